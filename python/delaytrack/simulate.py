"""Running a scenario: :func:`simulate` and its :class:`SimulationResult`."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delaytrack import _core
from delaytrack.scenario import Scenario, as_scenario, reference_warnings

SimulationError = _core.SimulationError


#: The fields a run records, in the order of :attr:`SimulationResult.data`'s
#: columns (the trajectory CSV's first).
FIELDS = ("t", "pose", "command", "reference", "stage_states", "tracking_error", "body", "prediction")


class NotRecordedError(LookupError):
    """A field of a :class:`SimulationResult` that its run did not record
    (``simulate(..., record=...)`` left it out)."""


@dataclass(frozen=True)
class SimulationResult:
    """A closed-loop run, one row per integration step from t = 0 to the end.

    Every recorded number is in one buffer, :attr:`data`; the fields
    (:attr:`t`, :attr:`pose`, :attr:`body`, :attr:`command`,
    :attr:`reference`, :attr:`stage_states`, :attr:`prediction`,
    :attr:`tracking_error`) are views of its columns, not copies, and a
    field the run did not record raises :class:`NotRecordedError`.

    Attributes
    ----------
    scenario : Scenario
        What was run.
    data : ndarray, shape (N, k)
        Every recorded number, row-major, the fields in :data:`FIELDS`'
        order.
    fields : dict
        Each recorded field's first column in :attr:`data` and its width.
    stages : int
        Number of chain stages n (0 without a chain).
    """

    scenario: Scenario
    data: np.ndarray
    fields: Mapping[str, tuple[int, int]]
    stages: int

    @property
    def recorded(self) -> tuple[str, ...]:
        """The names of the recorded fields, in :data:`FIELDS`' order."""
        return tuple(self.fields)

    def field(self, name: str) -> np.ndarray:
        """The view of :attr:`data` that holds field ``name`` (one of
        :data:`FIELDS`): shape (N,) for ``t``, (N, width) for the others."""
        try:
            at, width = self.fields[name]
        except KeyError:
            if name not in FIELDS:
                raise ValueError(f"{name!r} is not a field of a run (the fields: {', '.join(FIELDS)})") from None
            raise NotRecordedError(
                f"{name} was not recorded: this run recorded {', '.join(self.recorded) or 'nothing'} "
                f"(simulate(..., record=...) names the fields to keep)"
            ) from None
        return self.data[:, at] if name == "t" else self.data[:, at : at + width]

    @property
    def t(self) -> np.ndarray:
        """Time, s, shape (N,)."""
        return self.field("t")

    @property
    def pose(self) -> np.ndarray:
        """World pose ``(x, y, θ)`` of the robot, m, m, rad (θ continuous), shape (N, 3)."""
        return self.field("pose")

    @property
    def body(self) -> np.ndarray:
        """The body-frame state ξr (4), shape (N, 3)."""
        return self.field("body")

    @property
    def command(self) -> np.ndarray:
        """``(v, ω)`` computed at t (it reaches the wheels at t + h), m/s, rad/s, shape (N, 2)."""
        return self.field("command")

    @property
    def reference(self) -> np.ndarray:
        """The desired pose at t, ``(xd, yd, θd)``, θd in (−π, π], shape (N, 3)."""
        return self.field("reference")

    @property
    def stage_states(self) -> np.ndarray:
        """ŵ1..ŵn of the chain (10), body frame, shape (N, 3n); empty for ``predictor = "none"``."""
        return self.field("stage_states")

    @property
    def prediction(self) -> np.ndarray:
        """The estimate of ξr(t + h) the law acted on, shape (N, 3)."""
        return self.field("prediction")

    @property
    def tracking_error(self) -> np.ndarray:
        """es(t) (34): the true state against the reference at t, in the
        scenario's error definition, shape (N, 3)."""
        return self.field("tracking_error")

    @property
    def row_step(self) -> float:
        """Time between rows, s: the RK4 step, or the control period of a
        sampled run."""
        s = self.scenario
        return s.control_period if s.mode == "sampled" and s.control_period else s.step

    @property
    def steps_per_stage(self) -> int:
        """h̄ in rows (integration steps, or control ticks in sampled mode)."""
        return round(self.scenario.stage_delay / self.row_step)

    def stage(self, j: int) -> np.ndarray:
        """ŵj, shape (N, 3), for ``j = 1..n``."""
        if not 1 <= j <= self.stages:
            raise IndexError(f"stage {j} out of 1..{self.stages}")
        return self.stage_states[:, 3 * (j - 1) : 3 * j]

    def prediction_errors(self) -> np.ndarray:
        """w̃j(t) = ξr(t + j h̄) − ŵj(t) (13), shape (n, N, 3).

        Rows where ``t + j h̄`` lies past the end of the run are NaN.
        """
        m, n, rows = self.steps_per_stage, self.stages, len(self.t)
        out = np.full((n, rows, 3), np.nan)
        for j in range(1, n + 1):
            k = rows - j * m
            if k > 0:
                out[j - 1, :k] = self.body[j * m :] - self.stage(j)[:k]
        return out

    def injection_errors(self) -> np.ndarray:
        """e_wj(t) (11)–(12), shape (n, N, 3): ``ξr(t+h̄) − ŵ1(t)`` for j = 1,
        ``ŵ_{j−1}(t+h̄) − ŵj(t)`` after; NaN where t + h̄ is past the end."""
        m, n, rows = self.steps_per_stage, self.stages, len(self.t)
        out = np.full((n, rows, 3), np.nan)
        for j in range(1, n + 1):
            ahead = self.body if j == 1 else self.stage(j - 1)
            out[j - 1, : rows - m] = ahead[m:] - self.stage(j)[: rows - m]
        return out

    def position_error(self) -> np.ndarray:
        """Distance from the robot to the reference at t, m, shape (N,)."""
        return np.hypot(self.pose[:, 0] - self.reference[:, 0], self.pose[:, 1] - self.reference[:, 1])

    def columns(self) -> list[str]:
        """The CSV header (docs/numerics.md, "The trajectory CSV")."""
        cols = ["t", "x", "y", "theta", "v", "omega", "x_ref", "y_ref", "theta_ref"]
        for j in range(1, self.stages + 1):
            cols += [f"w{j}_1", f"w{j}_2", f"w{j}_3"]
        return cols + ["e_1", "e_2", "e_3"]

    def table(self) -> np.ndarray:
        """All CSV columns as one (N, k) array: a view of :attr:`data` when
        the run recorded every CSV field (they lead its columns)."""
        csv = FIELDS[:6]
        if all(name in self.fields for name in csv):
            return self.data[:, : len(self.columns())]
        return np.column_stack([self.field(name) for name in csv])

    def to_csv(self, path: str | Path) -> Path:
        """Writes ``trajectory.csv`` columns (docs/numerics.md, "The trajectory CSV") to ``path``, numbers in
        the shortest form that reads back to the same double."""
        path = Path(path)
        _core.write_csv(path, self.columns(), np.ascontiguousarray(self.table()))
        return path


class FeasibilityWarning(UserWarning):
    """A reference close to the robot's limits (above 80 % of one)."""


def simulate(scenario: Scenario | str | Path, record: Iterable[str] | None = None) -> SimulationResult:
    """Runs the closed loop of a scenario (or a scenario file).

    The plant (3) with input delay h, the predictor and the law (37) are
    integrated together by fixed-step RK4 in the Rust core.

    Parameters
    ----------
    scenario
        A :class:`Scenario`, or the path of a scenario file.
    record
        The fields to keep, names from :data:`FIELDS` (``None``: every
        field). A run computes only what its fields need (the world pose,
        the reference and the tracking error are skipped where not asked
        for), and what it records is the same, to the bit, as in a run
        that records everything. For a run's summary alone, see
        :func:`summarize`.

    Raises
    ------
    ScenarioError
        The scenario is refused (a reference whose peak ``vd`` or ``|ωd|``
        exceeds the robot's limits among the reasons).
    SimulationError
        The closed loop diverged (``.time`` says when).
    ValueError
        ``record`` names something that is not a field.
    TypeError
        ``record`` holds something that is not a name.

    Warns
    -----
    FeasibilityWarning
        The reference comes within 80 % of a robot limit: it runs, with
        little room for the law to correct. Or a waypoints path strays more
        than :data:`delaytrack.scenario.OVERSHOOT_TOLERANCE` from the
        polyline through its points (:func:`delaytrack.scenario.reference_warnings`).
    """
    scenario = as_scenario(scenario)
    for line in [*scenario.feasibility(), *reference_warnings(scenario)]:
        warnings.warn(line, FeasibilityWarning, stacklevel=2)
    names = None if record is None else [record] if isinstance(record, str) else list(record)
    for name in names or ():
        if not isinstance(name, str):
            raise TypeError(f"record: {name!r} is not a field's name (the fields: {', '.join(FIELDS)})")
    out = _core.simulate(scenario, names)
    return SimulationResult(scenario=scenario, data=out["table"], fields=out["fields"], stages=out["stages"])


@dataclass(frozen=True)
class RunSummary:
    """A run summarised as it went, no row recorded: the numbers of a sweep
    row (docs/design-tool.md, "Sweeps").

    Attributes
    ----------
    converged : bool
        Finished, no blow-up, and ``final_prediction_error < tolerance``.
    final_prediction_error : float
        ``max_j ‖w̃j‖∞`` (13) over the final window, m or rad (NaN when no
        prediction could be checked).
    prediction_error_trend : float
        The largest prediction error of the run's last quarter over that of
        the quarter before (< 1: decaying; NaN when undefined).
    rms_position_error : float
        RMS robot-to-reference distance over the tail window, m.
    tail : float
        That window's length, s.
    settling_time : float or None
        The time after which the position error stays within
        ``settle_radius``, s (None: it does not end within it).
    peak_linear_speed, peak_angular_speed : float
        ``max |v|`` (m/s) and ``max |ω|`` (rad/s) of the commands computed.
    diverged_at : float or None
        When the run blew up, s (None: it did not).
    end_time : float
        The last time observed, s.
    """

    converged: bool
    final_prediction_error: float
    prediction_error_trend: float
    rms_position_error: float
    tail: float
    settling_time: float | None
    peak_linear_speed: float
    peak_angular_speed: float
    diverged_at: float | None
    end_time: float


def summarize(
    scenario: Scenario | str | Path,
    *,
    tolerance: float = 1e-6,
    final_window: float = 1.0,
    settle_radius: float = 0.01,
    blow_up: float = 1e3,
    tail: float | None = None,
) -> RunSummary:
    """Runs a scenario's continuous loop and summarises it as it goes,
    recording no row: a run in its cheapest form, with the numbers a sweep
    of this one run gives. The options are the batch runner's
    (:func:`delaytrack._core.run_batch`).

    Raises
    ------
    ScenarioError
        The scenario or an option is refused (a sampled scenario among the
        reasons: summaries are of the continuous loop).

    Warns
    -----
    FeasibilityWarning
        As :func:`simulate`.
    """
    scenario = as_scenario(scenario)
    for line in [*scenario.feasibility(), *reference_warnings(scenario)]:
        warnings.warn(line, FeasibilityWarning, stacklevel=2)
    out = _core.summarize(scenario, tolerance=tolerance, final_window=final_window, settle_radius=settle_radius, blow_up=blow_up, tail=tail)
    settling, diverged = float(out["settling_time"][0]), float(out["diverged_at"][0])
    return RunSummary(
        converged=bool(out["converged"][0]),
        final_prediction_error=float(out["final_prediction_error"][0]),
        prediction_error_trend=float(out["prediction_error_trend"][0]),
        rms_position_error=float(out["rms_position_error"][0]),
        tail=float(out["tail"][0]),
        settling_time=None if math.isnan(settling) else settling,
        peak_linear_speed=float(out["peak_linear_speed"][0]),
        peak_angular_speed=float(out["peak_angular_speed"][0]),
        diverged_at=None if math.isnan(diverged) else diverged,
        end_time=float(out["end_time"][0]),
    )
