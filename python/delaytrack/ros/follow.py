"""Platoons in the node: a node that publishes what its followers need
(:class:`CommandEcho`), and a node that follows another robot
(:class:`Follower`, ``--follow NAME --time-gap S --offset M``); see
docs/platoon.md, "In the node".

The exact semantics (the paper's Remark 6), follower i of robot f, gap τ,
lateral offset d:

    xd_i(t) = x_f(t − τ) − d·sin θ_f(t − τ),  yd_i(t) = y_f(t − τ) + d·cos θ_f(t − τ),
    θd_i(t) = θ_f(t − τ),  vd_i = v_f(t − τ) − d·ω_f(t − τ),  ωd_i = ω_f(t − τ),

with (v_f, ω_f)(s) the input f has applied at s. The law is fed ξd_i(t + h_i),
so it needs f's motion up to t + h_i − τ: in the past when τ ≥ h_i, and a
shorter gap is refused (:func:`follow_config`).

Deployed. The follower knows what it receives: f's measured poses
(PoseStamped on f's pose topic), screened by a :class:`PoseGate` of its own
(docs/safety.md's rules: one source, finite values, a unit quaternion, the
workspace, stamps, speed), and the commands f's node sent, stamped when sent
(``/f/delaytrack/command``), with the delay from a command's stamp to its
action (``/f/delaytrack/input_delay``). A pose is placed at its capture
time (its receipt less its age, the node's monotonic clock). Every
:data:`UPDATE` s a thread of its own builds f's path:

- up to the newest pose, the poses themselves (one every :data:`SAMPLE_STEP` s);
- beyond it, f's motion dead-reckoned from the newest pose with the inputs
  f has applied (a command sent at s acts from s + h_f until the next one
  does), as far as they are known: to the newest command's stamp + h_f;
- then :data:`HOLD` s more at the last input, so the spline has no end
  inside the window the tick reads (never used as known).

Each point is offset by d across f's heading and shifted by τ onto the
follower's reference clock, and the points go to the core as a timed-samples
reference (``kind = "samples"``: a quintic spline in t; heading, vd and ωd
from its derivatives, which equal θ_f and v_f − d·ω_f where v_f − d·ω_f > 0),
prepared off the tick (:func:`delaytrack._core.prepare_reference`, the GIL
released), its peaks checked against the robot's limits, and handed to the
tracker at the tick (``Tracker.set_prepared_reference``, blended from
t + h_i over :data:`BLEND` s, as a live path is).

What the poses' age adds to the gap rule: nothing, while f's commands
arrive. f's motion at t + h_i − τ ≤ t is known from the poses up to the
newest one's capture, t − a, and from f's commands up to t + h_f; the
span between is dead-reckoned, at most ``pose_timeout`` s (a older than
that is a stale robot, below). Without f's commands (a robot that is not a
delaytrack node) the reference reaches only the newest pose, and the gap
must cover the age too: τ ≥ h_i + a, a ≤ ``pose_timeout``.

Stops (the node's, :meth:`Follower.check`, zero velocity and the reason in
the log), resuming as the node does after its own:

- no pose of f yet, or none accepted for ``pose_timeout`` s (a stale
  robot), or f's newest pose refused;
- f's motion at t + h_i − τ not known (the reference handed over does not
  reach it: a reference refused for the robot's limits, or neither poses
  nor commands reach that far).
"""

from __future__ import annotations

import bisect
import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64

from delaytrack.ros import msgs, raw_take
from delaytrack.ros.namespace import check_namespace, expand_topic
from delaytrack.ros.pose_gate import PoseGate

#: The node's own topics for its followers (private names: ``/NS/delaytrack/...``).
COMMAND_TOPIC = "/delaytrack/command"
INPUT_DELAY_TOPIC = "/delaytrack/input_delay"
#: The log's record of the reference the law acts on, ξd_i(t + h_i), each tick.
FOLLOW_REFERENCE_TOPIC = "/delaytrack/follow_reference"

#: The thread builds a reference this often, s.
UPDATE = 0.1
#: How often the thread takes what arrived, s.
POLL = 0.02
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
#: While f stands still its path creeps forward along its heading at this
#: speed, m/s, so that the spline's tangent, the reference's heading, is
#: f's heading (a path that does not move has none); the creep is taken
#: back at half f's speed once it moves (:func:`creep`).
CREEP = 1e-4
#: The longest time gap, s (the poses kept grow with it).
MAX_TIME_GAP = 60.0
#: The largest |offset|, m.
MAX_OFFSET = 10.0
#: The largest delay a followed node may announce, s.
MAX_DELAY = 10.0
#: A command of a larger |ω| is refused, rad/s.
MAX_TURN_RATE = 100.0
#: Commands kept (the newest), at most.
MAX_COMMANDS = 4096


class FollowError(ValueError):
    """A follow configuration refused (the message names the option)."""


@dataclass
class Float64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    """std_msgs/Float64."""

    data: float64 = 0.0


@dataclass(frozen=True)
class FollowConfig:
    """Whom to follow and how: the followed robot's namespace (fully
    qualified) and its pose topic (full name), the gap τ (s) and the offset
    d (m, > 0 to the left of its heading)."""

    namespace: str
    pose_topic: str
    time_gap: float
    offset: float = 0.0

    @property
    def command_topic(self) -> str:
        return own_topic(COMMAND_TOPIC, self.namespace)

    @property
    def delay_topic(self) -> str:
        return own_topic(INPUT_DELAY_TOPIC, self.namespace)


def own_topic(topic: str, namespace: str) -> str:
    """A node topic ``/delaytrack/x`` (its private ``~/x``) in ``namespace``."""
    assert topic.startswith("/delaytrack/")
    return expand_topic("~" + topic[len("/delaytrack") :], namespace)


def follow_config(
    namespace: str,
    time_gap: float,
    offset: float,
    own_namespace: str,
    pose_topic_given: str,
    own_pose_topic: str,
    delay: float,
    follow_pose_topic: str | None = None,
) -> FollowConfig:
    """The follow configuration checked: ``--follow`` a namespace, not the
    node's own; ``--time-gap`` finite, at least the node's input delay
    ``delay`` (h_i, s; the law needs f's motion up to t + h_i − τ, in the
    past only then), at most :data:`MAX_TIME_GAP`; ``--offset`` finite,
    |d| ≤ :data:`MAX_OFFSET`. f's pose topic: ``follow_pose_topic``, else
    the node's ``--pose-topic`` as given (``pose_topic_given``, relative)
    in f's namespace.

    Raises
    ------
    FollowError
        Naming the option and the bound.
    """
    try:
        leader = check_namespace(namespace, "--follow")
    except ValueError as e:
        raise FollowError(str(e)) from None
    if not math.isfinite(time_gap):
        raise FollowError(f"--time-gap must be a finite number of seconds, not {time_gap!r}")
    if time_gap < 0:
        raise FollowError(f"--time-gap must not be negative, not {time_gap:g} s")
    if time_gap < delay:
        raise FollowError(
            f"--time-gap {time_gap:g} s is shorter than this robot's input delay h = {delay:g} s (delay.input): "
            f"the law would need the followed robot's motion {delay - time_gap:.4g} s ahead of now; give at least {delay:g} s"
        )
    if time_gap > MAX_TIME_GAP:
        raise FollowError(f"--time-gap must be at most {MAX_TIME_GAP:g} s, not {time_gap:g} s")
    if not (math.isfinite(offset) and abs(offset) <= MAX_OFFSET):
        raise FollowError(f"--offset must be a finite number of metres within ±{MAX_OFFSET:g}, not {offset!r}")
    if leader == own_namespace:
        raise FollowError(f"--follow {namespace}: that is this node's own namespace ({own_namespace}); a robot cannot follow itself")
    if follow_pose_topic is not None:
        pose = expand_topic(follow_pose_topic, leader)
    elif pose_topic_given.startswith(("/", "~")):
        raise FollowError(
            f"--follow {namespace}: the followed robot's pose topic cannot be put in its namespace from the absolute --pose-topic "
            f"{pose_topic_given}; give --follow-pose-topic"
        )
    else:
        pose = expand_topic(pose_topic_given, leader)
    if pose == own_pose_topic:
        raise FollowError(f"--follow {namespace}: its pose topic {pose} is this robot's own; a robot cannot follow itself")
    return FollowConfig(leader, pose, float(time_gap), float(offset))


class CommandEcho:
    """What a node publishes for its followers: each command it sends on
    ``~/command`` (geometry_msgs/TwistStamped, stamped with the wall time it
    was sent; reliable, keep last 10) and on ``~/input_delay``
    (std_msgs/Float64, transient local, keep last 1) the delay from a
    command's stamp to its action at the wheels, s: h less the delay
    injected before publication."""

    def __init__(self, participant: Any, namespace: str, command_qos: Any, latched_qos: Any):
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        from delaytrack.ros.topics import dds_topic_name

        self.command_writer = DataWriter(
            participant, Topic(participant, dds_topic_name(own_topic(COMMAND_TOPIC, namespace)), msgs.TwistStamped), qos=command_qos
        )
        self.delay_writer = DataWriter(
            participant, Topic(participant, dds_topic_name(own_topic(INPUT_DELAY_TOPIC, namespace)), Float64), qos=latched_qos
        )
        self._delay: float | None = None

    @property
    def writers(self) -> list[Any]:
        return [self.command_writer, self.delay_writer]

    def sent(self, twist: msgs.Twist, wall: float) -> None:
        """The command ``twist`` went out at ``wall`` (s, wall clock)."""
        header = msgs.Header(stamp=msgs.Time.from_seconds(wall), frame_id="base_link")
        self.command_writer.write(msgs.TwistStamped(header=header, twist=twist))

    def delay(self, seconds: float) -> None:
        """Announces the delay (s) from a command's stamp to its action, when it changes."""
        seconds = max(0.0, float(seconds))
        if seconds != self._delay:
            self._delay = seconds
            self.delay_writer.write(Float64(data=seconds))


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


@dataclass
class FollowStats:
    poses: int = 0
    commands: int = 0
    commands_refused: int = 0
    undecodable: int = 0
    references: int = 0
    references_refused: int = 0
    refused: collections.Counter[str] = field(default_factory=collections.Counter)


def creep(c: float, previous: tuple[float, float, float, float], pose: tuple[float, float, float, float]) -> float:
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


def _crept(c: float, pose: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    s, x, y, th = pose
    return s, x + c * math.cos(th), y + c * math.sin(th), th


def _arc(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """The unicycle (1) moved ``dt`` s at constant (v, ω): an arc."""
    if abs(w) > 1e-12:
        return x + v / w * (math.sin(th + w * dt) - math.sin(th)), y - v / w * (math.cos(th + w * dt) - math.cos(th)), th + w * dt
    return x + v * dt * math.cos(th), y + v * dt * math.sin(th), th


def dead_reckon(
    start: tuple[float, float, float, float], commands: list[tuple[float, float, float]], delay: float, until: float, step: float
) -> list[tuple[float, float, float, float]]:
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
            x, y, th = _arc(x, y, th, v, w, a - s)
            s = a
            k += 1
            v, w = switches[k][1], switches[k][2]
        x, y, th = _arc(x, y, th, v, w, target - s)
        s = target
        out.append((s, x, y, th))
    return out


class Follower:
    """The follower's side (see the module's docs): readers of f's poses,
    commands and delay, read and turned into references by a thread of its
    own; :meth:`check` at each tick hands over what is ready and says why
    the robot must stop, if it must.

    ``participant``: the node's; ``qos(qos, type)``: the node's QoS with its
    type hash; ``context()``: ``(t0, h, scenario)``, the reference clock's
    origin on the monotonic clock (None before it starts), the node's
    input delay h_i (s) and the scenario a reference is prepared against.
    """

    def __init__(
        self,
        config: FollowConfig,
        participant: Any,
        qos: Callable[[Any, type], Any],
        context: Callable[[], tuple[float | None, float, Any]],
        *,
        pose_timeout: float,
        max_clock_skew: float,
        workspace: float,
        max_pose_speed: float,
        max_linear_speed: float,
        max_angular_speed: float,
    ):
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from delaytrack.ros.topics import COMMAND_QOS, PATH_QOS, POSE_READER_QOS, dds_topic_name

        self.config = config
        self.pose_timeout = pose_timeout
        self.max_linear_speed, self.max_angular_speed = max_linear_speed, max_angular_speed
        self.max_clock_skew = max_clock_skew
        # No resynchronisation of lagging stamps: a follower times f's motion
        # by them (a stamp older than pose_timeout is a stale robot, below).
        self.gate = PoseGate(max_clock_skew, workspace, max_pose_speed)
        self.stats = FollowStats()
        self._context = context
        pose_topic = Topic(participant, dds_topic_name(config.pose_topic), msgs.PoseStamped)
        self._pose_reader = DataReader(participant, pose_topic, qos=qos(POSE_READER_QOS, msgs.PoseStamped))
        command_topic = Topic(participant, dds_topic_name(config.command_topic), msgs.TwistStamped)
        self._command_reader = DataReader(participant, command_topic, qos=qos(COMMAND_QOS, msgs.TwistStamped))
        delay_topic = Topic(participant, dds_topic_name(config.delay_topic), Float64)
        self._delay_reader = DataReader(participant, delay_topic, qos=qos(PATH_QOS, Float64))
        self._lock = threading.Lock()
        # The thread's own: f's accepted poses (capture on the monotonic clock, x, y, θ) and commands (sent, v, ω).
        self._poses: collections.deque[tuple[float, float, float, float]] = collections.deque()
        self._creep: collections.deque[float] = collections.deque()  # the creep at each pose, m
        #: Whether f stood still at its first two poses (then it is known to have stood there before).
        self._at_rest_first = False
        self._first: float | None = None  # the first pose's capture, monotonic s
        self._commands: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=MAX_COMMANDS)
        self._command_source: int | None = None
        self._delay_source: int | None = None
        # Shared with the tick (under the lock).
        self._ready: FollowReference | None = None
        self._events: list[str] = []
        self._newest: float | None = None  # the newest accepted pose's capture (its stamp), monotonic clock
        self._refused: str | None = None  # the newest pose sample's refusal, until one is accepted
        self.delay: float | None = None  # h_f, s
        #: The reference handed to the tracker, and whether one was.
        self.current: FollowReference | None = None
        self._last_refusal = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="delaytrack-follower", daemon=True)
        self._thread.start()

    @property
    def readers(self) -> list[Any]:
        return [self._pose_reader, self._command_reader, self._delay_reader]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)

    # -- the tick -------------------------------------------------------------

    def check(
        self, arrival: float, t: float, h: float, hand_over: Callable[[Any, float, float], None], warn: Callable[[str], None]
    ) -> str | None:
        """At the tick of ``arrival`` (monotonic clock, s), reference time
        ``t`` (s), input delay ``h`` (s): the ready reference handed over
        (``hand_over(reference, start, blend)``; the first replaces the
        scenario's reference outright), the thread's messages said
        (``warn``), and the stop reason, or None to track."""
        with self._lock:
            ready, self._ready = self._ready, None
            events, self._events = self._events, []
            last, refused = self._newest, self._refused
        for message in events:
            warn(message)
        name = self.config.namespace
        if ready is not None:
            if self.current is None:
                hand_over(ready.reference, -1e9, 1e-3)
            else:
                hand_over(ready.reference, t + h, BLEND)
            self.current = ready
        if last is None:
            return f"following {name}: no pose of it yet on {self.config.pose_topic}"
        if refused is not None:
            return f"followed robot {name}: {refused}"
        if arrival - last > self.pose_timeout:
            return f"followed robot {name}: no pose for {self.pose_timeout:g} s (its newest is {arrival - last:.3f} s old)"
        if self.current is None:
            return f"following {name}: no reference built yet"
        need = t + h - self.config.time_gap
        if need < self.current.first:
            return f"followed robot {name}: its motion at t + h - τ is not known (before its first pose, which found it moving)"
        if need > self.current.known + 1e-9:
            return f"followed robot {name}: its motion at t + h - τ is not known (known to {self.current.known:.3f} s, needed {need:.3f} s)"
        return None

    def summary(self) -> str:
        """What the follower did, for the node's summary."""
        s, g = self.stats, self.gate
        refused = ", ".join(f"{n} {k}" for k, n in sorted(g.refused.items())) or "none"
        return (
            f"following {self.config.namespace} (time gap {self.config.time_gap:g} s, offset {self.config.offset:g} m): "
            f"{s.poses} poses accepted (refused: {refused}), {s.commands} commands ({s.commands_refused} refused), "
            f"{s.undecodable} undecodable, {s.references} references built ({s.references_refused} refused)"
        )

    # -- the thread -----------------------------------------------------------

    def _say(self, message: str) -> None:
        with self._lock:
            if len(self._events) < 64:
                self._events.append(message)

    def _run(self) -> None:
        next_update = time.monotonic()
        while not self._stop.wait(POLL):
            try:
                self._take()
                now = time.monotonic()
                if now >= next_update:
                    next_update = max(next_update + UPDATE, now)
                    self._update(now)
            except Exception as e:  # noqa: BLE001 - the thread must outlive any one bad sample
                self._say(f"follower: {type(e).__name__}: {' '.join(str(e).split())[:200]}")

    def _take(self) -> None:
        now, wall = time.monotonic(), time.time()
        accepted = None
        for data, info in raw_take.take_raw(self._pose_reader, 256):
            source = info.publication_handle & ((1 << 64) - 1)
            if self.gate.is_foreign(source):
                continue
            try:
                sample = msgs.PoseStamped.deserialize(data)
                p, o = sample.pose.position, sample.pose.orientation
                stamp, x, y = sample.header.stamp.to_seconds(), float(p.x), float(p.y)
                q = (float(o.x), float(o.y), float(o.z), float(o.w))
            except Exception:  # noqa: BLE001 - any decoder failure is a bad sample
                self.stats.undecodable += 1
                continue
            screened = self.gate.screen(stamp, x, y, q, wall, source)
            if screened is None:
                if self.gate.kind in (self.gate.CHOOSING, self.gate.SEVERAL):
                    continue
                with self._lock:
                    self._refused = self.gate.reason
                if self.gate.kind != self._last_refusal:
                    self._last_refusal = self.gate.kind
                    self._say(f"followed robot {self.config.namespace}: {self.gate.reason}")
                continue
            self._last_refusal = ""
            self.stats.poses += 1
            accepted = now - (wall - screened.stamp)  # its stamp on the monotonic clock
            pose = (accepted, screened.x, screened.y, screened.theta)
            if self._first is None:
                self._first = accepted
            elif len(self._poses) == 1 and self._poses[0][0] == self._first and accepted > self._first:
                moved = math.hypot(pose[1] - self._poses[0][1], pose[2] - self._poses[0][2]) / (accepted - self._first)
                self._at_rest_first = moved < REST
            self._creep.append(creep(self._creep[-1], self._poses[-1], pose) if self._poses else 0.0)
            self._poses.append(pose)
            with self._lock:
                self._refused = None
        for message in self.gate.events:
            self._say(f"followed robot {self.config.namespace}: {message}")
        self.gate.events.clear()
        if accepted is not None:
            with self._lock:
                self._newest = accepted
        self._take_commands(now, wall)
        # Kept: from t − τ − HISTORY on (f's time), at least the newest two.
        horizon = now - self.config.time_gap - HISTORY - 1.0
        while len(self._poses) > 2 and self._poses[0][0] < horizon:
            self._poses.popleft()
            self._creep.popleft()

    def _take_commands(self, now: float, wall: float) -> None:
        for data, info in raw_take.take_raw(self._delay_reader, 4):
            source = info.publication_handle & ((1 << 64) - 1)
            try:
                value = float(Float64.deserialize(data).data)
            except Exception:  # noqa: BLE001
                self.stats.undecodable += 1
                continue
            if self._delay_source is not None and source != self._delay_source:
                continue
            if not (math.isfinite(value) and 0.0 <= value <= MAX_DELAY):
                self._say(f"followed robot {self.config.namespace}: input delay {value!r} s refused (a number in [0, {MAX_DELAY:g}] s)")
                continue
            self._delay_source = source
            if value != self.delay:
                self._say(f"followed robot {self.config.namespace}: its commands act {value:.3f} s after their stamps")
            self.delay = value
        for data, info in raw_take.take_raw(self._command_reader, 256):
            source = info.publication_handle & ((1 << 64) - 1)
            if self._command_source is not None and source != self._command_source:
                self.stats.commands_refused += 1
                continue
            try:
                sample = msgs.TwistStamped.deserialize(data)
                stamp, v, w = sample.header.stamp.to_seconds(), float(sample.twist.linear.x), float(sample.twist.angular.z)
            except Exception:  # noqa: BLE001
                self.stats.undecodable += 1
                continue
            sent = now - (wall - stamp)  # its stamp on the monotonic clock
            last = self._commands[-1][0] if self._commands else -math.inf
            if not (
                all(math.isfinite(c) for c in (stamp, v, w))
                and abs(v) <= self.gate.max_pose_speed
                and abs(w) <= MAX_TURN_RATE
                and stamp - wall <= self.max_clock_skew
                and sent >= last
            ):
                self.stats.commands_refused += 1
                continue
            self._command_source = source
            self.stats.commands += 1
            self._commands.append((sent, v, w))

    def _path(self, now: float) -> tuple[list[tuple[float, float, float, float]], float, float]:
        """f's path (monotonic s, x, y, θ), how far it is known (s) and how
        much of it is dead-reckoned (s)."""
        points: list[tuple[float, float, float, float]] = []
        for p, c in zip(self._poses, self._creep, strict=True):
            if not points or p[0] - points[-1][0] >= SAMPLE_STEP - 1e-9:
                points.append(_crept(c, p))
        if self._at_rest_first:
            # f stood still when its first pose came: it stood there before
            # (as a platoon starts), creeping as the rest does.
            s0, x0, y0, th0 = self._poses[0]
            c0 = self._creep[0]
            span = max(0.0, s0 - (now - self.config.time_gap - HISTORY - 1.0))
            n = math.ceil(span / SAMPLE_STEP)
            before = [_crept(c0 - CREEP * k * SAMPLE_STEP, (s0 - k * SAMPLE_STEP, x0, y0, th0)) for k in range(n, 0, -1)]
            points = before + points
        c, raw = self._creep[-1], self._poses[-1]
        newest = _crept(c, raw)
        if points[-1] != newest:
            if newest[0] - points[-1][0] < 0.5 * SAMPLE_STEP and len(points) > 1:
                points[-1] = newest
            else:
                points.append(newest)
        known = newest[0]
        dead = 0.0
        commands = list(self._commands)
        if self.delay is not None and commands:
            until = commands[-1][0] + self.delay
            tail = dead_reckon(raw, commands, self.delay, until, SAMPLE_STEP)
            if tail:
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
            (s0, x0, y0, th0), (s1, x1, y1, th1) = self._poses[-2], raw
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

    def _update(self, now: float) -> None:
        t0, h, scenario = self._context()
        if t0 is None or len(self._poses) < 2:
            return
        from delaytrack._core import prepare_reference
        from delaytrack.scenario import ScenarioError

        points, known, dead = self._path(now)
        tau, d = self.config.time_gap, self.config.offset
        t = [s - t0 + tau for s, _, _, _ in points]
        x = [px - d * math.sin(th) for _, px, _, th in points]
        y = [py + d * math.cos(th) for _, _, py, th in points]
        try:
            prepared = prepare_reference(scenario, {"kind": "samples", "t": t, "x": x, "y": y})
        except (ScenarioError, ValueError) as e:
            self.stats.references_refused += 1
            self._say(f"followed robot {self.config.namespace}: reference not built ({' '.join(str(e).split())[:200]})")
            return
        # The span the tick may read before the next reference (a spline's
        # end, beyond it, bends as ends do).
        start = now - t0 + h
        end = min(known - t0 + tau, start + USED)
        if end > start:
            peak_v, v_at, peak_w, w_at = prepared.peaks(start, end, 0.005)
            for what, peak, at, limit, unit in (
                ("vd", peak_v, v_at, self.max_linear_speed, "m/s"),
                ("|ωd|", peak_w, w_at, self.max_angular_speed, "rad/s"),
            ):
                if not peak <= limit:
                    self.stats.references_refused += 1
                    self._say(
                        f"followed robot {self.config.namespace}: reference refused: its peak {what} = {peak:.4g} {unit} "
                        f"at t = {at:.3f} s exceeds the robot's limit of {limit:g} {unit}"
                    )
                    return
        self.stats.references += 1
        with self._lock:
            first = -math.inf if self._at_rest_first or self._first is None else self._first - t0
            self._ready = FollowReference(prepared, known - t0, first, len(points), dead)


def log_reference(log: Any, tracker: Any, t: float, h: float, wall0_ns: int, frame: str, now_ns: int) -> None:
    """The reference the law acts on at the tick of reference time ``t``,
    ξd_i(t + h) (h, s, on the control grid, as the tracker reads it), on
    :data:`FOLLOW_REFERENCE_TOPIC`, stamped with the ROS time it is for
    (``t0_wall + t + h``)."""
    period = tracker.control_period
    ahead = round(h / period) * period
    x, y, th = tracker.reference(t + ahead)
    stamp_ns = wall0_ns + round((t + ahead) * 1e9)
    header = msgs.Header(stamp=msgs.Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=frame)
    pose = msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(th))
    log.write(FOLLOW_REFERENCE_TOPIC, msgs.PoseStamped(header=header, pose=pose), now_ns)
