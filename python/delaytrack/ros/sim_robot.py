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

A command older than ``cmd_timeout`` (default 0.5 s, like the robot's own
watchdog) is replaced by zero. Any finite command is clamped to the limits
before the truncation (1e307 and subnormals included; :func:`command_for`);
a command with a value that is not finite, or a sample that fails to
decode, stops the robot (zero) and is counted; the counts are printed at
exit.
"""

from __future__ import annotations

import collections
import math
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any

from delaytrack.ros import msgs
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


class SimRobot:
    """The simulated robot; :meth:`run` blocks until stopped or the duration ends."""

    def __init__(self, config: RobotConfig):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.config = config
        self.pose = list(config.initial_pose)
        self._dp = DomainParticipant(domain_id())
        self._cmd_reader = DataReader(self._dp, Topic(self._dp, dds_topic_name(config.cmd_topic), msgs.Twist), qos=COMMAND_QOS)
        self._pose_writer = DataWriter(self._dp, Topic(self._dp, dds_topic_name(config.pose_topic), msgs.PoseStamped), qos=SENSOR_QOS)
        self._odom_writer = DataWriter(self._dp, Topic(self._dp, dds_topic_name(config.odom_topic), msgs.Odometry), qos=SENSOR_QOS)
        self._pending: collections.deque[tuple[float, float, float]] = collections.deque()
        self._command = (0.0, 0.0)
        self._command_time = -math.inf
        #: Commands obeyed, commands not finite (zero instead), samples that did not decode.
        self.commands = self.nonfinite_commands = self.undecodable = 0
        self._physics = None
        if config.plant == "mujoco":
            from delaytrack.mujoco_plant import MujocoRobot
            from delaytrack.scenario import Plant

            # The firmware's truncation and clamp are applied here already.
            self._physics = MujocoRobot(pose=config.initial_pose, timestep=0.001, firmware=Plant())
        elif config.plant != "kinematic":
            raise ValueError(f"plant must be kinematic or mujoco, not {config.plant!r}")
        self.stop_event = threading.Event()

    def _poll_commands(self, now: float) -> None:
        try:
            samples = self._cmd_reader.take(N=100)
        except Exception:  # noqa: BLE001 - a sample that does not decode is dropped (with its batch)
            self.undecodable += 1
            samples = []
        for sample in samples:
            if isinstance(sample, msgs.Twist):
                self._pending.append((now + self.config.network_delay, float(sample.linear.x), float(sample.angular.z)))
        while self._pending and self._pending[0][0] <= now:
            _, v, w = self._pending.popleft()
            command = command_for(v, w)
            if command is None:
                self.nonfinite_commands += 1
                command = (0.0, 0.0)
            else:
                self.commands += 1
            self._command = command
            self._command_time = now

    def _publish(self, wall: float, pose: bool, odom: bool) -> None:
        x, y, th = self.pose
        header = msgs.Header(stamp=msgs.Time.from_seconds(wall), frame_id=self.config.frame_id)
        p = msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(th))
        if pose:
            self._pose_writer.write(msgs.PoseStamped(header=header, pose=p))
        if odom:
            v, w = self._command
            self._odom_writer.write(
                msgs.Odometry(
                    header=msgs.Header(stamp=header.stamp, frame_id="odom"),
                    child_frame_id="base_footprint",
                    pose=msgs.PoseWithCovariance(pose=p),
                    twist=msgs.TwistWithCovariance(twist=msgs.twist(v, w)),
                )
            )

    def run(self) -> None:
        dt = 0.001
        start = time.monotonic()
        next_tick = start
        pose_every = max(1, round(1.0 / (self.config.pose_rate * dt)))
        odom_every = max(1, round(1.0 / (self.config.odom_rate * dt)))
        k = 0
        while not self.stop_event.is_set():
            now = time.monotonic()
            if self.config.duration is not None and now - start >= self.config.duration:
                break
            self._poll_commands(now)
            v, w = self._command if now - self._command_time <= self.config.cmd_timeout else (0.0, 0.0)
            if self._physics is not None:
                self._physics.command(v, w)
                self._physics.step(dt)
                self.pose = list(self._physics.pose())
            else:
                # One exact step of (1) under a held command (arc of a circle).
                x, y, th = self.pose
                if abs(w) > 1e-12:
                    x += v / w * (math.sin(th + w * dt) - math.sin(th))
                    y -= v / w * (math.cos(th + w * dt) - math.cos(th))
                else:
                    x += v * dt * math.cos(th)
                    y += v * dt * math.sin(th)
                self.pose = [x, y, th + w * dt]
            if k % pose_every == 0 or k % odom_every == 0:
                self._publish(time.time(), k % pose_every == 0, k % odom_every == 0)
            k += 1
            next_tick += dt
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:
                next_tick = time.monotonic()  # fell behind: do not try to catch up

    def close(self) -> None:
        self.stop_event.set()


def main(config: RobotConfig) -> int:
    robot = SimRobot(config)

    def stop(signum: int, frame: Any) -> None:  # noqa: ARG001 - signal API
        robot.close()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    robot.run()
    print(f"delaytrack sim-robot: {robot.commands} commands, {robot.nonfinite_commands} not finite (zero), {robot.undecodable} undecodable")
    return 0
