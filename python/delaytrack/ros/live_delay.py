"""The node's online delay estimate (``delaytrack node``, docs/deploying.md,
"Live delay estimate").

Every second the node hands :func:`estimate_window` a copy of its sliding
window (:class:`DelayWindow`): the commands it published (their
publication times on its monotonic clock) and the poses it accepted (their
capture times on the same clock: the receipt less the pose's age). A worker
thread (:class:`EstimatorThread`) fits the delay ``d`` from publication to
the effect on the pose with :func:`delaytrack.identify.identify_delay` and
adds the rest of the loop the chain (10)–(12) must compensate: the delay
injected in software (measured, from each command's computation to its
publication) and the pose latency (from a pose's capture to the tick that
used it). The unicycle (1) adds an input and a measurement delay, so

    total = injected + d + pose latency   (s),

the h of (3) the chain should be built for. :class:`DelayMonitor` compares
it with the chain's h: a warning when they differ by more than 10 % for
5 s (once, and again after they have agreed again), and with
``--adapt-delay`` the h (rounded to the control period) and the stages
(the design tool's n_min, :func:`delaytrack.identify.suggest_chain`) to
rebuild the tracker for, once the estimate has been steady for 5 s.

After the first full search (d over [0, ``max_delay``]), the search runs
only over ``±margin`` around the last estimate (the commands' times are
shifted by the window's start, an exact change of variable of the
model), and falls back to the full search when the optimum lies at an edge.

Units: s, m, rad.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from delaytrack.identify import ChainSuggestion, IdentificationError, identify_delay, suggest_chain

if TYPE_CHECKING:
    from delaytrack.scenario import Scenario

#: The topic of the estimates (geometry_msgs/Vector3Stamped: x = d, y = its
#: standard error, z = the total), in the log and on DDS.
DELAY_ESTIMATE_TOPIC = "/delaytrack/delay_estimate"
#: The ``/rosout`` text of each estimate begins with this.
ESTIMATE_PREFIX = "delay estimate: "
#: A mismatch is a total off the chain's h by more than this share of h.
TOLERANCE = 0.1
#: How long a mismatch lasts before the warning, and how long the estimate
#: must be steady before the tracker is rebuilt, s.
WARN_AFTER, STEADY_FOR = 5.0, 5.0
#: Fewest estimates a steady stretch holds.
STEADY_COUNT = 4


def max_delay_for(h: float) -> float:
    """The search range of d, s: 4 h, at least 0.5 s, at most 1.5 s."""
    return min(1.5, max(0.5, 4.0 * h))


@dataclass(frozen=True)
class Snapshot:
    """What the estimator fits: copies of the window (s on the node's
    monotonic clock; m, rad, m/s, rad/s)."""

    now: float
    commands: list[tuple[float, float, float]]  # (t, v, ω)
    poses: list[tuple[float, float, float, float]]  # (capture t, x, y, θ)
    latencies: list[float]  # per tick: tick time less the capture time of its pose
    injections: list[float]  # per command: publication less computation


@dataclass(frozen=True)
class LiveEstimate:
    """One window's estimate (s)."""

    t: float
    delay: float
    delay_stderr: float
    pose_latency: float
    injected: float
    total: float
    samples: int
    #: Time the fit took, s.
    compute: float


@dataclass(frozen=True)
class NoEstimate:
    """A window that identifies nothing (the robot barely moves, never turns …)."""

    t: float
    reason: str
    compute: float


Result = LiveEstimate | NoEstimate


class DelayWindow:
    """The node's sliding window: the newest ``window`` s of poses and the
    commands that can explain them (``max_delay`` s more)."""

    def __init__(self, window: float, max_delay: float):
        if not (math.isfinite(window) and window > 0):
            raise ValueError(f"--delay-window must be a finite number > 0, not {window!r}")
        self.window = window
        self.max_delay = max_delay
        self.commands: collections.deque[tuple[float, float, float]] = collections.deque()
        self.poses: collections.deque[tuple[float, float, float, float]] = collections.deque()
        self.latencies: collections.deque[tuple[float, float]] = collections.deque()
        self.injections: collections.deque[tuple[float, float]] = collections.deque()

    def _prune(self, now: float) -> None:
        keep = now - self.window
        while self.poses and self.poses[0][0] < keep:
            self.poses.popleft()
        while self.latencies and self.latencies[0][0] < keep:
            self.latencies.popleft()
        while self.injections and self.injections[0][0] < keep:
            self.injections.popleft()
        # The commands of the oldest pose's last max_delay s still act on it.
        first = self.poses[0][0] if self.poses else keep
        while len(self.commands) > 1 and self.commands[1][0] < min(first, keep) - self.max_delay:
            self.commands.popleft()

    def add_command(self, t: float, v: float, w: float, injected: float | None = None) -> None:
        """A command published at ``t``; ``injected``: the time from its
        computation to its publication (s), for a command the tracker made."""
        if self.commands and t <= self.commands[-1][0]:
            return  # two writes in one instant: the robot obeys the later one
        self.commands.append((t, v, w))
        if injected is not None:
            self.injections.append((t, injected))
        self._prune(t)

    def add_pose(self, t: float, x: float, y: float, theta: float) -> None:
        """A pose captured at ``t``."""
        if self.poses and t <= self.poses[-1][0]:
            return
        self.poses.append((t, x, y, theta))

    def add_latency(self, t: float, latency: float) -> None:
        """At tick ``t``, the age of the pose the tracker was given."""
        self.latencies.append((t, latency))

    def full(self, now: float) -> bool:
        """Whether the poses span the whole window (the first estimate waits for that)."""
        return bool(self.poses) and now - self.poses[0][0] >= 0.9 * self.window

    def snapshot(self, now: float) -> Snapshot:
        self._prune(now)
        return Snapshot(
            now,
            list(self.commands),
            list(self.poses),
            [a for _, a in self.latencies],
            [s for _, s in self.injections],
        )


def estimate_window(snap: Snapshot, max_delay: float, segment: float, previous: float | None = None, margin: float = 0.08) -> Result:
    """The delay of one window (:class:`LiveEstimate`), or why there is
    none (:class:`NoEstimate`). ``previous``: the last estimate of d (s),
    to search only ``±margin`` s around it first."""
    began = time.perf_counter()
    try:
        if len(snap.commands) < 10 or len(snap.poses) < 10:
            raise IdentificationError(f"too few samples: {len(snap.commands)} commands and {len(snap.poses)} poses")
        c = np.asarray(snap.commands, dtype=np.float64)
        p = np.asarray(snap.poses, dtype=np.float64)
        pose_args = (p[:, 0], p[:, 1], p[:, 2], p[:, 3])
        found = None
        if previous is not None:
            # d = s + d' with d' in [0, 2 margin]: the commands published s later.
            s = min(max(0.0, previous - margin), max(0.0, max_delay - 2 * margin))
            span = min(2 * margin, max_delay - s)
            local = identify_delay(c[:, 0] + s, c[:, 1], c[:, 2], *pose_args, max_delay=span, segment=segment)
            at_edge = (s > 0 and local.delay < 1e-3) or (s + span < max_delay and local.delay > span - 1e-3)
            if not at_edge:
                found = (s + local.delay, local.delay_stderr, local.samples)
        if found is None:
            full = identify_delay(c[:, 0], c[:, 1], c[:, 2], *pose_args, max_delay=max_delay, segment=segment)
            found = (full.delay, full.delay_stderr, full.samples)
    except IdentificationError as e:
        return NoEstimate(snap.now, str(e), time.perf_counter() - began)
    latency = float(np.median(snap.latencies)) if snap.latencies else 0.0
    injected = float(np.median(snap.injections)) if snap.injections else 0.0
    d, stderr, samples = found
    return LiveEstimate(snap.now, d, stderr, latency, injected, injected + d + latency, samples, time.perf_counter() - began)


class EstimatorThread:
    """Runs :func:`estimate_window` off the control loop: :meth:`submit` a
    snapshot (refused while the last one is still being fitted),
    :meth:`poll` the results. ``chain`` is called there too for the h a
    result suggests (to warm its cache: the design tool takes ~20 ms)."""

    def __init__(self, max_delay: float, segment: float, chain: Callable[[float], Any] | None = None):
        self.max_delay = max_delay
        self.segment = segment
        self._chain = chain
        self._in: queue.Queue[tuple[Snapshot, float] | None] = queue.Queue(maxsize=1)
        self._out: queue.Queue[Result] = queue.Queue()
        self._previous: float | None = None
        self._thread = threading.Thread(target=self._work, name="delay-estimate", daemon=True)
        self._thread.start()

    def submit(self, snap: Snapshot, period: float) -> bool:
        try:
            self._in.put_nowait((snap, period))
        except queue.Full:
            return False
        return True

    def poll(self) -> list[Result]:
        out = []
        while True:
            try:
                out.append(self._out.get_nowait())
            except queue.Empty:
                return out

    def _work(self) -> None:
        # One fit at start, thrown away: the thread's first fit allocates its
        # memory (~3 MB of the allocator's arena), which then stays flat.
        try:
            estimate_window(_warm_up_window(), self.max_delay, self.segment)
        except Exception:  # noqa: BLE001 - only a warm-up
            pass
        while True:
            item = self._in.get()
            if item is None:
                return
            snap, period = item
            try:
                result = estimate_window(snap, self.max_delay, self.segment, self._previous)
            except Exception as e:  # noqa: BLE001 - the control loop must never lose its estimator to one window
                result = NoEstimate(snap.now, f"estimator failed ({type(e).__name__}: {e})", 0.0)
            if isinstance(result, LiveEstimate):
                self._previous = result.delay
                if self._chain is not None:
                    try:
                        self._chain(rounded(result.total, period))
                    except Exception:  # noqa: BLE001 - the node asks again, and reports it then
                        pass
            self._out.put(result)

    def close(self, timeout: float = 2.0) -> None:
        try:
            self._in.put(None, timeout=timeout)
        except queue.Full:
            return
        self._thread.join(timeout)


def _warm_up_window() -> Snapshot:
    """6 s of a unicycle weaving at 0.1 m/s, 0.1 s behind its commands (50 Hz)."""
    t = np.arange(0.0, 6.0, 0.02)
    w = 0.8 * np.sin(2.0 * t)
    theta = np.concatenate(([0.0], np.cumsum(np.interp(t[:-1] - 0.1, t, w, left=0.0) * 0.02)))
    x = np.concatenate(([0.0], np.cumsum(0.1 * np.cos(theta[:-1]) * 0.02)))
    y = np.concatenate(([0.0], np.cumsum(0.1 * np.sin(theta[:-1]) * 0.02)))
    commands = [(float(a), 0.1, float(b)) for a, b in zip(t, w, strict=True)]
    poses = [(float(a), float(b), float(c), float(d)) for a, b, c, d in zip(t, x, y, theta, strict=True)]
    return Snapshot(float(t[-1]), commands, poses, [], [])


def rounded(total: float, period: float) -> float:
    """``total`` on the control grid: a whole number (at least 1) of periods, s."""
    return max(1, round(total / period)) * period


class ChainCache:
    """:func:`delaytrack.identify.suggest_chain` for the scenario's stage
    gains, remembered per h (whole control periods)."""

    def __init__(self, scenario: Scenario, period: float):
        self.scenario = scenario
        self.period = period
        gains = scenario.predictor_gains[0] if scenario.predictor_gains else (4.0, 4.0, 4.0)
        self.gains: Sequence[float] = tuple(float(g) for g in gains)
        self._cache: dict[int, ChainSuggestion] = {}

    def __call__(self, h: float) -> ChainSuggestion:
        key = max(1, round(h / self.period))
        hit = self._cache.get(key)
        if hit is None:
            hit = suggest_chain(key * self.period, self.period, self.gains, self.scenario)
            self._cache[key] = hit
        return hit


@dataclass(frozen=True)
class Action:
    """What the monitor asks of the node: ``warn`` (stderr and the log),
    ``agree`` (the log), ``adapt`` (rebuild for ``h``)."""

    kind: str
    message: str
    h: float = 0.0


class DelayMonitor:
    """The warning and the adaptation rules on the stream of results.

    A result's total is a mismatch when it is off the chain's ``h`` by
    more than :data:`TOLERANCE` × h. A mismatch lasting ``warn_after`` s
    (every estimate in between a mismatch; windows without an estimate
    neither break nor extend it) gives one ``warn``; the next agreeing
    estimate gives one ``agree`` and re-arms it. The estimate is steady once
    the estimates of the last ``steady_for`` s (at least
    :data:`STEADY_COUNT`; windows without one between them are no
    evidence either way) all lie within ±``period`` of their median; with
    ``adapt`` on, a steady total whose rounding to the control period is
    not h and that is off h by more than 10 % or more than one period gives
    ``adapt`` (the steadiness then starts over).
    """

    def __init__(
        self,
        h: float,
        period: float,
        adapt: bool = False,
        tolerance: float = TOLERANCE,
        warn_after: float = WARN_AFTER,
        steady_for: float = STEADY_FOR,
    ):
        self.h = h
        self.period = period
        self.adapt = adapt
        self.tolerance = tolerance
        self.warn_after = warn_after
        self.steady_for = steady_for
        self.estimates = 0
        self.failures = 0
        self.warnings = 0
        self._mismatch_since: float | None = None
        self._warned = False
        self._run: list[tuple[float, float]] = []

    def mismatch(self, total: float) -> bool:
        return abs(total - self.h) > self.tolerance * self.h

    def steady_total(self) -> float | None:
        """The median total of the steady run, or None when not steady."""
        if len(self._run) < STEADY_COUNT or self._run[-1][0] - self._run[0][0] < self.steady_for - 1e-9:
            return None
        return float(np.median([total for _, total in self._run]))

    def feed(self, result: Result) -> list[Action]:
        if isinstance(result, NoEstimate):
            self.failures += 1
            return []
        self.estimates += 1
        actions = []
        t, total = result.t, result.total
        if self.mismatch(total):
            if self._mismatch_since is None:
                self._mismatch_since = t
            if not self._warned and t - self._mismatch_since >= self.warn_after - 1e-9:
                self._warned = True
                self.warnings += 1
                share = 100.0 * (total - self.h) / self.h
                actions.append(
                    Action(
                        "warn",
                        f"delay mismatch: the loop's delay is {total:.4f} s (d = {result.delay:.4f} s + pose latency "
                        f"{result.pose_latency:.4f} s + injected {result.injected:.4f} s), {share:+.0f} % off the chain's "
                        f"h = {self.h:.3f} s for {t - self._mismatch_since:.0f} s",
                    )
                )
        else:
            self._mismatch_since = None
            if self._warned:
                self._warned = False
                actions.append(Action("agree", f"delay agrees again: {total:.4f} s, h = {self.h:.3f} s"))
        median = float(np.median([x for _, x in self._run])) if self._run else total
        if self._run and abs(total - median) > self.period:
            self._run = []
        self._run.append((t, total))
        # Only the last steady_for s make the run (older ones drop out).
        while len(self._run) > 1 and self._run[-1][0] - self._run[1][0] >= self.steady_for - 1e-9:
            self._run.pop(0)
        steady = self.steady_total()
        if self.adapt and steady is not None:
            target = rounded(steady, self.period)
            off = abs(steady - self.h)
            if round(target / self.period) != round(self.h / self.period) and off > min(self.tolerance * self.h, self.period):
                actions.append(
                    Action(
                        "adapt",
                        f"the estimated total {steady:.4f} s was steady within ±{self.period:g} s for {self.steady_for:g} s, "
                        f"{100.0 * (steady - self.h) / self.h:+.0f} % off h = {self.h:.3f} s",
                        target,
                    )
                )
        return actions

    def rebuilt(self, h: float) -> None:
        """The tracker now runs with ``h``: the steadiness starts over, and
        a mismatch is one against the new h."""
        self.h = h
        self._run = []
        self._mismatch_since = None


def estimate_text(e: LiveEstimate, h: float) -> str:
    """The ``/rosout`` line of an estimate."""
    return (
        f"{ESTIMATE_PREFIX}d = {e.delay:.4f} s ± {e.delay_stderr * 1e3:.2f} ms, pose latency {e.pose_latency * 1e3:.1f} ms, "
        f"injected {e.injected:.4f} s, total {e.total:.4f} s (h = {h:.3f} s; {e.samples} poses, fitted in {e.compute * 1e3:.0f} ms)"
    )


def delay_estimates(path: str | Path) -> np.ndarray:
    """The estimates a node's log holds: rows (log time s, d s, stderr s,
    total s) from :data:`DELAY_ESTIMATE_TOPIC` (none: shape (0, 4))."""
    from delaytrack.logs import bag

    data = bag.read_bag(Path(path))
    rows = [(m.t, m.msg.vector.x, m.msg.vector.y, m.msg.vector.z) for m in data.messages if m.topic == DELAY_ESTIMATE_TOPIC]
    return np.array(rows, dtype=np.float64).reshape(-1, 4)
