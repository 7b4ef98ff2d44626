"""A follower's knowledge of the robot it follows, and the reference it
builds from it (docs/platoon.md, "In the node" and "Sampled platoons"):
what the node's follower (:mod:`delaytrack.ros.follow`) and a sampled
platoon's (:mod:`delaytrack.platoon_sampled`) share. Nothing here reads
DDS or a clock: its caller hands it f's measured poses, each at its capture
time, and f's commands, each at the time it was sent, on one clock.

Exact semantics (the paper's Remark 6), follower i of robot f, gap τ,
lateral offset d:

    xd_i(t) = x_f(t − τ) − d·sin θ_f(t − τ),  yd_i(t) = y_f(t − τ) + d·cos θ_f(t − τ),
    θd_i(t) = θ_f(t − τ),  vd_i = v_f(t − τ) − d·ω_f(t − τ),  ωd_i = ω_f(t − τ).

Deployed, f's path is built from what is received (:meth:`FollowedMotion.path`):

- up to the newest pose, the poses themselves (one every :data:`SAMPLE_STEP` s);
- beyond it, f's motion dead-reckoned from the newest pose with the inputs
  f has applied (a command sent at s acts from s + h_f until the next one
  does), as far as they are known: to the newest command's time + h_f;
- then :data:`HOLD` s more at the last input, so the spline has no end
  inside the window the tick reads (never used as known).

Each point is offset by d across f's heading and shifted by τ onto the
follower's reference clock, and the points go to the core with f's headings
as a timed-samples reference (``kind = "samples"`` with ``theta``: a quintic
spline in t moving in the direction of the headings, so that its heading is
θ_f and its vd is v_f − d·ω_f, negative where f backs or the parallel folds
back), its peaks checked against the robot's limits
(:meth:`FollowedMotion.build`).
"""

from __future__ import annotations

import bisect
import collections
import math
from dataclasses import dataclass
from typing import Any

#: A follower builds a reference this often, s; sooner while the one it
#: holds runs short (:meth:`FollowedMotion.build_due`).
UPDATE = 0.1
#: The blend from one reference to the next, s.
BLEND = 0.2
#: Spacing of the points of f's path, s.
SAMPLE_STEP = 0.02
#: The path starts this long before t − τ (the log's reference at t and a blend need it), s.
HISTORY = 1.5
#: Beyond the known motion, the last input held this long (not known), s.
HOLD = 0.5
#: A reference's peaks are checked over this span from t + h, s: the
#: longest it is used before the next one takes over, with room.
USED = 1.0
#: Below this speed along its heading f counts as standing still, m/s.
REST = 1e-3
#: f's first poses tell whether it stood still (a platoon's start) once
#: they span this long, s: long enough to average motion capture's noise
#: (:meth:`FollowedMotion._stood_still`), short beside a start's wait.
REST_WINDOW = 0.1
#: f stood still at the start if its poses' means over the first and the
#: second half of REST_WINDOW are closer than this, m: some 5σ of 1 mm of
#: noise averaged over five poses; a robot moving at 0.06 m/s or more is
#: seen moving.
REST_RADIUS = 3e-3
#: While f stands still its path creeps forward along its heading at this
#: speed, m/s, so that the spline's tangent, the reference's heading, is
#: f's heading (a path that does not move has none); the creep is taken
#: back at half f's speed once it moves (:func:`creep`).
CREEP = 1e-4
#: Commands kept (the newest), at most.
MAX_COMMANDS = 4096
#: The pose filter's drift is held within these, m/s and rad/s.
MAX_DRIFT_SPEED = 0.2
MAX_DRIFT_TURN = 1.0
#: Time scale of the pose filter, s (:meth:`FollowedMotion.add_pose`).
#: Motion capture's noise (1 mm) at 100 Hz, interpolated raw, gives the
#: spline accelerations of metres per second squared, and turn rates beyond
#: any robot's: while f's inputs are known they carry the motion, and the
#: poses only correct its drift, through a low-pass of their innovations.
FILTER_TIME = 1.0

Stamped = tuple[float, float, float, float]  # (s, x, y, θ): a pose at its time


@dataclass(frozen=True)
class FollowReference:
    """A reference built from f's motion, ready for the tick: the prepared
    spline, and how far f's motion is known (reference clock, f's time, s:
    the follower's reference at ``known + τ``)."""

    reference: Any  # delaytrack._core.PreparedReference
    known: float
    first: float  # f's motion known from here (s, reference clock, f's time; -inf: it stood still before)
    points: int
    dead_reckoned: float  # s of f's motion dead-reckoned beyond its newest pose


class ReferenceRefused(ValueError):
    """A reference could not be built, or exceeds the robot's limits (the message says which)."""


def _clamp(value: float, bound: float) -> float:
    return max(-bound, min(bound, value))


def creep(c: float, previous: Stamped, pose: Stamped) -> float:
    """The creep (m) at ``pose`` = (s, x, y, θ) after ``previous``, given
    ``c`` at it: grown by :data:`CREEP` × dt while f moves slower than
    :data:`REST` along its heading, taken back at half its speed (never
    below 0) while it moves."""
    dt = pose[0] - previous[0]
    if dt <= 0:
        return c
    along = ((pose[1] - previous[1]) * math.cos(pose[3]) + (pose[2] - previous[2]) * math.sin(pose[3])) / dt
    if abs(along) < REST:
        return c + CREEP * dt
    return max(0.0, c - 0.5 * abs(along) * dt)


def _crept(c: float, pose: Stamped) -> Stamped:
    s, x, y, th = pose
    return s, x + c * math.cos(th), y + c * math.sin(th), th


def arc(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """The unicycle (1) moved ``dt`` s at constant (v, ω): an arc."""
    if abs(w) > 1e-12:
        return x + v / w * (math.sin(th + w * dt) - math.sin(th)), y - v / w * (math.cos(th + w * dt) - math.cos(th)), th + w * dt
    return x + v * dt * math.cos(th), y + v * dt * math.sin(th), th


def dead_reckon(start: Stamped, commands: list[tuple[float, float, float]], delay: float, until: float, step: float) -> list[Stamped]:
    """f's poses (s, x, y, θ) every ``step`` s after ``start`` = (s0, x, y, θ)
    up to ``until`` (s, inclusive), moved by the inputs applied: command
    (sent, v, ω) acts from ``sent + delay`` until the next one does; the
    input at s0 must be known (a command acting by then)."""
    switches = [(sent + delay, v, w) for sent, v, w in commands]
    times = [a for a, _, _ in switches]
    k = bisect.bisect_right(times, start[0]) - 1
    if k < 0:
        return []
    s, x, y, th = start
    out = []
    v, w = switches[k][1], switches[k][2]
    target = s
    while target + step <= until + 1e-12:
        target += step
        while k + 1 < len(switches) and switches[k + 1][0] <= target:
            a = switches[k + 1][0]
            x, y, th = arc(x, y, th, v, w, a - s)
            s = a
            k += 1
            v, w = switches[k][1], switches[k][2]
        x, y, th = arc(x, y, th, v, w, target - s)
        s = target
        out.append((s, x, y, th))
    return out


class FollowedMotion:
    """What a follower knows of robot f: its accepted poses (capture time,
    x, y, θ), the commands it sent (time sent, v, ω) and the delay from a
    command's sending to its action (``delay``, h_f, s; None: not known),
    all on the follower's clock (s). ``time_gap`` τ (s) and ``offset`` d
    (m, left) are the follower's link."""

    def __init__(self, time_gap: float, offset: float) -> None:
        self.time_gap, self.offset = time_gap, offset
        #: The reference the last :meth:`build` made (None: none yet, or refused).
        self.last_built: FollowReference | None = None
        self.poses: collections.deque[Stamped] = collections.deque()
        self._creep: collections.deque[float] = collections.deque()  # the creep at each pose, m
        #: Whether f stood still over its first poses (then it is known to
        #: have stood there before): decided once they span REST_WINDOW.
        self.at_rest_first = False
        self._rest_decided = False
        self.first: float | None = None  # the first pose's capture, s
        self.commands: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=MAX_COMMANDS)
        self.delay: float | None = None
        # The pose filter's low-passed innovation (m, m, rad) and its drift
        # (m/s, m/s, rad/s: what f does beyond its inputs, a clamp or a slip).
        self._innovation = (0.0, 0.0, 0.0)
        self._drift = (0.0, 0.0, 0.0)

    def add_pose(self, capture: float, x: float, y: float, theta: float) -> None:
        """An accepted pose of f, captured at ``capture`` (s), in order:
        kept as measured, or filtered (:data:`FILTER_TIME`) where f's inputs
        since the pose before are known."""
        pose = (capture, x, y, theta)
        carried = self._carried(capture)
        if carried is None:
            self._innovation = self._drift = (0.0, 0.0, 0.0)
        else:
            # The estimate moves with the inputs (``carried``), its drift
            # b, and by l / T, l the innovation low-passed at 3 / T, b its
            # integral over 3 T²: a loop with its triple pole at -1 / T,
            # whose corrections are smooth (the spline's second derivative
            # sees them) and which follows a steady drift without a lag.
            dt = capture - self.poses[-1][0]
            gain, low_pass, drift = min(1.0, dt / FILTER_TIME), min(1.0, 3.0 * dt / FILTER_TIME), dt / (3.0 * FILTER_TIME**2)
            _, cx, cy, cth = carried
            bx, by, bth = self._drift
            cx, cy, cth = cx + bx * dt, cy + by * dt, cth + bth * dt
            innovation = (x - cx, y - cy, math.remainder(theta - cth, math.tau))
            lx, ly, lth = (low + low_pass * (new - low) for low, new in zip(self._innovation, innovation, strict=True))
            self._innovation = (lx, ly, lth)
            self._drift = (
                _clamp(bx + drift * lx, MAX_DRIFT_SPEED),
                _clamp(by + drift * ly, MAX_DRIFT_SPEED),
                _clamp(bth + drift * lth, MAX_DRIFT_TURN),
            )
            pose = (capture, cx + gain * lx, cy + gain * ly, cth + gain * lth)
        if self.first is None:
            self.first = capture
        self._creep.append(creep(self._creep[-1], self.poses[-1], pose) if self.poses else 0.0)
        self.poses.append(pose)
        if not self._rest_decided and capture - self.first >= REST_WINDOW:
            self._rest_decided = True
            self.at_rest_first = self._stood_still()
            if self.at_rest_first:
                self._stand_at_mean()

    def _carried(self, until: float) -> Stamped | None:
        """The newest pose moved on to ``until`` (s) by the inputs f applied
        since it; None where they are not all known (no delay heard, no
        command acting by then) or there is no pose yet."""
        if not self.poses or self.delay is None or not self.commands or until <= self.poses[-1][0]:
            return None
        if until > self.commands[-1][0] + self.delay + 1e-9:
            return None  # past the newest command's action: f's input then is not known
        s0 = self.poses[-1][0]
        # The commands acting over [s0, until]: the last sent by s0 − h_f, and any after it.
        acting: list[tuple[float, float, float]] = []
        for sent, v, w in reversed(self.commands):
            acting.append((sent, v, w))
            if sent + self.delay <= s0:
                break
        else:
            return None
        acting.reverse()
        moved = dead_reckon(self.poses[-1], acting, self.delay, until, until - s0)
        return moved[-1] if moved else None

    def _stood_still(self) -> bool:
        """Whether f stood still over its first :data:`REST_WINDOW` s: the
        mean of its poses in the window's first half and that in its second
        half less than :data:`REST_RADIUS` apart. With fewer than two poses
        in either half (poses lost, a slow stream) it is not known to have
        stood still: it counts as moving."""
        window = self._window()
        half = [p for p in window if p[0] < self.first + 0.5 * REST_WINDOW]  # type: ignore[operator]
        later = window[len(half) :]
        if len(half) < 2 or len(later) < 2:
            return False
        ax, ay = sum(p[1] for p in half) / len(half), sum(p[2] for p in half) / len(half)
        bx, by = sum(p[1] for p in later) / len(later), sum(p[2] for p in later) / len(later)
        return math.hypot(bx - ax, by - ay) < REST_RADIUS

    def _stand_at_mean(self) -> None:
        """f stood still over its first :data:`REST_WINDOW` s: each of its
        poses there becomes their mean (its noise averaged out), creeping as
        a standing robot's path does."""
        window = self._window()
        n = len(window)
        x, y = sum(p[1] for p in window) / n, sum(p[2] for p in window) / n
        th = math.atan2(sum(math.sin(p[3]) for p in window), sum(math.cos(p[3]) for p in window))
        first = window[0][0]
        for i in range(n):
            self.poses[i] = (window[i][0], x, y, th)
            self._creep[i] = CREEP * (window[i][0] - first)

    def _window(self) -> list[Stamped]:
        """f's poses over its first :data:`REST_WINDOW` s."""
        assert self.first is not None
        return [p for p in self.poses if p[0] <= self.first + REST_WINDOW + 1e-9]

    def last_command_sent(self) -> float:
        """When the newest command was sent, s (-inf: none yet)."""
        return self.commands[-1][0] if self.commands else -math.inf

    def add_command(self, sent: float, v: float, omega: float) -> None:
        """A command f sent at ``sent`` (s, not before the last one)."""
        self.commands.append((sent, v, omega))

    def _commands_reach(self) -> float | None:
        """How far f's commands carry its motion past its newest pose, s:
        the newest command's action (sent + h_f), where they do (its delay
        known, a command acting by the newest pose, and that action a
        :data:`SAMPLE_STEP` past it: :func:`dead_reckon`'s first point);
        None where they do not. Needs a pose."""
        newest = self.poses[-1][0]
        if self.delay is None or not self.commands or self.commands[0][0] + self.delay > newest:
            return None
        until = self.commands[-1][0] + self.delay
        return until if newest + SAMPLE_STEP <= until + 1e-12 else None

    def known(self) -> float:
        """How far f's motion is known now, s (the caller's clock): what
        :meth:`path` gives as known (-inf before a pose)."""
        if not self.poses:
            return -math.inf
        reach = self._commands_reach()
        return self.poses[-1][0] if reach is None else reach

    def forget_before(self, now: float) -> None:
        """Drops the poses no reference needs after ``now`` (those before
        now − τ − :data:`HISTORY` − 1 s), keeping the newest two."""
        horizon = now - self.time_gap - HISTORY - 1.0
        while len(self.poses) > 2 and self.poses[0][0] < horizon:
            self.poses.popleft()
            self._creep.popleft()

    def path(self, now: float) -> tuple[list[Stamped], float, float]:
        """f's path (s, x, y, θ) at ``now``, how far it is known (s) and
        how much of it is dead-reckoned (s). Needs a pose."""
        points: list[Stamped] = []
        for p, c in zip(self.poses, self._creep, strict=True):
            if not points or p[0] - points[-1][0] >= SAMPLE_STEP - 1e-9:
                points.append(_crept(c, p))
        if self.at_rest_first and self.poses[0][0] == self.first:
            # f stood still when its first pose came: it stood there before
            # (as a platoon starts), creeping as the rest does (while that
            # pose is kept: later, the path starts where the poses do).
            s0, x0, y0, th0 = self.poses[0]
            c0 = self._creep[0]
            span = max(0.0, s0 - (now - self.time_gap - HISTORY - 1.0))
            n = math.ceil(span / SAMPLE_STEP)
            before = [_crept(c0 - CREEP * k * SAMPLE_STEP, (s0 - k * SAMPLE_STEP, x0, y0, th0)) for k in range(n, 0, -1)]
            points = before + points
        c, raw = self._creep[-1], self.poses[-1]
        newest = _crept(c, raw)
        if points[-1] != newest:
            if newest[0] - points[-1][0] < 0.5 * SAMPLE_STEP and len(points) > 1:
                points[-1] = newest
            else:
                points.append(newest)
        known = newest[0]
        dead = 0.0
        until = self._commands_reach()
        if until is not None:
            assert self.delay is not None
            commands = list(self.commands)
            tail = dead_reckon(raw, commands, self.delay, until, SAMPLE_STEP)
            if tail:  # never empty: _commands_reach's conditions are dead_reckon's
                known = until
                dead = until - newest[0]
                _, v, w = commands[-1]
                tail += dead_reckon(tail[-1], [(tail[-1][0] - self.delay, v, w)], self.delay, tail[-1][0] + HOLD, SAMPLE_STEP)
                previous = raw
                for pose in tail:  # the creep goes on as it would over poses
                    c = creep(c, previous, pose)
                    previous = pose
                    points.append(_crept(c, pose))
        if known == newest[0] and len(points) > 1:
            # No input known past the newest pose: its motion since the pose
            # before, held (never known; a stop here would bend the spline).
            (s0, x0, y0, th0), (s1, x1, y1, th1) = self.poses[-2], raw
            dt = max(s1 - s0, 1e-6)
            v = math.hypot(x1 - x0, y1 - y0) / dt
            if math.cos(math.atan2(y1 - y0, x1 - x0) - th1) < 0:
                v = -v
            w = math.remainder(th1 - th0, math.tau) / dt
            previous = raw
            for pose in dead_reckon(raw, [(s1, v, w)], 0.0, s1 + HOLD, SAMPLE_STEP):
                c = creep(c, previous, pose)
                previous = pose
                points.append(_crept(c, pose))
        return points, known, dead

    def build(self, now: float, t0: float, h: float, scenario: Any, max_linear_speed: float, max_angular_speed: float) -> FollowReference:
        """The follower's reference at ``now`` (s): f's :meth:`path` offset
        by d and moved τ later onto the reference clock, whose origin is
        ``t0`` on the caller's clock, prepared against ``scenario`` (the
        follower's), its peaks over the span the tick reads before the next
        one (from now + h, ``h`` the follower's input delay, s) within the
        robot's limits (m/s, rad/s). Needs two poses.

        Raises
        ------
        ReferenceRefused
            The core refuses the points, or a peak exceeds a limit.
        """
        self.last_built = None
        self.last_built = self._build(now, t0, h, scenario, max_linear_speed, max_angular_speed)
        return self.last_built

    def build_due(self, now: float, t0: float, h: float) -> bool:
        """Whether the follower builds its reference at ``now`` (s, on the
        caller's clock; ``t0`` the reference clock's origin on it, ``h`` its
        input delay, s) before its next scheduled build (:data:`UPDATE` s
        apart): the reference built last would not reach f's motion the law
        needs by then (at t + UPDATE + h − τ), and f's motion is known
        further now (:meth:`known`) than that reference knew it.

        Without it a gap τ within UPDATE − h_f of h stops the follower for
        part of every UPDATE: the law needs f's motion up to t + h − τ, and a
        reference knows it only to the newest command's action, h_f past its
        sending (docs/platoon.md, "The gap rule, deployed"). Builds come then
        at most once for each newer pose or command of f; none built yet, or
        the last build refused, leaves them to the schedule."""
        held = self.last_built
        if held is None or now - t0 + UPDATE + h - self.time_gap <= held.known:
            return False
        return self.known() - t0 > held.known + 1e-9

    def _build(self, now: float, t0: float, h: float, scenario: Any, max_linear_speed: float, max_angular_speed: float) -> FollowReference:
        from delaytrack._core import prepare_reference
        from delaytrack.scenario import ScenarioError

        points, known, dead = self.path(now)
        tau, d = self.time_gap, self.offset
        t = [s - t0 + tau for s, _, _, _ in points]
        x = [px - d * math.sin(th) for _, px, _, th in points]
        y = [py + d * math.cos(th) for _, _, py, th in points]
        try:
            # f's headings with them: where f backs (or the parallel at d
            # folds back) the reference backs too, as the exact one does.
            theta = [th for _, _, _, th in points]
            prepared = prepare_reference(scenario, {"kind": "samples", "t": t, "x": x, "y": y, "theta": theta})
        except (ScenarioError, ValueError) as e:
            raise ReferenceRefused(f"reference not built ({' '.join(str(e).split())[:200]})") from None
        # The span the tick may read before the next reference (a spline's
        # end, beyond it, bends as ends do).
        start = now - t0 + h
        end = min(known - t0 + tau, start + USED)
        if end > start:
            peak_v, v_at, peak_w, w_at = prepared.peaks(start, end, 0.005)
            for what, peak, at, limit, unit in (
                ("vd", peak_v, v_at, max_linear_speed, "m/s"),
                ("|ωd|", peak_w, w_at, max_angular_speed, "rad/s"),
            ):
                if not peak <= limit:
                    raise ReferenceRefused(
                        f"reference refused: its peak {what} = {peak:.4g} {unit} "
                        f"at t = {at:.3f} s exceeds the robot's limit of {limit:g} {unit}"
                    )
        first = -math.inf if self.at_rest_first or self.first is None else self.first - t0
        return FollowReference(prepared, known - t0, first, len(points), dead)


def handover(current: FollowReference | None, t: float, h: float) -> tuple[float, float]:
    """Where a new reference takes over at the tick of reference time ``t``
    (s), input delay ``h`` (s), and over how long: (start, blend), s. The
    first (``current`` None) replaces the scenario's outright; each next is
    blended in from t + h over :data:`BLEND`, as a live path is."""
    return (-1e9, 1e-3) if current is None else (t + h, BLEND)


def not_known(current: FollowReference | None, t: float, h: float, time_gap: float) -> str | None:
    """Why the follower's law cannot act at reference time ``t`` (s) with
    input delay ``h`` (s) on ``current``, the reference it holds: none yet,
    or f's motion at t + h − τ not in it. None: it can."""
    if current is None:
        return "no reference built yet"
    need = t + h - time_gap
    if need < current.first:
        return "its motion at t + h - τ is not known (before its first pose, which found it moving)"
    if need > current.known + 1e-9:
        return f"its motion at t + h - τ is not known (known to {current.known:.3f} s, needed {need:.3f} s)"
    return None
