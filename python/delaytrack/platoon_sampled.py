"""Sampled platoons (``[simulation] mode = "sampled"`` in a platoon file):
every robot's discrete tracker ticks at the control period Ts, and each
follower knows only what a deployed one receives (docs/platoon.md,
"Sampled platoons").

Per tick k (t_k = k·Ts), robot by robot, each after the one it follows:

1. the motion-capture sample of t_k is taken from the robot's true pose,
   with its scenario's ``[noise]`` (Gaussian, seeded), lost with
   probability ``plant.drop_rate`` and delivered after a latency uniform in
   ``[0, delay.jitter)``, as a single sampled run's are (other draws of the
   same laws: ``numpy``'s generator, seeded by the same seeds);
2. a follower takes the samples of the robot it follows that have arrived
   (in order of their stamps; one older than the newest taken is refused,
   as the node's pose gate does) and the commands that robot sent before
   t_k, with the delay from a command's sending to its action (the
   followed robot's plant delay, as its node publishes it); every
   :data:`~delaytrack.followed_motion.UPDATE` s (and sooner while the one
   it holds runs short, :meth:`~delaytrack.followed_motion.FollowedMotion.build_due`) it
   builds its reference from them (:class:`~delaytrack.followed_motion.FollowedMotion`, the
   node's follower's code) and hands it to its tracker;
3. the tracker is given the newest own sample arrived by t_k, and its
   command is sent; a follower stops instead (zero, as its node does) while
   the robot ahead has sent no pose, its newest is older than the node's
   pose timeout, or its motion at t + h − τ is not in the reference, and
   resumes after :data:`RESUME_TICKS` good ticks with its tracker restarted;
4. the robot moves over the tick under the command sent its plant delay
   earlier, as the robot's firmware leaves it (``plant.command_resolution``
   and its clamp), along the unicycle's (1) exact arc.

One row per tick per robot. A follower's ``reference`` is its exact one,
built from the true motion of the robot it follows (xd_i(t) = x_f(t − τ) −
d·sin θ_f(t − τ), ...); its ``tracking_error`` is its law's, against the
reference it built (what the law sees); :attr:`PlatoonResult.deployed`
holds that reference at each tick.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from delaytrack import _core
from delaytrack.followed_motion import UPDATE, FollowedMotion, FollowReference, ReferenceRefused, arc, handover, not_known
from delaytrack.scenario import Scenario, scenario_error

if TYPE_CHECKING:
    from delaytrack.platoon import Platoon, PlatoonResult

#: Good ticks in a row before a stopped follower moves again (the node's
#: ``delaytrack.ros.node.RESUME_TICKS``).
RESUME_TICKS = 3
#: A followed robot whose newest pose is older than this is stale, s (the
#: node's ``--pose-timeout`` default).
POSE_TIMEOUT = 0.2
#: The tracker's own pose timeout, s (a sampled run's).
TRACKER_TIMEOUT = 0.5
#: Streams of the seeded draws.
NOISE, DROP, LATENCY = 1, 2, 3


def check_sampled(robot: str, scenario: Scenario) -> None:
    """Refuses what the sampled platoon's plant does not model, by key
    (``follower "NAME": KEY`` for a follower): a plant delay that is not a
    whole number of control periods or varies, a wheel-speed drive and a
    first-order lag (the single sampled run's)."""
    where = "" if robot == "leader" else f'follower "{robot}": '
    ts = float(scenario.control_period)
    if abs(scenario.plant_delay / ts - round(scenario.plant_delay / ts)) > 1e-9:
        key = "delay.input" if scenario.actual_delay is None else "delay.actual"
        raise scenario_error(f"{where}{key}", f"{scenario.plant_delay:g} s is not a whole number of control periods of {ts:g} s")
    if scenario.delay_change_at is not None:
        raise scenario_error(f"{where}delay.change_at", "a sampled platoon's plants apply a constant delay (a step is a single run's)")
    if scenario.delay_drift:
        raise scenario_error(f"{where}delay.drift", "a sampled platoon's plants apply a constant delay (a drift is a single run's)")
    if scenario.plant.drive != "unicycle":
        raise scenario_error(f"{where}plant.drive", 'a sampled platoon drives the unicycle (1) ("unicycle")')
    if scenario.plant.lag is not None:
        raise scenario_error(f"{where}plant.lag", "a sampled platoon's robots have no lag")


def _bound(limit: float | None) -> float:
    return math.inf if limit is None else float(limit)


@dataclass
class _Robot:
    """One robot's loop: its plant, sensor, tracker and what it sent."""

    name: str
    scenario: Scenario
    index: int
    ts: float
    lag: int  # the plant delay, ticks
    tracker: _core.Tracker
    pose: tuple[float, float, float]
    link: Any = None  # platoon.Link, or None for the leader
    motion: FollowedMotion | None = None
    current: FollowReference | None = None
    stopped: str | None = None
    good: int = 0
    stops: int = 0
    fed: float = -math.inf  # the newest capture of the followed robot taken, s
    taken: int = 0  # the followed robot's commands taken
    next_build: float = 0.0  # when the next reference is built, s
    queue: deque[tuple[float, float]] = field(default_factory=deque)
    flight: list[tuple[float, tuple[float, float, float], float]] = field(default_factory=list)  # (stamp, pose, arrival)
    newest: tuple[float, tuple[float, float, float]] | None = None  # own newest arrived sample
    sent: list[tuple[float, float, float]] = field(default_factory=list)  # (t, v, ω)
    poses: list[tuple[float, float, float]] = field(default_factory=list)  # true, at each tick
    applied: list[tuple[float, float]] = field(default_factory=list)  # over each tick
    rows: dict[str, list[Any]] = field(default_factory=dict)
    recorded: list[str] = field(default_factory=list)  # the fields kept, in FIELDS' order

    def __post_init__(self) -> None:
        self.queue.extend([(0.0, 0.0)] * self.lag)
        noise = self.scenario.noise
        self.sigma = (noise.position, noise.heading) if noise is not None else (0.0, 0.0)
        s = self.scenario
        self.rng_noise = np.random.default_rng([noise.seed if noise is not None else 0, NOISE, self.index])
        self.rng_drop = np.random.default_rng([s.plant.drop_seed, DROP, self.index])
        self.rng_latency = np.random.default_rng([s.jitter_seed, LATENCY, self.index])
        plant = s.plant
        #: Whether its firmware changes a command (truncation, a clamp).
        self.firmware = any(v is not None for v in (plant.command_resolution, plant.max_linear_speed, plant.max_angular_speed))
        #: The robot's speed limits, m/s and rad/s (none: unbounded).
        self.limits = (_bound(s.max_linear_speed), _bound(s.max_angular_speed))
        for name in ("t", "pose", "command", "reference", "stage_states", "tracking_error", "body", "prediction", "deployed"):
            self.rows[name] = []

    def capture(self, t: float) -> None:
        """Step 1: the sample of t, on its way."""
        x, y, th = self.pose
        if self.sigma != (0.0, 0.0):
            dx, dy, dth = self.rng_noise.normal(0.0, 1.0, 3)
            x, y, th = x + self.sigma[0] * dx, y + self.sigma[0] * dy, th + self.sigma[1] * dth
        lost = self.scenario.plant.drop_rate > 0 and self.rng_drop.random() < self.scenario.plant.drop_rate
        arrival = math.nan if lost else t + self.scenario.jitter * self.rng_latency.random()
        self.flight.append((t, (x, y, th), arrival))
        # Own newest arrived by t.
        for stamp, pose, at in reversed(self.flight):
            if at <= t + 1e-12:
                if self.newest is None or stamp > self.newest[0]:
                    self.newest = (stamp, pose)
                break
        horizon = t - self.scenario.jitter - 2 * self.ts
        while len(self.flight) > 1 and self.flight[0][0] < horizon:
            self.flight.pop(0)

    def arrived(self, t: float) -> list[tuple[float, tuple[float, float, float]]]:
        """Its samples arrived by t, in order of arrival (stamp, pose)."""
        return [(stamp, pose) for stamp, pose, at in sorted(self.flight, key=lambda f: f[2]) if at <= t + 1e-12]


def simulate_sampled_platoon(platoon: Platoon, record: Iterable[str] | None = None) -> PlatoonResult:
    """Runs a sampled platoon (the module's docs): every robot at the
    control period, each follower on what it receives.

    Parameters
    ----------
    platoon
        A validated :class:`delaytrack.platoon.Platoon` whose
        ``simulation.mode`` is ``"sampled"``.
    record
        The fields to keep (``None``: every field), as :func:`delaytrack.simulate`'s.

    Raises
    ------
    ScenarioError
        Something the sampled platoon's plant does not model (by key).
    SimulationError
        A robot's state stopped being finite (``.time`` says when).
    """
    from delaytrack.platoon import PlatoonResult
    from delaytrack.simulate import FIELDS, SimulationResult

    names = list(FIELDS) if record is None else list(record)
    for robot, s in zip(platoon.names, platoon.scenarios, strict=True):
        check_sampled(robot, s)
    leader = platoon.scenarios[0]
    ts = float(leader.control_period)
    ticks = round(leader.duration / ts)
    robots: list[_Robot] = []
    for i, (robot, s, link) in enumerate(zip(platoon.names, platoon.scenarios, platoon.links, strict=True)):
        age = s.fixed_age() if s.timestamps == "fixed-age" else None
        tracker = _core.Tracker(s, ts, pose_age=age, timeout=TRACKER_TIMEOUT)
        x, y, th = s.initial_pose
        r = _Robot(robot, s, i, ts, round(s.plant_delay / ts), tracker, (x, y, th), link=link)
        if link is not None:
            r.motion = FollowedMotion(link.time_gap, link.offset)
        robots.append(r)
    by_name = {r.name: r for r in robots}
    for r in robots:
        r.recorded = [n for n in FIELDS if n in names]
        if r.motion is not None:
            # What the followed robot's node says: its commands act its plant delay after they are sent.
            r.motion.delay = by_name[r.link.follows].scenario.plant_delay
    order = _order(robots, by_name)
    for k in range(ticks + 1):
        t = k * ts
        for r in order:
            r.capture(t)
            u = _follow(r, by_name, t) if r.link is not None else None
            if u is None:
                u = _track(r, t)
            r.sent.append((t, *u))
            _record(r, t, u, by_name)
            if k == ticks:
                continue
            r.queue.append(u)
            held = r.queue.popleft()
            applied = r.scenario.received(*held) if r.firmware else held
            r.applied.append(applied)
            r.pose = arc(*r.pose, applied[0], applied[1], ts)
            if not all(math.isfinite(c) for c in r.pose):
                error = _core.SimulationError(f"{r.name}: the state is not finite at t = {t + ts:g} s")
                error.time = t + ts
                raise error
    runs = {}
    if "reference" in names:
        ref = leader.reference_at(np.arange(ticks + 1) * ts)
        robots[0].rows["reference"] = list(zip(ref.x, ref.y, ref.theta, strict=True))
    for r in robots:
        cols = {n: np.asarray(r.rows[n], dtype=float).reshape(ticks + 1, -1) for n in FIELDS if n in names}
        data = np.hstack([cols[n] for n in FIELDS if n in cols]) if cols else np.empty((ticks + 1, 0))
        fields, at = {}, 0
        for n in FIELDS:
            if n in cols:
                fields[n] = (at, cols[n].shape[1])
                at += cols[n].shape[1]
        runs[r.name] = SimulationResult(scenario=r.scenario, data=np.ascontiguousarray(data), fields=fields, stages=r.tracker.stages)
    deployed = {r.name: np.asarray(r.rows["deployed"], dtype=float) for r in robots if r.link is not None}
    stops = {r.name: r.stops for r in robots if r.link is not None}
    return PlatoonResult(platoon=platoon, runs=runs, deployed=deployed, stops=stops)


def _order(robots: list[_Robot], by_name: dict[str, _Robot]) -> list[_Robot]:
    """The robots, each after the one it follows."""
    out: list[_Robot] = []
    placed: set[str] = set()
    while len(out) < len(robots):
        for r in robots:
            if r.name not in placed and (r.link is None or r.link.follows in placed):
                out.append(r)
                placed.add(r.name)
    return out


def _track(r: _Robot, t: float) -> tuple[float, float]:
    """Step 3: the tracker's command on the newest sample arrived."""
    if r.newest is None:
        return r.tracker.update(t, None)
    stamp, pose = r.newest
    return r.tracker.update(t, pose, stamp)


def _follow(r: _Robot, by_name: dict[str, _Robot], t: float) -> tuple[float, float] | None:
    """Step 2 and a follower's stops: zero while it must stop (None: track)."""
    assert r.motion is not None
    f = by_name[r.link.follows]
    for stamp, pose in f.arrived(t):
        if stamp > r.fed:  # in stamp order: an older one is refused
            r.motion.add_pose(stamp, *pose)
            r.fed = stamp
    while r.taken < len(f.sent) and f.sent[r.taken][0] < t - 1e-12:
        r.motion.add_command(*f.sent[r.taken])
        r.taken += 1
    r.motion.forget_before(t)
    h = r.scenario.delay
    scheduled = t >= r.next_build - 1e-9
    if scheduled:
        r.next_build += UPDATE * max(1, math.floor((t - r.next_build) / UPDATE + 1e-9) + 1)
    if (scheduled or r.motion.build_due(t, 0.0, h)) and len(r.motion.poses) >= 2:
        try:
            ready = r.motion.build(t, 0.0, h, r.scenario, *r.limits)
        except ReferenceRefused:
            ready = None
        if ready is not None:
            r.tracker.set_prepared_reference(ready.reference, *handover(r.current, t, h))
            r.current = ready
    if r.fed == -math.inf:
        why: str | None = "no pose of it yet"
    elif t - r.fed > POSE_TIMEOUT:
        why = f"no pose for {POSE_TIMEOUT:g} s"
    else:
        why = not_known(r.current, t, h, r.link.time_gap)
    if why is not None:
        if r.stopped is None:
            r.stops += 1
        r.stopped, r.good = why, 0
        return (0.0, 0.0)
    if r.stopped is not None:
        r.good += 1
        if r.good < RESUME_TICKS:
            return (0.0, 0.0)
        r.tracker.reset()
        r.stopped = None
    return None


def _exact_pose(f: _Robot, s: float) -> tuple[float, float, float]:
    """Robot f's true pose at ``s`` (s): at rest at its start before 0, on
    the arc of its applied command between ticks."""
    if s <= 0:
        x, y, th = f.scenario.initial_pose
        return (x, y, th)
    j = min(int(s / f.ts + 1e-9), len(f.poses) - 1)
    if j >= len(f.applied):
        return f.poses[j]
    v, w = f.applied[j]
    return arc(*f.poses[j], v, w, s - j * f.ts)


def _record(r: _Robot, t: float, u: tuple[float, float], by_name: dict[str, _Robot]) -> None:
    """The row of tick t: the recorded fields (only those), and a
    follower's deployed reference."""
    r.poses.append(r.pose)
    x, y, th = r.pose
    rows = r.rows
    for name in r.recorded:
        if name == "t":
            rows["t"].append(t)
        elif name == "pose":
            rows["pose"].append(r.pose)
        elif name == "command":
            rows["command"].append(u)
        elif name == "reference":
            rows["reference"].append(_exact_reference(r, t, by_name))
        elif name == "stage_states":
            rows["stage_states"].append(r.tracker.stage_states)
        elif name == "tracking_error":
            rows["tracking_error"].append(r.tracker.tracking_error(t, r.pose))
        elif name == "body":
            c, s = math.cos(th), math.sin(th)
            rows["body"].append((x * c + y * s, -x * s + y * c, th))
        elif name == "prediction":
            rows["prediction"].append(r.tracker.prediction)
    if r.link is not None:
        rows["deployed"].append(r.tracker.reference(t))


def _exact_reference(r: _Robot, t: float, by_name: dict[str, _Robot]) -> tuple[float, float, float]:
    """A follower's exact reference at t, from the true motion of the robot
    it follows (the leader's: NaN here, its scenario's all at once at the end)."""
    if r.link is None:
        return (math.nan, math.nan, math.nan)
    fx, fy, fth = _exact_pose(by_name[r.link.follows], t - r.link.time_gap)
    d = r.link.offset
    return (fx - d * math.sin(fth), fy + d * math.cos(fth), fth)
