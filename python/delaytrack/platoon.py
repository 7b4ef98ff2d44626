"""Platoons: several robots, each with its own input delay, each following
another a time gap τ later and an offset d to its left (the paper's
Remark 6; docs/platoon.md).

A platoon is a scenario file with ``[[follower]]`` tables: the file's robot
is the leader (named ``"leader"``), and each table names a follower, the
robot it follows, its gap and offset, and any scenario keys of its own::

    [[follower]]
    name = "left"
    follows = "leader"
    time_gap = 3.0          # s, τ ≥ the follower's delay.input
    offset = 0.3            # m, to the left of the followed path
    delay.input = 0.2       # its own keys; the others are the leader's

The core validates the whole file once and runs every robot on the
continuous loop (:func:`simulate_platoon`).
"""

from __future__ import annotations

import copy
import math
import os
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from delaytrack import _core
from delaytrack.scenario import Scenario, resolve_paths, scenario_error
from delaytrack.simulate import FIELDS, FeasibilityWarning, SimulationResult
from delaytrack.textfile import quote, read_toml

#: The most robots a platoon holds (the leader and its followers).
MAX_ROBOTS: int = _core.MAX_ROBOTS

#: The name of the scenario file's own robot.
LEADER = "leader"


def is_platoon(document: Mapping[str, Any]) -> bool:
    """Whether a parsed scenario file has ``[[follower]]`` tables."""
    return "follower" in document


@dataclass(frozen=True)
class Link:
    """How a follower follows: the robot's name, τ (s) and d (m, left)."""

    follows: str
    time_gap: float
    offset: float


class Platoon:
    """A validated platoon: the leader, then its followers in the file's order.

    Parameters
    ----------
    document
        The scenario file's TOML as plain Python, its ``follower`` list included.
    source
        The file it was read from, if any.

    Raises
    ------
    ScenarioError
        A value is refused; the message names the key (``follower[2].time_gap``,
        ``follower[1].delay.input``, ...): a cycle in ``follows``, a follower
        following itself, an unknown or duplicate name, ``τ < h``, a gap or
        offset that is not finite, more than :data:`MAX_ROBOTS` robots.
    """

    def __init__(self, document: Mapping[str, Any], source: Path | None = None) -> None:
        self._core = _core.Platoon(dict(document))
        self._warnings: list[str] | None = None
        #: The document it was read from (a sweep varies it).
        self.document: dict[str, Any] = copy.deepcopy(dict(document))
        self.source = source
        self.names: tuple[str, ...] = tuple(self._core.names)
        self.links: tuple[Link | None, ...] = tuple(None if link is None else Link(**link) for link in self._core.links())
        name = document.get("name", source.stem if source else "platoon")
        documents = self._core.documents()
        self.scenarios: tuple[Scenario, ...] = tuple(
            Scenario({**doc, "name": f"{name}:{robot}"}, source=source) for robot, doc in zip(self.names, documents, strict=True)
        )

    def __len__(self) -> int:
        return len(self.names)

    @property
    def sampled(self) -> bool:
        """Whether its robots run sampled (``simulation.mode = "sampled"``,
        every robot's): :mod:`delaytrack.platoon_sampled`."""
        return bool(self.scenarios[0].mode == "sampled")

    def index(self, name: str) -> int:
        """The robot called ``name``'s position in :attr:`names`."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"{name!r} is no robot of the platoon (the robots: {', '.join(self.names)})") from None

    def warnings(self) -> list[str]:
        """The followers whose references fold back (an offset past the
        followed path's radius of curvature makes ``vd`` change sign), one
        line each, naming when; and each robot's reference warnings.
        Computed once (a platoon does not change)."""
        if self._warnings is None:
            out = list(self._core.warnings())
            for robot, s in zip(self.names, self.scenarios, strict=True):
                if robot == LEADER:
                    out += [f"leader: {line}" for line in s.feasibility()]
            self._warnings = out
        return list(self._warnings)

    def shift_from_leader(self, name: str) -> tuple[float, float]:
        """A robot's time gap (s) and offset (m) from the leader's path,
        summed along its chain of links."""
        return self._core.shift_from_leader(self.index(name))

    def followed(self, name: str) -> str | None:
        """The name of the robot that ``name`` follows (None: the leader)."""
        link = self.links[self.index(name)]
        return None if link is None else link.follows


def load_platoon(path: str | os.PathLike[str]) -> Platoon:
    """Reads and validates a platoon file (a scenario file with
    ``[[follower]]`` tables; one without is a platoon of one).

    Raises
    ------
    ScenarioError
        A value is refused; the message names the key.
    InputFileError
        The file cannot be read as TOML (:mod:`delaytrack.textfile`).
    """
    path = Path(path)
    doc = read_toml(path, "scenario file")
    return Platoon(resolve_paths(doc, path.parent), source=path)


def as_platoon(value: Platoon | str | os.PathLike[str]) -> Platoon:
    """``value`` if it is a :class:`Platoon`, else the file it names."""
    if isinstance(value, Platoon):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_platoon(value)
    raise scenario_error("platoon", f"must be a Platoon or a scenario file's path, not {type(value).__name__} {quote(value)}")


@dataclass(frozen=True)
class FollowerMetrics:
    """A follower's summary (docs/platoon.md, "Results").

    Attributes
    ----------
    name, follows : str
        The follower and the robot it follows.
    rms_error : float
        RMS distance to its own reference over the last :attr:`window` s, m.
    window : float
        That window's length, s.
    min_spacing : float
        The least distance to the robot it follows once in formation: from
        its gaps from the leader summed on (before that it stands at its
        start while the robot ahead pulls away), m.
    string_ratio : float
        ``‖e_i‖₂ / ‖e_f‖₂``: the L2 norm over the run of its distance to its
        reference over that of the robot it follows (< 1: the error shrinks
        down the string; ``inf`` where the followed robot's is zero).
    """

    name: str
    follows: str
    rms_error: float
    window: float
    min_spacing: float
    string_ratio: float


@dataclass(frozen=True)
class PlatoonResult:
    """Every robot's run of a platoon, one row per integration step each.

    ``runs[name]`` is a :class:`~delaytrack.SimulationResult` whose
    ``reference`` column is the robot's own reference (a follower's: the
    followed robot's path, τ later and offset); its ``scenario`` is the
    robot's (a follower's holds the leader's path as its ``[reference]``,
    which it does not follow). A sampled platoon's rows are its control
    ticks (:mod:`delaytrack.platoon_sampled`).
    """

    platoon: Platoon
    runs: Mapping[str, SimulationResult]
    #: A sampled platoon's (else None): each follower's reference as it
    #: built it from what it received, at each tick, (N, 3) m, m, rad.
    deployed: Mapping[str, np.ndarray] | None = None
    #: A sampled platoon's (else None): how many times each follower stopped.
    stops: Mapping[str, int] | None = None

    @property
    def t(self) -> np.ndarray:
        """Time, s, shape (N,): the same grid for every robot."""
        return self.runs[LEADER].t

    def spacing(self, name: str) -> np.ndarray:
        """Distance from follower ``name`` to the robot it follows, m, shape (N,)."""
        followed = self.platoon.followed(name)
        if followed is None:
            raise ValueError(f"{name!r} is the leader: it follows no robot")
        a, b = self.runs[name].pose, self.runs[followed].pose
        return np.asarray(np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1]))

    def metrics(self, window: float | None = None) -> list[FollowerMetrics]:
        """Per follower, in :attr:`Platoon.names`' order: the RMS error over
        the last ``window`` s (default: the last 10 s, or half the run if
        shorter), the minimum spacing in formation and the string ratio."""
        t = self.t
        duration = float(t[-1])
        window = min(10.0, duration / 2) if window is None else float(window)
        if not (math.isfinite(window) and 0 < window <= duration):
            raise ValueError(f"window: {window} s must be > 0 and at most the run's {duration} s")
        tail = t >= duration - window
        dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
        out = []
        for name, link in zip(self.platoon.names, self.platoon.links, strict=True):
            if link is None:
                continue
            e = self.runs[name].position_error()
            e_f = self.runs[link.follows].position_error()
            norm, norm_f = math.sqrt(float(np.sum(e**2)) * dt), math.sqrt(float(np.sum(e_f**2)) * dt)
            # In formation once it moves: its gaps from the leader summed
            # (before that it stands at its start, and the robot ahead
            # pulls away from it).
            in_formation = t >= self.platoon.shift_from_leader(name)[0]
            spacing = self.spacing(name)[in_formation]
            out.append(
                FollowerMetrics(
                    name=name,
                    follows=link.follows,
                    rms_error=float(np.sqrt(np.mean(e[tail] ** 2))),
                    window=window,
                    min_spacing=float(spacing.min()) if spacing.size else math.nan,
                    string_ratio=norm / norm_f if norm_f > 0 else math.inf,
                )
            )
        return out

    def columns(self) -> list[str]:
        """The CSV header: ``t``, then each robot's trajectory columns
        (docs/numerics.md, "The trajectory CSV") but ``t``, as ``NAME.x``,
        ``NAME.y``, ..., robot by robot (docs/platoon.md, "Results")."""
        cols = ["t"]
        for name, run in self.runs.items():
            cols += [f"{name}.{c}" for c in run.columns()[1:]]
        return cols

    def table(self) -> np.ndarray:
        """All CSV columns as one (N, k) array."""
        parts = [self.t[:, None]] + [run.table()[:, 1:] for run in self.runs.values()]
        return np.hstack(parts)

    def to_csv(self, path: str | Path) -> Path:
        """Writes :meth:`columns` to ``path``, numbers in the shortest form
        that reads back to the same double."""
        path = Path(path)
        _core.write_csv(path, self.columns(), np.ascontiguousarray(self.table()))
        return path


def simulate_platoon(platoon: Platoon | str | os.PathLike[str], record: Iterable[str] | None = None) -> PlatoonResult:
    """Runs every robot of a platoon on the continuous loop (the exact
    semantics, docs/platoon.md): each after the robot it follows, whose run
    is recorded and becomes its reference.

    Parameters
    ----------
    platoon
        A :class:`Platoon`, or a platoon file's path.
    record
        The fields to keep of each run (``None``: every field), as
        :func:`delaytrack.simulate`'s.

    Raises
    ------
    ScenarioError
        The platoon is refused (by the key).
    SimulationError
        A robot's closed loop diverged (``.time`` says when).

    Warns
    -----
    FeasibilityWarning
        A follower's reference folds back, or the leader's path comes within
        80 % of a robot limit.
    """
    platoon = as_platoon(platoon)
    for line in platoon.warnings():
        warnings.warn(line, FeasibilityWarning, stacklevel=2)
    names = None if record is None else [record] if isinstance(record, str) else list(record)
    for name in names or ():
        if not isinstance(name, str):
            raise TypeError(f"record: {name!r} is not a field's name (the fields: {', '.join(FIELDS)})")
        if name not in FIELDS:
            raise ValueError(f'record: "{name}" is not a field of a run (the fields: {", ".join(FIELDS)})')
    if platoon.sampled:
        from delaytrack.platoon_sampled import simulate_sampled_platoon

        return simulate_sampled_platoon(platoon, names)
    tables = _core.simulate_platoon(platoon._core, names)
    runs = {
        robot: SimulationResult(scenario=s, data=out["table"], fields=out["fields"], stages=out["stages"])
        for robot, s, out in zip(platoon.names, platoon.scenarios, tables, strict=True)
    }
    return PlatoonResult(platoon=platoon, runs=runs)
