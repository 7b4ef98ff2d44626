"""``delaytrack node``: the delay-compensated tracker as a ROS 2 node over DDS.

The paper's experiment (§V): motion-capture poses in, ``cmd_vel`` out, a
delay injected in software. Each control tick (``--rate`` Hz) the node takes
the newest pose, feeds it to the discrete :class:`delaytrack.Tracker`
(the chain (10)–(12) and the law (37)), clamps the command to the robot's
limits and, after the injected delay (``--inject-delay``, a FIFO of
commands), publishes it.

Safety. The node publishes zero velocity, logs why and drops the queued
commands when

- no valid pose has arrived for ``pose_timeout`` (default 0.2 s);
- a pose is not finite;
- a pose is stamped earlier than the one before it.

It resumes when valid poses return, re-initialising the tracker from the
measured pose (its command history no longer matches what the wheels got).
SIGINT or SIGTERM: zero velocity, log closed, exit 0.

Clock. The reference starts (t = 0) at the first valid pose; t is the node's
monotonic clock since then. Pose stamps are only compared with each other.
"""

from __future__ import annotations

import collections
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from delaytrack.ros import msgs
from delaytrack.ros.topics import COMMAND_QOS, SENSOR_QOS, dds_topic_name, domain_id
from delaytrack.scenario import WAFFLE_PI, Scenario

if TYPE_CHECKING:
    from delaytrack._core import Tracker


def _firmware_limit(value: float | None) -> float:
    """A speed limit of the Waffle Pi's firmware (:data:`WAFFLE_PI` sets both)."""
    if value is None:
        raise ValueError("WAFFLE_PI has no speed limit")
    return value


@dataclass
class NodeConfig:
    """Parameters of the node (see the README's table)."""

    scenario: Scenario
    pose_topic: str = "/vrpn_mocap/turtlebot3/pose"
    pose_type: str = "pose"  # "pose": PoseStamped; "odom": nav_msgs/Odometry
    cmd_topic: str = "/cmd_vel"
    stamped: bool = False
    rate: float = 50.0
    inject_delay: float = 0.0
    log: Path | None = None
    duration: float | None = None
    pose_timeout: float = 0.2
    max_linear_speed: float = _firmware_limit(WAFFLE_PI.max_linear_speed)
    max_angular_speed: float = _firmware_limit(WAFFLE_PI.max_angular_speed)

    def __post_init__(self) -> None:
        if self.pose_type not in ("pose", "odom"):
            raise ValueError(f"--pose-type must be pose or odom, not {self.pose_type!r}")
        for name in ("rate", "pose_timeout", "max_linear_speed", "max_angular_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name.replace('_', '-')} must be a finite number > 0, not {value!r}")
        if not (math.isfinite(self.inject_delay) and self.inject_delay >= 0):
            raise ValueError(f"--inject-delay must be a finite number >= 0, not {self.inject_delay!r}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"--duration must be a finite number > 0, not {self.duration!r}")


def make_tracker(scenario: Scenario, period: float) -> Tracker:
    """The discrete tracker for ``scenario`` at control period ``period`` (s)."""
    from delaytrack import Tracker

    return Tracker(scenario, period)


@dataclass
class Stats:
    poses: int = 0
    invalid_poses: int = 0
    commands: int = 0
    stops: int = 0
    #: Age of the pose a command was computed from when it was published, s.
    latencies: list[float] = field(default_factory=list)
    #: Time from the tick's start (poses taken) to publication, s.
    compute: list[float] = field(default_factory=list)


class ControllerNode:
    """The node; :meth:`run` blocks until stopped or the duration ends."""

    def __init__(self, config: NodeConfig):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from delaytrack.ros.log import FlightLog

        self.config = config
        self.period = 1.0 / config.rate
        self.tracker = make_tracker(config.scenario, self.period)
        self._dp = DomainParticipant(domain_id())
        pose_type = msgs.PoseStamped if config.pose_type == "pose" else msgs.Odometry
        self._pose_reader = DataReader(self._dp, Topic(self._dp, dds_topic_name(config.pose_topic), pose_type), qos=SENSOR_QOS)
        cmd_type = msgs.TwistStamped if config.stamped else msgs.Twist
        self._cmd_writer = DataWriter(self._dp, Topic(self._dp, dds_topic_name(config.cmd_topic), cmd_type), qos=COMMAND_QOS)
        self.log = FlightLog(config.log) if config.log else None
        self.stats = Stats()
        self.stop_event = threading.Event()
        self._queue: collections.deque[tuple[float, float, float, float]] = collections.deque()
        self._t0: float | None = None
        self._last_stamp = -math.inf
        self._last_valid_arrival = -math.inf
        self._latest: tuple[float, tuple[float, float, float]] | None = None
        self._stopped_for: str | None = "waiting for the first pose"

    # -- helpers ------------------------------------------------------------

    def _now(self) -> float:
        return time.monotonic() - (self._t0 if self._t0 is not None else time.monotonic())

    def _event(self, message: str) -> None:
        if self.log:
            self.log.write("/event", t=self._now(), message=message)

    def _publish(self, v: float, omega: float, reason: str) -> None:
        twist = msgs.twist(v, omega)
        if self.config.stamped:
            header = msgs.Header(stamp=msgs.Time.from_seconds(time.time()), frame_id="base_link")
            self._cmd_writer.write(msgs.TwistStamped(header=header, twist=twist))
        else:
            self._cmd_writer.write(twist)
        self.stats.commands += 1
        if self.log:
            self.log.write("/cmd_vel", t=self._now(), v=v, omega=omega, reason=reason)

    def _stop(self, reason: str) -> None:
        """Zero velocity now, queue dropped; logged once per stop."""
        self._queue.clear()
        self._publish(0.0, 0.0, reason)
        if self._stopped_for != reason:
            self.stats.stops += 1
            self._event(f"stop: {reason}")
        self._stopped_for = reason

    def _read_poses(self, arrival: float) -> str | None:
        """Takes every pose that arrived; returns a stop reason or None."""
        problem = None
        for sample in self._pose_reader.take(N=1000):
            if isinstance(sample, msgs.Odometry):
                header, pose = sample.header, sample.pose.pose
            elif isinstance(sample, msgs.PoseStamped):
                header, pose = sample.header, sample.pose
            else:
                continue
            stamp = header.stamp.to_seconds()
            xyz = (pose.position.x, pose.position.y, msgs.yaw_from_quaternion(pose.orientation))
            finite = all(math.isfinite(c) for c in xyz) and all(
                math.isfinite(c) for c in (pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w)
            )
            valid = finite and stamp >= self._last_stamp
            self.stats.poses += 1
            if self.log:
                self.log.write("/pose", t=self._now(), stamp=stamp, x=xyz[0], y=xyz[1], theta=xyz[2], valid=valid)
            if not finite:
                self.stats.invalid_poses += 1
                problem = "non-finite pose"
                continue
            if stamp < self._last_stamp:
                self.stats.invalid_poses += 1
                problem = "pose older than the last one"
                continue
            self._last_stamp = stamp
            self._last_valid_arrival = arrival
            self._latest = (stamp, xyz)
            problem = None
        return problem

    def _tick(self) -> None:
        arrival = time.monotonic()
        problem = self._read_poses(arrival)
        if problem is not None:
            self._stop(problem)
            return
        if self._latest is None:
            return  # nothing seen yet: the robot is still
        if arrival - self._last_valid_arrival > self.config.pose_timeout:
            self._stop(f"no pose for {self.config.pose_timeout:g} s")
            return
        if self._t0 is None:
            self._t0 = arrival
            self._event("start: first valid pose")
        if self._stopped_for is not None:
            if self._stopped_for != "waiting for the first pose":
                self._event(f"resume after: {self._stopped_for}")
            self.tracker.reset()
            self._stopped_for = None
        stamp, pose = self._latest
        t = arrival - self._t0
        v, w = self.tracker.update(t, pose)
        if not (math.isfinite(v) and math.isfinite(w)):
            self._stop("non-finite command")
            return
        v = max(-self.config.max_linear_speed, min(self.config.max_linear_speed, v))
        w = max(-self.config.max_angular_speed, min(self.config.max_angular_speed, w))
        self._log_state(t, pose)
        self._queue.append((arrival + self.config.inject_delay, v, w, stamp))
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now + 1e-6:
            _, qv, qw, qstamp = self._queue.popleft()
            self._publish(qv, qw, "track")
            if self.config.inject_delay == 0.0:
                self.stats.latencies.append(time.time() - qstamp)
                self.stats.compute.append(time.monotonic() - arrival)

    def _log_state(self, t: float, pose: tuple[float, float, float]) -> None:
        if not self.log:
            return
        # The tracker's prediction is body frame (4); the log is world frame.
        xr, yr, th = self.tracker.prediction
        x, y = math.cos(th) * xr - math.sin(th) * yr, math.sin(th) * xr + math.cos(th) * yr
        self.log.write("/prediction", t=t, x=x, y=y, theta=th)
        xd, yd, thd = self.tracker.reference(t)
        e = self.tracker.tracking_error(t, pose)
        self.log.write("/tracking_error", t=t, e1=e[0], e2=e[1], e3=e[2], x_ref=xd, y_ref=yd, theta_ref=thd)

    # -- running ------------------------------------------------------------

    def run(self) -> Stats:
        start = time.monotonic()
        next_tick = start
        self._event("node up")
        try:
            while not self.stop_event.is_set():
                if self.config.duration is not None and time.monotonic() - start >= self.config.duration:
                    break
                self._tick()
                next_tick += self.period
                delay = next_tick - time.monotonic()
                if delay > 0:
                    self.stop_event.wait(delay)
                else:
                    next_tick = time.monotonic()
        finally:
            self.shutdown()
        return self.stats

    def shutdown(self) -> None:
        """Zero velocity and the log closed (idempotent)."""
        self._queue.clear()
        try:
            self._publish(0.0, 0.0, "shutdown")
        finally:
            if self.log:
                self._event("shutdown")
                self.log.close()
                self.log = None


def main(config: NodeConfig) -> int:
    node = ControllerNode(config)

    def stop(signum: int, frame: Any) -> None:  # noqa: ARG001 - signal API
        node.stop_event.set()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    stats = node.run()
    print(f"delaytrack node: {stats.poses} poses ({stats.invalid_poses} refused), {stats.commands} commands, {stats.stops} safety stops")
    if stats.latencies:
        lat = sorted(stats.latencies)
        median, p99 = lat[len(lat) // 2], lat[min(len(lat) - 1, int(0.99 * len(lat)))]
        print(f"latency pose stamp -> cmd_vel: median {median * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms over {len(lat)} commands")
        comp = sorted(stats.compute)
        comp_p99 = comp[min(len(comp) - 1, int(0.99 * len(comp)))]
        print(f"tick compute (poses taken -> cmd_vel): median {comp[len(comp) // 2] * 1e3:.3f} ms, p99 {comp_p99 * 1e3:.3f} ms")
    return 0
