"""Identifying the loop's input delay from commands and measured poses.

The paper takes the delay h as known (§II). On a real robot it is the
injected delay plus the network, the motion-capture pipeline and the
firmware, and the chain must be built for that total: an input delay and a
measurement delay add up for the unicycle (1), so the delay that matters is
the one from a command's publication to its effect on the pose *as the
tracker receives it*.

Model. The commands ``u_k = (v_k, ω_k)`` are held from their publication
times ``t_k`` (zero before the first), reach the robot ``d`` seconds later
and, optionally, pass a first-order lag ``τ`` (``ẏ = (u(t − d) − y)/τ``,
as ``plant.lag`` simulates). The unicycle (1) then turns by
``Ω(t − d)``, the integral of the (lagged) ω, and moves along its heading
by the integral of v. Both integrals are exact for held commands (the lag's
exponential too); the position is summed over the pose steps along the
model's mean heading of each step (a step is a pose period, 10 ms or so).

Fit. The log is cut into segments of ``segment`` seconds, each with its own
start pose (fitted in closed form: the residuals' mean over the segment),
so a slowly drifting measurement or a wheel's slip costs nothing; every
pose is a residual, so the noise of the motion capture averages out over
every sample. The residuals of the positions and of the headings, each
scaled by its noise level (estimated from the fit, then re-estimated
once), are minimised in least squares: a grid over ``d`` (every half
command period; with a lag, ``τ`` every 10 ms along the ridge ``d + τ``
constant, which is what slow commands tell) first, then Gauss–Newton from the
best grid point, which refines below the command period. The standard
error comes from the Jacobian at the optimum, ``σ² (JᵀJ)⁻¹``.

Excitation. A log in which the robot barely moves, never turns, or whose
commands do not change enough for the residual to depend on ``d``, is
refused with the reason (:class:`IdentificationError`).

Units: s, m, rad, m/s, rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from delaytrack.logs.logdata import Run
    from delaytrack.scenario import Scenario

FloatArray = npt.NDArray[np.float64]

#: Least path length, m, and least total turn, rad, a log must show.
MIN_PATH_LENGTH, MIN_TURN = 0.1, 0.5
#: Fewest poses a fit uses.
MIN_POSES = 50
#: The fit is refused when the delay's standard error exceeds this, s.
MAX_STDERR = 0.05


class IdentificationError(ValueError):
    """The data cannot identify the delay; the message says why."""


@dataclass(frozen=True)
class DelayEstimate:
    """What :func:`identify_delay` found.

    Attributes
    ----------
    delay : float
        d, s: from a command's publication to its effect on the measured pose.
    delay_stderr : float
        Its standard error, s.
    lag : float or None
        τ, s, when a lag was fitted.
    lag_stderr : float or None
        Its standard error, s.
    residual : float
        RMS of the position residuals at the optimum, m (about the motion
        capture's noise when the model fits).
    residual_heading : float
        RMS of the heading residuals, rad.
    samples : int
        Poses the fit used.
    segment : float
        The segments' length, s.
    """

    delay: float
    delay_stderr: float
    lag: float | None
    lag_stderr: float | None
    residual: float
    residual_heading: float
    samples: int
    segment: float


def _as_array(name: str, values: npt.ArrayLike) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise IdentificationError(f"{name} must be one-dimensional, not of shape {array.shape}")
    if not np.all(np.isfinite(array)):
        index = int(np.flatnonzero(~np.isfinite(array))[0])
        raise IdentificationError(f"{name}[{index}] is not finite ({array[index]!r})")
    return array


def _increasing(name: str, t: FloatArray) -> None:
    steps = np.diff(t)
    if np.any(steps <= 0):
        index = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise IdentificationError(f"{name} must increase: sample {index} ({t[index]!r} s) is not after the one before ({t[index - 1]!r} s)")


class HeldCommands:
    """One command channel, held from its publication times; its integral
    after a delay ``d`` and a first-order lag ``τ`` (both s), evaluated exactly."""

    def __init__(self, t: FloatArray, u: FloatArray):
        self.t = t
        self.u = u
        self._span = np.diff(t)
        self._lagged: dict[float, tuple[FloatArray, FloatArray]] = {}

    def _segments(self, tau: float) -> tuple[FloatArray, FloatArray]:
        """The lag's output at each segment's start and the integral up to
        it (τ = 0: the command itself); computed once per τ."""
        cached = self._lagged.get(tau)
        if cached is not None:
            return cached
        u, span = self.u, self._span
        if tau <= 0.0:
            y_start = u
            whole = u[:-1] * span
        else:
            decay = np.exp(-span / tau)
            y_start = np.empty_like(u)
            y_start[0] = 0.0  # at rest before the first command
            y = 0.0
            for k in range(1, len(u)):  # the exact response over each held segment
                y = float(u[k - 1] + (y - u[k - 1]) * decay[k - 1])
                y_start[k] = y
            whole = u[:-1] * span + (y_start[:-1] - u[:-1]) * tau * (1.0 - decay)
        running = np.concatenate(([0.0], np.cumsum(whole)))
        if len(self._lagged) > 256:
            self._lagged.clear()
        self._lagged[tau] = (y_start, running)
        return y_start, running

    def integral(self, at: FloatArray, tau: float) -> FloatArray:
        """``∫_{t_0}^{at} y(s) ds`` with y the lagged held command (y = u when τ = 0)."""
        t, u = self.t, self.u
        y_start, running = self._segments(tau)
        k = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 1)
        dt = np.maximum(at - t[k], 0.0)
        if tau <= 0.0:
            part = u[k] * dt
        else:
            part = u[k] * dt + (y_start[k] - u[k]) * tau * (1.0 - np.exp(-dt / tau))
        return np.where(at < t[0], 0.0, running[k] + part)


def _segments_of(pt: FloatArray, length: float) -> tuple[npt.NDArray[np.intp], int]:
    """Each pose's segment (consecutive spans of about ``length`` s) and
    how many segments there are."""
    index = np.floor((pt - pt[0]) / length).astype(np.intp)
    return index, int(index[-1]) + 1


def _demeaned(values: FloatArray, segment: npt.NDArray[np.intp], count: int, weight: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``values`` less their mean over each segment (the segment's free
    offset, fitted), and those means per pose."""
    sums = np.bincount(segment, weights=values, minlength=count)
    means = (sums / weight)[segment]
    return values - means, means


@dataclass
class _Problem:
    """The residuals of the model for given (d, τ): each measured pose
    against the unicycle (1) driven by the delayed, lagged commands, from a
    free start pose per segment (fitted in closed form)."""

    pt: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    v: HeldCommands
    w: HeldCommands
    segment: npt.NDArray[np.intp]
    count: int
    scale: tuple[float, float]

    def __post_init__(self) -> None:
        self._weight = np.bincount(self.segment, minlength=self.count).astype(np.float64)
        self._first = np.concatenate(([True], self.segment[1:] != self.segment[:-1]))

    def residuals(self, d: float, tau: float) -> FloatArray:
        turn = self.w.integral(self.pt - d, tau)  # Ω(t − d), rad
        r_theta, offset = _demeaned(self.theta - turn, self.segment, self.count, self._weight)
        heading = turn + offset  # the model's heading, through the measured one
        # Position: the exact distance of each pose step along the mean of
        # the model's headings at its ends (the step is 1/100 s or so).
        distance = np.diff(self.v.integral(self.pt - d, tau))
        mid = 0.5 * (heading[1:] + heading[:-1])
        step_x, step_y = distance * np.cos(mid), distance * np.sin(mid)
        step_x[self._first[1:]] = 0.0  # each segment starts from its own offset
        step_y[self._first[1:]] = 0.0
        px = np.concatenate(([0.0], np.cumsum(step_x)))
        py = np.concatenate(([0.0], np.cumsum(step_y)))
        r_x, _ = _demeaned(self.x - px, self.segment, self.count, self._weight)
        r_y, _ = _demeaned(self.y - py, self.segment, self.count, self._weight)
        return np.concatenate((r_x / self.scale[0], r_y / self.scale[0], r_theta / self.scale[1]))

    def cost(self, d: float, tau: float) -> float:
        r = self.residuals(d, tau)
        return float(r @ r)

    def rescale(self, d: float, tau: float) -> None:
        """Each channel scaled by its own residual RMS at (d, τ): the noise
        levels of the positions (m) and headings (rad)."""
        r = self.residuals(d, tau)
        n = len(self.pt)
        sp = float(np.sqrt(np.mean(r[: 2 * n] ** 2))) * self.scale[0]
        sw = float(np.sqrt(np.mean(r[2 * n :] ** 2))) * self.scale[1]
        # A floor keeps a noiseless channel from dominating.
        self.scale = (max(sp, 1e-9), max(sw, 1e-9))


def _gauss_newton(
    problem: _Problem, p0: FloatArray, fit_lag: bool, lo: FloatArray, hi: FloatArray, step: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gauss–Newton from p0 on (d) or (d, τ), inside [lo, hi]; returns the
    optimum, its residuals and the Jacobian there (central differences)."""

    def res(p: FloatArray) -> FloatArray:
        return problem.residuals(float(p[0]), float(p[1]) if fit_lag else 0.0)

    def jac(p: FloatArray) -> FloatArray:
        cols = []
        for i in range(len(p)):
            e = np.zeros_like(p)
            e[i] = step
            up, down = np.clip(p + e, lo, hi), np.clip(p - e, lo, hi)
            cols.append((res(up) - res(down)) / (up[i] - down[i]))
        return np.stack(cols, axis=1)

    p = p0.copy()
    r = res(p)
    cost = float(r @ r)
    for _ in range(30):
        j = jac(p)
        jtj = j.T @ j
        if not np.all(np.isfinite(jtj)) or np.linalg.det(jtj) <= 0:
            break
        delta = -np.linalg.solve(jtj, j.T @ r)
        # Halve the step until the cost falls (the cost is piecewise quadratic in d).
        for _ in range(20):
            trial = np.clip(p + delta, lo, hi)
            r_trial = res(trial)
            c_trial = float(r_trial @ r_trial)
            if c_trial <= cost:
                break
            delta *= 0.5
        else:
            break
        moved = float(np.max(np.abs(trial - p)))
        p, r, cost = trial, r_trial, c_trial
        if moved < 1e-7:
            break
    return p, r, jac(p)


MAX_DELAY = 10.0
"""The longest delay (and lag) :func:`identify_delay` searches, s: five
times the default, far past any loop a predictor chain could close (the
search grid and its costs grow with it)."""


def check_max_delay(max_delay: float, max_lag: float = 0.5) -> None:
    """Refuses a search range that is not finite, not > 0 or over
    :data:`MAX_DELAY` (s), with :class:`IdentificationError`."""
    for name, value in (("max_delay", max_delay), ("max_lag", max_lag)):
        if not (math.isfinite(value) and value > 0):
            raise IdentificationError(f"{name} must be finite and > 0, not {value!r}")
        if value > MAX_DELAY:
            raise IdentificationError(f"{name} {value:g} s is over the {MAX_DELAY:g} s searched at most")


def identify_delay(
    cmd_t: npt.ArrayLike,
    v: npt.ArrayLike,
    omega: npt.ArrayLike,
    pose_t: npt.ArrayLike,
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    theta: npt.ArrayLike,
    *,
    lag: bool = False,
    segment: float = 5.0,
    max_delay: float = 2.0,
    max_lag: float = 0.5,
) -> DelayEstimate:
    """The input delay d (and lag τ when ``lag``) that best explains the poses.

    Parameters
    ----------
    cmd_t, v, omega
        Publication times (s) and the commands published (m/s, rad/s).
    pose_t, x, y, theta
        The measured poses and when they were received (s, on the same clock
        as ``cmd_t``), m, m, rad.
    lag
        Fit a first-order lag τ as well.
    segment
        Length of the segments with a free start pose each, s.
    max_delay, max_lag
        The search range, s.

    Raises
    ------
    IdentificationError
        Bad arrays (not finite, not increasing, too few), or data that do
        not excite the model enough; the message names the problem.
    """
    ct = _as_array("command times", cmd_t)
    cv, cw = _as_array("v", v), _as_array("omega", omega)
    pt = _as_array("pose times", pose_t)
    px, py, pth = _as_array("x", x), _as_array("y", y), _as_array("theta", theta)
    if not (len(ct) == len(cv) == len(cw)):
        raise IdentificationError(f"command arrays differ in length: {len(ct)}, {len(cv)}, {len(cw)}")
    if not (len(pt) == len(px) == len(py) == len(pth)):
        raise IdentificationError(f"pose arrays differ in length: {len(pt)}, {len(px)}, {len(py)}, {len(pth)}")
    if len(ct) < 10 or len(pt) < 10:
        raise IdentificationError(f"too few samples: {len(ct)} commands and {len(pt)} poses (at least 10 of each)")
    _increasing("command times", ct)
    _increasing("pose times", pt)
    check_max_delay(max_delay, max_lag)
    period = float(np.median(np.diff(ct)))
    w = float(segment)
    if not (math.isfinite(w) and w > 0):
        raise IdentificationError(f"segment must be a finite number > 0, not {segment!r}")

    path = float(np.sum(np.hypot(np.diff(px), np.diff(py))))
    turn = float(np.sum(np.abs(np.diff(np.unwrap(pth)))))
    if path < MIN_PATH_LENGTH:
        raise IdentificationError(f"the robot barely moves: {path:.3f} m of path (at least {MIN_PATH_LENGTH} m needed)")
    if turn < MIN_TURN or float(np.max(np.abs(cw))) == 0.0:
        raise IdentificationError(f"the robot never turns: {turn:.3f} rad of heading change (at least {MIN_TURN} rad needed)")

    # Poses in the span where a delayed command can explain them.
    keep = (pt >= ct[0]) & (pt <= ct[-1] + max_delay)
    pt, px, py, pth = pt[keep], px[keep], py[keep], np.unwrap(pth[keep])
    which, count = _segments_of(pt, w)
    if len(pt) < MIN_POSES or len(pt) < 4 * count:
        raise IdentificationError(
            f"too few samples: {len(pt)} poses over {count} segments of {w:g} s (at least {MIN_POSES}, and 4 a segment)"
        )

    problem = _Problem(pt, px, py, pth, HeldCommands(ct, cv), HeldCommands(ct, cw), which, count, (1e-3, 1e-2))

    # Coarse grid over d, every half command period. A lag τ acts, on slow
    # commands, much as a delay of τ, so with a lag the grid over τ follows
    # that ridge, d = d0 − τ, a few command periods either side.
    spacing = max(period / 2.0, 1e-3)
    grid_d = np.arange(0.0, max_delay + 1e-12, spacing)
    costs = [problem.cost(float(d), 0.0) for d in grid_d]
    best = (float(np.min(costs)), float(grid_d[int(np.argmin(costs))]), 0.0)
    if lag:
        d0 = best[1]
        for tau in np.arange(0.01, max_lag + 1e-12, 0.01):
            for d in np.arange(d0 - tau - 4 * spacing, d0 - tau + 4 * spacing + 1e-12, spacing):
                if 0.0 <= d <= max_delay:
                    c = problem.cost(float(d), float(tau))
                    if c < best[0]:
                        best = (c, float(d), float(tau))

    lo = np.array([0.0, 0.0][: 2 if lag else 1])
    hi = np.array([max_delay, max_lag][: 2 if lag else 1])
    p0 = np.array([best[1], best[2]][: 2 if lag else 1])
    step = max(period / 20.0, 1e-4)
    p, r, j = _gauss_newton(problem, p0, lag, lo, hi, step)
    problem.rescale(float(p[0]), float(p[1]) if lag else 0.0)  # weights from the noise found
    p, r, j = _gauss_newton(problem, p, lag, lo, hi, step)

    dof = max(len(r) - len(p), 1)
    sigma2 = float(r @ r) / dof
    jtj = j.T @ j
    if not np.all(np.isfinite(jtj)) or np.linalg.det(jtj) <= 0:
        raise IdentificationError("the commands do not change enough for the motion to depend on the delay")
    cov = sigma2 * np.linalg.inv(jtj)
    stderr = np.sqrt(np.maximum(np.diag(cov), 0.0))
    if stderr[0] > MAX_STDERR:
        raise IdentificationError(
            f"the commands do not change enough to tell the delay: standard error {stderr[0]:.3f} s (at most {MAX_STDERR} s)"
        )
    n = len(pt)
    residual = float(np.sqrt(np.mean(r[: 2 * n] ** 2))) * problem.scale[0]
    residual_heading = float(np.sqrt(np.mean(r[2 * n :] ** 2))) * problem.scale[1]
    return DelayEstimate(
        delay=float(p[0]),
        delay_stderr=float(stderr[0]),
        lag=float(p[1]) if lag else None,
        lag_stderr=float(stderr[1]) if lag else None,
        residual=residual,
        residual_heading=residual_heading,
        samples=n,
        segment=w,
    )


@dataclass(frozen=True)
class ChainSuggestion:
    """The chain to build for a measured delay.

    Attributes
    ----------
    input_delay : float
        ``delay.input``, s: the injected delay plus the one identified,
        rounded to a whole number of control periods (the tracker needs
        h̄ = h/n on the control grid).
    stages : int
        ``predictor.stages``: the design tool's n_min for the scenario's
        gains (Corollary 1 (31)), raised, if need be, to the least n that
        puts h/n on the control grid; at most h/Ts (h̄ = Ts), which is
        below n_min only when the control period is too long for the
        gains (``stages < n_min`` then says so).
    n_min : int
        The design tool's n_min itself.
    control_period : float
        Ts, s, the grid both are rounded to.
    """

    input_delay: float
    stages: int
    n_min: int
    control_period: float


def suggest_chain(
    delay: float, control_period: float, gains: Sequence[float], scenario: Scenario | None = None, injected: float = 0.0
) -> ChainSuggestion:
    """``delay.input`` and ``predictor.stages`` for a delay identified by
    :func:`identify_delay` (s), at control period ``control_period`` (s),
    with stage gains ``gains`` (1/s) and ``injected`` s of delay added in
    software ahead of the measured loop."""
    from delaytrack.design import design

    if not (math.isfinite(control_period) and control_period > 0):
        raise IdentificationError(f"control period must be a finite number > 0, not {control_period!r}")
    total = delay + injected
    periods = max(1, round(total / control_period))
    h = periods * control_period
    n_min = design(h, gains, scenario=scenario).n_min
    # The least n >= n_min dividing the delay's periods (more stages cost a
    # little computation and shorten h̄, which the bound only welcomes);
    # h̄ cannot go below one period, so n is at most their number.
    n = next((k for k in range(n_min, periods + 1) if periods % k == 0), periods)
    return ChainSuggestion(input_delay=h, stages=n, n_min=n_min, control_period=control_period)


def _logged_option(command_line: str | None, flag: str) -> float | None:
    """The number a node's logged command line gave ``flag`` (None when
    it gave none, or not a finite number >= 0)."""
    import shlex

    if not command_line:
        return None
    try:
        words = shlex.split(command_line)
    except ValueError:
        return None
    for k, word in enumerate(words):
        value = None
        if word.startswith(flag + "="):
            value = word.split("=", 1)[1]
        elif word == flag and k + 1 < len(words):
            value = words[k + 1]
        if value is not None:
            try:
                number = float(value)
            except ValueError:
                return None
            return number if math.isfinite(number) and number >= 0 else None
    return None


#: Stamps are taken for the log's clock when the median time from stamp to
#: receipt lies within this range, s (a clock skewed by more is not).
STAMP_LATENCY_RANGE = (-0.005, 0.5)


def _stamp_latency(receipt: FloatArray, stamp: FloatArray) -> float | None:
    """The median time from the poses' header stamps to their receipt (s),
    when the stamps are times on the log's clock (the median within
    :data:`STAMP_LATENCY_RANGE`); else None (the poses are then timed when
    received).

    Raises
    ------
    IdentificationError
        Stamps on the log's clock that are not finite or do not increase.
    """
    if len(stamp) != len(receipt) or len(stamp) < 2:
        return None
    finite = np.isfinite(stamp)
    latency = float(np.median(receipt[finite] - stamp[finite])) if finite.any() else math.nan
    if not STAMP_LATENCY_RANGE[0] <= latency <= STAMP_LATENCY_RANGE[1]:
        return None
    _as_array("pose stamps", stamp)
    _increasing("pose stamps", stamp)
    return max(latency, 0.0)


def identify_run(
    run: Run,
    *,
    lag: bool = False,
    scenario: Scenario | None = None,
    injected: float | None = None,
    max_delay: float = 2.0,
    segment: float = 5.0,
) -> dict[str, Any]:
    """:func:`identify_delay` on a log read by :func:`delaytrack.logs.logdata.load_run`,
    and the chain :func:`suggest_chain` builds for it.

    The poses are those the node accepted (all of another program's bag);
    the commands are timed when they were published. When the poses' header
    stamps are on the log's clock (:func:`_stamp_latency`), the poses are
    timed by them: ``delay`` is then from publication to the motion at its
    capture, and ``pose_latency`` the median time from capture to receipt,
    which the chain must compensate as well (a measurement delay adds to
    the input delay for the unicycle); otherwise they are timed when
    received and ``delay`` holds both. ``injected`` (s): the delay the node added in software
    before publishing (default: the ``--inject-delay`` of the logged command
    line). ``scenario`` gives the stage gains for the suggestion (default:
    the log's own scenario, else the paper's).

    Returns the keys of ``delaytrack identify --json``: ``delay``,
    ``delay_stderr``, ``lag``, ``lag_stderr``, ``residual`` (m),
    ``residual_heading`` (rad), ``samples``, ``pose_time`` (``stamp`` or
    ``receipt``), ``pose_latency`` (s), ``control_period``,
    ``injected_delay``, ``suggested_input_delay``, ``suggested_stages``,
    ``n_min``.
    """
    from delaytrack.scenario import paper_scenario, parse_scenario
    from delaytrack.textfile import parse_toml

    valid = run.pose_valid if len(run.pose_valid) == len(run.pose_t) else np.ones(len(run.pose_t), dtype=bool)
    receipt, stamp = run.pose_t[valid], run.pose_stamp[valid] if len(run.pose_stamp) == len(run.pose_t) else np.zeros(0)
    latency = _stamp_latency(receipt, stamp)
    times = receipt if latency is None else stamp
    poses = (times, run.x[valid], run.y[valid], run.theta[valid])
    estimate = identify_delay(run.cmd_t, run.v, run.omega, *poses, lag=lag, max_delay=max_delay, segment=segment)
    if injected is None:
        injected = (_logged_option(run.metadata.get("command_line"), "--inject-delay") if run.kind == "node" else None) or 0.0
    if scenario is None:
        text = run.scenario
        scenario = parse_scenario(parse_toml(text, run.path, "scenario in the log")) if text else paper_scenario()
    # The control period: the node's --rate (default 50 Hz) when the log is
    # the node's, else the commands' median interval.
    rate = _logged_option(run.metadata.get("command_line"), "--rate") if run.kind == "node" else None
    # (to the microsecond: log times are whole nanoseconds, seconds since 1970).
    period = 1.0 / (rate or 50.0) if run.kind == "node" and rate != 0.0 else round(float(np.median(np.diff(run.cmd_t))), 6)
    gains = scenario.predictor_gains[0] if scenario.predictor_gains else (4.0, 4.0, 4.0)
    chain = suggest_chain(estimate.delay + (latency or 0.0), period, gains, scenario, injected=injected)
    return {
        "delay": estimate.delay,
        "delay_stderr": estimate.delay_stderr,
        "lag": estimate.lag,
        "lag_stderr": estimate.lag_stderr,
        "residual": estimate.residual,
        "residual_heading": estimate.residual_heading,
        "samples": estimate.samples,
        "pose_time": "receipt" if latency is None else "stamp",
        "pose_latency": latency or 0.0,
        "control_period": period,
        "injected_delay": injected,
        "suggested_input_delay": chain.input_delay,
        "suggested_stages": chain.stages,
        "n_min": chain.n_min,
    }
