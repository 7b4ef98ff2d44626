"""``delaytrack sim-robot --robot NAME,DELAY,X,Y,THETA ...``: several simulated
robots in one process, each in a namespace of its own (docs/platoon.md, "In
the node").

Each robot is the simulated Turtlebot3 of :mod:`delaytrack.ros.sim_robot`
(its :class:`~delaytrack.ros.sim_robot.RobotModel`: the firmware's
truncation and limits, the command delay, the lag, the pose noise), on the
sim-robot's topics put in its namespace: ``/NAME/cmd_vel``,
``/NAME/vrpn_mocap/turtlebot3/pose``, ``/NAME/odom`` by default (a relative
topic option goes under each robot's namespace, an absolute one would be
shared and is refused). Its delay is its own network delay, its start pose
its own; the other options (noise, lag, plant, delay changes) apply to
every robot, the noise seeded per robot (``seed + k`` for the k-th).

All robots step together at 1 kHz on one clock, each pose stamped with the
instant it holds, as the single robot does. ``--truth FILE.csv`` writes,
at the pose rate, each robot's true pose and the velocities it moved with
over the step before: ``robot,t,x,y,theta,v,omega`` (t the pose's stamp,
s since the epoch; m, m, rad; m/s, rad/s), the truth a platoon's errors are
computed from.

Each robot warns on its own while no command comes for it, as the single
robot does (:class:`~delaytrack.ros.sim_robot.CommandWatch`), the line
beginning with its namespace; the Twist-like topics named leave out the
fleet's other robots' command topics.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from delaytrack.ros import msgs
from delaytrack.ros.console import Console
from delaytrack.ros.graph import Graph, did_you_mean_command
from delaytrack.ros.namespace import check_namespace, expand_topic
from delaytrack.ros.security import participant_qos
from delaytrack.ros.sim_robot import MAX_CATCH_UP, CommandWatch, RobotConfig, RobotModel, open_graph, publish_state
from delaytrack.ros.topics import COMMAND_QOS, SENSOR_QOS, dds_topic_name, domain_id

#: The most robots one process simulates.
MAX_ROBOTS = 32


class FleetError(ValueError):
    """A ``--robot`` refused (the message names it and the rule)."""


@dataclass(frozen=True)
class FleetRobot:
    """One robot of the fleet: its namespace (fully qualified), its command
    delay (s) and its start pose (m, m, rad)."""

    namespace: str
    delay: float
    pose: tuple[float, float, float]


def parse_robot(text: str) -> FleetRobot:
    """``NAME,DELAY,X,Y,THETA``: a namespace (ROS's rules), a delay ≥ 0 (s),
    three finite numbers; :class:`FleetError` otherwise."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 5:
        raise FleetError(f"--robot {text!r}: expected NAME,DELAY,X,Y,THETA")
    try:
        name = check_namespace(parts[0], "--robot")
    except ValueError as e:
        raise FleetError(str(e)) from None
    if name == "/":
        raise FleetError(f"--robot {text!r}: a robot of a fleet needs a namespace of its own, not the root")
    try:
        numbers = [float(p) for p in parts[1:]]
    except ValueError:
        raise FleetError(f"--robot {text!r}: DELAY,X,Y,THETA must be numbers") from None
    if not all(math.isfinite(v) for v in numbers) or numbers[0] < 0:
        raise FleetError(f"--robot {text!r}: DELAY must be a finite number >= 0 (s) and X,Y,THETA finite")
    return FleetRobot(name, numbers[0], (numbers[1], numbers[2], numbers[3]))


def robot_configs(base: RobotConfig, robots: list[FleetRobot], topics: tuple[str, str, str]) -> list[RobotConfig]:
    """Each robot's :class:`RobotConfig`: ``base`` with its delay, start pose,
    seed, and ``topics`` (pose, odometry, commands, relative names) in its
    namespace.

    Raises
    ------
    FleetError
        No robot, more than :data:`MAX_ROBOTS`, two in one namespace, or an
        absolute topic (every robot would share it).
    """
    if not robots:
        raise FleetError("a fleet needs at least one --robot")
    if len(robots) > MAX_ROBOTS:
        raise FleetError(f"{len(robots)} robots, more than the {MAX_ROBOTS} one process simulates")
    names = [r.namespace for r in robots]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise FleetError(f"--robot: two robots in namespace {twice[0]}")
    for topic in topics:
        if topic.startswith(("/", "~")):
            raise FleetError(f"with --robot the topics must be relative (each robot's in its namespace), not {topic}")
    out = []
    for k, r in enumerate(robots):
        pose, odom, cmd = (expand_topic(t, r.namespace) for t in topics)
        out.append(
            dataclasses.replace(
                base, network_delay=r.delay, initial_pose=r.pose, pose_topic=pose, odom_topic=odom, cmd_topic=cmd, seed=base.seed + k
            )
        )
    return out


class _Unit:
    """One robot of the fleet on DDS: its model, its reader and writers."""

    def __init__(
        self, name: str, config: RobotConfig, participant: Any, console: Console | None = None, hint: Callable[[_Unit], str] | None = None
    ):
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.name = name
        self.config = config
        self.model = RobotModel(config)
        self.cmd_reader = DataReader(participant, Topic(participant, dds_topic_name(config.cmd_topic), msgs.Twist), qos=COMMAND_QOS)
        self.pose_writer = DataWriter(participant, Topic(participant, dds_topic_name(config.pose_topic), msgs.PoseStamped), qos=SENSOR_QOS)
        self.odom_writer = DataWriter(participant, Topic(participant, dds_topic_name(config.odom_topic), msgs.Odometry), qos=SENSOR_QOS)
        self.undecodable = 0
        #: The warning while no command comes (``hint`` of this robot ends it: :meth:`SimFleet.hint`).
        self.watch = CommandWatch(config.cmd_topic, console, None if hint is None else lambda: hint(self), who=f"{name}: ")
        self.physics: Any = None
        if config.plant == "mujoco":
            from delaytrack.mujoco_plant import MujocoRobot
            from delaytrack.scenario import Plant

            self.physics = MujocoRobot(pose=config.initial_pose, timestep=0.001, firmware=Plant())
        elif config.plant != "kinematic":
            raise ValueError(f"plant must be kinematic or mujoco, not {config.plant!r}")

    def poll(self, now: float) -> None:
        try:
            samples = self.cmd_reader.take(N=100)
        except Exception:  # noqa: BLE001 - a sample that does not decode is dropped (with its batch)
            self.undecodable += 1
            samples = []
        for sample in samples:
            if isinstance(sample, msgs.Twist):
                self.model.receive(now, float(sample.linear.x), float(sample.angular.z))
                self.watch.received(now)

    def step(self, t: float, dt: float) -> None:
        model = self.model
        model.deliver(t)
        velocity = model.actuate(model.command(t), dt)
        if self.physics is not None:
            self.physics.command(*velocity)
            self.physics.step(dt)
            model.pose = list(self.physics.pose())
        else:
            model.move(*velocity, dt)

    def publish(self, wall: float, pose: bool, odom: bool) -> None:
        publish_state(self.model, self.config.frame_id, self.pose_writer if pose else None, self.odom_writer if odom else None, wall)


class SimFleet:
    """The fleet; :meth:`run` blocks until stopped or the duration ends."""

    def __init__(self, configs: list[RobotConfig], names: list[str], truth: Path | None = None):
        from cyclonedds.domain import DomainParticipant

        self.configs = configs
        self._dp = DomainParticipant(domain_id(), qos=participant_qos())
        #: stderr, written by a thread of its own (a step never waits for it).
        self.console = Console("delaytrack sim-robot: ")
        quiet = any(c.quiet for c in configs)
        self.graph: Graph | None = None if quiet else open_graph(self._dp)
        watch_console = None if quiet else self.console
        self.units = [_Unit(name, c, self._dp, watch_console, self.hint) for name, c in zip(names, configs, strict=True)]
        self.truth = truth
        self.stop_event = threading.Event()

    def hint(self, unit: _Unit) -> str:
        """The end of ``unit``'s warning while no command comes for it: what
        the DDS graph holds, the other robots' command topics left out."""
        if self.graph is None:
            return "the DDS graph cannot be read"
        self.graph.poll()
        matched = len(unit.cmd_reader.get_matched_publications())
        others = [u.config.cmd_topic for u in self.units if u is not unit]
        return did_you_mean_command(unit.config.cmd_topic, self.graph.command_like(), matched, option="", exclude=others)

    def run(self) -> None:
        """Steps every robot at 1 kHz on the monotonic clock until stopped,
        as :meth:`delaytrack.ros.sim_robot.SimRobot.run` steps one."""
        dt = 0.001
        base = self.configs[0]
        start, wall_start = time.monotonic(), time.time()
        for u in self.units:
            u.model.start = start
            u.watch.start(start)
        pose_every = max(1, round(1.0 / (base.pose_rate * dt)))
        odom_every = max(1, round(1.0 / (base.odom_rate * dt)))
        out: TextIO | None = None
        if self.truth is not None:
            out = self.truth.open("w", encoding="utf-8")
            out.write("robot,t,x,y,theta,v,omega\n")
        k = 0
        try:
            while not self.stop_event.is_set():
                t = start + k * dt
                if base.duration is not None and t - start >= base.duration:
                    break
                now = time.monotonic()
                for u in self.units:
                    u.poll(now)
                    u.watch.check(now)
                    u.step(t, dt)
                k += 1
                pose, odom = k % pose_every == 0, k % odom_every == 0
                if pose or odom:
                    wall = wall_start + k * dt
                    for u in self.units:
                        u.publish(wall, pose, odom)
                        if out is not None and pose:
                            x, y, th = u.model.pose
                            v, w = u.model.velocity
                            out.write(f"{u.name},{wall:.6f},{x!r},{y!r},{th!r},{v!r},{w!r}\n")
                late = time.monotonic() - (start + k * dt)
                if late < 0:
                    time.sleep(-late)
                elif late > MAX_CATCH_UP:
                    k += int(late / dt)
        finally:
            if out is not None:
                out.close()

    def close(self) -> None:
        self.stop_event.set()


def main(configs: list[RobotConfig], names: list[str], truth: Path | None = None) -> int:
    fleet = SimFleet(configs, names, truth)

    def stop(signum: int, frame: Any) -> None:  # noqa: ARG001 - signal API
        fleet.close()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        fleet.run()
    finally:
        fleet.console.close()
    for u in fleet.units:
        m = u.model
        counts = f"{m.commands} commands, {m.nonfinite_commands} not finite (zero), {u.undecodable} undecodable"
        print(f"delaytrack sim-robot {u.name}: {counts}")
    return 0
