"""The design tool: how many sub-predictors a delay needs, and is the loop stable.

Each stage of the chain (10)–(12) sees the delay ``h̄ = h/n``; a stage with
gains ``(λj1, λj2, λj3)`` is stable while ``h̄`` stays under a bound, so a
delay ``h`` needs ``n_min``, the least ``n`` with ``h/n < h̄max``. This
module gives that bound four ways (Báez-Hernández et al. 2023, §III-D, with
``λj = max(λj1, λj2)``):

.. math::

    \\bar h_{\\max}^{C1} = \\min\\Big\\{\\frac{1}{\\lambda_j e},
        \\frac{\\pi}{2\\lambda_{j3}}\\Big\\}                        \\quad (31)

    \\bar h_{\\max}^{T1} = \\sup_{2\\alpha\\beta > \\eta > \\epsilon}
        \\min\\Big\\{\\frac{1}{\\alpha}\\ln\\frac{\\sqrt{\\epsilon(\\eta-\\epsilon)}}
        {\\lambda_j \\bar p}, \\frac{\\pi}{2\\lambda_{j3}}\\Big\\}    \\quad (24)

    \\bar h_{\\max}^{\\rm scalar} = \\frac{\\pi}{2\\max_i \\lambda_{ji}}

and by simulation of the closed loop. Theorem 1 is computed numerically:
``P(t)`` of Lemma 2 (18) is integrated for the reference's ``ωd(t)`` from
``P(t0) = 0`` and ``α, β, ε`` are searched (η = 1; (24) is invariant to
scaling β, ε, η together). The search lands on Corollary 1's value: the
corollary is the supremum of the theorem over its free parameters. The
scalar bound is the exact delay margin of ``ė = −λ e(t − h̄)``, which is
each channel of the injection-error system (23) when ``ω = 0``; the paper's
conditions are sufficient and sit a factor ``πe/2 ≈ 4.27`` below it.

:func:`stability_map` simulates a grid of ``(λ, h̄)`` or ``(λ, n)`` and
classifies each run as converged (prediction error below ``tolerance`` over
the final second) or not; it shows how conservative (31) is.

References
----------
J. A. Báez-Hernández et al., "Non-linear prediction-based trajectory
tracking for non-holonomic mobile robots", IEEE Access 11 (2023) 124272.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

from delaytrack import _core
from delaytrack.progress import Progress, bar
from delaytrack.scenario import (
    OVERSHOOT_TOLERANCE,
    Scenario,
    ScenarioError,
    as_scenario,
    paper_scenario,
    scenario_error,
    waypoint_overshoot,
)

if TYPE_CHECKING:
    from delaytrack._core import _BatchSummaries, _Theorem1

DEFAULT_DURATION = 20.0
"""The shortest simulated run, s (:func:`run_duration`)."""
DEFAULT_STEP = 0.005
"""RK4 step of the simulated runs, s (every h̄ of a map is a multiple of it)."""
DEFAULT_TOLERANCE = 1e-6
"""A run has converged when its prediction error stays below this over its final second."""
MAP_CHUNK_RUNS = 1000
"""Runs per chunk of :func:`stability_map` by default: the default 100 × 100 map in ten chunks."""


# --- argument checks -----------------------------------------------------------


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise scenario_error(name, f"must be a number > 0, not {value!r}")
    x = float(value)
    if not (math.isfinite(x) and x > 0):
        raise scenario_error(name, f"must be a finite number > 0, not {value!r}")
    return x


def _gains(value: Any) -> tuple[float, float, float]:
    try:
        items = list(value)
    except TypeError:
        raise scenario_error("gains", f"must be three numbers (λj1, λj2, λj3), not {value!r}") from None
    if len(items) != 3:
        raise scenario_error("gains", f"must be three numbers (λj1, λj2, λj3), not {len(items)}")
    g1, g2, g3 = (_positive("gains", g) for g in items)
    return g1, g2, g3


def _base(scenario: Scenario | str | Path | None) -> Scenario:
    s = paper_scenario() if scenario is None else as_scenario(scenario)
    if s.predictor != "subpredictor":
        raise scenario_error("predictor.kind", f"the design tool needs the sub-predictor chain, not {s.predictor!r}")
    return s


def run_duration(lam: Any) -> Any:
    """The length (s) of a simulated run whose smallest predictor gain is
    ``lam`` (1/s; a number or an array): ``max(20, 60/λ)``. The prediction
    error falls as ``exp(−λ t)`` at best, so it needs ``ln(10⁶)/λ ≈ 14/λ`` s to
    reach the default tolerance of 10⁻⁶, and more near the stability
    boundary, where it decays slowly; 60/λ leaves room for that. The one
    rule of :func:`design` and :func:`stability_map` (per row of λ), and so
    of ``delaytrack design`` and ``delaytrack stability-map``."""
    return np.maximum(DEFAULT_DURATION, 60.0 / np.asarray(lam, dtype=float)) if np.ndim(lam) else max(DEFAULT_DURATION, 60.0 / lam)


def _stage_step(hbar: np.ndarray, step: float) -> np.ndarray:
    """The largest step ≤ ``step`` that divides each ``h̄`` into whole steps."""
    return hbar / np.maximum(1, np.ceil(hbar / step * (1 - 1e-12)))


def _whole_duration(duration: float | np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``duration`` (one, or one per run) rounded up to a whole number of each run's step."""
    return steps * np.ceil(duration / steps * (1 - 1e-12))


# --- the bounds --------------------------------------------------------------


@dataclass(frozen=True)
class DesignReport:
    """Every bound for a delay and a gain triple (one for all stages).

    Attributes
    ----------
    delay : float
        The input delay h, s.
    gains : tuple of 3 floats
        ``(λj1, λj2, λj3)``, 1/s, the same for every stage.
    lambda_j : float
        ``max(λj1, λj2)``, 1/s.
    n_min : int
        The least n with ``h/n < hbar_max_corollary1`` (Corollary 1).
    hbar_max_corollary1, hbar_max_theorem1, hbar_max_scalar, hbar_max_frozen_omega : float
        The per-stage delay bounds, s: (31); (24) by numerical search; the
        exact scalar margin ``π/(2 max λji)``; and ``π/(2(λj + |ω|max))``,
        the 2-D channel's margin were ω frozen at the reference's largest
        ``|ωd|``.
    omega_max : float
        The reference's largest ``|ωd|`` over the horizon, rad/s.
    n_min_theorem1, n_min_scalar, n_min_frozen_omega : int
        The least n for each of those bounds.
    theorem1 : dict
        Where the search found (24)'s best: ``alpha``, ``beta``, ``epsilon``,
        ``eta``, ``p_bar``, ``first_term``, ``heading_term``, ``evaluations``.
    horizon : float
        The span over which Lemma 2's ``P(t)`` was integrated, s.
    hbar_max_empirical : float or None
        With ``simulate=True``: the largest h̄ for which the closed loop
        (one stage, ``h = h̄``) converged, by a grid and bisection, s.
    n_min_empirical : int or None
        The least n with ``h/n < hbar_max_empirical``.
    simulation : dict or None
        How the empirical bound was found, and whether the full chain with
        ``n_min`` stages converged at ``h``.
    reference : dict or None
        The reference against the robot's limits over the run, as
        ``simulate`` and the node check it (:func:`reference_peaks`: the
        peaks, when they occur or that they are constant, the limits, a
        waypoints path's overshoot of its polyline). A peak above a limit
        is refused by ``simulate`` and the node; above 80 % of one they warn.
    """

    delay: float
    gains: tuple[float, float, float]
    lambda_j: float
    n_min: int
    hbar_max_corollary1: float
    hbar_max_theorem1: float
    hbar_max_scalar: float
    hbar_max_frozen_omega: float
    omega_max: float
    n_min_theorem1: int
    n_min_scalar: int
    n_min_frozen_omega: int
    theorem1: _Theorem1
    horizon: float
    hbar_max_empirical: float | None = None
    n_min_empirical: int | None = None
    simulation: dict[str, Any] | None = field(default=None)
    reference: dict[str, Any] | None = field(default=None)

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers, JSON-ready (None where not computed)."""
        d = {
            "delay": self.delay,
            "gains": list(self.gains),
            "lambda_j": self.lambda_j,
            "n_min": self.n_min,
            "hbar_max_corollary1": self.hbar_max_corollary1,
            "hbar_max_theorem1": self.hbar_max_theorem1,
            "hbar_max_scalar": self.hbar_max_scalar,
            "hbar_max_frozen_omega": self.hbar_max_frozen_omega,
            "omega_max": self.omega_max,
            "n_min_theorem1": self.n_min_theorem1,
            "n_min_scalar": self.n_min_scalar,
            "n_min_frozen_omega": self.n_min_frozen_omega,
            "theorem1": dict(self.theorem1),
            "horizon": self.horizon,
        }
        if self.reference is not None:
            d["reference"] = dict(self.reference)
        if self.simulation is not None:
            d["hbar_max_empirical"] = self.hbar_max_empirical
            d["n_min_empirical"] = self.n_min_empirical
            d["simulation"] = dict(self.simulation)
        return d

    def describe(self) -> str:
        """The report in words (what ``delaytrack design`` prints)."""
        g = ", ".join(f"{x:g}" for x in self.gains)
        t1 = self.theorem1
        lines = [
            f"Delay h = {self.delay:g} s; sub-predictor gains λ = ({g}) 1/s in every stage, λj = max(λj1, λj2) = {self.lambda_j:g} 1/s.",
            f"Sub-predictors needed: n_min = {self.n_min} (the least n with h/n below Corollary 1's bound; "
            f"then h̄ = h/n = {self.delay / self.n_min:.4g} s).",
            "Largest per-stage delay h̄ each condition allows:",
            f"  Corollary 1 (31), min{{1/(λj e), π/(2 λj3)}}:     {self.hbar_max_corollary1:.4f} s  -> n >= {self.n_min}",
            f"  Theorem 1 (24), searched over α, β, ε, η:         {self.hbar_max_theorem1:.4f} s  -> n >= {self.n_min_theorem1}"
            f"  (best at α = {t1['alpha']:.4g}, β = {t1['beta']:.4g}, ε = {t1['epsilon']:.3g}, η = {t1['eta']:g};"
            f" P(t) from Lemma 2 with P(t0) = 0)",
            f"  Exact scalar margin π/(2 max λji) (ω = 0):        {self.hbar_max_scalar:.4f} s  -> n >= {self.n_min_scalar}",
            f"  With ω frozen at max|ωd| = {self.omega_max:.3g} rad/s, π/(2(λj+|ω|)): "
            f"{self.hbar_max_frozen_omega:.4f} s  -> n >= {self.n_min_frozen_omega}",
        ]
        if self.simulation is not None:
            sim = self.simulation
            if self.hbar_max_empirical is None:
                lines.append(
                    f"  Simulated closed loop: no h̄ converged within {sim['duration']:g} s "
                    f"(prediction error < {sim['tolerance']:g}); try a longer --duration."
                )
            else:
                lines.append(
                    f"  Simulated closed loop (n = 1, h = h̄, {sim['duration']:g} s runs, error < {sim['tolerance']:g}): "
                    f"{self.hbar_max_empirical:.4f} s  -> n >= {self.n_min_empirical}"
                )
            verdict = "converged" if sim["converged_at_n_min"] else "did NOT converge"
            lines.append(f"  The full chain with n = {self.n_min} stages at h = {self.delay:g} s {verdict} in simulation.")
        if self.reference is not None:
            lines.append(_describe_reference(self.reference))
        lines.append(
            f"Theorem 1 reaches Corollary 1 ({self.hbar_max_theorem1 / self.hbar_max_corollary1:.4f} of it); both are "
            f"sufficient conditions, {self.hbar_max_scalar / self.hbar_max_corollary1:.2f} times below the exact scalar margin."
        )
        return "\n".join(lines)


def reference_peaks(scenario: Scenario) -> dict[str, Any]:
    """The reference's peak ``vd`` and ``|ωd|`` over the run as the core's
    check of it computes them (``Scenario.reference_peaks``: the one
    computation, which ``simulate`` and the node use too), with the robot's
    limits and how far a waypoints path strays from its polyline.

    Returns
    -------
    dict
        ``horizon`` (the span sampled, s), ``peak_v`` (m/s), ``peak_v_at``
        (s, the first time within rounding of it), ``peak_v_constant``
        (held over the whole span: a circle's), ``peak_v_text`` (the peak in
        the checks' words); the same for ``peak_omega`` (``|ωd|``, rad/s);
        ``max_linear_speed``, ``max_angular_speed`` (the scenario's limits,
        None where unset); ``overshoot`` (m, a waypoints path's largest
        distance from the polyline through its points, else None) and
        ``overshoot_at`` (t, x, y: s, m, m).
    """
    out = dict(scenario.reference_peaks())
    out["max_linear_speed"] = scenario.max_linear_speed
    out["max_angular_speed"] = scenario.max_angular_speed
    over = waypoint_overshoot(scenario)
    out["overshoot"] = None if over is None else over.distance
    out["overshoot_at"] = None if over is None else [over.t, over.x, over.y]
    return out


def _describe_reference(r: Mapping[str, Any]) -> str:
    def against(peak: float, limit: float | None, unit: str) -> str:
        if limit is None:
            return "no robot limit set"
        verdict = "OVER the limit: refused" if peak > limit else ("above 80 %: warned" if peak > 0.8 * limit else "within")
        return f"{100 * peak / limit:.0f} % of the robot's {limit:g} {unit}, {verdict}"

    text = (
        f"Reference over {r['horizon']:.4g} s: {r['peak_v_text']} ({against(r['peak_v'], r['max_linear_speed'], 'm/s')}); "
        f"{r['peak_omega_text']} ({against(r['peak_omega'], r['max_angular_speed'], 'rad/s')})."
    )
    if r.get("overshoot") is not None:
        t, x, y = r["overshoot_at"]
        verdict = "more than" if r["overshoot"] > OVERSHOOT_TOLERANCE else "within"
        text += (
            f"\nWaypoints: the path strays up to {r['overshoot']:.3f} m from the polyline through its points "
            f"({verdict} the {OVERSHOOT_TOLERANCE:g} m tolerance), at t = {t:.2f} s, (x, y) = ({x:.3f}, {y:.3f}) m."
        )
    return text


def design(
    delay: float,
    gains: Sequence[float],
    *,
    scenario: Scenario | str | Path | None = None,
    simulate: bool = False,
    duration: float | None = None,
    step: float = DEFAULT_STEP,
    tolerance: float = DEFAULT_TOLERANCE,
) -> DesignReport:
    """How many sub-predictors the delay ``delay`` needs with ``gains``.

    Parameters
    ----------
    delay : float
        The input delay h, s, > 0.
    gains : three floats
        ``(λj1, λj2, λj3)``, 1/s, > 0, for every stage.
    scenario : Scenario or path, optional
        Whose reference drives Lemma 2 and whose closed loop is simulated
        (a scenario file's path is read; default: the paper's).
    simulate : bool
        Also find the empirical bound by simulation (:func:`empirical_hbar_max`)
        and run the full chain with ``n_min`` stages at ``h``.
    duration : float, optional
        Length of the simulated runs, s (default :func:`run_duration` of the
        smallest gain, ``max(20, 60/min λ)``: the error must have time to
        fall by 10⁻⁶).
    step : float
        Largest RK4 step of the runs, s.
    tolerance : float
        Convergence threshold of the prediction error.

    Returns
    -------
    DesignReport

    Raises
    ------
    ScenarioError
        A value is refused (the message names it).
    """
    delay = _positive("delay", delay)
    gains = _gains(gains)
    step = _positive("step", step)
    tolerance = _positive("tolerance", tolerance)
    base = _base(scenario)
    d = _core.design_bounds(delay, list(gains), base)
    report = DesignReport(
        delay=d["delay"],
        gains=gains,
        lambda_j=d["lambda_j"],
        n_min=int(d["n_min"]),
        hbar_max_corollary1=d["hbar_max_corollary1"],
        hbar_max_theorem1=d["hbar_max_theorem1"],
        hbar_max_scalar=d["hbar_max_scalar"],
        hbar_max_frozen_omega=d["hbar_max_frozen_omega"],
        omega_max=d["omega_max"],
        n_min_theorem1=int(d["n_min_theorem1"]),
        n_min_scalar=int(d["n_min_scalar"]),
        n_min_frozen_omega=int(d["n_min_frozen_omega"]),
        theorem1=d["theorem1"].copy(),
        horizon=d["horizon"],
        reference=reference_peaks(base),
    )
    if not simulate:
        return report
    duration = run_duration(min(gains)) if duration is None else _positive("duration", duration)
    emp = empirical_hbar_max(gains, scenario=base, duration=duration, step=step, tolerance=tolerance, upper=1.5 * d["hbar_max_scalar"])
    n = report.n_min
    chain = _runs(
        base,
        {
            "delay.input": np.array([delay]),
            "predictor.stages": np.array([n], dtype=np.int64),
            "predictor.gains": np.array([gains], dtype=float),
            "simulation.step": (chain_step := _stage_step(np.array([delay / n]), step)),
            "simulation.duration": _whole_duration(duration, chain_step),
        },
        tolerance,
    )
    hbar_emp = emp["hbar_max"]
    return dataclasses.replace(
        report,
        hbar_max_empirical=hbar_emp,
        n_min_empirical=None if hbar_emp is None else _n_min(delay, hbar_emp),
        simulation={
            "duration": duration,
            "step": step,
            "tolerance": tolerance,
            "runs": emp["runs"],
            "converged_at_n_min": bool(chain["converged"][0]),
            "final_prediction_error_at_n_min": float(chain["final_prediction_error"][0]),
        },
    )


def _n_min(delay: float, hbar_max: float) -> int:
    n = max(1, math.floor(delay / hbar_max) + 1)
    while n > 1 and delay / (n - 1) < hbar_max:
        n -= 1
    while delay / n >= hbar_max:
        n += 1
    return n


def _runs(base: Scenario, overrides: dict[str, np.ndarray], tolerance: float) -> _BatchSummaries:
    cols = {k: np.ascontiguousarray(v) for k, v in overrides.items()}
    return _core.run_batch(base, cols, tolerance=tolerance)


def empirical_hbar_max(
    gains: Sequence[float],
    *,
    scenario: Scenario | str | Path | None = None,
    duration: float = DEFAULT_DURATION,
    step: float = DEFAULT_STEP,
    tolerance: float = DEFAULT_TOLERANCE,
    upper: float | None = None,
    points: int = 40,
    resolution: float = 1e-3,
) -> dict[str, Any]:
    """The largest per-stage delay for which the closed loop converges.

    One stage (``n = 1``, ``h = h̄``) with ``gains``, simulated for
    ``duration`` s (rounded up to whole steps): first at ``points`` delays evenly spaced over
    ``(0, upper]``, then by bisection between the last delay below which
    every run converged and the first that did not, to a relative
    ``resolution``. Each run's step is the largest one ≤ ``step`` that
    divides h̄. The bisection makes at most ``ceil(log2(1/resolution)) + 1``
    runs: enough for the resolution whenever a grid delay converged; when
    none did, it tries delays down to about ``resolution·upper/points`` s
    and stops.

    Returns
    -------
    dict
        ``hbar_max`` (s, None if even the smallest delay did not converge),
        ``hbar_fail`` (the first failing delay, None if none failed), ``runs``.
    """
    gains = _gains(gains)
    base = _base(scenario)
    upper = 1.5 * math.pi / (2 * max(gains)) if upper is None else _positive("upper", upper)
    duration = _positive("duration", duration)
    step = _positive("step", step)
    tolerance = _positive("tolerance", tolerance)
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 1:
        raise scenario_error("points", f"must be an integer >= 1, not {points!r}")
    resolution = _positive("resolution", resolution)
    if resolution >= 1:
        raise scenario_error("resolution", f"must be below 1 (a relative width), not {resolution!r}")

    def run(hbars: np.ndarray) -> np.ndarray:
        n = len(hbars)
        out = _runs(
            base,
            {
                "delay.input": hbars,
                "predictor.stages": np.ones(n, dtype=np.int64),
                "predictor.gains": np.tile(np.array(gains, dtype=float), (n, 1)),
                "simulation.step": (steps := _stage_step(hbars, step)),
                "simulation.duration": _whole_duration(duration, steps),
            },
            tolerance,
        )
        return out["converged"]

    grid = upper * np.arange(1, points + 1) / points
    ok = run(grid)
    runs = points
    bad = np.flatnonzero(~ok)
    if len(bad) == 0:
        return {"hbar_max": float(grid[-1]), "hbar_fail": None, "runs": runs}
    k = int(bad[0])
    lo, hi = (float(grid[k - 1]) if k > 0 else 0.0), float(grid[k])
    # With lo = 0 (not even the smallest grid delay converged) the relative
    # width never shrinks, and every halving of h̄ doubles a run's steps: cap
    # the halvings. The cap never binds when lo > 0 (hi >= grid[0] there).
    for _ in range(math.ceil(math.log2(1 / resolution)) + 1):
        if hi - lo <= resolution * hi:
            break
        mid = 0.5 * (lo + hi)
        runs += 1
        if run(np.array([mid]))[0]:
            lo = mid
        else:
            hi = mid
    return {"hbar_max": lo if lo > 0 else None, "hbar_fail": hi, "runs": runs}


# --- the map -----------------------------------------------------------------

# The run summaries a map keeps, in the order of its CSV columns.
_SummaryField = Literal[
    "converged",
    "final_prediction_error",
    "prediction_error_trend",
    "diverged_at",
    "rms_position_error",
    "settling_time",
    "peak_linear_speed",
    "peak_angular_speed",
]
_SUMMARY_FIELDS: tuple[_SummaryField, ...] = get_args(_SummaryField)


@dataclass(frozen=True)
class StabilityMap:
    """A grid of simulated closed loops over ``(λ, h̄)`` or ``(λ, n)``.

    Every run uses gains ``(λ, λ, λ)`` in every stage; the rest (initial
    pose, reference, controller) is the base scenario's.

    Attributes
    ----------
    axis : str
        ``"hbar"`` (columns are per-stage delays h̄, with ``stages`` fixed and
        ``h = stages·h̄``) or ``"stages"`` (columns are n, with ``delay`` fixed
        and ``h̄ = delay/n``).
    lambdas : ndarray, shape (L,)
        The gains λ, 1/s (rows).
    values : ndarray, shape (H,)
        The columns: h̄ in s, or n.
    hbar : ndarray, shape (L, H)
        The per-stage delay of each run, s.
    converged, final_prediction_error, prediction_error_trend, diverged_at,
    rms_position_error, settling_time, peak_linear_speed, peak_angular_speed : ndarray, shape (L, H)
        The run summaries (see :func:`delaytrack._core.run_batch`); NaN where
        a value does not exist (``diverged_at`` for a run that did not blow up).
    bounds : dict of ndarray, shape (L,)
        ``corollary1``, ``theorem1``, ``scalar``, ``frozen_omega``: h̄max per λ, s.
    omega_max : float
        The reference's largest ``|ωd|``, rad/s.
    stages, delay : int or None, float or None
        The fixed one of the two.
    duration : float
        The longest run, s.
    durations : ndarray, shape (L,)
        Each row's run length, s (:func:`run_duration` of its λ unless one
        duration was given).
    step, tolerance : float
        How the runs were made.
    wall_time : float
        Seconds the simulations took.
    base : Scenario
        The scenario the runs were made from.
    """

    axis: str
    lambdas: np.ndarray
    values: np.ndarray
    hbar: np.ndarray
    converged: np.ndarray
    final_prediction_error: np.ndarray
    prediction_error_trend: np.ndarray
    diverged_at: np.ndarray
    rms_position_error: np.ndarray
    settling_time: np.ndarray
    peak_linear_speed: np.ndarray
    peak_angular_speed: np.ndarray
    bounds: dict[str, np.ndarray]
    omega_max: float
    stages: int | None
    delay: float | None
    duration: float
    durations: np.ndarray
    step: float
    tolerance: float
    wall_time: float
    base: Scenario

    def empirical_boundary(self) -> np.ndarray:
        """Per λ, shape (L,): for ``axis="hbar"`` the largest h̄ of the grid
        below which (inclusive) every run converged; for ``axis="stages"`` the
        least n from which every larger n of the grid converged. NaN where
        there is none."""
        out = np.full(len(self.lambdas), np.nan)
        for i, row in enumerate(self.converged):
            if self.axis == "hbar":
                fail = np.flatnonzero(~row)
                k = len(row) if len(fail) == 0 else int(fail[0])
                if k > 0:
                    out[i] = self.values[k - 1]
            else:
                fail = np.flatnonzero(~row)
                k = 0 if len(fail) == 0 else int(fail[-1]) + 1
                if k < len(row):
                    out[i] = self.values[k]
        return out

    def bound_columns(self) -> dict[str, np.ndarray]:
        """The bounds per λ on the map's own axis: h̄max in s (``"hbar"``), or
        the continuous stage count ``delay/h̄max`` above which each bound holds
        (``"stages"``)."""
        if self.axis == "hbar":
            return dict(self.bounds)
        return {k: self.delay / v for k, v in self.bounds.items()}

    def to_csv(self, path: str | Path) -> Path:
        """The grid, one row per run: ``lambda, hbar, stages, delay`` and the
        summaries (``converged`` as 0/1), full double precision."""
        path = Path(path)
        L, H = self.converged.shape
        lam = np.repeat(self.lambdas, H)
        hbar = self.hbar.ravel()
        if self.axis == "hbar":
            assert self.stages is not None  # a (λ, h̄) map fixes n
            n = np.full(L * H, float(self.stages))
        else:
            n = np.tile(self.values.astype(float), L)
        cols = [lam, hbar, n, hbar * n] + [getattr(self, f).astype(float).ravel() for f in _SUMMARY_FIELDS]
        header = ["lambda", "hbar", "stages", "delay", *_SUMMARY_FIELDS]
        _core.write_csv(path, header, np.ascontiguousarray(np.column_stack(cols)))
        return path

    def bounds_to_csv(self, path: str | Path) -> Path:
        """Per λ: the bounds (s) and the empirical boundary on the map's axis."""
        path = Path(path)
        names = ["corollary1", "theorem1", "scalar", "frozen_omega"]
        emp = "empirical_hbar_max" if self.axis == "hbar" else "empirical_n_min"
        cols = [self.lambdas] + [self.bounds[k] for k in names] + [self.empirical_boundary()]
        header = ["lambda"] + [f"hbar_max_{k}" for k in names] + [emp]
        _core.write_csv(path, header, np.ascontiguousarray(np.column_stack(cols)))
        return path


def _grid(name: str, values: Any) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise scenario_error(name, f"must be numbers, not {values!r}") from None
    if a.size == 0:
        raise scenario_error(name, "must not be empty")
    if not (np.isfinite(a).all() and (a > 0).all()):
        raise scenario_error(name, "must be finite numbers > 0")
    return a


def stability_map(
    lambdas: Sequence[float] | np.ndarray | None = None,
    hbars: Sequence[float] | np.ndarray | None = None,
    *,
    stages: int | Sequence[int] | np.ndarray | None = None,
    delay: float | None = None,
    scenario: Scenario | str | Path | None = None,
    duration: float | None = None,
    step: float = DEFAULT_STEP,
    tolerance: float = DEFAULT_TOLERANCE,
    progress: Progress | bool | None = None,
    chunks: int | None = None,
) -> StabilityMap:
    """Simulates the closed loop over a grid and classifies every run.

    Two kinds of map:

    * ``(λ, h̄)`` (``delay`` None): ``hbars`` are per-stage delays, each a
      whole multiple of ``step`` (default ``step·(1..100)``: 5 ms to 0.5 s);
      ``stages`` is the fixed n (default 1), ``h = n·h̄``.
    * ``(λ, n)`` (``delay`` given): ``stages`` are the stage counts (default
      1..20), ``h̄ = delay/n``, each run's step the largest ≤ ``step`` that
      divides h̄.

    Parameters
    ----------
    lambdas : array, optional
        The gains λ (all three of every stage), 1/s (default ``linspace(1, 20, 100)``).
    hbars, stages, delay
        The columns, as above.
    scenario : Scenario or path, optional
        The base run, or a scenario file's path (default: the paper's, whose
        ``initial = "zero"`` gives the predictor an error to remove).
    duration : float, optional
        Length of every run, s (default: per row, :func:`run_duration` of
        its λ, ``max(20, 60/λ)``, as :func:`design` simulates).
    step, tolerance : float
        RK4 step (s), convergence threshold.
    progress : callable(done, total) or bool, optional
        Called after each chunk; ``True`` draws a bar on stderr
        (:func:`delaytrack.progress.bar`).
    chunks : int, optional
        The grid runs in this many chunks (default: one per
        :data:`MAP_CHUNK_RUNS` runs, at least one). The GIL-free core runs
        each chunk on all cores; progress is reported, and Ctrl-C seen,
        between them. A chunk ends with its slowest group of runs while the
        other cores wait, so each chunk costs up to a group's time (the
        default map in 50 chunks took 0.97–1.11× its time in ten, within
        the host's noise: ``bench/stability_map.py``).

    Returns
    -------
    StabilityMap
    """
    base = _base(scenario)
    fixed_duration = None if duration is None else _positive("duration", duration)
    step = _positive("step", step)
    tolerance = _positive("tolerance", tolerance)
    lam = _grid("lambdas", np.linspace(1.0, 20.0, 100) if lambdas is None else lambdas)
    durations = run_duration(lam) if fixed_duration is None else np.full(len(lam), fixed_duration)
    if delay is None:
        if stages is None:
            stages = 1
        if isinstance(stages, bool) or not isinstance(stages, (int, np.integer)) or stages < 1:
            raise scenario_error("stages", f"must be an integer >= 1 for a (λ, h̄) map, not {stages!r}")
        n_fixed = int(stages)
        values = _grid("hbars", step * np.arange(1, 101) if hbars is None else hbars)
        k = np.round(values / step)
        bad = np.flatnonzero((k < 1) | (np.abs(k * step - values) > 1e-9 * values))
        if len(bad):
            raise scenario_error("hbars", f"{values[bad[0]]:g} s is not a whole number of steps of {step:g} s")
        hbar = np.tile(values, (len(lam), 1))
        n_grid = np.full(hbar.shape, n_fixed, dtype=np.int64)
        step_grid = np.full(hbar.shape, step)
        axis, fixed_delay = "hbar", None
    else:
        if hbars is not None:
            raise scenario_error("hbars", "give either hbars (a (λ, h̄) map) or delay (a (λ, n) map), not both")
        fixed_delay = _positive("delay", delay)
        try:
            counts = np.arange(1, 21) if stages is None else np.asarray(stages).ravel()
        except (TypeError, ValueError):
            raise scenario_error("stages", f"must be integers >= 1, not {stages!r}") from None
        if counts.size == 0 or not np.issubdtype(counts.dtype, np.integer) or (counts < 1).any():
            raise scenario_error("stages", "must be integers >= 1")
        values = counts.astype(np.int64)
        n_grid = np.tile(values, (len(lam), 1))
        hbar = fixed_delay / n_grid
        step_grid = _stage_step(hbar, step)
        axis, n_fixed = "stages", None
    L, H = hbar.shape

    def column_major(a: np.ndarray) -> np.ndarray:
        # The runs go h̄ (or n) first: the runs of one delay, which share a
        # structure, then sit side by side in every chunk, and the core packs
        # them eight to a group of SIMD lanes (docs/performance.md).
        return np.ascontiguousarray(a.T).ravel()

    gains = np.tile(lam, H)[:, None] * np.ones((1, 3))
    steps = column_major(step_grid)
    overrides = {
        "delay.input": column_major(hbar * n_grid),
        "predictor.stages": column_major(n_grid).astype(np.int64),
        "predictor.gains": gains,
        "simulation.step": steps,
        "simulation.duration": _whole_duration(np.tile(durations, H), steps),
    }
    total = L * H
    if chunks is None:
        chunks = max(1, round(total / MAP_CHUNK_RUNS))
    if isinstance(chunks, bool) or not isinstance(chunks, (int, np.integer)) or chunks < 1:
        raise scenario_error("chunks", f"must be an integer >= 1, not {chunks!r}")
    report: Progress | None = bar("stability map") if progress is True else (progress or None)
    parts: list[_BatchSummaries] = []
    bounds_cfg = base
    start = time.perf_counter()
    edges = np.linspace(0, total, max(1, min(chunks, total)) + 1).astype(int)
    if report:
        report(0, total)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        parts.append(_runs(base, {k: v[a:b] for k, v in overrides.items()}, tolerance))
        if report:
            report(int(b), total)
    wall = time.perf_counter() - start
    joined = {f: np.concatenate([p[f] for p in parts]).reshape(H, L).T.copy() for f in _SUMMARY_FIELDS}
    mb = _core.map_bounds(np.ascontiguousarray(np.repeat(lam[:, None], 3, axis=1)), bounds_cfg)
    bounds = {"corollary1": mb["corollary1"], "theorem1": mb["theorem1"], "scalar": mb["scalar"], "frozen_omega": mb["frozen_omega"]}
    omega_max = float(mb["omega_max"])
    return StabilityMap(
        axis=axis,
        lambdas=lam,
        values=values,
        hbar=hbar,
        bounds=bounds,
        omega_max=omega_max,
        stages=n_fixed,
        delay=fixed_delay,
        duration=float(durations.max()),
        durations=durations,
        step=step,
        tolerance=tolerance,
        wall_time=wall,
        base=base,
        **joined,
    )


__all__ = [
    "DEFAULT_DURATION",
    "DEFAULT_STEP",
    "DEFAULT_TOLERANCE",
    "MAP_CHUNK_RUNS",
    "DesignReport",
    "ScenarioError",
    "StabilityMap",
    "design",
    "empirical_hbar_max",
    "reference_peaks",
    "run_duration",
    "stability_map",
]
