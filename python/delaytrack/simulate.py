"""Running a scenario: :func:`simulate` and its :class:`SimulationResult`."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delaytrack import _core
from delaytrack.scenario import Scenario, as_scenario

SimulationError = _core.SimulationError


@dataclass(frozen=True)
class SimulationResult:
    """A closed-loop run, one row per integration step from t = 0 to the end.

    Attributes
    ----------
    scenario : Scenario
        What was run.
    t : ndarray, shape (N,)
        Time, s.
    pose : ndarray, shape (N, 3)
        World pose ``(x, y, θ)`` of the robot, m, m, rad (θ continuous).
    body : ndarray, shape (N, 3)
        The body-frame state ξr (4).
    command : ndarray, shape (N, 2)
        ``(v, ω)`` computed at t (it reaches the wheels at t + h), m/s, rad/s.
    reference : ndarray, shape (N, 3)
        The desired pose at t, ``(xd, yd, θd)``, θd in (−π, π].
    stage_states : ndarray, shape (N, 3n)
        ŵ1..ŵn of the chain (10), body frame; empty for ``predictor = "none"``.
    prediction : ndarray, shape (N, 3)
        The estimate of ξr(t + h) the law acted on.
    tracking_error : ndarray, shape (N, 3)
        es(t) (34): the true state against the reference at t, in the
        scenario's error definition.
    """

    scenario: Scenario
    t: np.ndarray
    pose: np.ndarray
    body: np.ndarray
    command: np.ndarray
    reference: np.ndarray
    stage_states: np.ndarray
    prediction: np.ndarray
    tracking_error: np.ndarray

    @property
    def stages(self) -> int:
        """Number of chain stages recorded (0 without a chain)."""
        return self.stage_states.shape[1] // 3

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
        """All CSV columns as one (N, k) array."""
        return np.column_stack([self.t, self.pose, self.command, self.reference, self.stage_states, self.tracking_error])

    def to_csv(self, path: str | Path) -> Path:
        """Writes ``trajectory.csv`` columns (docs/numerics.md, "The trajectory CSV") to ``path``, numbers in
        the shortest form that reads back to the same double."""
        path = Path(path)
        _core.write_csv(path, self.columns(), np.ascontiguousarray(self.table()))
        return path


class FeasibilityWarning(UserWarning):
    """A reference close to the robot's limits (above 80 % of one)."""


def simulate(scenario: Scenario | str | Path) -> SimulationResult:
    """Runs the closed loop of a scenario (or a scenario file).

    The plant (3) with input delay h, the predictor and the law (37) are
    integrated together by fixed-step RK4 in the Rust core.

    Raises
    ------
    ScenarioError
        The scenario is refused (a reference whose peak ``vd`` or ``|ωd|``
        exceeds the robot's limits among the reasons).
    SimulationError
        The closed loop diverged (``.time`` says when).

    Warns
    -----
    FeasibilityWarning
        The reference comes within 80 % of a robot limit: it runs, with
        little room for the law to correct.
    """
    scenario = as_scenario(scenario)
    for line in scenario.feasibility():
        warnings.warn(line, FeasibilityWarning, stacklevel=2)
    out = _core.simulate(scenario)
    return SimulationResult(
        scenario=scenario,
        t=out["t"],
        pose=out["pose"],
        body=out["body"],
        command=out["command"],
        reference=out["reference"],
        stage_states=out["stage_states"],
        prediction=out["prediction"],
        tracking_error=out["tracking_error"],
    )
