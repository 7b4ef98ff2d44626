"""The reference file the node's ``--reference FILE`` names: a CSV of
``t, x, y`` or a TOML ``[reference]`` table, read into the ``[reference]``
table a scenario takes (:func:`load_reference`), and a scenario given that
reference (:func:`with_reference`). No DDS is needed to read one.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from delaytrack.scenario import Scenario, ScenarioError, scenario_error
from delaytrack.textfile import MAX_CSV_BYTES, InputFileError, read_text, read_toml

__all__ = ["load_reference", "with_reference"]


def load_reference(path: Path) -> dict[str, Any]:
    """The reference ``--reference`` names, as a ``[reference]`` table.

    ``path`` is a CSV of ``t, x, y`` (s, m, m; a ``.csv`` file; a header row
    and ``#`` comments allowed), which becomes the ``samples`` kind (a spline
    through the rows, at rest at the last one after it), or a TOML file
    holding a ``[reference]`` table (a whole scenario file, whose other
    sections are ignored, or that table alone). A relative ``path`` of the
    ``file`` kind is made absolute against the directory of ``path``. The
    times are the node's reference clock (t = 0 at the first valid pose).
    The core checks the table when the scenario takes it.

    Raises
    ------
    ScenarioError
        The file cannot be read, is neither, or a row is malformed; the
        message begins with the file's name.
    """
    name = str(path)
    if path.suffix.lower() == ".csv":
        return _csv_reference(name, read_text(path, "reference file", MAX_CSV_BYTES))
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
    ``simulation.duration`` to fit (whole steps), and nothing else changes.

    Raises
    ------
    ScenarioError
        The core refuses the table (the message names the key).
    """
    changes: dict[str, Any] = {"reference": dict(table)}
    end = _reference_end(table)
    if end is not None and scenario.duration + scenario.delay > end:
        steps = math.floor((end - scenario.delay) / scenario.step + 1e-9)
        if steps >= 1:
            changes["duration"] = steps * scenario.step
    return scenario.with_(**changes)


def _reference_end(table: Mapping[str, Any]) -> float | None:
    """The last sample's time of a timed reference (s), or None."""
    t = table.get("t")
    if table.get("kind") == "samples" and isinstance(t, (list, tuple)) and t and isinstance(t[-1], (int, float)):
        return float(t[-1])
    if table.get("kind") == "file" and isinstance(table.get("path"), str):
        try:
            path = Path(table["path"])
            return float(_csv_reference(str(path), read_text(path, "reference file", MAX_CSV_BYTES))["t"][-1])
        except ScenarioError:
            return None  # the core reads the file and says what is wrong
    return None


def _csv_reference(name: str, text: str) -> dict[str, Any]:
    rows: list[tuple[float, float, float]] = []
    header = False
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != 3:
            raise scenario_error(name, f"line {number}: expected 3 columns t,x,y, not {len(cells)}")
        try:
            t, x, y = (float(c) for c in cells)
        except ValueError:
            if rows or header:
                raise scenario_error(name, f"line {number}: {line.strip()!r} is not three numbers") from None
            header = True  # the first row may name the columns
            continue
        if not all(math.isfinite(v) for v in (t, x, y)):
            raise scenario_error(name, f"line {number}: {line.strip()!r} is not finite")
        if rows and t <= rows[-1][0]:
            raise scenario_error(name, f"line {number}: t = {t:g} s is not after the row before (t = {rows[-1][0]:g} s)")
        rows.append((t, x, y))
    if len(rows) < 2:
        raise scenario_error(name, f"needs at least 2 rows of t,x,y, has {len(rows)}")
    return {"kind": "samples", "t": [r[0] for r in rows], "x": [r[1] for r in rows], "y": [r[2] for r in rows]}
