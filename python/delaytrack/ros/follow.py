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
:data:`UPDATE` s (and at each newer pose or command of f while the
reference it built last would run out sooner:
:meth:`delaytrack.followed_motion.FollowedMotion.build_due`) a thread of its own builds
f's path and the follower's reference from them (:class:`delaytrack.followed_motion.FollowedMotion`,
shared with the sampled platoon), prepared off the tick (the GIL released),
and hands it to the tracker at the tick (``Tracker.set_prepared_reference``,
blended from t + h_i over :data:`BLEND` s, as a live path is).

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

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64

from delaytrack.followed_motion import UPDATE, FollowedMotion, FollowReference, ReferenceRefused, handover, not_known
from delaytrack.ros import msgs, raw_take
from delaytrack.ros.namespace import check_namespace, expand_topic
from delaytrack.ros.pose_gate import PoseGate

#: The node's own topics for its followers (private names: ``/NS/delaytrack/...``).
COMMAND_TOPIC = "/delaytrack/command"
INPUT_DELAY_TOPIC = "/delaytrack/input_delay"
#: The log's record of the reference the law acts on, ξd_i(t + h_i), each tick.
FOLLOW_REFERENCE_TOPIC = "/delaytrack/follow_reference"

#: How often the thread takes what arrived, s.
POLL = 0.02
#: The longest time gap, s (the poses kept grow with it).
MAX_TIME_GAP = 60.0
#: The largest |offset|, m.
MAX_OFFSET = 10.0
#: The largest delay a followed node may announce, s.
MAX_DELAY = 10.0
#: A command of a larger |ω| is refused, rad/s.
MAX_TURN_RATE = 100.0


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


@dataclass
class FollowStats:
    poses: int = 0
    commands: int = 0
    commands_refused: int = 0
    undecodable: int = 0
    references: int = 0
    references_refused: int = 0
    refused: collections.Counter[str] = field(default_factory=collections.Counter)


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
        # The thread's own: f's accepted poses (capture on the monotonic
        # clock), commands (sent) and delay.
        self.motion = FollowedMotion(config.time_gap, config.offset)
        self._command_source: int | None = None
        self._delay_source: int | None = None
        # Shared with the tick (under the lock).
        self._ready: FollowReference | None = None
        self._events: list[str] = []
        self._newest: float | None = None  # the newest accepted pose's capture (its stamp), monotonic clock
        self._refused: str | None = None  # the newest pose sample's refusal, until one is accepted
        #: The reference handed to the tracker, and whether one was.
        self.current: FollowReference | None = None
        self._last_refusal = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="delaytrack-follower", daemon=True)
        self._thread.start()

    @property
    def delay(self) -> float | None:
        """h_f, s: the delay from f's command's stamp to its action (None: not heard yet)."""
        return self.motion.delay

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
            hand_over(ready.reference, *handover(self.current, t, h))
            self.current = ready
        if last is None:
            return f"following {name}: no pose of it yet on {self.config.pose_topic}"
        if refused is not None:
            return f"followed robot {name}: {refused}"
        if arrival - last > self.pose_timeout:
            return f"followed robot {name}: no pose for {self.pose_timeout:g} s (its newest is {arrival - last:.3f} s old)"
        why = not_known(self.current, t, h, self.config.time_gap)
        if why is None:
            return None
        return f"{'following' if self.current is None else 'followed robot'} {name}: {why}"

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
                elif self._runs_short(now):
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
            self.motion.add_pose(accepted, screened.x, screened.y, screened.theta)
            with self._lock:
                self._refused = None
        for message in self.gate.events:
            self._say(f"followed robot {self.config.namespace}: {message}")
        self.gate.events.clear()
        if accepted is not None:
            with self._lock:
                self._newest = accepted
        self._take_commands(now, wall)
        self.motion.forget_before(now)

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
            if value != self.motion.delay:
                self._say(f"followed robot {self.config.namespace}: its commands act {value:.3f} s after their stamps")
            self.motion.delay = value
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
            last = self.motion.last_command_sent()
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
            self.motion.add_command(sent, v, w)

    def _runs_short(self, now: float) -> bool:
        """Whether the reference built last runs out before the next
        scheduled build and f's motion is known further now
        (:meth:`FollowedMotion.build_due`)."""
        t0, h, _ = self._context()
        return t0 is not None and self.motion.build_due(now, t0, h)

    def _update(self, now: float) -> None:
        t0, h, scenario = self._context()
        if t0 is None or len(self.motion.poses) < 2:
            return
        try:
            ready = self.motion.build(now, t0, h, scenario, self.max_linear_speed, self.max_angular_speed)
        except ReferenceRefused as e:
            self.stats.references_refused += 1
            self._say(f"followed robot {self.config.namespace}: {e}")
            return
        self.stats.references += 1
        with self._lock:
            self._ready = ready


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
