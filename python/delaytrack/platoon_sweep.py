"""Platoons on the sweep's batch runner (``delaytrack sweep`` of a platoon
file; docs/platoon.md, "Sweeps"): what a platoon sweep's parameters name,
how each run's platoon is made from the file, and one chunk of runs, each
summarised per robot.

A parameter of a platoon sweep is one of:

- a scenario key (``delay.input``, ``controller.gains``, ...): the file's own
  key, so the leader's and that of every follower that does not set its own
  (a follower's keys default to the leader's);
- ``followers.KEY``: every follower's ``KEY``, where ``KEY`` is
  ``time_gap`` (s), ``offset`` (m) or a key a follower may set (of
  ``[robot]``, ``[delay]``, ``[noise]``, ``[predictor]``, ``[controller]``,
  ``[plant]``);
- ``follower[i].KEY``: the i-th ``[[follower]]`` table's (1-based, as the
  core's refusals name it).

A run's row holds, besides its parameters, the platoon's worst cell
(``string_ratio`` and ``rms_error`` the largest over the followers,
``min_spacing`` the least) and every robot's own (``NAME.rms_error``; a
follower's ``NAME.string_ratio`` and ``NAME.min_spacing``), NaN where the
run failed, and ``failure`` (empty, or why it failed: the closed loop
diverged, naming the robot and when).

A sampled platoon (``simulation.mode = "sampled"``) is run tick by tick in
Python (:mod:`delaytrack.platoon_sampled`), the runs of a chunk one after
another (on Dask, chunks side by side), and summarised as the core
summarises a continuous one (:func:`summarize_sampled`).
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from delaytrack import _core
from delaytrack.scenario import KEYS, ScenarioError, scenario_error

#: The keys of a follower's link (beside the scenario keys it may set).
LINK_KEYS = {"time_gap": "float", "offset": "float"}
#: The scenario sections a follower may set (the core refuses the others).
FOLLOWER_SECTIONS = ("robot", "delay", "noise", "predictor", "controller", "plant")
#: The prefix of a key every follower takes.
EVERY = "followers."
_ONE = re.compile(r"follower\[([1-9][0-9]{0,5})\]\.(.+)", re.DOTALL)


def split_key(key: str) -> tuple[int | None, str] | None:
    """A platoon parameter's target and inner key: ``(None, KEY)`` for
    ``followers.KEY``, ``(i, KEY)`` for ``follower[i].KEY`` (i 1-based),
    None for a plain scenario key."""
    if key.startswith(EVERY):
        return None, key[len(EVERY) :]
    m = _ONE.fullmatch(key)
    return (int(m.group(1)), m.group(2)) if m else None


def key_kind(key: str) -> str | None:
    """The kind of one value of a follower's key (float, int, str, bool or
    triple), or None when ``key`` names no key a follower may be swept in."""
    target = split_key(key)
    if target is None:
        return None
    inner = target[1]
    if inner in LINK_KEYS:
        return LINK_KEYS[inner]
    entry = KEYS.get(inner)
    if entry is None or not entry["sweep"] or inner.split(".", 1)[0] not in FOLLOWER_SECTIONS:
        return None
    return str(entry["kind"])


def check_key(key: str, followers: int) -> None:
    """Refuses a follower's key that names no follower of a platoon of
    ``followers`` followers, or no key a follower may be swept in."""
    name = f"parameters.{key}"
    if key_kind(key) is None:
        sections = ", ".join(f"[{s}]" for s in FOLLOWER_SECTIONS)
        raise scenario_error(name, f"is not a follower's key that can be swept (time_gap, offset, or a key of {sections})")
    target = split_key(key)
    assert target is not None
    if target[0] is not None and target[0] > followers:
        raise scenario_error(name, f"there is no follower {target[0]}: the platoon has {followers} follower table(s)")


def _set(table: dict[str, Any], key: str, value: Any) -> None:
    """Sets a dotted ``section.name`` (or a link's bare ``name``) in a TOML table."""
    value = list(value) if isinstance(value, tuple) else value
    section, dot, name = key.partition(".")
    if not dot:
        table[key] = value
        return
    inner = table.get(section)
    inner = dict(inner) if isinstance(inner, dict) else {}
    inner[name] = value
    table[section] = inner


def run_document(document: Mapping[str, Any], run: Mapping[str, Any]) -> dict[str, Any]:
    """The platoon file ``document`` with one run's values set (see the
    module's text); ``document`` itself is not changed."""
    doc = copy.deepcopy(dict(document))
    followers = doc.get("follower", [])
    for key, value in run.items():
        target = split_key(key)
        if target is None:
            _set(doc, key, value)
        elif target[0] is None:
            for table in followers:
                _set(table, target[1], value)
        else:
            _set(followers[target[0] - 1], target[1], value)
    return doc


def metric_columns(names: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    """A platoon sweep's result columns and their kinds, for the robots ``names``
    (the leader first)."""
    out = [("string_ratio", "float"), ("rms_error", "float"), ("min_spacing", "float")]
    for i, name in enumerate(names):
        out.append((f"{name}.rms_error", "float"))
        if i > 0:
            out += [(f"{name}.string_ratio", "float"), (f"{name}.min_spacing", "float")]
    return (*out, ("failure", "str"))


def default_window(duration: float) -> float:
    """The RMS window when the spec gives none: the last 10 s, or the run's
    second half when shorter (as ``platoon-map``)."""
    return min(10.0, duration / 2)


def summarize_sampled(document: dict[str, Any], window: float) -> list[dict[str, float]] | str:
    """A sampled platoon run and summarised as the core summarises a
    continuous one (:func:`delaytrack._core.summarize_platoons`): per robot,
    ``rms_error`` over the last ``window`` s, ``error_norm``,
    ``min_spacing`` and ``string_ratio`` (NaN for the leader's last two);
    or the reason it failed."""
    from delaytrack.platoon import Platoon
    from delaytrack.platoon_sampled import simulate_sampled_platoon

    try:
        result = simulate_sampled_platoon(Platoon(document), ["t", "pose", "reference"])
        window = min(window, float(result.t[-1]))  # a window past the run's length: the whole run, as the core takes it
        metrics = {m.name: m for m in result.metrics(window)}
    except ScenarioError as e:
        return f"refused: {e}"
    except _core.SimulationError as e:
        return str(e)
    t = result.t
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    out = []
    for name, run in result.runs.items():
        dist = run.position_error()
        row = {"rms_error": float(np.sqrt(np.mean(dist[t >= t[-1] - window] ** 2))), "error_norm": float(np.sqrt(np.sum(dist**2) * dt))}
        m = metrics.get(name)
        row["min_spacing"] = math.nan if m is None else m.min_spacing
        row["string_ratio"] = math.nan if m is None else m.string_ratio
        out.append(row)
    return out


def run_platoon_chunk(document: dict[str, Any], runs: list[dict[str, Any]], tail: float | None) -> dict[str, np.ndarray]:
    """Runs one chunk of a platoon sweep on the core's thread pool (a
    sampled platoon's runs in Python, :func:`summarize_sampled`), each run
    ``document`` with its values set, results in the chunk's order (the
    columns of :func:`metric_columns`), each run's RMS taken over its last
    ``tail`` s (None: :func:`default_window` of its duration).

    A module-level function of plain arguments, so a Dask worker can run it.
    A run whose platoon is refused here (the spec's check passed it, so only
    a worker of another core could) fails with the core's reason, and the
    chunk goes on.
    """
    results: dict[int, Any] = {}
    by_window: dict[float, list[tuple[int, Any]]] = {}
    names: tuple[str, ...] = ()
    for k, run in enumerate(runs):
        try:
            p = _core.Platoon(run_document(document, run))
        except ScenarioError as e:
            results[k] = f"refused: {e}"
            continue
        names = names or tuple(p.names)
        leader = p.documents()[0]["simulation"]
        window = default_window(float(leader["duration"])) if tail is None else tail
        if leader.get("mode") == "sampled":
            results[k] = summarize_sampled(run_document(document, run), window)
        else:
            by_window.setdefault(window, []).append((k, p))
    for window, group in by_window.items():  # one window per call of the core's runner
        for (k, _), result in zip(group, _core.summarize_platoons([p for _, p in group], window), strict=True):
            results[k] = result
    if not names:
        names = ("leader", *(str(f.get("name", "")) for f in document.get("follower", [])))
    columns = metric_columns(names)
    out: dict[str, list[Any]] = {c: [] for c, _ in columns}
    for k in range(len(runs)):
        result = results[k]
        if isinstance(result, str):
            for c, _ in columns:
                out[c].append(result if c == "failure" else math.nan)
            continue
        followers = result[1:]
        row: dict[str, Any] = {
            "string_ratio": max(r["string_ratio"] for r in followers),
            "rms_error": max(r["rms_error"] for r in followers),
            "min_spacing": min(r["min_spacing"] for r in followers),
            "failure": "",
        }
        for i, (name, r) in enumerate(zip(names, result, strict=True)):
            row[f"{name}.rms_error"] = r["rms_error"]
            if i > 0:
                row[f"{name}.string_ratio"] = r["string_ratio"]
                row[f"{name}.min_spacing"] = r["min_spacing"]
        for c, _ in columns:
            out[c].append(row[c])
    return {c: np.asarray(v, dtype=object if kind == "str" else float) for (c, kind), v in zip(columns, out.values(), strict=True)}
