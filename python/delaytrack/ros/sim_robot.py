"""``delaytrack sim-robot``: a simulated Turtlebot3 Waffle Pi on ROS 2 topics.

It obeys ``cmd_vel`` (geometry_msgs/Twist, reliable) the way turtlebot3_node
does — the command is truncated to 0.01 m/s and 0.01 rad/s (it sends
``int32(v·100)``, ``int32(ω·100)`` to the wheel board) and limited to the
Waffle Pi's 0.26 m/s and 1.82 rad/s — after a configurable network delay,
integrates the kinematic unicycle (1) at 1 kHz — or, with ``plant =
"mujoco"``, steps the MuJoCo robot of :mod:`delaytrack.mujoco_plant` (mass,
inertia, torque-limited wheel servos) at 1 kHz — and publishes its pose as
geometry_msgs/PoseStamped at 100 Hz (best effort, as vrpn_mocap does) and
nav_msgs/Odometry at 20 Hz.

Options for identification tests (:class:`RobotConfig`):

* ``network_delay_changes``: ``(T, D)`` pairs; a command received ``T`` s
  or more after :meth:`SimRobot.run` starts is delayed by ``D`` s instead
  (the last change reached applies). A command already queued keeps its
  delivery time, and commands are obeyed in the order of their delivery
  times. So after a *decrease* by Δ the commands received after the change
  overtake those still queued: for Δ s both streams arrive interleaved
  (each command is obeyed when it arrives, an older one after a newer one
  included, as a robot without sequence numbers on a re-routed network
  does), after which only the new ones arrive. After an *increase* by Δ no
  command arrives for Δ s and the last one is held (zero once it is older
  than ``cmd_timeout``).
* ``pose_noise``: ``(σ_m, σ_rad)``, Gaussian noise on the published
  PoseStamped (each position coordinate, m, and the yaw, rad), as a motion
  capture system adds; seeded by ``seed``. The odometry is not noised.
* ``lag``: τ, s, a first-order actuator lag ``ẏ = (u − y)/τ`` on the body
  velocities (v, ω), as the simulator's ``plant.lag``: integrated exactly
  over each 1 kHz step (``y ← u + (y − u) e^{−Δt/τ}``) and the pose moved
  with the step's exact mean velocity. With ``plant = "mujoco"`` the lagged
  velocity is the servos' set point.

The simulated time is kept on the wall clock (a pause of the process is
made up at once) and each pose is stamped with the instant it holds. So
the truth for an identified delay, from a command's publication to the
motion at the pose's stamp, is the network delay plus 0 to 2 ms (the
command waits up to one 1 kHz step to be polled, and up to one more for
the step that delivers it), plus the loopback DDS latency (tens of µs).

A command older than ``cmd_timeout`` (default 0.5 s, like the robot's own
watchdog) is replaced by zero. Any finite command is clamped to the limits
before the truncation (1e307 and subnormals included; :func:`command_for`);
a command with a value that is not finite, or a sample that fails to
decode, stops the robot (zero) and is counted; the counts are printed at
exit.

While no command comes, :data:`WAITING_WARN` s after the start or after
the last one, it warns on stderr, and again every :data:`WAITING_WARN` s
while none comes (:class:`CommandWatch`): the topic and type it waits on
and the Twist-like topics the DDS graph holds
(:func:`delaytrack.ros.graph.did_you_mean_command`). The lines go through
the node's console writer (:class:`delaytrack.ros.console.Console`), so
a step never waits for stderr; ``quiet`` leaves them out.
"""

from __future__ import annotations

import heapq
import math
import random
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from delaytrack.ros import msgs
from delaytrack.ros.console import Console
from delaytrack.ros.graph import TWIST, Graph, did_you_mean_command
from delaytrack.ros.security import participant_qos
from delaytrack.ros.topics import COMMAND_QOS, SENSOR_QOS, dds_topic_name, domain_id
from delaytrack.scenario import WAFFLE_PI


def truncate_command(v: float, omega: float) -> tuple[float, float]:
    """The Waffle Pi's handling of a command: int32(x·100)/100 (truncation
    toward zero, as a C cast does), then its limits."""
    return WAFFLE_PI.received(v, omega)


def command_for(v: float, omega: float) -> tuple[float, float] | None:
    """What the robot does with ``cmd_vel`` (v, ω) (m/s, rad/s): clamped to
    the Waffle Pi's limits first (so no value reaches the int32 conversion
    out of its range), then :func:`truncate_command`; None when a value is
    not finite (the robot stops)."""
    if not (math.isfinite(v) and math.isfinite(omega)):
        return None
    lv, lw = WAFFLE_PI.max_linear_speed or 0.0, WAFFLE_PI.max_angular_speed or 0.0
    return truncate_command(max(-lv, min(lv, v)), max(-lw, min(lw, omega)))


@dataclass
class RobotConfig:
    initial_pose: tuple[float, float, float] = (0.7, -0.5, math.pi / 2)
    network_delay: float = 0.0
    pose_topic: str = "/vrpn_mocap/turtlebot3/pose"
    odom_topic: str = "/odom"
    cmd_topic: str = "/cmd_vel"
    pose_rate: float = 100.0
    odom_rate: float = 20.0
    cmd_timeout: float = 0.5
    duration: float | None = None
    frame_id: str = "world"
    plant: str = "kinematic"  # or "mujoco"
    #: (T, D) pairs, s: from T s after the start the network delay is D.
    network_delay_changes: tuple[tuple[float, float], ...] = ()
    #: (σ position m, σ yaw rad) of the published PoseStamped, or None.
    pose_noise: tuple[float, float] | None = None
    #: Actuator time constant τ, s, or None.
    lag: float | None = None
    seed: int = 0
    #: ``[HOST:]PORT`` to serve the true pose to Foxglove on (delaytrack.live_view), or None.
    foxglove: str | None = None
    #: No warning while no command comes.
    quiet: bool = False


class RobotModel:
    """The robot without DDS: the command queue, the firmware, the lag and
    the kinematics; times in s on any clock, ``start`` its origin.

    :meth:`receive` queues a command, :meth:`step` advances by ``dt``
    (delivering what is due first), :meth:`measured_pose` is the pose as
    the motion capture publishes it (noise included).
    """

    def __init__(self, config: RobotConfig, start: float = 0.0):
        for t, d in config.network_delay_changes:
            if not (math.isfinite(t) and t >= 0 and math.isfinite(d) and d >= 0):
                raise ValueError(f"network delay change must be T,D with finite T >= 0 and D >= 0 (s), not {t!r},{d!r}")
        if config.pose_noise is not None and not all(math.isfinite(x) and x >= 0 for x in config.pose_noise):
            raise ValueError(f"pose noise must be finite and >= 0, not {config.pose_noise!r}")
        if config.lag is not None and not (math.isfinite(config.lag) and config.lag > 0):
            raise ValueError(f"lag must be a finite number > 0 (s), not {config.lag!r}")
        self.config = config
        self.start = start
        self.pose = list(config.initial_pose)
        self._changes = sorted(config.network_delay_changes)
        # (delivery time, receipt order, v, ω): a heap, so that commands are
        # obeyed in the order of their delivery times (ties: as received).
        self._pending: list[tuple[float, int, float, float]] = []
        self._received = 0
        self._command = (0.0, 0.0)
        self._command_time = -math.inf
        #: The lag's state: the body velocities (v, ω) the robot moves with.
        self.velocity = (0.0, 0.0)
        self._rng = random.Random(config.seed)
        #: Commands obeyed, commands not finite (zero instead).
        self.commands = self.nonfinite_commands = 0

    def network_delay(self, now: float) -> float:
        """The delay (s) of a command received at ``now``."""
        delay = self.config.network_delay
        for t, d in self._changes:
            if now - self.start >= t:
                delay = d
        return delay

    def receive(self, now: float, v: float, omega: float) -> None:
        """Queue ``cmd_vel`` (v, ω) received at ``now``."""
        heapq.heappush(self._pending, (now + self.network_delay(now), self._received, v, omega))
        self._received += 1

    def deliver(self, now: float) -> None:
        """Obey, in delivery order, the commands due by ``now``."""
        while self._pending and self._pending[0][0] <= now:
            _, _, v, w = heapq.heappop(self._pending)
            command = command_for(v, w)
            if command is None:
                self.nonfinite_commands += 1
                command = (0.0, 0.0)
            else:
                self.commands += 1
            self._command = command
            self._command_time = now

    def command(self, now: float) -> tuple[float, float]:
        """The command in force at ``now`` (zero once older than ``cmd_timeout``)."""
        return self._command if now - self._command_time <= self.config.cmd_timeout else (0.0, 0.0)

    def actuate(self, u: tuple[float, float], dt: float) -> tuple[float, float]:
        """The body velocities over the next ``dt`` s under command ``u``:
        ``u`` itself without a lag; with one, the exact mean of
        ``ẏ = (u − y)/τ`` over the step, the state advanced exactly."""
        tau = self.config.lag
        if tau is None:
            self.velocity = u
            return u
        decay = math.exp(-dt / tau)
        mean = tau / dt * (1.0 - decay)
        (v0, w0), (uv, uw) = self.velocity, u
        self.velocity = (uv + (v0 - uv) * decay, uw + (w0 - uw) * decay)
        return (uv + (v0 - uv) * mean, uw + (w0 - uw) * mean)

    def move(self, v: float, w: float, dt: float) -> None:
        """One exact step of (1) at constant (v, ω) (an arc of a circle)."""
        x, y, th = self.pose
        if abs(w) > 1e-12:
            x += v / w * (math.sin(th + w * dt) - math.sin(th))
            y -= v / w * (math.cos(th + w * dt) - math.cos(th))
        else:
            x += v * dt * math.cos(th)
            y += v * dt * math.sin(th)
        self.pose = [x, y, th + w * dt]

    def step(self, now: float, dt: float) -> None:
        """Deliver what is due at ``now``, then move the kinematic robot ``dt`` s."""
        self.deliver(now)
        self.move(*self.actuate(self.command(now), dt), dt)

    def measured_pose(self) -> tuple[float, float, float]:
        """The pose as published on the pose topic: with ``pose_noise``,
        Gaussian noise on x, y (m) and the yaw (rad)."""
        x, y, th = self.pose
        if self.config.pose_noise is None:
            return (x, y, th)
        sp, sh = self.config.pose_noise
        gauss = self._rng.gauss
        return (x + gauss(0.0, sp), y + gauss(0.0, sp), th + gauss(0.0, sh))


#: The longest pause of the process, s, that :meth:`SimRobot.run` makes up
#: by running the missed steps at once.
MAX_CATCH_UP = 1.0
#: While no command has come for this long, s, the robot warns, and again
#: every this many seconds while none comes (as the node does for poses).
WAITING_WARN = 2.0


class CommandWatch:
    """The warning while no command comes on ``topic``, on ``console``
    (None: never). Times in s on the monotonic clock.

    :meth:`start` at the start of the run, :meth:`received` at each
    command, :meth:`check` at each step: it costs a comparison until
    :data:`WAITING_WARN` s have passed since the start or the last command,
    then writes the warning (``who`` begins it, the text ``hint`` returns
    ends it: the DDS graph's Twist-like topics) and again every
    :data:`WAITING_WARN` s while none comes.
    """

    def __init__(self, topic: str, console: Console | None, hint: Callable[[], str] | None = None, who: str = ""):
        self.topic = topic
        self._console = console
        self._hint = hint
        self._who = who
        self._start = 0.0
        self._last: float | None = None
        self._warn_at = math.inf
        #: Commands received, warnings written.
        self.received_count = self.warnings = 0

    def start(self, now: float) -> None:
        self._start = now
        self._warn_at = now + WAITING_WARN if self._console is not None else math.inf

    def received(self, now: float) -> None:
        self._last = now
        self.received_count += 1
        if self._console is not None:
            self._warn_at = now + WAITING_WARN

    def check(self, now: float) -> str | None:
        """The warning written at ``now``, if one was due."""
        if now < self._warn_at or self._console is None:
            return None
        self._warn_at = now + WAITING_WARN
        if self._last is None:
            since, which = self._start, "since the start"
        else:
            since, which = self._last, f"since the last one ({self.received_count} received)"
        hint = ""
        if self._hint is not None:
            try:
                hint = "; " + self._hint()
            except Exception as e:  # noqa: BLE001 - a hint must not stop the robot
                hint = f"; the DDS graph cannot be read ({type(e).__name__})"
        line = f"{self._who}NO COMMAND for {now - since:.0f} s on {self.topic} ({TWIST}) {which}{hint}"
        self._console.limited(f"no command {self._who}", line, now)
        self.warnings += 1
        return line


def open_graph(participant: Any) -> Graph | None:
    """The DDS graph of ``participant``; None where the binding has no built-in readers."""
    try:
        return Graph(participant)
    except Exception:  # noqa: BLE001 - a binding without built-in readers: no hints
        return None


class SimRobot:
    """The simulated robot; :meth:`run` blocks until stopped or the duration ends."""

    def __init__(self, config: RobotConfig):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.config = config
        self.model = RobotModel(config)
        # Before the participant: a port in use is refused with nothing on DDS yet.
        self.live = None
        if config.foxglove is not None:
            from delaytrack.live_view import LiveView

            self.live = LiveView(config.foxglove, name="delaytrack sim-robot", frame=config.frame_id)
        self._dp = DomainParticipant(domain_id(), qos=participant_qos())
        self._cmd_reader = DataReader(self._dp, Topic(self._dp, dds_topic_name(config.cmd_topic), msgs.Twist), qos=COMMAND_QOS)
        self._pose_writer = DataWriter(self._dp, Topic(self._dp, dds_topic_name(config.pose_topic), msgs.PoseStamped), qos=SENSOR_QOS)
        self._odom_writer = DataWriter(self._dp, Topic(self._dp, dds_topic_name(config.odom_topic), msgs.Odometry), qos=SENSOR_QOS)
        #: stderr, written by a thread of its own (a step never waits for it).
        self.console = Console("delaytrack sim-robot: ")
        self.graph = None if config.quiet else open_graph(self._dp)
        self.watch = CommandWatch(config.cmd_topic, None if config.quiet else self.console, self._hint)
        #: Samples that did not decode.
        self.undecodable = 0
        self._physics = None
        if config.plant == "mujoco":
            from delaytrack.mujoco_plant import MujocoRobot
            from delaytrack.scenario import Plant

            # The firmware's truncation and clamp are applied here already.
            self._physics = MujocoRobot(pose=config.initial_pose, timestep=0.001, firmware=Plant())
        elif config.plant != "kinematic":
            raise ValueError(f"plant must be kinematic or mujoco, not {config.plant!r}")
        self.stop_event = threading.Event()

    @property
    def pose(self) -> list[float]:
        """The true pose (x m, y m, θ rad)."""
        return self.model.pose

    @property
    def commands(self) -> int:
        return self.model.commands

    @property
    def nonfinite_commands(self) -> int:
        return self.model.nonfinite_commands

    def _hint(self) -> str:
        """The end of the warning while no command comes: what the DDS graph holds."""
        if self.graph is None:
            return "the DDS graph cannot be read"
        self.graph.poll()
        matched = len(self._cmd_reader.get_matched_publications())
        return did_you_mean_command(self.config.cmd_topic, self.graph.command_like(), matched)

    def _cmd_poll(self, now: float) -> None:
        """Queue the commands received by ``now`` (monotonic s)."""
        try:
            samples = self._cmd_reader.take(N=100)
        except Exception:  # noqa: BLE001 - a sample that does not decode is dropped (with its batch)
            self.undecodable += 1
            samples = []
        for sample in samples:
            if isinstance(sample, msgs.Twist):
                self.model.receive(now, float(sample.linear.x), float(sample.angular.z))
                self.watch.received(now)

    def _publish(self, wall: float, pose: bool, odom: bool) -> None:
        publish_state(self.model, self.config.frame_id, self._pose_writer if pose else None, self._odom_writer if odom else None, wall)

    def run(self) -> None:
        """Step at 1 kHz on the monotonic clock until stopped. The simulated
        time is kept on the wall clock: after a pause of the process (a
        loaded machine) the missed steps are run at once, so the robot
        never loses motion, and each pose is stamped with the instant it
        holds, not with when it was sent; a pause longer than
        :data:`MAX_CATCH_UP` is skipped instead (the robot stands still
        through it)."""
        dt = 0.001
        start, wall_start = time.monotonic(), time.time()
        self.model.start = start
        self.watch.start(start)
        pose_every = max(1, round(1.0 / (self.config.pose_rate * dt)))
        odom_every = max(1, round(1.0 / (self.config.odom_rate * dt)))
        k = 0
        while not self.stop_event.is_set():
            t = start + k * dt  # the simulated instant, on the monotonic clock
            if self.config.duration is not None and t - start >= self.config.duration:
                break
            # Commands are queued when received (now), obeyed from the step
            # whose instant reaches their delivery time.
            now = time.monotonic()
            self._cmd_poll(now)
            self.watch.check(now)
            self.model.deliver(t)
            velocity = self.model.actuate(self.model.command(t), dt)
            if self._physics is not None:
                self._physics.command(*velocity)
                self._physics.step(dt)
                self.model.pose = list(self._physics.pose())
            else:
                self.model.move(*velocity, dt)
            k += 1
            if k % pose_every == 0 or k % odom_every == 0:
                self._publish(wall_start + k * dt, k % pose_every == 0, k % odom_every == 0)
                if self.live is not None and k % pose_every == 0:
                    x, y, th = self.model.pose
                    self.live.robot(wall_start + k * dt, (x, y, th))
            late = time.monotonic() - (start + k * dt)
            if late < 0:
                time.sleep(-late)
            elif late > MAX_CATCH_UP:
                k += int(late / dt)  # too far behind: skip the pause
        if self.live is not None:
            self.live.close()

    def close(self) -> None:
        self.stop_event.set()


def main(config: RobotConfig) -> int:
    robot = SimRobot(config)

    def stop(signum: int, frame: Any) -> None:  # noqa: ARG001 - signal API
        robot.close()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        robot.run()
    finally:
        robot.console.close()
    print(f"delaytrack sim-robot: {robot.commands} commands, {robot.nonfinite_commands} not finite (zero), {robot.undecodable} undecodable")
    return 0


def publish_state(model: RobotModel, frame_id: str, pose_writer: Any, odom_writer: Any, wall: float) -> None:
    """Publishes a simulated robot's state stamped ``wall`` (s since the
    epoch): its measured pose as PoseStamped in ``frame_id`` on
    ``pose_writer`` and its true pose and velocity as Odometry on
    ``odom_writer``, each where the writer is not None (the pose and the
    odometry have rates of their own)."""
    header = msgs.Header(stamp=msgs.Time.from_seconds(wall), frame_id=frame_id)
    if pose_writer is not None:
        mx, my, mth = model.measured_pose()
        measured = msgs.Pose(position=msgs.Point(x=mx, y=my), orientation=msgs.quaternion_from_yaw(mth))
        pose_writer.write(msgs.PoseStamped(header=header, pose=measured))
    if odom_writer is not None:
        x, y, th = model.pose
        p = msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(th))
        v, w = model.velocity
        odom_writer.write(
            msgs.Odometry(
                header=msgs.Header(stamp=header.stamp, frame_id="odom"),
                child_frame_id="base_footprint",
                pose=msgs.PoseWithCovariance(pose=p),
                twist=msgs.TwistWithCovariance(twist=msgs.twist(v, w)),
            )
        )
