"""Parameter sweeps: many closed-loop runs, one table row per run.

``delaytrack sweep SPEC.toml --out runs.parquet [--scheduler tcp://HOST:PORT]``
runs a grid, or a seeded random sample, over any scenario parameters on the
core's batch runner (rayon, all local cores) or, with ``--scheduler``, on a
Dask cluster (``pip install "delaytrack[cluster]"``, i.e. dask.distributed),
in chunks of many runs per task. Each run is summarised in the core as it
goes (no trajectory is kept; see ``delaytrack._core.run_batch``).

SPEC format (TOML)::

    scenario = "paper.toml"     # base scenario; a path relative to the spec
                                # file, or "paper" for the built-in one
    mode = "random"             # "grid": every combination of the values
                                # "random": `samples` draws, seeded by `seed`
    samples = 200               # random only: number of runs (>= 1)
    seed = 0                    # random only: the sampler's seed (>= 0)
    chunk = 64                  # runs per task and per part file (default 64)

    [summary]                   # optional: how a run is judged
    tolerance = 1e-6            # converged: prediction error below this, m/rad
    settle_radius = 0.01        # settle time: position error stays below, m
    final_window = 1.0          # s
    blow_up = 1e3
    tail = 40.0                 # RMS window, s (default: the last lap)

    [parameters]                # dotted scenario keys (docs/scenario.md)
    "controller.gains" = [[1.0, 5.0, 2.0], [2.0, 5.0, 2.0]]   # a list: grid values, or random choices
    "predictor.stages" = { low = 2, high = 4 }                # random: integers, inclusive
    "predictor.gains" = { low = [2.0, 2.0, 2.0], high = [8.0, 8.0, 8.0] }  # random: uniform in the box, 1/s
    "delay.input" = { choices = [0.06, 0.12, 0.18] }          # random: one of these (see below), s
    "controller.error" = { choices = ["paper", "robot-frame"] }

A parameter is any key of the scenario (``robot.initial_pose``,
``delay.input``, ``delay.actual``, ``noise.position`` / ``heading`` /
``seed``, ``predictor.stages`` / ``gains`` / ``initial`` / ``kind``,
``controller.gains`` / ``error``, ``reference.*``, ``simulation.step`` /
``duration``, and any plant option the scenario has). In ``grid`` mode every
parameter is a non-empty list; in ``random`` mode a list (or
``{choices = [...]}``) is drawn from uniformly and ``{low, high}`` (numbers,
or triples for the triple-valued keys) uniformly in the box; integer keys
draw integers. A value that is a triple (``controller.gains``,
``predictor.gains`` — one triple for all stages —, ``robot.initial_pose``)
becomes three columns ``KEY_1``, ``KEY_2``, ``KEY_3``.

Runs of one structure in a chunk (step, delay, stages, …) run eight to a
SIMD group, so in ``grid`` mode, where the last parameter varies fastest,
list the parameters that change the structure first.

Every run must be a valid scenario, whose ``simulation.step`` divides its
``h/n`` (and ``delay.actual`` and the duration) into whole steps. A delay
drawn uniformly from ``{low, high}`` essentially never does (the spec is
refused, naming ``simulation.step``): draw it from ``choices`` on that grid
instead, as above, where every choice is a multiple of ``n`` × 1 ms (the
paper scenario's step) for each ``n`` drawn.

A platoon file (a scenario with ``[[follower]]`` tables) is swept the
same way, each run summarised per robot; its parameters may also name every
follower's keys (``followers.time_gap``) or one follower's
(``follower[2].delay.input``): see :mod:`delaytrack.platoon_sweep`.

Output: a Parquet file, one row per run, in the sweep's order: ``run``
(0..N−1), the parameters, then ``converged``, ``rms_position_error`` (m),
``settling_time`` (s; NaN when it does not settle), ``peak_linear_speed``
(m/s), ``peak_angular_speed`` (rad/s), ``final_prediction_error``,
``diverged_at`` (s; NaN when it did not) and ``end_time``.

Resuming: while a sweep runs, each finished chunk is written to
``OUT.parts/part-NNNNNN.parquet`` under a temporary name, fsync'ed, renamed
into place and the directory fsync'ed; only at the end are the parts joined
into OUT and removed. An interrupted sweep keeps its finished chunks, and the
same command again runs only the missing ones (a different spec with the same
OUT is refused). Each part's Parquet key-value metadata records the spec's
digest (of the resolved runs, the base scenario's document, the summary
options and the chunk size), the core's version, its chunk, its run ids and
the SHA-256 of its rows' columns. On resuming, a part that cannot be read, is
empty, comes from another spec or core, has other columns, fails its
checksum, holds run ids out of range, already taken by another part, or not
those of the chunk its name claims, or parameter values other than the
spec's, is renamed to ``*.rejected`` (never deleted), named on one line of
stderr with the reason, and its runs are computed again: OUT holds run ids
0 … N − 1 once each, in order. (The checksum finds damage and hand edits; it
is not a signature: whoever can write the directory can write a consistent
part, though not one with other parameter values.)

Errors: a bad spec raises :class:`ScenarioError` naming the key (e.g.
``parameters.predictor.stages: ...``); the command prints it on one line and
exits with status 2. A spec of more than :data:`MAX_RUNS` runs (a grid's
product of list lengths, or ``samples``) is refused before any run is drawn,
and one of more than :data:`MAX_WORK` steps of work (the sum over its runs of
``simulation.duration / simulation.step``) before any run is checked or
run; ``max_work`` (``--max-work``) raises that budget.

Parts are read with care too: a part's file must be a regular file
(:func:`delaytrack.textfile.open_regular`), and its Parquet footer (key-value
metadata, schema, row count, the sizes it declares) is checked before any
of its columns is read, so a foreign or oversized part is set aside unread.

A ``--scheduler`` address is checked before anything connects
(:func:`scheduler_address`): a malformed one is refused, and one that is
not on this machine's loopback is named in a one-line warning (Dask's
protocol is unauthenticated: whoever reaches the scheduler can run code on
its workers and read or change the runs).
"""

from __future__ import annotations

import hashlib
import ipaddress
import itertools
import json
import math
import os
import re
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from delaytrack import _core, platoon_sweep
from delaytrack.platoon import Platoon, is_platoon
from delaytrack.progress import Progress
from delaytrack.scenario import KEYS, Scenario, ScenarioError, paper_scenario, parse_scenario, resolve_paths, scenario_error
from delaytrack.textfile import InputFileError, open_regular, quote, read_text, read_toml

# The run summaries a sweep keeps, in the order of its table's columns.
_Metric = Literal[
    "converged",
    "rms_position_error",
    "settling_time",
    "peak_linear_speed",
    "peak_angular_speed",
    "final_prediction_error",
    "diverged_at",
    "end_time",
]
METRICS: tuple[_Metric, ...] = get_args(_Metric)
#: The result columns of a sweep of one robot, and their kinds.
SCENARIO_COLUMNS: tuple[tuple[str, str], ...] = tuple((m, "bool" if m == "converged" else "float") for m in METRICS)
SUMMARY_KEYS = {"tolerance", "settle_radius", "final_window", "blow_up", "tail"}
# The most runs one spec may ask for, checked before any run is drawn or
# combined (each run is held as a dict and checked by the core, so the work
# of reading a spec grows with it); split a larger sweep into several specs.
MAX_RUNS = 1_000_000
# The most work one spec may ask for, in steps: the sum over its runs of
# simulation.duration / simulation.step. 1e10 steps take some 7.5 minutes on
# two cores at the 2.2e7 steps/s measured for the paper's runs (64 runs of
# 60 s at 1 ms through _core.run_batch in 0.17 s); a spec of 1e6 paper runs
# (6e10 steps, 45 minutes) is refused unless the budget is raised.
MAX_WORK = 1e10
TOP_KEYS = {"scenario", "mode", "samples", "seed", "chunk", "summary", "parameters"}


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the base scenario (or platoon), the runs' parameter
    values, the summary options and the chunk size.

    Attributes
    ----------
    base : Scenario or Platoon
        The scenario, or the platoon (:mod:`delaytrack.platoon_sweep`), every
        run starts from.
    keys : tuple of str
        The swept keys, in spec order.
    runs : list of dict
        One dict per run, key → value (a float, int, str or 3-tuple).
    summary : dict
        Keyword options of ``_core.run_batch`` (a platoon's: ``tail``, its
        RMS window in s, when the spec gives one).
    chunk : int
        Runs per task.
    digest : str
        A hash of all the above (a resumed sweep must match it).
    columns : tuple of (name, kind)
        The result columns of each row, after ``run`` and the parameters.
    """

    base: Scenario | Platoon
    keys: tuple[str, ...]
    runs: list[dict[str, Any]]
    summary: dict[str, float]
    chunk: int
    digest: str
    columns: tuple[tuple[str, str], ...] = SCENARIO_COLUMNS

    def chunks(self) -> list[list[dict[str, Any]]]:
        """The runs in chunks of ``chunk``, in order."""
        return [self.runs[i : i + self.chunk] for i in range(0, len(self.runs), self.chunk)]


# --- reading a spec -------------------------------------------------------------------


def _kind(key: str) -> str:
    """The kind of one value of ``key`` (the schema's, or a follower's key's:
    :func:`delaytrack.platoon_sweep.key_kind`): float, int, str or triple."""
    return platoon_sweep.key_kind(key) or str(KEYS[key]["kind"])


def _brief(v: Any) -> str:
    """``v`` as an error quotes it: at most 40 characters of its text (a
    string's, else its ``repr``), control characters escaped
    (:func:`delaytrack.textfile.quote`; an error names the value, not all of it)."""
    return quote(v)


def _value(name: str, kind: str, v: Any) -> Any:
    """One parameter value, checked for its kind."""
    if kind == "triple":
        if not (isinstance(v, list) and len(v) == 3):
            raise scenario_error(name, f"each value must be three numbers, not {_brief(v)}")
        return tuple(_value(name, "float", x) for x in v)
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise scenario_error(name, f"each value must be an integer, not {_brief(v)}")
        if not -(2**63) <= v < 2**63:
            raise scenario_error(name, f"{_brief(v)} does not fit a 64-bit integer")
        return int(v)
    if kind == "float":
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, int) and abs(v) > 2**1023):
            raise scenario_error(name, f"each value must be a finite number, not {_brief(v)}")
        if not math.isfinite(v):
            raise scenario_error(name, f"each value must be a finite number, not {_brief(v)}")
        return float(v)
    if kind == "str" and not isinstance(v, str):
        raise scenario_error(name, f"each value must be a string, not {_brief(v)}")
    if kind == "bool" and not isinstance(v, bool):
        raise scenario_error(name, f"each value must be true or false, not {_brief(v)}")
    return v


def _draw(name: str, kind: str, rule: Any, count: int, rng: np.random.Generator) -> list[Any]:
    """``count`` random values of one parameter."""
    if isinstance(rule, list):
        rule = {"choices": rule}
    if not isinstance(rule, dict):
        raise scenario_error(name, "in random mode must be a list of choices or a table {low, high} or {choices}")
    extra = set(rule) - {"low", "high", "choices"}
    if extra:
        raise scenario_error(f"{name}.{sorted(extra)[0]}", "unknown key (expected low, high or choices)")
    if "choices" in rule:
        if set(rule) != {"choices"}:
            raise scenario_error(name, "give either choices or low and high, not both")
        choices = rule["choices"]
        if not isinstance(choices, list) or not choices:
            raise scenario_error(f"{name}.choices", "must be a non-empty list")
        vals = [_value(name, kind, c) for c in choices]
        return [vals[i] for i in rng.integers(0, len(vals), size=count)]
    for b in ("low", "high"):
        if b not in rule:
            raise scenario_error(f"{name}.{b}", "is missing")
    if kind not in ("float", "int", "triple"):
        raise scenario_error(name, "low/high need a numeric key; give choices instead")
    lo, hi = _value(f"{name}.low", kind, rule["low"]), _value(f"{name}.high", kind, rule["high"])
    if np.any(np.asarray(hi) < np.asarray(lo)):
        raise scenario_error(f"{name}.high", f"{_brief(rule['high'])} is below low {_brief(rule['low'])}")
    with np.errstate(over="ignore"):
        if kind != "int" and not np.all(np.isfinite(np.asarray(hi) - np.asarray(lo))):
            raise scenario_error(f"{name}.high", "high - low must be a finite number (the box is too wide to draw from)")
    if kind == "int":
        return [int(x) for x in rng.integers(lo, hi + 1, size=count)]
    if kind == "triple":
        a = rng.uniform(np.asarray(lo), np.asarray(hi), size=(count, 3))
        return [tuple(float(x) for x in row) for row in a]
    return [float(x) for x in rng.uniform(lo, hi, size=count)]


def _int_option(doc: dict[str, Any], key: str, default: int | None, minimum: int) -> int:
    v = doc.get(key, default)
    if v is None:
        raise scenario_error(key, "is missing")
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise scenario_error(key, f"must be an integer >= {minimum}, not {_brief(v)}")
    return v


def parse_spec(doc: dict[str, Any], root: Path = Path("."), *, max_work: float = MAX_WORK) -> SweepSpec:
    """Validates a parsed sweep spec; relative paths are taken from ``root``.

    ``max_work`` is the work budget, in steps (:data:`MAX_WORK`; see
    :func:`work`).

    Raises
    ------
    ScenarioError
        For any document that is not a valid spec, naming the key, on one
        line (unprintable characters of the document's keys and values are
        escaped); a spec of more than :data:`MAX_RUNS` runs is refused before
        any run is drawn, one of more than ``max_work`` steps before any run
        is checked.
    """
    try:
        return _parse_spec(doc, root, max_work)
    except ScenarioError as e:
        key, problem = str(getattr(e, "key", "")), str(getattr(e, "problem", e))
        if (key + problem).isprintable() and len(key) <= 200 and len(problem) <= 1000:
            raise
        raise scenario_error(_cut(_printable(key), 200), _cut(_printable(problem), 1000)) from None


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _parse_spec(doc: dict[str, Any], root: Path, max_work: float) -> SweepSpec:
    if not isinstance(doc, dict):
        raise scenario_error("spec", f"must be a table of keys, not {type(doc).__name__}")
    for k in doc:
        if k not in TOP_KEYS:
            raise scenario_error(str(k) or '""', f"unknown key (expected one of: {', '.join(sorted(TOP_KEYS))})")
    src = doc.get("scenario", "paper")
    if not isinstance(src, str) or not src or "\x00" in src:
        raise scenario_error("scenario", f'must be a path (string) or "paper", not {_brief(src)}')
    base: Scenario | Platoon
    if src == "paper":
        base = paper_scenario()
    else:
        try:
            base = _load_base(root / src)
        except ScenarioError as e:
            raise scenario_error("scenario", str(e)) from None
        except (OSError, ValueError) as e:  # a name the OS refuses (too long, ...)
            raise scenario_error("scenario", f"cannot read {_brief(src)}: {e}") from None
    platoon = base if isinstance(base, Platoon) else None
    mode = doc.get("mode", "grid")
    if not isinstance(mode, str) or mode not in ("grid", "random"):
        raise scenario_error("mode", f'must be "grid" or "random", not {_brief(mode)}')
    chunk = _int_option(doc, "chunk", 64, 1)
    summary_doc = doc.get("summary", {})
    if not isinstance(summary_doc, dict):
        raise scenario_error("summary", "must be a table ([summary])")
    summary = {}
    for k, v in summary_doc.items():
        if k not in SUMMARY_KEYS:
            raise scenario_error(f"summary.{k}", f"unknown key (expected one of: {', '.join(sorted(SUMMARY_KEYS))})")
        if platoon is not None and k != "tail":
            raise scenario_error(f"summary.{k}", "applies to a sweep of one robot; a platoon's runs are summarised over the last tail s")
        v = _value(f"summary.{k}", "float", v)
        if v <= 0:
            raise scenario_error(f"summary.{k}", f"must be > 0, not {_brief(v)}")
        summary[k] = v
    params = doc.get("parameters")
    if not isinstance(params, dict) or not params:
        raise scenario_error("parameters", "must be a non-empty table ([parameters]) of scenario keys")
    keys = tuple(params)
    for key in keys:
        if isinstance(key, str) and platoon_sweep.split_key(key) is not None:
            if platoon is None:
                raise scenario_error(f"parameters.{key}", "names followers, and the scenario is not a platoon (no [[follower]] tables)")
            platoon_sweep.check_key(key, len(platoon) - 1)
        elif not isinstance(key, str) or key not in KEYS or not KEYS[key]["sweep"]:
            raise scenario_error(f"parameters.{key}", "is not a scenario key that can be swept")
    if mode == "grid":
        for k in ("samples", "seed"):
            if k in doc:
                raise scenario_error(k, 'applies to mode = "random" only')
        axes = []
        for key in keys:
            vals = params[key]
            if not isinstance(vals, list) or not vals:
                raise scenario_error(f"parameters.{key}", "must be a non-empty list of values in grid mode")
        size = math.prod(len(params[key]) for key in keys)
        if size > MAX_RUNS:
            raise scenario_error("parameters", f"the grid has {size} runs; a spec may have at most {MAX_RUNS} (split it)")
        for key in keys:
            axes.append([_value(f"parameters.{key}", _kind(key), v) for v in params[key]])
        runs = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*axes)]
    else:
        samples = _int_option(doc, "samples", None, 1)
        if samples > MAX_RUNS:
            raise scenario_error("samples", f"{samples} runs; a spec may have at most {MAX_RUNS} (split it)")
        seed = _int_option(doc, "seed", 0, 0)
        rng = np.random.default_rng(seed)
        columns = [_draw(f"parameters.{k}", _kind(k), params[k], samples, rng) for k in keys]
        runs = [dict(zip(keys, row, strict=True)) for row in zip(*columns, strict=True)]
    _check_work(base, runs, max_work, "parameters" if mode == "grid" else "samples")
    # Check every distinct run against the core's rules (all its values
    # together: a step must divide h/n whichever of them is swept).
    seen: set[str] = set()
    for i, run in enumerate(runs):
        fp = json.dumps(run, sort_keys=True, default=list)
        if fp in seen:
            continue
        seen.add(fp)
        try:
            if platoon is None:
                assert isinstance(base, Scenario)
                base.with_values(run)
            else:
                Platoon(platoon_sweep.run_document(platoon.document, run))
        except ScenarioError as e:
            key = getattr(e, "key", "")
            name = f"parameters.{key}" if key in keys else (key or "parameters")
            problem = getattr(e, "problem", str(e))
            shown = ", ".join(f"{k} = {list(v) if isinstance(v, tuple) else _brief(v)}" for k, v in run.items())
            raise scenario_error(name, f"{problem} (run {i}: {shown})") from None
    document = base.document() if isinstance(base, Scenario) else base.document
    blob = json.dumps({"base": document, "runs": runs, "summary": summary, "chunk": chunk}, sort_keys=True, default=list)
    results = SCENARIO_COLUMNS if platoon is None else platoon_sweep.metric_columns(platoon.names)
    return SweepSpec(base, keys, runs, summary, chunk, hashlib.sha256(blob.encode()).hexdigest()[:16], results)


def _load_base(path: Path) -> Scenario | Platoon:
    """The scenario file a spec names, or the platoon when it has
    ``[[follower]]`` tables (at least one)."""
    doc = resolve_paths(read_toml(path, "scenario file"), path.parent)
    if not is_platoon(doc):
        return parse_scenario(doc, name=path.stem, source=path)
    platoon = Platoon(doc, source=path)
    if len(platoon) < 2:
        raise scenario_error("follower", "a platoon sweep needs at least one [[follower]] table")
    return platoon


def work(base: Scenario | Platoon, runs: list[dict[str, Any]]) -> float:
    """The work of ``runs`` (each ``base`` with its values set), in steps:
    the sum of ``simulation.duration / simulation.step`` over the runs and
    their robots (one, or a platoon's).

    A value the core would refuse (not a positive finite number) counts as
    the base's; the core names it when the run is checked."""

    def positive(v: Any, default: float) -> float:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        return float(v) if ok else default

    one = base if isinstance(base, Scenario) else base.scenarios[0]
    robots = 1 if isinstance(base, Scenario) else len(base)
    if not any("simulation.duration" in r or "simulation.step" in r for r in runs[:1]):
        return float(robots * len(runs) * one.duration / one.step)
    per_run = (positive(r.get("simulation.duration"), one.duration) / positive(r.get("simulation.step"), one.step) for r in runs)
    return robots * math.fsum(per_run)


def _check_work(base: Scenario | Platoon, runs: list[dict[str, Any]], max_work: float, key: str) -> None:
    """Refuses ``runs`` whose :func:`work` is over ``max_work`` steps."""
    total = work(base, runs)
    if total > max_work:
        per = total / len(runs)
        raise scenario_error(
            key,
            f"{len(runs):,} runs × {per:.3g} steps (simulation.duration / simulation.step, over a run's robots) "
            f"is {total:.3g} steps of work; "
            f"the budget is {max_work:.3g} steps (fewer or shorter runs, or raise it with --max-work)",
        )


def load_spec(path: str | Path, *, max_work: float = MAX_WORK) -> SweepSpec:
    """Reads and validates a sweep spec file (see the module docstring);
    ``max_work`` is the work budget in steps (:func:`parse_spec`)."""
    path = Path(path)
    doc = read_toml(path, "sweep spec")  # size, nesting and encoding checked before parsing
    return parse_spec(doc, root=path.parent, max_work=max_work)


# --- the scheduler's address ----------------------------------------------------------

# Dask's address schemes; "inproc" is this process.
_SCHEMES = ("tcp", "tls", "ucx", "ws", "wss", "inproc")
_LABEL = r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_HOST_NAME = re.compile(rf"(?=.{{1,253}}\Z){_LABEL}(?:\.{_LABEL})*\.?")


def scheduler_address(address: str) -> tuple[str, bool]:
    """The Dask scheduler ``address`` checked, without connecting: the
    address as given and whether it is on this machine's loopback.

    An address is ``[SCHEME://]HOST:PORT`` (``SCHEME`` one of tcp, tls,
    ucx, ws, wss; tcp when absent; ``HOST`` an IPv4 address, an IPv6 one in
    brackets or a host name; ``PORT`` 1 to 65535), or ``inproc://…`` (this
    process). Loopback means ``localhost`` or a loopback IP address
    (127.0.0.0/8, ::1); any other host, names included (they are not
    looked up), is taken as not local.

    Raises
    ------
    ScenarioError
        The address is malformed (key ``--scheduler``; the message quotes at
        most 40 characters of it).
    """

    def bad(why: str) -> ScenarioError:
        return scenario_error("--scheduler", f"{quote(address)} is not a Dask scheduler address ({why}); give tcp://HOST:PORT")

    if not isinstance(address, str) or not address or not address.isprintable() or any(c.isspace() for c in address):
        raise bad("empty, or holds spaces or control characters")
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in _SCHEMES:
        raise bad(f"the scheme {quote(scheme)} is not one of {', '.join(_SCHEMES)}")
    if scheme == "inproc":
        return address, True
    if rest.startswith("["):
        host, close, tail = rest[1:].partition("]")
        if not close or not tail.startswith(":"):
            raise bad("an IPv6 address in brackets must be followed by :PORT")
        port = tail[1:]
        try:
            ip: ipaddress.IPv4Address | ipaddress.IPv6Address | None = ipaddress.IPv6Address(host)
        except ValueError:
            raise bad(f"{quote(host)} is not an IPv6 address") from None
    else:
        host, colon, port = rest.rpartition(":")
        if not colon or not host:
            raise bad("no HOST:PORT")
        try:
            ip = ipaddress.IPv4Address(host)
        except ValueError:
            ip = None
            if not _HOST_NAME.fullmatch(host) or host.replace(".", "").isdigit():
                raise bad(f"{quote(host)} is not a host name or an IPv4 address") from None
    if not (port.isascii() and port.isdigit() and 1 <= int(port) <= 65535):
        raise bad(f"the port {quote(port)} is not a number from 1 to 65535")
    local = ip.is_loopback if ip is not None else host.rstrip(".").lower() in ("localhost", "localhost.localdomain")
    return address, local


def _warn_remote(address: str, warn: Warn) -> None:
    """Checks ``address`` and warns, in one line, when it is not on loopback."""
    _, local = scheduler_address(address)
    if not local:
        warn(
            f"--scheduler {quote(address, 80)} is not on this machine's loopback: Dask's protocol is unauthenticated, "
            "so whoever can reach that scheduler can run code on its workers and read or change the runs; "
            "use it only on a network you trust"
        )


# --- running --------------------------------------------------------------------------


def run_chunk(config: Scenario, runs: list[dict[str, Any]], summary: dict[str, float]) -> dict[str, np.ndarray]:
    """Runs one chunk through the core's batch runner, each run the base
    scenario with its values set, results in the chunk's order.

    A module-level function of plain arguments, so a Dask worker can run it.
    """
    keys = list(runs[0]) if runs else []
    cols: dict[str, Any] = {key: [r[key] for r in runs] for key in keys}  # the core reads tuples as lists
    if not cols:  # one override column is needed to set the batch length
        cols["simulation.step"] = [config.step] * len(runs)
    res = _core.run_batch(config, cols, **summary)
    return {m: np.asarray(res[m]) for m in METRICS}


def _schema(spec: SweepSpec) -> Any:
    """The pyarrow schema of the sweep's rows: ``run``, the parameter columns, the metrics."""
    import pyarrow as pa

    types = {"int": pa.int64(), "float": pa.float64(), "str": pa.string(), "bool": pa.bool_()}
    fields = [pa.field("run", pa.int64())]
    for key in spec.keys:
        kind = _kind(key)
        if kind == "triple":
            fields += [pa.field(f"{key}_{c}", pa.float64()) for c in (1, 2, 3)]
        else:
            fields.append(pa.field(key, types[kind]))
    fields += [pa.field(m, types[kind]) for m, kind in spec.columns]
    return pa.schema(fields)


def _inputs(spec: SweepSpec, start: int, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``run`` and parameter columns of the runs ``start``, ``start + 1``, ..."""
    data: dict[str, Any] = {"run": np.arange(start, start + len(runs), dtype=np.int64)}
    for key in spec.keys:
        vals = [r[key] for r in runs]
        if _kind(key) == "triple":
            a = np.asarray(vals, dtype=float).reshape(len(runs), 3)
            for c in range(3):
                data[f"{key}_{c + 1}"] = a[:, c]
        else:
            data[key] = vals
    return data


def _table(spec: SweepSpec, start: int, runs: list[dict[str, Any]], res: dict[str, np.ndarray]) -> Any:
    """A pyarrow Table of one chunk's rows."""
    import pyarrow as pa

    return pa.table({**_inputs(spec, start, runs), **res}, schema=_schema(spec))


def _checksum(table: Any) -> str:
    """SHA-256 of a table's rows: each column's name, type and null count,
    then its values (fixed-width types as little-endian bytes, others as
    JSON), so equal rows give equal digests whatever the file's layout."""
    import pyarrow as pa

    h = hashlib.sha256(f"rows {table.num_rows}\n".encode())
    for name, col in zip(table.column_names, table.columns, strict=True):
        h.update(json.dumps([name, str(col.type), col.null_count]).encode() + b"\n")
        if pa.types.is_integer(col.type) or pa.types.is_floating(col.type) or pa.types.is_boolean(col.type):
            a = np.asarray(col.to_numpy())
            h.update(np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tobytes())
        else:
            h.update(json.dumps(col.to_pylist(), default=repr).encode())
        h.update(b"\n")
    return h.hexdigest()


# Keys of the Parquet key-value metadata of a part (and of the joined file).
_FORMAT = "delaytrack-sweep-part/1"
_META = ("format", "spec_digest", "core", "chunk", "runs", "sha256")


def _stamped(table: Any, spec: SweepSpec, chunk: int | None, start: int) -> Any:
    """``table`` with the sweep's metadata: the spec's digest, the core's
    version, the chunk, its run ids (``first:stop``) and its rows' checksum."""
    meta = {
        "format": _FORMAT,
        "spec_digest": spec.digest,
        "core": _core.__version__,
        "chunk": "all" if chunk is None else str(chunk),
        "runs": f"{start}:{start + table.num_rows}",
        "sha256": _checksum(table),
    }
    return table.replace_schema_metadata({f"delaytrack.{k}".encode(): v.encode() for k, v in meta.items()})


def _metadata(table: Any) -> dict[str, str]:
    """The sweep's metadata of a table read back (keys without the prefix)."""
    raw = table.schema.metadata or {}
    out = {}
    for k in _META:
        v = raw.get(f"delaytrack.{k}".encode())
        if v is not None:
            out[k] = v.decode("utf-8", "replace")
    return out


def _fsync_dir(path: Path) -> None:
    """Makes a rename in the directory ``path`` durable (where the OS lets one open a directory)."""
    if not hasattr(os, "O_DIRECTORY"):
        return
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_durably(table: Any, path: Path) -> None:
    """Writes a Parquet file to a temporary name, flushes and fsyncs it, renames
    it over ``path`` and fsyncs the directory: after a crash ``path`` is either
    absent, the old file or the whole new one."""
    import pyarrow.parquet as pq

    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # one writer's own name
    with open(tmp, "wb") as f:
        pq.write_table(table, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


_PART_NAME = re.compile(r"part-(\d{6})\.parquet")


def _part(parts: Path, k: int) -> Path:
    return parts / f"part-{k:06d}.parquet"


Warn = Callable[[str], None]


def _warn_stderr(message: str) -> None:
    print(f"delaytrack: warning: {message}", file=sys.stderr)


def _ids(a: int, b: int) -> str:
    """Run ids ``a`` … ``b - 1``, as a short text."""
    return f"run {a}" if b == a + 1 else f"runs {a}-{b - 1}"


Screen = Callable[[Any], "str | None"]


def _read_part(path: Path, screen: Screen) -> tuple[Any, str | None]:
    """A part's table, or None and why it cannot be read.

    The file must be a regular one (:func:`delaytrack.textfile.open_regular`:
    a FIFO never blocks the sweep). Its Parquet footer is read first and
    handed to ``screen`` (a ``pyarrow.parquet.ParquetFile``, of which only
    the footer has been read): a part it refuses, with the reason it
    returns, is set aside without any of its columns being read."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        with open_regular(path, "sweep part") as f:
            if os.fstat(f.fileno()).st_size == 0:
                return None, "empty file (0 bytes)"
            # Read in this thread, without prefetching: pyarrow reading a Python
            # file from its own threads could outlive the file (and abort at exit).
            pf = pq.ParquetFile(f, pre_buffer=False)
            reason = screen(pf)
            if reason is not None:
                return None, reason
            return pf.read(use_threads=False), None
    except InputFileError as e:
        return None, e.problem
    except (pa.ArrowException, OSError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        return None, f"unreadable ({first[:200]})"
    except UnicodeDecodeError:
        # A damaged column name: pyarrow reads it, and fails to decode it only when asked.
        return None, "unreadable (a column name that is not UTF-8)"


def _footer_metadata(pf: Any) -> dict[str, str]:
    """The sweep's key-value metadata in a Parquet footer (keys without the prefix)."""
    raw = pf.metadata.metadata or {}
    out = {}
    for k in _META:
        v = raw.get(f"delaytrack.{k}".encode())
        if v is not None:
            out[k] = v.decode("utf-8", "replace")
    return out


def _declared_bytes(pf: Any) -> int:
    """The uncompressed bytes a Parquet footer declares for all its columns."""
    md = pf.metadata
    return sum(md.row_group(i).column(j).total_uncompressed_size for i in range(md.num_row_groups) for j in range(md.num_columns))


def _rows_claimed(m: dict[str, str]) -> tuple[int, int] | None:
    try:
        a, b = (int(x) for x in m.get("runs", "").split(":"))
    except ValueError:
        return None
    return a, b


def _longest_strings(spec: SweepSpec) -> int:
    """The bytes of a row's longest string values: for each string-valued
    key, its longest value in the spec (UTF-8)."""
    keys = [k for k in spec.keys if _kind(k) == "str"]
    return sum(max((len(str(r[k]).encode()) for r in spec.runs), default=0) for k in keys)


def _footer_problem(spec: SweepSpec | None, pf: Any, chunk: int | None, strings: int = 0) -> str | None:
    """Why a part cannot be this sweep's, from its footer alone (None: read
    its columns and check them). ``spec`` None: any sweep's part (its
    metadata and row count only), of at most ``chunk`` rows when known.

    The rows a part may hold are bounded (a chunk's), and so are the bytes
    its footer declares: per row, 64 a column and twice ``strings`` (the
    bytes of a row's longest string values, :func:`_longest_strings`), plus
    1 MB for a part's own overhead."""
    m = _footer_metadata(pf)
    if m.get("format") != _FORMAT or "spec_digest" not in m:
        return "foreign: no sweep metadata (not a part written by delaytrack sweep); its columns were not read"
    rows = pf.metadata.num_rows
    claimed = _rows_claimed(m)
    if spec is not None:
        if m["spec_digest"] != spec.digest:
            return f"foreign: from the sweep with spec digest {m['spec_digest'][:16]!r}, not this one's {spec.digest!r}"
        if m.get("core") != _core.__version__:
            return f"written by delaytrack core {_brief(m.get('core'))}, not this one's {_core.__version__!r}"
        want = _schema(spec)
        got_schema = pf.schema_arrow.remove_metadata()
        if not got_schema.equals(want):
            got = [f"{f.name}: {f.type}" for f in got_schema]
            exp = [f"{f.name}: {f.type}" for f in want]
            diff = next((f"{g} where {e} is expected" for g, e in zip(got, exp, strict=False) if g != e), None)
            return f"other schema ({diff or f'{len(got)} columns, not {len(exp)}'})"
        chunk = spec.chunk
    if claimed is not None and claimed[1] - claimed[0] != rows:
        return f"{rows:,} rows, not the {_ids(*claimed)} its metadata records; its columns were not read"
    if chunk is not None and rows > chunk:
        return f"{rows:,} rows, more than a chunk's {chunk}; its columns were not read"
    limit = 1_000_000 + max(rows, 1) * (64 * pf.metadata.num_columns + 2 * strings)
    declared = _declared_bytes(pf)
    if declared > limit:
        return f"its footer declares {declared:,} bytes of columns for {rows:,} rows, over the {limit:,} a part may hold; not read"
    return None


def _part_problem(spec: SweepSpec, path: Path, table: Any, taken: dict[int, tuple[int, str]]) -> tuple[int, str | None]:
    """Checks one part against the sweep: the chunk it holds, or why it is refused.

    ``taken`` maps each chunk already accepted to its run count and file name;
    a part must be named for its chunk, carry this spec's digest and this
    core's version, have the sweep's schema, match its checksum and hold
    exactly its chunk's run ids and parameter values."""
    import pyarrow as pa

    m = _metadata(table)
    if m.get("format") != _FORMAT or "spec_digest" not in m:
        return -1, "foreign: no sweep metadata (not a part written by delaytrack sweep)"
    if m["spec_digest"] != spec.digest:
        return -1, f"foreign: from the sweep with spec digest {m['spec_digest'][:16]!r}, not this one's {spec.digest!r}"
    if m.get("core") != _core.__version__:
        return -1, f"written by delaytrack core {_brief(m.get('core'))}, not this one's {_core.__version__!r}"
    want = _schema(spec)
    if not table.schema.remove_metadata().equals(want):
        got = [f"{f.name}: {f.type}" for f in table.schema]
        exp = [f"{f.name}: {f.type}" for f in want]
        diff = next((f"{g} where {e} is expected" for g, e in zip(got, exp, strict=False) if g != e), None)
        return -1, f"other schema ({diff or f'{len(got)} columns, not {len(exp)}'})"
    if m.get("sha256") != _checksum(table):
        return -1, "bad checksum (its rows are not the ones written)"
    runs = np.asarray(table.column("run").to_numpy())
    try:
        a, b = (int(x) for x in m.get("runs", "").split(":"))
        j = int(m.get("chunk", ""))
    except ValueError:
        return -1, f"bad run ids in its metadata ({_brief(m.get('runs'))}, chunk {_brief(m.get('chunk'))})"
    n = len(spec.runs)
    if not 0 <= a < b <= n:
        return -1, f"{_ids(a, b)} out of range (this sweep has runs 0-{n - 1})"
    if b - a != len(runs) or not np.array_equal(runs, np.arange(a, b)):
        return -1, f"its run column is not the {_ids(a, b)} its metadata records"
    for c, (count, name) in taken.items():
        lo = c * spec.chunk
        if a < lo + count and lo < b:
            return -1, f"duplicates {_ids(max(a, lo), min(b, lo + count))}, already taken from {name}"
    match = _PART_NAME.fullmatch(path.name)
    if not match:
        return -1, f"holds chunk {j} ({_ids(a, b)}) but is not named part-NNNNNN.parquet"
    k = int(match.group(1))
    lo, hi = k * spec.chunk, min((k + 1) * spec.chunk, n)
    if j != k or (a, b) != (lo, hi):
        claimed = f"chunk {k} ({_ids(lo, hi)})" if 0 <= lo < hi else f"chunk {k}, which this sweep does not have"
        return -1, f"holds chunk {j} ({_ids(a, b)}) but its name claims {claimed}"
    inputs = pa.table(_inputs(spec, a, spec.runs[a:b]), schema=pa.schema(list(want)[: len(want) - len(spec.columns)]))
    if not table.select(inputs.column_names).equals(inputs):
        return -1, f"its parameter values are not the spec's for {_ids(a, b)}"
    return k, None


def _set_aside(path: Path, reason: str, warn: Warn) -> None:
    """Renames a refused part to ``*.rejected`` (never over another file) and says why, in one line."""
    target = path.with_name(path.name + ".rejected")
    i = 1
    while target.exists() or target.is_symlink():
        target = path.with_name(f"{path.name}.rejected.{i}")
        i += 1
    os.rename(path, target)
    _fsync_dir(path.parent)
    warn(f"{path}: set aside as {target.name}: {_printable(reason)}; its runs are computed again")


def _printable(text: str) -> str:
    """``text`` on one line: control and other unprintable characters escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _marker_chunk(parts: Path) -> int | None:
    """The chunk size recorded in ``parts/spec.json``, or None."""
    try:
        doc = json.loads(read_text(parts / "spec.json", "sweep marker", 10_000))
    except (ValueError, OSError):  # InputFileError is a ValueError
        return None
    chunk = doc.get("chunk") if isinstance(doc, dict) else None
    return chunk if isinstance(chunk, int) and not isinstance(chunk, bool) and chunk >= 1 else None


def _write_marker(spec: SweepSpec, parts: Path) -> None:
    marker = parts / "spec.json"
    tmp = marker.with_name(f"{marker.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(json.dumps({"digest": spec.digest, "runs": len(spec.runs), "chunk": spec.chunk}) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, marker)
    _fsync_dir(parts)


def _prepare(spec: SweepSpec, out: Path, warn: Warn) -> tuple[Path, dict[int, Any]]:
    """The parts directory, with the chunks already done there that pass every
    check (see ``_part_problem``); the others are set aside."""
    parts = _parts_dir(out)
    if not parts.exists():
        parts.mkdir(parents=True)
        _fsync_dir(parts.parent)
        _write_marker(spec, parts)
        return parts, {}
    if not parts.is_dir():
        raise scenario_error(str(parts), "is not a directory; remove it or choose another --out")
    marker = parts / "spec.json"
    try:
        doc = json.loads(read_text(marker, "sweep marker", 10_000))
        digest = doc.get("digest") if isinstance(doc, dict) else None
    except InputFileError as e:
        digest = None
        if not (marker.exists() or marker.is_symlink()):
            warn(f"{marker}: missing; each part is checked against this sweep's spec digest {spec.digest!r}")
        else:
            _set_aside(marker, f"unreadable ({_printable(e.problem)[:200]})", lambda _: None)
            warn(f"{marker}: unreadable, set aside; each part is checked against this sweep's spec digest {spec.digest!r}")
    except ValueError as e:
        digest = None
        _set_aside(marker, f"unreadable ({_printable(str(e))[:200]})", lambda _: None)
        warn(f"{marker}: unreadable, set aside; each part is checked against this sweep's spec digest {spec.digest!r}")
    if digest is not None and digest != spec.digest:
        raise scenario_error(str(out), f"{parts} holds the parts of a different sweep; remove it or choose another --out")
    if digest is None:
        _write_marker(spec, parts)
    done: dict[int, Any] = {}
    taken: dict[int, tuple[int, str]] = {}
    strings = _longest_strings(spec)
    for path in sorted(parts.glob("part-*.parquet")):
        table, reason = _read_part(path, lambda pf: _footer_problem(spec, pf, None, strings))
        if reason is None:
            try:
                k, reason = _part_problem(spec, path, table, taken)
            except UnicodeDecodeError:
                # A damaged column name: pyarrow reads it, and fails to decode it only when asked.
                k, reason = -1, "unreadable (a column name that is not UTF-8)"
        if reason is not None:
            _set_aside(path, reason, warn)
            continue
        done[k] = table
        taken[k] = (table.num_rows, path.name)
    return parts, done


def _finish(spec: SweepSpec, parts: Path, tables: list[Any], out: Path, warn: Warn) -> Path:
    """Joins the chunks' tables into ``out`` (checking that it holds run ids
    0 … N − 1 once each, in order), then removes the parts directory's own
    files; it stays if anything set aside is left in it."""
    import pyarrow as pa

    table = pa.concat_tables(tables)
    runs = np.asarray(table.column("run").to_numpy())
    if not np.array_equal(runs, np.arange(len(spec.runs))):  # unreachable: each chunk was checked
        raise RuntimeError(f"sweep rows out of order: {runs[:10]} ...")
    _write_durably(_stamped(table, spec, None, 0), out)
    for k in range(len(tables)):
        _part(parts, k).unlink(missing_ok=True)
    for p in [parts / "spec.json", *parts.glob("part-*.tmp"), *parts.glob("spec.json*.tmp")]:
        p.unlink(missing_ok=True)  # a temporary file is never a finished part
    left = sorted(p.name for p in parts.iterdir())
    if left:
        shown = ", ".join(left[:3]) + (f" and {len(left) - 3} more" if len(left) > 3 else "")
        warn(f"{parts} kept: it holds files this sweep set aside or did not write ({shown})")
    else:
        parts.rmdir()
        _fsync_dir(parts.parent)
    return out


def _task(spec: SweepSpec, runs: list[dict[str, Any]]) -> tuple[Callable[..., dict[str, np.ndarray]], tuple[Any, ...]]:
    """The function that runs one chunk, and its plain arguments (a Dask
    worker is sent both): the core's batch runner for one robot, the platoon
    runner (:func:`delaytrack.platoon_sweep.run_platoon_chunk`) for a platoon."""
    if isinstance(spec.base, Platoon):
        return platoon_sweep.run_platoon_chunk, (spec.base.document, runs, spec.summary.get("tail"))
    return run_chunk, (spec.base, runs, spec.summary)


def _local(spec: SweepSpec, todo: Iterable[int], chunks: list[list[dict[str, Any]]]) -> Iterable[tuple[int, dict[str, np.ndarray]]]:
    for k in todo:
        fn, args = _task(spec, chunks[k])
        yield k, fn(*args)


def _dask(
    spec: SweepSpec, todo: list[int], chunks: list[list[dict[str, Any]]], scheduler: Any
) -> Iterable[tuple[int, dict[str, np.ndarray]]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise scenario_error("--scheduler", 'needs dask.distributed: pip install "delaytrack[cluster]"') from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler, timeout=30)
    try:
        futures = {}
        for k in todo:
            fn, args = _task(spec, chunks[k])
            futures[client.submit(fn, *args, pure=False, key=f"sweep-{spec.digest}-{k}")] = k
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        if client is not scheduler:
            client.close()


def run_sweep(
    spec: SweepSpec | str | Path,
    out: str | Path,
    *,
    scheduler: Any = None,
    progress: Progress | None = None,
    warn: Warn | None = None,
    max_work: float = MAX_WORK,
) -> Path:
    """Runs a sweep and writes its rows to the Parquet file ``out``.

    Parameters
    ----------
    spec : SweepSpec or path
        The sweep (see the module docstring for the file format).
    out : path
        The Parquet file to write; ``out.parts/`` holds finished chunks until
        the end, and a run with the same spec resumes from them.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (``tcp://HOST:PORT``) or client; each chunk
        is one task. None: run locally on the core's thread pool. An
        address is checked (:func:`scheduler_address`) before the spec is
        read or anything connects; one not on loopback is warned of.
    progress : callable(done, total), optional
        Called after each chunk with the number of runs done.
    warn : callable(str), optional
        Told, in one line each, of every part set aside on resuming and of a
        scheduler not on loopback (default: ``delaytrack: warning: ...`` on
        stderr).
    max_work : float
        The work budget in steps when ``spec`` is a path (:func:`parse_spec`).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ScenarioError
        The spec is refused, the scheduler's address is malformed, or
        ``out.parts`` belongs to another sweep.
    """
    warn = warn or _warn_stderr
    if isinstance(scheduler, str):
        _warn_remote(scheduler, warn)
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec, max_work=max_work)
    out = Path(out)
    if out.is_dir():
        raise scenario_error(str(out), "is a directory; --out names the Parquet file to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    parts, done = _prepare(spec, out, warn)
    chunks = spec.chunks()
    todo = [k for k in range(len(chunks)) if k not in done]
    total = len(spec.runs)
    count = sum(len(chunks[k]) for k in done)
    starts = list(itertools.accumulate([0] + [len(c) for c in chunks]))
    if progress:
        progress(count, total)
    source = _local(spec, todo, chunks) if scheduler is None else _dask(spec, todo, chunks, scheduler)
    for k, res in source:
        table = _stamped(_table(spec, starts[k], chunks[k], res), spec, k, starts[k])
        _write_durably(table, _part(parts, k))
        done[k] = table
        count += len(chunks[k])
        if progress:
            progress(count, total)
    return _finish(spec, parts, [done[k] for k in range(len(chunks))], out, warn)


def read_runs(out: str | Path, *, warn: Warn | None = None) -> Any:
    """The rows of a sweep as a pyarrow Table: the finished file, or the
    parts kept by an interrupted one (in run order; a part that cannot be
    read or fails its checksum is left out, with a warning)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    warn = warn or _warn_stderr
    out = Path(out)
    if out.exists():
        with open_regular(out, "sweep output") as f:
            return pq.read_table(f, use_threads=False, pre_buffer=False)  # in this thread: see _read_part
    chunk = _marker_chunk(_parts_dir(out))
    tables = []
    for path in sorted(_parts_dir(out).glob("part-*.parquet")):
        if not _PART_NAME.fullmatch(path.name):
            continue
        table, reason = _read_part(path, lambda pf: _footer_problem(None, pf, chunk))
        if reason is None and _metadata(table).get("sha256") != _checksum(table):
            reason = "no sweep metadata or a bad checksum"
        if reason is not None:
            warn(f"{path}: left out: {reason}")
            continue
        tables.append(table)
    if not tables:
        raise FileNotFoundError(out)
    tables.sort(key=lambda t: int(t.column("run")[0].as_py()) if t.num_rows else -1)
    return pa.concat_tables(tables)
