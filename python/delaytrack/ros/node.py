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
monotonic clock since then (the reference clock: ``--reference`` files and
the tracker are timed on it). Pose stamps are only compared with each other;
a path's stamps (ROS time) are mapped onto the reference clock through the
wall clock, ``t = stamp − now_wall + now_ref``.

Reference. The scenario's ``[reference]``, or the one ``--reference`` gives
(:func:`load_reference`), until a path arrives on ``/delaytrack/reference``
(nav_msgs/Path: a reliable, transient-local reader, so a path published
before the node starts still arrives, and a volatile one for publishers
with ROS 2's default QoS; a path both take is used once). A command computed at t acts
at t + h, so an accepted path takes effect from ``max(first stamp, t + h)``
and the tracker blends its reference into it over :data:`PATH_BLEND` s
(:func:`reference_from_path` says how a path becomes a reference and when
one is refused; a refused path leaves the reference as it was, a path
equal to the one being followed is ignored).

Viewers. Every second the next 10 s of the reference goes out on
``/delaytrack/reference_path`` (nav_msgs/Path, transient local) and every
tick the chain's prediction of the pose at t + h on
``/delaytrack/predicted_pose`` (geometry_msgs/PoseStamped), both in the
frame of the received poses, so RViz and Foxglove draw them as they are.
"""

from __future__ import annotations

import collections
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from delaytrack.ros import msgs
from delaytrack.ros.topics import (
    COMMAND_QOS,
    PATH_QOS,
    PATH_TOPIC,
    PATH_VOLATILE_QOS,
    PREDICTED_POSE_TOPIC,
    REFERENCE_PATH_TOPIC,
    SENSOR_QOS,
    STATE_QOS,
    dds_topic_name,
    domain_id,
)
from delaytrack.scenario import WAFFLE_PI, Scenario, ScenarioError, scenario_error
from delaytrack.textfile import MAX_CSV_BYTES, InputFileError, read_text, read_toml

if TYPE_CHECKING:
    from delaytrack._core import Tracker


#: Time over which the tracker's reference moves into a new path, s.
PATH_BLEND = 1.0
#: Length, spacing and period of the reference published for viewers, s.
PREVIEW_LENGTH, PREVIEW_STEP, PREVIEW_PERIOD = 10.0, 0.1, 1.0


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
    #: Cruise speed of a path with zero stamps when the scenario's reference
    #: is not a waypoints one (whose ``speed`` is used), m/s.
    path_speed: float = 0.15
    max_linear_speed: float = _firmware_limit(WAFFLE_PI.max_linear_speed)
    max_angular_speed: float = _firmware_limit(WAFFLE_PI.max_angular_speed)

    def __post_init__(self) -> None:
        if self.pose_type not in ("pose", "odom"):
            raise ValueError(f"--pose-type must be pose or odom, not {self.pose_type!r}")
        for name in ("rate", "pose_timeout", "path_speed", "max_linear_speed", "max_angular_speed"):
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


def load_reference(path: Path) -> dict[str, Any]:
    """The reference ``--reference`` names, as a ``[reference]`` table.

    ``path`` is a CSV of ``t, x, y`` (s, m, m; a ``.csv`` file; a header row
    and ``#`` comments allowed), which becomes the ``samples`` kind (a spline
    through the rows, at rest at the last one after it), or a TOML file
    holding a ``[reference]`` table (a whole scenario file, whose other
    sections are ignored, or that table alone). A relative ``path`` of the
    ``file`` kind is made absolute against the directory of ``path``. The
    times are the node's reference clock (t = 0 at the first valid pose).
    The core checks the table when the scenario takes it.

    Raises
    ------
    ScenarioError
        The file cannot be read, is neither, or a row is malformed; the
        message begins with the file's name.
    """
    name = str(path)
    if path.suffix.lower() == ".csv":
        return _csv_reference(name, read_text(path, "reference file", MAX_CSV_BYTES))
    try:  # size, nesting and encoding checked before parsing
        doc = read_toml(path, "reference file")
    except InputFileError as e:
        if "not valid TOML" not in e.problem:
            raise
        raise InputFileError(path, f"{e.problem}; a CSV of t,x,y must end in .csv") from None
    table = doc.get("reference", doc if "kind" in doc else None)
    if not isinstance(table, dict):
        raise scenario_error(name, "no [reference] table")
    table = dict(table)
    if table.get("kind") == "file" and isinstance(table.get("path"), str) and not os.path.isabs(table["path"]):
        table["path"] = os.path.abspath(os.path.join(path.parent, table["path"]))
    return table


def with_reference(scenario: Scenario, table: Mapping[str, Any]) -> Scenario:
    """``scenario`` with ``table`` as its ``[reference]``.

    ``simulate`` needs the reference to last ``simulation.duration + h``; a
    node runs until stopped and has no use for that key, and a timed
    reference (``samples``, ``file``) rests at its last point after its
    last sample. So a timed reference that ends sooner shortens
    ``simulation.duration`` to fit (whole steps), and nothing else changes.

    Raises
    ------
    ScenarioError
        The core refuses the table (the message names the key).
    """
    changes: dict[str, Any] = {"reference": dict(table)}
    end = _reference_end(table)
    if end is not None and scenario.duration + scenario.delay > end:
        steps = math.floor((end - scenario.delay) / scenario.step + 1e-9)
        if steps >= 1:
            changes["duration"] = steps * scenario.step
    return scenario.with_(**changes)


def _reference_end(table: Mapping[str, Any]) -> float | None:
    """The last sample's time of a timed reference (s), or None."""
    t = table.get("t")
    if table.get("kind") == "samples" and isinstance(t, (list, tuple)) and t and isinstance(t[-1], (int, float)):
        return float(t[-1])
    if table.get("kind") == "file" and isinstance(table.get("path"), str):
        try:
            path = Path(table["path"])
            return float(_csv_reference(str(path), read_text(path, "reference file", MAX_CSV_BYTES))["t"][-1])
        except ScenarioError:
            return None  # the core reads the file and says what is wrong
    return None


def _csv_reference(name: str, text: str) -> dict[str, Any]:
    rows: list[tuple[float, float, float]] = []
    header = False
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != 3:
            raise scenario_error(name, f"line {number}: expected 3 columns t,x,y, not {len(cells)}")
        try:
            t, x, y = (float(c) for c in cells)
        except ValueError:
            if rows or header:
                raise scenario_error(name, f"line {number}: {line.strip()!r} is not three numbers") from None
            header = True  # the first row may name the columns
            continue
        if not all(math.isfinite(v) for v in (t, x, y)):
            raise scenario_error(name, f"line {number}: {line.strip()!r} is not finite")
        if rows and t <= rows[-1][0]:
            raise scenario_error(name, f"line {number}: t = {t:g} s is not after the row before (t = {rows[-1][0]:g} s)")
        rows.append((t, x, y))
    if len(rows) < 2:
        raise scenario_error(name, f"needs at least 2 rows of t,x,y, has {len(rows)}")
    return {"kind": "samples", "t": [r[0] for r in rows], "x": [r[1] for r in rows], "y": [r[2] for r in rows]}


class PathRefused(ValueError):
    """A nav_msgs/Path that cannot be a reference (the message says why)."""


def reference_from_path(
    path: msgs.Path,
    now: float,
    clock: Callable[[float], float],
    delay: float,
    timing: Mapping[str, Any],
    frame: str | None = None,
) -> tuple[dict[str, Any], float]:
    """The reference a path received at ``now`` stands for, and the time it
    takes effect (both on the reference clock, s).

    A command computed at ``now`` acts at ``now + delay`` (h of (3)), the
    earliest a new reference can take effect. Stamps all zero: the points
    timed as ``waypoints`` (``timing``: ``speed`` and optionally ``accel``),
    from rest at ``now + delay``. Otherwise each stamp (ROS time, s; mapped
    by ``clock``) is its point's time: the ``samples`` kind, effective from
    ``max(first stamp, now + delay)`` and at rest at its last point after
    its last stamp. Orientations are not used: the heading is the path's
    tangent.

    Raises
    ------
    PathRefused
        Fewer than 2 poses, a value not finite, stamps zero and not, stamps
        not increasing, a path that ended before ``now``, or a frame other
        than ``frame`` (the poses', when both are named).
    """
    poses = list(path.poses)
    if len(poses) < 2:
        raise PathRefused(f"{len(poses)} poses (at least 2)")
    if frame and path.header.frame_id and path.header.frame_id != frame:
        raise PathRefused(f"frame {path.header.frame_id!r}, but the poses are in {frame!r}")
    for k, p in enumerate(poses):
        q, o = p.pose.position, p.pose.orientation
        if not all(math.isfinite(v) for v in (q.x, q.y, q.z, o.x, o.y, o.z, o.w)):
            raise PathRefused(f"pose {k} is not finite")
    points = [[p.pose.position.x, p.pose.position.y] for p in poses]
    stamps = [p.header.stamp.to_seconds() for p in poses]
    if all(s == 0.0 for s in stamps):
        start = now + delay
        return {"kind": "waypoints", "points": points, **timing, "closed": False, "start": start}, start
    if any(s == 0.0 for s in stamps):
        raise PathRefused("some stamps are zero and some not (all zero: the node times the path; none: the stamps do)")
    for k in range(1, len(stamps)):
        if stamps[k] <= stamps[k - 1]:
            raise PathRefused(f"stamp of pose {k} ({stamps[k]:.6f} s) is not after pose {k - 1}'s ({stamps[k - 1]:.6f} s)")
    t = [clock(s) for s in stamps]
    if t[-1] <= now:
        raise PathRefused(f"stamps in the past: the path ended {now - t[-1]:.3f} s before it arrived")
    start = max(t[0], now + delay)
    return {"kind": "samples", "t": t, "x": [p[0] for p in points], "y": [p[1] for p in points]}, start


@dataclass
class Stats:
    poses: int = 0
    invalid_poses: int = 0
    commands: int = 0
    stops: int = 0
    paths_accepted: int = 0
    paths_refused: int = 0
    #: Paths equal to the one being followed, ignored.
    paths_repeated: int = 0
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
        path_topic = Topic(self._dp, dds_topic_name(PATH_TOPIC), msgs.Path)
        self._path_readers = [DataReader(self._dp, path_topic, qos=qos) for qos in (PATH_QOS, PATH_VOLATILE_QOS)]
        self._seen_paths: collections.deque[tuple[int, int]] = collections.deque(maxlen=64)
        self._following: tuple[Any, ...] | None = None  # the accepted path's frame, stamps and points
        preview_topic = Topic(self._dp, dds_topic_name(REFERENCE_PATH_TOPIC), msgs.Path)
        self._preview_writer = DataWriter(self._dp, preview_topic, qos=PATH_QOS)
        predicted_topic = Topic(self._dp, dds_topic_name(PREDICTED_POSE_TOPIC), msgs.PoseStamped)
        self._predicted_writer = DataWriter(self._dp, predicted_topic, qos=STATE_QOS)
        self._timing = self._path_timing(config)
        self.log = FlightLog(config.log) if config.log else None
        self.stats = Stats()
        self.stop_event = threading.Event()
        self._queue: collections.deque[tuple[float, float, float, float]] = collections.deque()
        self._t0: float | None = None
        self._last_stamp = -math.inf
        self._last_valid_arrival = -math.inf
        self._latest: tuple[float, tuple[float, float, float]] | None = None
        self._stopped_for: str | None = "waiting for the first pose"
        self._frame = ""  # the received poses' frame
        self._next_preview = 0.0

    @staticmethod
    def _path_timing(config: NodeConfig) -> dict[str, Any]:
        """How a path with zero stamps is timed: the scenario's waypoints
        speed and acceleration, or ``path_speed``."""
        table = config.scenario.document().get("reference", {})
        if table.get("kind") == "waypoints":
            return {k: table[k] for k in ("speed", "accel") if k in table}
        return {"speed": config.path_speed}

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
            self._frame = header.frame_id
            self._latest = (stamp, xyz)
            problem = None
        return problem

    def _clock(self, stamp: float) -> float:
        """A ROS time (s) on the reference clock (s)."""
        assert self._t0 is not None
        now = time.monotonic()
        return stamp - time.time() + (now - self._t0)

    def _take_paths(self) -> list[msgs.Path]:
        """The paths that arrived, in the order they were sent; one that
        both readers took (a transient-local writer) once."""
        fresh: list[tuple[int, msgs.Path]] = []
        for reader in self._path_readers:
            for sample in reader.take(N=10):
                if not isinstance(sample, msgs.Path):
                    continue
                info = cast(Any, sample).sample_info  # set by cyclonedds on each sample taken
                key = (info.publication_handle, info.source_timestamp)
                if key not in self._seen_paths:
                    self._seen_paths.append(key)
                    fresh.append((info.source_timestamp, sample))
        return [sample for _, sample in sorted(fresh, key=lambda pair: pair[0])]

    def _read_paths(self, t: float) -> None:
        """Takes the paths that arrived; each accepted one becomes the reference."""
        for sample in self._take_paths():
            # A publisher that repeats its path (a latched topic republished,
            # `ros2 topic pub` at its rate) must not restart it from rest.
            same = (
                sample.header.frame_id,
                *((p.header.stamp.sec, p.header.stamp.nanosec, p.pose.position.x, p.pose.position.y) for p in sample.poses),
            )
            if same == self._following:
                self.stats.paths_repeated += 1
                continue
            try:
                ref, start = reference_from_path(sample, t, self._clock, self.config.scenario.delay, self._timing, self._frame)
                self.tracker.set_reference(ref, start, PATH_BLEND)
            except (PathRefused, ScenarioError) as e:
                self.stats.paths_refused += 1
                message = f"path refused: {e}"
                print(f"delaytrack node: {message}", file=sys.stderr, flush=True)
                self._event(message)
                continue
            self.stats.paths_accepted += 1
            self._following = same
            self._event(f"path accepted: {len(sample.poses)} poses ({ref['kind']}), from t = {start:.3f} s")

    def _predicted_pose(self) -> tuple[float, float, float]:
        """The chain's prediction of the world pose at t + h (x, y, θ)."""
        x, y, th = self.tracker.predicted_pose
        return x, y, th

    def _stamped(self, stamp: float, x: float, y: float, theta: float) -> msgs.PoseStamped:
        header = msgs.Header(stamp=msgs.Time.from_seconds(stamp), frame_id=self._frame)
        return msgs.PoseStamped(header=header, pose=msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(theta)))

    def _publish_preview(self, t: float, wall: float) -> None:
        """The next :data:`PREVIEW_LENGTH` s of the reference, for viewers."""
        n = round(PREVIEW_LENGTH / PREVIEW_STEP)
        stamps, xs, ys, poses = [], [], [], []
        for k in range(n + 1):
            x, y, th = self.tracker.reference(t + k * PREVIEW_STEP)
            stamps.append(wall + k * PREVIEW_STEP)
            xs.append(x)
            ys.append(y)
            poses.append(self._stamped(stamps[-1], x, y, th))
        header = msgs.Header(stamp=msgs.Time.from_seconds(wall), frame_id=self._frame)
        self._preview_writer.write(msgs.Path(header=header, poses=poses))
        if self.log:
            self.log.write("/reference_path", t=t, stamp=stamps, x=xs, y=ys)

    def _tick(self) -> None:
        arrival, wall = time.monotonic(), time.time()
        self._control(arrival, wall)
        if self._t0 is not None and arrival - self._t0 >= self._next_preview:
            t = arrival - self._t0
            self._next_preview = max(self._next_preview + PREVIEW_PERIOD, t)
            self._publish_preview(t, wall)

    def _control(self, arrival: float, wall: float) -> None:
        problem = self._read_poses(arrival)
        if self._t0 is not None:
            self._read_paths(arrival - self._t0)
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
        predicted = self._predicted_pose()
        self._log_state(t, pose, predicted)
        self._queue.append((arrival + self.config.inject_delay, v, w, stamp))
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now + 1e-6:
            _, qv, qw, qstamp = self._queue.popleft()
            self._publish(qv, qw, "track")
            if self.config.inject_delay == 0.0:
                self.stats.latencies.append(time.time() - qstamp)
                self.stats.compute.append(time.monotonic() - arrival)
        # For viewers, after the command: the pose the law acted on, at the
        # ROS time it is predicted for.
        h = self.config.scenario.delay
        self._predicted_writer.write(self._stamped(wall + h, *predicted))
        if self.log:
            self.log.write("/predicted_pose", t=t, stamp=wall + h, x=predicted[0], y=predicted[1], theta=predicted[2])

    def _log_state(self, t: float, pose: tuple[float, float, float], predicted: tuple[float, float, float]) -> None:
        if not self.log:
            return
        x, y, th = predicted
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
    print(f"reference paths: {stats.paths_accepted} accepted, {stats.paths_refused} refused, {stats.paths_repeated} repeats ignored")
    if stats.latencies:
        lat = sorted(stats.latencies)
        median, p99 = lat[len(lat) // 2], lat[min(len(lat) - 1, int(0.99 * len(lat)))]
        print(f"latency pose stamp -> cmd_vel: median {median * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms over {len(lat)} commands")
        comp = sorted(stats.compute)
        comp_p99 = comp[min(len(comp) - 1, int(0.99 * len(comp)))]
        print(f"tick compute (poses taken -> cmd_vel): median {comp[len(comp) // 2] * 1e3:.3f} ms, p99 {comp_p99 * 1e3:.3f} ms")
    return 0
