"""Scenario files: TOML in, a validated :class:`Scenario` out.

A scenario describes one closed-loop run: the robot's initial pose and
limits, the input delay ``h``, the reference path, the predictor (the chain
(10)–(12) of Báez-Hernández et al. 2023, or a baseline), the tracking law
(37) and the integration grid. All quantities are SI: metres, radians,
seconds. Every key, its type, default, unit and rule is defined once, in the
core's schema (``docs/scenario.md`` is generated from it by :func:`key_page`,
``make scenario-keys``); this module reads the TOML and
hands the core plain values, which the core validates once.

Every refusal is a :class:`ScenarioError` (a ``ValueError``) whose message
begins with the dotted key at fault, e.g. ``simulation.step: ...``, and whose
``.key`` and ``.problem`` attributes hold the two parts.

Example file (``scenarios/paper.toml``, the paper's case)::

    name = "paper"
    [robot]
    initial_pose = [0.7, -0.5, 1.5707963267948966]
    [delay]
    input = 0.12
    [reference]
    kind = "lemniscate"
    A = 0.7
    B = 0.4
    p = 0.15707963267948966
    [predictor]
    kind = "subpredictor"
    stages = 3
    gains = [4.0, 4.0, 4.0]
    initial = "zero"
    [controller]
    gains = [1.0, 5.0, 2.0]
    error = "paper"
    [simulation]
    duration = 60.0
    step = 0.001
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np

from delaytrack import _core
from delaytrack.textfile import QUOTE_CHARS, InputFileError, check_csv, quote, read_toml

ScenarioError = _core.ScenarioError
scenario_error = _core.scenario_error

SCHEMA: tuple[dict[str, Any], ...] = tuple(dict(k) for k in _core.schema())
"""Every scenario key (``_core.schema()``): dicts with ``key``, ``type``,
``kind``, ``choices``, ``default``, ``unit``, ``field``, ``sweep``, ``doc``."""

SECTIONS: tuple[dict[str, Any], ...] = tuple(dict(s) for s in _core.sections())
"""The sections of a scenario file, in file order."""

KEYS: dict[str, dict[str, Any]] = {k["key"]: k for k in SCHEMA}
"""The schema by dotted key."""


def _choices(key: str) -> tuple[str, ...]:
    return tuple(KEYS[key]["choices"])


PREDICTOR_KINDS = _choices("predictor.kind")
REFERENCE_KINDS = _choices("reference.kind")


class ReferencePoints(NamedTuple):
    """A reference at an array of times: ``x``, ``y`` (m), ``theta`` (rad,
    in (−π, π]), ``v`` (m/s) and ``omega`` (rad/s), each an array like the
    times (the flatness map of (35))."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray


class _Reference:
    """What every reference object can do."""

    def at(self, t: Any) -> ReferencePoints:
        """The reference at the times ``t`` (s, a number or an array) on its
        own (a scenario's waypoints are also timed by the robot's limits:
        :meth:`Scenario.reference_at` gives them as the run follows them)."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        return ReferencePoints(**_core.reference_at(_section_table(self), times))


@dataclass(frozen=True)
class Lemniscate(_Reference):
    """``[reference]`` of kind ``"lemniscate"``: the paper's path (35),
    ``xd = A cos(pt)``, ``yd = B sin(2pt)`` (m, m, rad/s)."""

    A: float = 0.7
    B: float = 0.4
    p: float = math.pi / 20
    kind: str = "lemniscate"


@dataclass(frozen=True)
class Circle(_Reference):
    """``[reference]`` of kind ``"circle"``: the point at t is
    ``(cx + R cos(rate·t + phase), cy + R sin(rate·t + phase))`` (m), driven
    forward: ``vd = R·|rate|``, ``ωd = rate`` (rad/s, > 0 counter-clockwise),
    ``θd`` the direction of motion."""

    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.5
    rate: float = 0.2
    phase: float = 0.0
    kind: str = "circle"


@dataclass(frozen=True)
class Waypoints(_Reference):
    """``[reference]`` of kind ``"waypoints"``: a smooth (quintic spline,
    C⁴) curve through ``points`` ((x, y) pairs, m, in order), driven from
    rest at the first at a cruise speed ``vd ≤ speed`` (m/s) with the
    reference point's acceleration at most ``accel`` (m/s², turns
    included), to rest at the last; ``closed``: around and around instead.
    It sets off at ``start`` (s). Within a scenario the robot's limits
    (``robot.max_linear_speed``, ``robot.max_angular_speed``) also bound
    ``vd`` and ``|ωd|``."""

    points: tuple[tuple[float, float], ...] = ()
    speed: float = 0.2
    accel: float = 0.5
    closed: bool = False
    start: float = 0.0
    kind: str = "waypoints"

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", tuple(tuple(float(c) for c in p) for p in self.points))


@dataclass(frozen=True)
class File(_Reference):
    """``[reference]`` of kind ``"file"``: timed samples from a CSV file of
    rows ``t, x, y`` (s, m, m; a header row and further columns allowed),
    interpolated by a quintic spline in t. A relative ``path`` in a scenario
    file is relative to that file."""

    path: str = ""
    kind: str = "file"

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", os.fspath(self.path))


@dataclass(frozen=True)
class Samples(_Reference):
    """``[reference]`` of kind ``"samples"``: the path through timed samples
    ``(t, x, y)`` (s, m, m; t increasing; arrays or lists), interpolated by
    a quintic spline in t; at rest on the first sample before it and on the
    last after it. ``theta`` (rad, optional): a heading per sample; the
    reference then moves along the path in the direction nearer them,
    backing where the path runs against them (``vd < 0``), and takes them
    where it is at rest."""

    t: tuple[float, ...] = ()
    x: tuple[float, ...] = ()
    y: tuple[float, ...] = ()
    theta: tuple[float, ...] | None = None
    kind: str = "samples"

    def __post_init__(self) -> None:
        for name in ("t", "x", "y", "theta"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, tuple(float(v) for v in np.ravel(np.asarray(getattr(self, name), dtype=float))))


@dataclass(frozen=True)
class Noise:
    """``[noise]``: pose measurement noise, zero-mean Gaussian, drawn once per
    step and held over it, seeded (a motion-capture system is σ ≈ 1 mm,
    0.005 rad)."""

    position: float = 0.0
    heading: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class Plant:
    """``[plant]``: what a real robot does to the command (all off by default),
    applied in this order: truncation to ``command_resolution`` (m/s and
    rad/s; Turtlebot3: 0.01, ``int32(v·100)``), the firmware's clamp
    (``max_linear_speed`` m/s, ``max_angular_speed`` rad/s; Waffle Pi 0.26,
    1.82), wheel speeds for ``drive = "differential"`` (``wheel_radius``,
    ``wheel_separation`` m, ``max_wheel_speed`` rad/s), a first-order lag
    of time constant ``lag`` (s). ``drop_rate`` (in [0, 1)) loses pose
    samples, seeded by ``drop_seed`` (sampled mode only). Remark 5 of the
    paper: none of this is in the model (1)."""

    command_resolution: float | None = None
    max_linear_speed: float | None = None
    max_angular_speed: float | None = None
    lag: float | None = None
    drive: str = "unicycle"
    wheel_radius: float = 0.033
    wheel_separation: float = 0.287
    max_wheel_speed: float | None = None
    drop_rate: float = 0.0
    drop_seed: int = 0

    @functools.cached_property
    def _firmware(self) -> _core.Scenario:
        return Scenario(_core.paper_document(), plant=self)

    def received(self, v: float, omega: float) -> tuple[float, float]:
        """The command ``(v, ω)`` (m/s, rad/s) as the robot's firmware leaves
        it: truncated toward zero to ``command_resolution`` (as a C cast of
        ``v / resolution`` does), then clamped to the speed limits (the
        core's rule, the one the simulator applies)."""
        return self._firmware.received(v, omega)


WAFFLE_PI = Plant(command_resolution=0.01, max_linear_speed=0.26, max_angular_speed=1.82)
"""The Turtlebot3 Waffle Pi's firmware limits and command truncation."""

#: The classes that stand for a whole section, by the Python field that
#: holds it (the reference by its kind).
REFERENCE_TYPES: dict[str, type] = {"lemniscate": Lemniscate, "circle": Circle, "waypoints": Waypoints, "file": File, "samples": Samples}
"""The class of each reference kind."""
SECTION_TYPES: dict[str, tuple[type, ...]] = {"reference": tuple(REFERENCE_TYPES.values()), "noise": (Noise,), "plant": (Plant,)}


@dataclass(frozen=True)
class _Field:
    """One attribute of :class:`Scenario`: a key, or a whole section."""

    name: str
    key: str | None  # the dotted key, for an attribute that is one key
    section: dict[str, Any] | None  # the section, for one that is a section


def _fields() -> dict[str, _Field]:
    out = {k["field"]: _Field(k["field"], k["key"], None) for k in SCHEMA if k["field"]}
    out.update({s["field"]: _Field(s["field"], None, s) for s in SECTIONS if s["field"]})
    return out


FIELDS: dict[str, _Field] = _fields()
"""The attributes of :class:`Scenario` and what each holds (from the schema)."""


def _frozen(value: Any) -> Any:
    """Lists as tuples, all the way down (a scenario's values are immutable)."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    return value


def _section_table(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if getattr(obj, f.name) is not None}


def _apply(doc: dict[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """``doc`` (a scenario document, changed in place) with the fields of
    ``changes`` set: a key's value, or a section's object; None unsets."""
    for name, value in changes.items():
        f = FIELDS.get(name)
        if f is None:
            raise scenario_error(name, f"unknown field (expected one of: {', '.join(sorted(FIELDS))})")
        if f.section is not None:
            section = f.section["name"]
            types = SECTION_TYPES[name]
            if value is None and f.section["off_when_absent"]:
                doc.pop(section, None)
            elif isinstance(value, types):
                doc[section] = _section_table(value)
            elif isinstance(value, Mapping):
                doc[section] = dict(value)
            else:
                names = " or a ".join(t.__name__ for t in types) + (" or None" if f.section["off_when_absent"] else "")
                raise scenario_error(name, f"must be a {names}, not {type(value).__name__} {quote(value)}")
            continue
        assert f.key is not None
        section, _, key = f.key.rpartition(".")
        table = doc.setdefault(section, {}) if section else doc
        if value is None:
            table.pop(key, None)
        else:
            table[key] = value  # tuples and numpy values are the core's to read
    # A kind without a chain takes one stage: the chain's count does not
    # carry over when only the kind changes (a file that leaves it out gets 1).
    if changes.get("predictor", "subpredictor") != "subpredictor" and "stages" not in changes:
        doc.get("predictor", {}).pop("stages", None)
    return doc


class Scenario(_core.Scenario):
    """One closed-loop run, validated once by the core.

    ``Scenario(document, source=None, **fields)``: ``document`` is a scenario
    file's TOML as plain values (a dict of sections; see ``docs/scenario.md``
    for every key), ``fields`` change it by attribute name (below); or
    ``Scenario(**fields)`` with every required field. The core checks the
    values against its schema and as a whole; a Scenario that exists is
    valid, and ``simulate``, :class:`delaytrack.Tracker` and the batch runner
    take it as it is.

    Attributes (read-only; lists come as tuples, unset options as None):
    ``name``; ``initial_pose`` (x, y, θ at t = 0, m, m, rad);
    ``max_linear_speed``, ``max_angular_speed`` (m/s, rad/s); ``delay`` (the
    input delay h of (3), s); ``actual_delay`` (the plant's, s; None:
    ``delay``); ``delay_change_at``, ``delay_change_to`` (s: the plant's
    delay steps to the second at the first), ``delay_drift`` (s/s);
    ``jitter``, ``jitter_seed``; ``noise`` (:class:`Noise` or
    None); ``reference`` (:class:`Lemniscate`, :class:`Circle`, :class:`Waypoints`,
    :class:`File` or :class:`Samples`); ``predictor`` (the kind);
    ``stages`` (n, h̄ = h/n); ``predictor_gains`` (triples (λj1, λj2, λj3),
    1/s); ``initial``; ``controller_gains`` ((k1, k2, k3) of (37));
    ``error``; ``duration``, ``step`` (s); ``mode``; ``control_period`` (s);
    ``timestamps``; ``plant`` (:class:`Plant`); ``source`` (the file, or None).

    Raises
    ------
    ScenarioError
        An unknown field, or a value refused (the message names the dotted
        key, e.g. ``predictor.gains`` for ``predictor_gains``).
    """

    source: Path | None
    _document: dict[str, Any]  # the core's document, read once: the attributes' source

    def __new__(cls, document: Mapping[str, Any] | None = None, *, source: Path | None = None, **fields: Any) -> Scenario:
        doc = _apply(_plain_document(document), fields)
        _check_reference_file(doc)
        try:
            self = cast(Scenario, super().__new__(cls, doc))
        except ScenarioError as e:
            raise _quoted_briefly(e) from None
        object.__setattr__(self, "source", source)
        object.__setattr__(self, "_document", super(Scenario, self).document())
        return self

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass  # everything happened in __new__

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"a Scenario is immutable; use with_({name}=...)")

    def __getattr__(self, name: str) -> Any:
        f = FIELDS.get(name)
        if f is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        if f.key is not None:
            section, _, key = f.key.rpartition(".")
            return _frozen((self._document.get(section, {}) if section else self._document).get(key))
        assert f.section is not None
        table = self._document.get(f.section["name"])
        if table is None:
            return None
        cls = REFERENCE_TYPES[table["kind"]] if name == "reference" else SECTION_TYPES[name][0]
        return cls(**{k: _frozen(v) for k, v in table.items()})

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(FIELDS))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, _core.Scenario):
            return NotImplemented
        theirs = other._document if isinstance(other, Scenario) else other.document()
        return bool(self._document == theirs)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Scenario(name={self.name!r}, delay={self.delay!r}, predictor={self.predictor!r}, stages={self.stages!r})"

    def __reduce__(self) -> tuple[Any, ...]:
        # Pickled as its document (a Dask worker rebuilds and revalidates it).
        return (_rebuild, (self._document, self.source))

    def with_(self, **changes: Any) -> Scenario:
        """A copy with fields replaced (None unsets an option), validated again.

        Switching ``predictor`` to a kind without stages without giving
        ``stages`` sets ``stages = 1``, as a file that leaves it out gets.
        """
        return type(self)(_apply(_plain_document(self._document), changes), source=self.source)

    def reference_at(self, t: Any) -> ReferencePoints:
        """The scenario's reference at the times ``t`` (s), as the run
        follows it (waypoints timed with the robot's limits too)."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        return ReferencePoints(**self.reference_columns(times))

    @property
    def plant_delay(self) -> float:
        """The delay the plant applies, s."""
        return float(self.delay if self.actual_delay is None else self.actual_delay)

    @property
    def stage_delay(self) -> float:
        """``h̄ = h/n``, s."""
        return float(self.delay / (self.stages if self.predictor == "subpredictor" else 1))


def _rebuild(document: dict[str, Any], source: Path | None) -> Scenario:
    return Scenario(document, source=source)


def _check_reference_file(doc: Mapping[str, Any]) -> None:
    """Refuses a ``file`` reference's CSV before the core reads it: not a
    regular file, larger than :data:`delaytrack.textfile.MAX_CSV_BYTES`, or
    starting with a UTF-8 byte-order mark (:func:`delaytrack.textfile.check_csv`);
    the core says what else is wrong with it."""
    reference = doc.get("reference")
    if not isinstance(reference, Mapping) or reference.get("kind") != "file" or not isinstance(reference.get("path"), (str, os.PathLike)):
        return
    path = os.fspath(reference["path"])
    try:
        os.stat(path)
    except (OSError, ValueError):
        return  # missing, or a name the system refuses: the core's message
    try:
        check_csv(path, "reference file")
    except InputFileError as e:
        raise scenario_error("reference.path", str(e)) from None


# A string the core quotes in a message, as Rust's Debug writes it.
_CORE_QUOTED = re.compile(r'"((?:[^"\\]|\\.)*)"')


def _quoted_briefly(e: ScenarioError) -> ScenarioError:
    """``e`` with each string the core quoted (a value of the file, a cell of
    a reference CSV) cut to :data:`delaytrack.textfile.QUOTE_CHARS`
    characters: a message never echoes a whole line of a file."""
    key, problem = str(getattr(e, "key", "")), str(getattr(e, "problem", e))

    def cut(m: re.Match[str]) -> str:
        body = m.group(1)
        return m.group() if len(body) <= QUOTE_CHARS else '"' + body[: QUOTE_CHARS - 1] + '\u2026"'

    short = _CORE_QUOTED.sub(cut, problem)
    return e if short == problem else scenario_error(key, short)


def _plain_document(document: Mapping[str, Any] | None) -> dict[str, Any]:
    """A mutable copy of a document's top level and sections."""
    if document is None:
        return {}
    if not isinstance(document, Mapping):
        raise scenario_error("scenario", f"must be a table of sections, not {type(document).__name__} {quote(document)}")
    return {k: dict(v) if isinstance(v, Mapping) else v for k, v in document.items()}


def parse_scenario(doc: Mapping[str, Any], name: str = "scenario", source: Path | None = None) -> Scenario:
    """Validates a parsed TOML document and returns the :class:`Scenario`
    (``name`` if the document has none)."""
    plain = _plain_document(doc)
    plain.setdefault("name", name)
    return Scenario(plain, source=source)


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Reads and validates a scenario TOML file.

    Raises
    ------
    ScenarioError
        A value is refused; the message names the key.
    InputFileError
        (a ScenarioError) The file is missing, unreadable, larger than 1 MB,
        not UTF-8 (a byte-order mark is allowed), nested more than 16 levels
        deep or not TOML (:mod:`delaytrack.textfile`); the message names the
        file.
    """
    path = Path(path)
    doc = read_toml(path, "scenario file")
    return parse_scenario(resolve_paths(doc, path.parent), name=path.stem, source=path)


def resolve_paths(doc: dict[str, Any], base: Path) -> dict[str, Any]:
    """``doc`` with a relative ``reference.path`` (a ``file`` reference's
    CSV) made relative to ``base``, the directory of the file that names it."""
    reference = doc.get("reference")
    if isinstance(reference, dict) and reference.get("kind") == "file" and isinstance(reference.get("path"), str):
        if not Path(reference["path"]).is_absolute():
            doc = {**doc, "reference": {**reference, "path": str(base / reference["path"])}}
    return doc


def as_scenario(value: Scenario | str | os.PathLike[str], name: str = "scenario") -> Scenario:
    """``value`` if it is a :class:`Scenario`, else the scenario file it names.

    Raises
    ------
    ScenarioError
        ``value`` is neither (the message begins with ``name``), or the file
        is refused.
    """
    if isinstance(value, Scenario):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_scenario(value)
    raise scenario_error(name, f"must be a Scenario or a scenario file's path, not {type(value).__name__} {quote(value)}")


def paper_scenario() -> Scenario:
    """The paper's case (§V): ``scenarios/paper.toml``, the one copy, as the
    core holds it."""
    return Scenario(_core.paper_document())


OVERSHOOT_TOLERANCE = 0.02
"""How far (m) a waypoints path may stray from the polyline through its
points before the tools warn (:func:`waypoint_overshoot`): 2 cm, a tenth of
a Turtlebot3 Waffle Pi's width."""

#: At most this many (sample, segment) pairs are measured by
#: :func:`waypoint_overshoot`: a course of many points is sampled more
#: coarsely, so that the check stays within tens of milliseconds.
_OVERSHOOT_WORK = 4e7


class Overshoot(NamedTuple):
    """Where a waypoints path strays furthest from the polyline through its
    points: ``distance`` (m), the time ``t`` (s) and the point ``x``, ``y``
    (m) of the path there."""

    distance: float
    t: float
    x: float
    y: float

    def describe(self, tolerance: float = OVERSHOOT_TOLERANCE) -> str:
        """The warning's words."""
        return (
            f"reference: the waypoints path strays up to {self.distance:.3f} m from the polyline through its points "
            f"(more than {tolerance:g} m), at t = {self.t:.2f} s, (x, y) = ({self.x:.3f}, {self.y:.3f}) m: "
            "the spline bulges past its corners; add points near them to keep it closer"
        )


def _polyline_distance(px: np.ndarray, py: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """The distance (m) of each point ``(px, py)`` to the polyline through
    ``corners`` (an (N, 2) array, in order): the least over its segments."""
    best = np.full(px.shape, np.inf)
    for (ax, ay), (bx, by) in zip(corners[:-1], corners[1:], strict=True):
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        u = np.zeros_like(px) if length2 == 0 else np.clip(((px - ax) * dx + (py - ay) * dy) / length2, 0.0, 1.0)
        np.minimum(best, np.hypot(px - (ax + u * dx), py - (ay + u * dy)), out=best)
    return best


def waypoint_overshoot(scenario: Scenario, step: float = 0.01) -> Overshoot | None:
    """The largest distance from a waypoints path to the polyline through
    its points (closing the last to the first for ``closed = true``), and
    where it occurs, over the span the run follows (one lap of a closed
    course, as the reference check samples it: ``Scenario.reference_peaks``);
    None for any other kind of path.

    The path is sampled every ``step`` s (coarser for courses of very many
    points); the distance is to the nearest point of the polyline, so a
    spline that swings outside a corner or wide of a side is measured by
    how far it leaves the drawn course. Users see it as a warning when it
    exceeds :data:`OVERSHOOT_TOLERANCE` (:func:`reference_warnings`).
    """
    ref = scenario.reference
    if not isinstance(ref, Waypoints) or len(ref.points) < 2:
        return None
    corners = np.asarray(ref.points, dtype=float)
    if ref.closed:
        corners = np.vstack([corners, corners[:1]])
    horizon = float(scenario.reference_peaks()["horizon"])
    samples = max(2.0, min(horizon / step, _OVERSHOOT_WORK / max(1, len(corners) - 1)))
    t = np.linspace(0.0, horizon, int(samples) + 1)
    pts = scenario.reference_at(t)
    d = _polyline_distance(pts.x, pts.y, corners)
    k = int(np.argmax(d))
    return Overshoot(float(d[k]), float(t[k]), float(pts.x[k]), float(pts.y[k]))


def reference_warnings(scenario: Scenario, tolerance: float = OVERSHOOT_TOLERANCE) -> list[str]:
    """The warnings about the scenario's path that are not its peaks (the
    core's :meth:`Scenario.feasibility` states those): a waypoints path that
    strays more than ``tolerance`` m from the polyline through its points
    (:func:`waypoint_overshoot`). One line each; ``simulate``, ``design
    --scenario`` and the node's check of its scenario print them."""
    over = waypoint_overshoot(scenario)
    if over is not None and over.distance > tolerance:
        return [over.describe(tolerance)]
    return []


KEY_PAGE_HEAD = """# Scenario files

A scenario file is TOML: one table per section, every quantity in SI units
(metres, radians, seconds). `scenarios/paper.toml` is the paper's case
(§V). Every key below is checked when the file is read; a refusal names the
dotted key (`simulation.step: ...`) and the command line exits with status 2.

The rules that join several keys are checked as well: `simulation.step`
divides h̄ = h/n (one step per stage at least), `simulation.duration` is a
whole number of steps, `predictor.gains` holds one triple or one per stage,
`delay.actual` is a whole number of steps, the sampled mode's keys are used
only with `simulation.mode = "sampled"`, and a run takes at most 10⁸ steps.

This page is generated from the core's schema (`crates/delaytrack-core/src/schema.rs`)
by `make scenario-keys`; a test checks that it is current.

"""


def key_page() -> str:
    """``docs/scenario.md``: the key table, from the core's schema."""
    sections = "\n".join(f"- `[{s['name']}]`{' (optional)' if not s['required'] else ''}: {s['doc']}" for s in SECTIONS)
    return KEY_PAGE_HEAD + "## Sections\n\n" + sections + "\n\n## Keys\n\n" + _core.key_table()
