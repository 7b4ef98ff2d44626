"""The reference file the node's ``--reference FILE`` names: a CSV of
``t, x, y`` or a TOML ``[reference]`` table, read into the ``[reference]``
table a scenario takes (:func:`load_reference`), and a scenario given that
reference (:func:`with_reference`). No DDS is needed to read one.

A CSV is not parsed here: it becomes the ``file`` reference kind, which
the core reads (``crates/delaytrack-core/src/reference/samples.rs``), so a
CSV given to the node and one named by a scenario's ``[reference]`` are
accepted and refused alike, with the same messages (docs/scenario.md).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from delaytrack.scenario import Scenario, ScenarioError, scenario_error
from delaytrack.textfile import MAX_CSV_BYTES, InputFileError, read_text, read_toml

__all__ = ["load_reference", "with_reference"]


def load_reference(path: Path) -> dict[str, Any]:
    """The reference ``--reference`` names, as a ``[reference]`` table.

    ``path`` is a CSV of ``t, x, y`` (s, m, m; a ``.csv`` file), which
    becomes the ``file`` kind with ``path`` made absolute: the core reads it
    when the scenario takes the table (a header row, blank lines and ``#``
    comments allowed, at least 6 rows, ``t`` increasing, no step faster than
    10 m/s, no byte-order mark; a spline through the rows, at rest at the
    last one after it; docs/scenario.md). Or a TOML file holding a
    ``[reference]`` table (a whole scenario file, whose other sections are
    ignored, or that table alone); a relative ``path`` of the ``file`` kind
    is made absolute against the directory of ``path``. The times are the
    node's reference clock (t = 0 at the first valid pose). The core checks
    the table when the scenario takes it (:func:`with_reference`).

    Raises
    ------
    ScenarioError
        The TOML file cannot be read, is not TOML or has no ``[reference]``
        table; the message begins with the file's name. (A CSV is read, and
        refused, by the core when the scenario takes it.)
    """
    name = str(path)
    if path.suffix.lower() == ".csv":
        return {"kind": "file", "path": os.path.abspath(path)}
    try:  # size, nesting and encoding checked before parsing
        doc = read_toml(path, "reference file")
    except InputFileError as e:
        if "not valid TOML" not in e.problem:
            raise
        raise InputFileError(path, f"{e.problem}; a CSV of t,x,y must end in .csv") from None
    table = doc.get("reference", doc if "kind" in doc else None)
    if not isinstance(table, dict):
        raise scenario_error(name, "no [reference] table")
    table = dict(table)
    if table.get("kind") == "file" and isinstance(table.get("path"), str) and not os.path.isabs(table["path"]):
        table["path"] = os.path.abspath(os.path.join(path.parent, table["path"]))
    return table


def with_reference(scenario: Scenario, table: Mapping[str, Any]) -> Scenario:
    """``scenario`` with ``table`` as its ``[reference]``.

    ``simulate`` needs the reference to last ``simulation.duration + h``; a
    node runs until stopped and has no use for that key, and a timed
    reference (``samples``, ``file``) rests at its last point after its
    last sample. So a timed reference that ends sooner shortens
    ``simulation.duration`` to the longest that fits: whole steps, and in
    the sampled mode whole control periods (s). The node then tracks the
    path to its end and holds its last point, whatever time it ends at.
    Nothing else changes. A path that ends before ``h`` plus one step (one
    control period) leaves no duration to run and is refused by the core.

    Raises
    ------
    ScenarioError
        The core refuses the table, or the CSV it names (the message names
        the key, ``reference.path`` for the CSV, and the file's row).
    """
    changes: dict[str, Any] = {"reference": dict(table)}
    end = _reference_end(table)
    if end is not None and scenario.duration + scenario.delay > end:
        unit = scenario.control_period if scenario.mode == "sampled" and scenario.control_period else scenario.step
        count = math.floor((end - scenario.delay) / unit + 1e-9)
        if count >= 1:
            changes["duration"] = count * unit
    return scenario.with_(**changes)


def _reference_end(table: Mapping[str, Any]) -> float | None:
    """The last sample's time of a timed reference (s), or None when there
    is none to find (the core then says what is wrong with the table)."""
    t = table.get("t")
    if table.get("kind") == "samples" and isinstance(t, (list, tuple)) and t and isinstance(t[-1], (int, float)):
        return float(t[-1])
    if table.get("kind") == "file" and isinstance(table.get("path"), (str, os.PathLike)):
        return _csv_end(Path(table["path"]))
    return None


# The cells of a CSV row as the core splits them.
_CELLS = re.compile(r"[,;\t]")


def _csv_end(path: Path) -> float | None:
    """The time (s) in the last row of the reference CSV ``path``, or None
    if it cannot be read or that row is not a number.

    Only the end is read here, to fit ``simulation.duration``; the core
    reads the whole file and is the one that accepts or refuses it (a file
    it refuses is refused whatever this returns)."""
    try:
        text = read_text(path, "reference file", MAX_CSV_BYTES)
    except ScenarioError:
        return None  # the core reads the file and says what is wrong
    for line in reversed(text.splitlines()):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            end = float(_CELLS.split(line, 1)[0].strip())
        except ValueError:
            return None
        return end if math.isfinite(end) else None
    return None
