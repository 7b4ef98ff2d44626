"""``delaytrack node``: the delay-compensated tracker as a ROS 2 node over DDS.

The paper's experiment (§V): motion-capture poses in, ``cmd_vel`` out, a
delay injected in software. Each control tick (``--rate`` Hz) the node takes
the newest pose, feeds it to the discrete :class:`delaytrack.Tracker`
(the chain (10)–(12) and the law (37)), clamps the command to the robot's
limits and, after the injected delay (``--inject-delay``, a FIFO of
commands), publishes it.

Safety. Every pose sample is screened first
(:class:`delaytrack.ros.pose_gate.PoseGate`): one pose source (the first
writer; ``--any-pose-source`` turns this off), finite values, a unit
quaternion, inside ``--workspace``, a stamp at most ``--max-clock-skew``
ahead of the node's clock, not before the last accepted one and not older
than the chain's horizon (a source whose clock steps back or comes to lag
is followed again after a run of consistent samples), a speed below
``--max-pose-speed`` from the last accepted pose. A sample that fails to
decode is counted and dropped. The node publishes zero velocity, logs why
and drops the queued commands when

- the newest pose sample of a tick is refused;
- the poses do not move as the commands of the last moments ask
  (:mod:`delaytrack.ros.motion_check`: a frozen stream, a robot that does
  not obey); the stop holds until a pose moves;
- no valid pose has arrived for ``pose_timeout`` (default 0.2 s);
- the tracker returns its own zero (it accepted no pose for
  ``pose_timeout``, or refused the pose it was given);
- the tracker's state is not finite (it is reset and restarts from the
  next valid pose);
- a tick raises (counted; when every tick has failed for
  :data:`FAILING_FOR` s, the node exits with status 1).

It resumes after :data:`RESUME_TICKS` good ticks in a row, re-initialising
the tracker from the measured pose (its command history no longer matches
what the wheels got). A stop is its cause: the same cause with new numbers
is the same stop; a stop (and its resume) is logged at most once every
:data:`STOP_LOG_PERIOD` s, the rest counted. stderr is written by a thread
of its own (:mod:`delaytrack.ros.console`): a tick never waits for it.
A second publisher on the command topic is named on stderr and in the log
as soon as it is matched. Statistics live in rings of :data:`RING_SIZE`;
ticks missed (the loop a whole period late) and overruns are counted and
reported at exit and in the log. SIGINT or SIGTERM: zero velocity, log
closed, exit 0.

Clock. The reference starts (t = 0) at the first valid pose; t is the node's
monotonic clock since then (the reference clock: ``--reference`` files and
the tracker are timed on it). A pose reaches ``Tracker.update`` with its
capture time on that clock, its receipt less its age (the wall clock at
receipt less its stamp, 0 for a stamp ahead within the skew allowed), so
the tracker's rules for repeated, stale and future samples and its timeout
(``pose_timeout``) apply, counted in its ``stats``. A path's stamps (ROS
time) are mapped onto the reference clock through the wall clock,
``t = stamp − now_wall + now_ref``.

Reference. The scenario's ``[reference]``, or the one ``--reference`` gives
(:func:`delaytrack.reference_file.load_reference`), until a path arrives on ``/delaytrack/reference``
(nav_msgs/Path: a reliable, transient-local reader, so a path published
before the node starts still arrives, and a volatile one for publishers
with ROS 2's default QoS; a path both take is used once). A command computed at t acts
at t + h, so an accepted path takes effect from ``max(first stamp, t + h)``
and the tracker blends its reference into it over :data:`PATH_BLEND` s
(:mod:`delaytrack.ros.path_source` reads, screens and fits each path in a
thread of its own and says when one is refused: one path source, counts
and bytes judged before decoding, frames, the workspace, the robot's
limits, at most one path a second; a path starting farther than
``--max-path-jump`` from the robot is refused at the tick; a refused path
leaves the reference as it was, a path equal to the one being followed is
ignored).

Viewers. Every second the next 10 s of the reference goes out on
``/delaytrack/reference_path`` (nav_msgs/Path, transient local) and every
tick the chain's prediction of the pose at t + h on
``/delaytrack/predicted_pose`` (geometry_msgs/PoseStamped), both in the
frame of the received poses, so RViz and Foxglove draw them as they are.

Delay. Once a second a worker thread fits the loop's delay over the last
``--delay-window`` s (default 10) of published commands and accepted poses
(:mod:`delaytrack.ros.live_delay`); the estimate goes to ``/rosout`` and
``/delaytrack/delay_estimate``, a total off h by more than 10 % for 5 s is
warned about, and ``--adapt-delay`` rebuilds the tracker for a steady
estimate (:meth:`ControllerNode._rebuild`), never past ``--max-delay``
(twice the scenario's h by default) nor for poses older than
``--pose-timeout``, and undoes a chain that cannot run
(:meth:`ControllerNode._revert`).

Log (``--log FILE.mcap``): a rosbag2 MCAP (:class:`delaytrack.logs.bag.BagWriter`)
that ``ros2 bag play``, RViz and Foxglove replay and
:func:`delaytrack.logs.logdata.load_run` reads: the pose topic as received,
the command topic as published, ``/delaytrack/predicted_pose``,
``/delaytrack/reference_pose`` and ``/delaytrack/tracking_error`` (e1, e2,
e3 of eq. (34)) each tick, ``/delaytrack/reference_path`` each preview,
refused poses again on ``/delaytrack/refused_pose``, the delay estimates
on ``/delaytrack/delay_estimate``, and ``/rosout``
(rcl_interfaces/Log, name ``delaytrack``): the events, and before the
first command of each new reason a DEBUG line ``command reason: …``. The
scenario (TOML) and the command line are its metadata. Log times are the
wall clock at receipt or publication; the tick's messages are stamped with
the ROS time of the tick, ``t0_wall + t`` (t the reference clock, t0_wall
the wall clock at its origin: the ``start`` event's stamp). The file is
flushed from the tick every second, so a killed node loses at most its
last second.
"""

from __future__ import annotations

import collections
import json
import math
import re
import shlex
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from delaytrack.live_view import LiveView
from delaytrack.logs import logdata
from delaytrack.logs.bag import COMMAND_LINE, QOS_LATCHED, QOS_ROSOUT, QOS_SENSOR, SCENARIO, BagWriter
from delaytrack.ros import follow, graph, live_delay, motion_check, msgs, path_source, raw_take
from delaytrack.ros.console import Console
from delaytrack.ros.discovery import DISTROS, GraphPublisher, type_hash_qos
from delaytrack.ros.graph import Graph, did_you_mean
from delaytrack.ros.motion_check import MotionCheck
from delaytrack.ros.namespace import check_namespace, expand_topic
from delaytrack.ros.path_source import PathLimits, PathSource
from delaytrack.ros.pose_gate import PoseGate, Screened
from delaytrack.ros.raw_take import take_raw
from delaytrack.ros.security import participant_qos
from delaytrack.ros.topics import (
    COMMAND_QOS,
    MONITOR_QOS,
    PATH_QOS,
    PATH_TOPIC,
    PATH_VOLATILE_QOS,
    POSE_BATCH,
    POSE_READER_QOS,
    PREDICTED_POSE_TOPIC,
    REFERENCE_PATH_TOPIC,
    STATE_QOS,
    dds_topic_name,
    domain_id,
    ignore_foreign_type_information,
    limit_sample_size,
)
from delaytrack.scenario import WAFFLE_PI, Scenario, ScenarioError

if TYPE_CHECKING:
    from delaytrack._core import PreparedReference, Tracker


#: Highest control rate, Hz, and longest injected delay, s.
MAX_RATE, MAX_INJECT_DELAY = 1000.0, 10.0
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
    #: Topic names as ROS 2 takes them: relative ones are put under ``namespace``
    #: (:mod:`delaytrack.ros.namespace`); full names once the config is made.
    pose_topic: str = "vrpn_mocap/turtlebot3/pose"
    pose_type: str = "pose"  # "pose": PoseStamped; "odom": nav_msgs/Odometry
    cmd_topic: str = "cmd_vel"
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
    #: A pose stamped further ahead of the node's wall clock is refused, s.
    max_clock_skew: float = 0.5
    #: Poses further from the origin are refused, m.
    workspace: float = 100.0
    #: Poses implying a faster move from the last accepted one are refused, m/s.
    max_pose_speed: float = 5.0
    #: Accept poses from every writer, not only the first.
    any_pose_source: bool = False
    #: The live delay estimate's sliding window, s (None: no estimate).
    delay_window: float | None = 10.0
    #: Rebuild the tracker for the estimated delay once it is steady.
    adapt_delay: bool = False
    #: The largest delay --adapt-delay may build for, s (None: twice the scenario's h).
    max_delay: float | None = None
    #: Accept paths from every writer, not only the first one accepted.
    any_path_source: bool = False
    #: Paths with more poses, or more bytes, are refused before they are decoded.
    max_path_poses: int = path_source.MAX_POSES
    max_path_bytes: int = path_source.MAX_BYTES
    #: A path starting farther from the robot is refused, m.
    max_path_jump: float = path_source.MAX_JUMP
    #: The ROS 2 distribution whose graph layout the node publishes ("jazzy": Iron on; "humble").
    ros_distro: str = "jazzy"
    #: No status line once a second on stderr (warnings still).
    quiet: bool = False
    #: Stop when the poses do not move as the commands ask (:mod:`delaytrack.ros.motion_check`);
    #: off for a robot on blocks or a pose that is held still on purpose.
    motion_check: bool = True
    #: ``[HOST:]PORT`` to serve the run live to Foxglove on (:mod:`delaytrack.live_view`), or None.
    foxglove: str | None = None
    #: The node's namespace (``/`` the root): its relative and private topics go under it.
    namespace: str = "/"
    #: Follow the robot in this namespace (:mod:`delaytrack.ros.follow`), with a
    #: time gap (s), a lateral offset (m) and its pose topic (default: ``pose_topic``, relative, in its namespace).
    follow: str | None = None
    time_gap: float | None = None
    offset: float = 0.0
    follow_pose_topic: str | None = None

    def __post_init__(self) -> None:
        self.namespace = check_namespace(self.namespace)
        given = self.pose_topic
        self.pose_topic = expand_topic(given, self.namespace)
        self.cmd_topic = expand_topic(self.cmd_topic, self.namespace)
        self.following: follow.FollowConfig | None = None
        if self.follow is None and (self.time_gap is not None or self.offset != 0.0 or self.follow_pose_topic is not None):
            raise ValueError("--time-gap, --offset and --follow-pose-topic need --follow NAME")
        if self.follow is not None:
            if self.time_gap is None:
                raise ValueError(f"--follow {self.follow} needs --time-gap S (at least the input delay h = {self.scenario.delay:g} s)")
            self.following = follow.follow_config(
                self.follow, self.time_gap, self.offset, self.namespace, given, self.pose_topic, self.scenario.delay, self.follow_pose_topic
            )
            self.follow_pose_topic = self.following.pose_topic
        if self.ros_distro not in DISTROS:
            raise ValueError(f"--ros-distro must be one of {', '.join(DISTROS)}, not {self.ros_distro!r}")
        if self.pose_type not in ("pose", "odom"):
            raise ValueError(f"--pose-type must be pose or odom, not {self.pose_type!r}")
        positive = (
            "rate",
            "pose_timeout",
            "path_speed",
            "max_linear_speed",
            "max_angular_speed",
            "max_clock_skew",
            "workspace",
            "max_path_jump",
        )
        for name in (*positive, "max_pose_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name.replace('_', '-')} must be a finite number > 0, not {value!r}")
        # The tracker's histories and the delay FIFO grow with the rate and
        # the injected delay: both are bounded.
        if self.rate > MAX_RATE:
            raise ValueError(f"--rate must be at most {MAX_RATE:g} Hz, not {self.rate!r}")
        if not (math.isfinite(self.inject_delay) and 0 <= self.inject_delay <= MAX_INJECT_DELAY):
            raise ValueError(f"--inject-delay must be a number in [0, {MAX_INJECT_DELAY:g}] s, not {self.inject_delay!r}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"--duration must be a finite number > 0, not {self.duration!r}")
        if self.delay_window is not None and not (math.isfinite(self.delay_window) and 2.0 <= self.delay_window <= 120.0):
            raise ValueError(f"--delay-window must be a number in [2, 120] s, not {self.delay_window!r}")
        for name, most in (("max_path_poses", 1_000_000), ("max_path_bytes", 256_000_000)):
            value = getattr(self, name)
            if not (isinstance(value, int) and 2 <= value <= most):
                raise ValueError(f"--{name.replace('_', '-')} must be a whole number in [2, {most}], not {value!r}")
        if self.max_delay is not None and not (math.isfinite(self.max_delay) and self.scenario.delay <= self.max_delay <= 10.0):
            raise ValueError(f"--max-delay must be a number in [h, 10] s (h = {self.scenario.delay:g} s), not {self.max_delay!r}")
        if self.adapt_delay and self.delay_window is None:
            raise ValueError("--adapt-delay needs the live delay estimate (a --delay-window)")


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON's escapes are TOML's basic string's
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"{type(v).__name__} has no TOML form")


def _toml_key(k: Any) -> str:
    k = str(k)
    return k if _BARE_KEY.match(k) else json.dumps(k, ensure_ascii=False)


def scenario_toml(document: Mapping[str, Any]) -> str:
    """A scenario document (:meth:`Scenario.document`) as TOML text, the form
    ``--scenario`` reads: top-level values first, then one table per
    section (nested tables inline)."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in document.items() if not isinstance(v, Mapping)]
    for k, v in document.items():
        if isinstance(v, Mapping):
            lines += ["", f"[{_toml_key(k)}]"]
            lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def make_tracker(scenario: Scenario, period: float, timeout: float = 0.5) -> Tracker:
    """The discrete tracker for ``scenario`` at control period ``period`` (s),
    stopping after ``timeout`` s without an accepted pose."""
    from delaytrack import Tracker

    return Tracker(scenario, period, timeout=timeout)


#: Samples kept for the latency and tick-time statistics (the newest).
RING_SIZE = 4096
#: The node exits (status 1) when every tick has failed for this long, s.
FAILING_FOR = 1.0
#: The node's name in the ROS 2 graph (namespace "/").
NODE_NAME = "delaytrack"
#: While no pose has come, the node warns every this many seconds, s.
WAITING_WARN = 2.0
#: The status line's RMS tracking error is over this many seconds, s.
STATUS_RMS_WINDOW = 5.0
#: An adapted chain that stops the robot within this many seconds of taking
#: over is undone (:meth:`ControllerNode._revert`), s.
REVERT_WITHIN = 5.0
#: Bytes a sample may have beyond ``max_path_bytes`` before DDS drops it.
SAMPLE_MARGIN = 65_536
#: Good ticks in a row after a stop before the robot moves again.
RESUME_TICKS = 3
#: At most one stop (and its resume) is logged in this many seconds.
STOP_LOG_PERIOD = 1.0
#: A tracker rebuilt for a new delay runs beside the one in charge this
#: long, plus twice its delay, before it takes over, s.
WARM_UP = 2.0


class Ring:
    """The newest ``size`` values of a statistic, in a list allocated once."""

    def __init__(self, size: int = RING_SIZE):
        self._values = [0.0] * size
        #: Values appended in all (the ring holds the newest ``size``).
        self.count = 0

    def append(self, value: float) -> None:
        self._values[self.count % len(self._values)] = value
        self.count += 1

    def __len__(self) -> int:
        return min(self.count, len(self._values))

    def __bool__(self) -> bool:
        return self.count > 0

    def sorted(self) -> list[float]:
        return sorted(self._values[: len(self)])


def quantile(values: list[float], q: float) -> float:
    """The ``q`` quantile of sorted ``values`` (nearest rank)."""
    return values[min(len(values) - 1, int(q * len(values)))]


@dataclass
class Stats:
    poses: int = 0
    invalid_poses: int = 0
    #: Samples that failed to decode, dropped.
    undecodable: int = 0
    commands: int = 0
    stops: int = 0
    paths_accepted: int = 0
    paths_refused: int = 0
    #: Control ticks run, ticks that raised, ticks skipped because the loop
    #: fell a whole period behind, ticks that ended after the next one was due.
    ticks: int = 0
    tick_failures: int = 0
    #: Stops that came less than STOP_LOG_PERIOD after the last one logged (counted, not logged).
    stops_unlogged: int = 0
    missed_ticks: int = 0
    overruns: int = 0
    #: Other publishers matched on the command topic.
    cmd_publishers: int = 0
    #: Safety stops by cause (the reason up to its details in parentheses).
    stop_reasons: collections.Counter[str] = field(default_factory=collections.Counter)
    #: Age of the pose a command was computed from when it was published, s.
    latencies: Ring = field(default_factory=Ring)
    #: Time from the tick's start (poses taken) to publication, s.
    compute: Ring = field(default_factory=Ring)
    #: Duration of each tick, s.
    tick_time: Ring = field(default_factory=Ring)
    #: The tracker's counts (its ``stats``), summed over its resets.
    tracker: collections.Counter[str] = field(default_factory=collections.Counter)


_HANDLE_MASK = (1 << 64) - 1


def _handle(value: int) -> int:
    """A DDS instance handle as an unsigned 64-bit number (cyclonedds gives
    a writer's own handle signed and a sample's publication handle unsigned)."""
    return value & _HANDLE_MASK


_take_raw = take_raw


WAITING = "waiting for the first pose"


class ControllerNode:
    """The node; :meth:`run` blocks until stopped or the duration ends."""

    def __init__(self, config: NodeConfig):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.config = config
        #: stderr, written by a thread of its own (a tick never waits for it).
        self.console = Console("delaytrack node: ")
        self.period = 1.0 / config.rate
        #: The scenario the tracker runs (its delay changed by --adapt-delay).
        self.scenario = config.scenario
        self.tracker = make_tracker(config.scenario, self.period, config.pose_timeout)
        self.gate = PoseGate(
            config.max_clock_skew, config.workspace, config.max_pose_speed, config.any_pose_source, max_age=self.tracker.horizon
        )
        # A path over the byte cap is dropped by DDS itself, before the reader holds it.
        limit_sample_size(config.max_path_bytes + SAMPLE_MARGIN)
        # Other vendors' readers and writers matched by type name, as rmw_cyclonedds does.
        ignore_foreign_type_information()
        # Before the participant: a port in use is refused with nothing on DDS yet.
        self.live = None if config.foxglove is None else LiveView(config.foxglove, name="delaytrack node")
        self._dp = DomainParticipant(domain_id(), qos=participant_qos())
        self._pose_type: type[msgs.PoseStamped] | type[msgs.Odometry] = msgs.PoseStamped if config.pose_type == "pose" else msgs.Odometry
        pose_topic = Topic(self._dp, dds_topic_name(config.pose_topic), self._pose_type)
        self._pose_reader = DataReader(self._dp, pose_topic, qos=self._ros_qos(POSE_READER_QOS, self._pose_type))
        self._take_poses: Callable[[], list[tuple[bytes, Any]]] = lambda: _take_raw(self._pose_reader, POSE_BATCH)
        cmd_type = msgs.TwistStamped if config.stamped else msgs.Twist
        cmd_topic = Topic(self._dp, dds_topic_name(config.cmd_topic), cmd_type)
        self._cmd_writer = DataWriter(self._dp, cmd_topic, qos=self._ros_qos(COMMAND_QOS, cmd_type))
        # Only to see who else publishes commands (its samples are never taken).
        self._cmd_monitor = DataReader(self._dp, cmd_topic, qos=MONITOR_QOS)
        self._own_cmd_writer = _handle(self._cmd_writer.instance_handle)
        self._cmd_publishers: set[int] = set()
        self._watch_failed = False
        ns = config.namespace
        path_topic = Topic(self._dp, dds_topic_name(follow.own_topic(PATH_TOPIC, ns)), msgs.Path)
        self._path_readers = [DataReader(self._dp, path_topic, qos=self._ros_qos(q, msgs.Path)) for q in (PATH_QOS, PATH_VOLATILE_QOS)]
        preview_topic = Topic(self._dp, dds_topic_name(follow.own_topic(REFERENCE_PATH_TOPIC, ns)), msgs.Path)
        self._preview_writer = DataWriter(self._dp, preview_topic, qos=self._ros_qos(PATH_QOS, msgs.Path))
        predicted_topic = Topic(self._dp, dds_topic_name(follow.own_topic(PREDICTED_POSE_TOPIC, ns)), msgs.PoseStamped)
        self._predicted_writer = DataWriter(self._dp, predicted_topic, qos=self._ros_qos(STATE_QOS, msgs.PoseStamped))
        #: The commands sent and their delay, for followers (:mod:`delaytrack.ros.follow`).
        self._echo = follow.CommandEcho(
            self._dp, ns, self._ros_qos(COMMAND_QOS, msgs.TwistStamped), self._ros_qos(PATH_QOS, follow.Float64)
        )
        self._echo.delay(config.scenario.delay - config.inject_delay)
        self._timing = self._path_timing(config)
        limits = PathLimits(
            max_poses=config.max_path_poses,
            max_bytes=config.max_path_bytes,
            max_jump=config.max_path_jump,
            workspace=config.workspace,
            max_linear_speed=config.max_linear_speed,
            max_angular_speed=config.max_angular_speed,
            any_source=config.any_path_source,
        )
        # The console's status line and the warning while no pose comes.
        self._started = self._next_status = time.monotonic()
        self._next_waiting_warn = WAITING_WARN
        self._status_counts = (0, 0, 0)
        self._errors: collections.deque[tuple[float, float]] = collections.deque(maxlen=round(STATUS_RMS_WINDOW * config.rate) + 1)
        self._last_total: float | None = None
        self._pose_type_name = graph.ros_type(self._pose_type.__idl_typename__)
        try:
            self.graph: Graph | None = Graph(self._dp)
        except Exception:  # noqa: BLE001 - a binding without built-in readers: no hints
            self.graph = None
        #: The live path, read and fitted by a thread of its own (:mod:`delaytrack.ros.path_source`).
        self.paths = PathSource(self._take_path_samples, self._path_context, limits)
        self.log = self._open_log(config) if config.log else None
        self._reason_logged: str | None = None  # the reason of the last command logged
        self._wall0_ns = 0  # the wall clock (ns) at the reference clock's origin
        self.stats = Stats()
        self.stop_event = threading.Event()
        #: Why the node gave up (exit status 1), or None.
        self.failure: str | None = None
        # (due, v, ω, pose stamp, computed at): the injected delay's FIFO.
        self._queue: collections.deque[tuple[float, float, float, float, float]] = collections.deque()
        self._t0: float | None = None
        self._last_valid_arrival = -math.inf
        #: The newest accepted pose: its receipt (monotonic clock, s) and the gate's verdict.
        self._latest: tuple[float, Screened] | None = None
        self._stopped_for: str | None = WAITING
        self._good_ticks = 0  # good ticks in a row while stopped (resume after RESUME_TICKS)
        self._stop_logged_at = -math.inf  # when the last stop was logged (monotonic clock)
        self._stop_logged = True  # whether the stop in force was logged (its resume is logged too)
        #: Whether the poses move as the commands ask (a frozen stream, a robot that does not obey).
        self.motion = MotionCheck(config.scenario.delay)
        self._frozen_at: tuple[float, float, float] | None = None  # the pose a frozen stream held
        self._refusal_logged = ""  # the kind of refusal last written to /event
        self._tracker_seen: dict[str, int] = {}
        self._errors_named: set[str] = set()
        self._missed_logged = -math.inf
        self._tracker_summed = False
        self._frame = ""  # the received poses' frame
        self._next_preview = 0.0
        self._path_reference: tuple[PreparedReference, float] | None = None  # the accepted path and its start
        #: The tracker warming up for --adapt-delay: it, its scenario, when it takes over (s), why.
        self._warming: tuple[Tracker, Scenario, float, str] | None = None
        self._delay_setup(config, Topic, DataWriter)
        #: The robot this one follows (--follow), or None.
        self.follower: follow.Follower | None = None
        if config.following is not None:
            self.follower = follow.Follower(
                config.following,
                self._dp,
                self._ros_qos,
                lambda: (self._t0, self.scenario.delay, self.scenario),
                pose_timeout=config.pose_timeout,
                max_clock_skew=config.max_clock_skew,
                workspace=config.workspace,
                max_pose_speed=config.max_pose_speed,
                max_linear_speed=config.max_linear_speed,
                max_angular_speed=config.max_angular_speed,
            )
        self._publish_graph()

    def _delay_setup(self, config: NodeConfig, topic: Any, writer: Any) -> None:
        """The live delay estimate (:mod:`delaytrack.ros.live_delay`): its
        window, worker thread, monitor and topic; nothing without a window."""
        self.window: live_delay.DelayWindow | None = None
        self.monitor: live_delay.DelayMonitor | None = None
        self._estimator: live_delay.EstimatorThread | None = None
        self._next_estimate = math.inf
        self._no_estimate_logged = ""
        #: Estimate windows skipped because the last one was still being fitted.
        self.estimates_skipped = 0
        #: Tracker rebuilds (--adapt-delay): (t, old h, old n, new h, new n).
        self.rebuilds: list[tuple[float, float, int, float, int]] = []
        #: The largest delay --adapt-delay builds for, s.
        self.max_delay = config.max_delay if config.max_delay is not None else min(2.0 * config.scenario.delay, MAX_INJECT_DELAY)
        self._previous: tuple[Scenario, float] | None = None  # the design before the last adaptation, and when it handed over
        self._failed_delays: list[float] = []  # adapted delays whose chain could not run
        if config.delay_window is None:
            return
        h = config.scenario.delay
        max_delay = live_delay.max_delay_for(h)
        self.window = live_delay.DelayWindow(config.delay_window, max_delay)
        self.monitor = live_delay.DelayMonitor(h, self.period, adapt=config.adapt_delay)
        self._chains = live_delay.ChainCache(config.scenario, self.period)
        segment = min(5.0, config.delay_window / 2.0)
        self._estimator = live_delay.EstimatorThread(max_delay, segment, self._chains if config.adapt_delay else None)
        self._estimate_writer = writer(
            self._dp,
            topic(self._dp, dds_topic_name(follow.own_topic(live_delay.DELAY_ESTIMATE_TOPIC, config.namespace)), msgs.Vector3Stamped),
            qos=self._ros_qos(STATE_QOS, msgs.Vector3Stamped),
        )

    def _ros_qos(self, qos: Any, msg_type: type) -> Any:
        """``qos`` with the user data a ROS 2 endpoint of ``msg_type`` carries
        in the node's distribution (its type hash from Iron on)."""
        return qos + type_hash_qos(graph.ros_type(msg_type.__idl_typename__), self.config.ros_distro)  # type: ignore[attr-defined]

    def _publish_graph(self) -> None:
        """The node in ``ros_discovery_info`` (:mod:`delaytrack.ros.discovery`):
        its readers and writers (the watch on the command topic is not the node's)."""
        readers = [self._pose_reader, *self._path_readers, *(self.follower.readers if self.follower else [])]
        writers = [self._cmd_writer, self._preview_writer, self._predicted_writer, *self._echo.writers]
        if self.window is not None:
            writers.append(self._estimate_writer)
        try:
            self._graph_publisher = GraphPublisher(self._dp, self.config.ros_distro)
            self._graph_publisher.publish(self.config.namespace, NODE_NAME, readers, writers)
        except Exception as e:  # noqa: BLE001 - the graph is for tools: the node tracks without it
            self._warn(f"not in the ROS 2 graph: ros_discovery_info cannot be written ({type(e).__name__}: {e})")

    @staticmethod
    def _path_timing(config: NodeConfig) -> dict[str, Any]:
        """How a path with zero stamps is timed: the scenario's waypoints
        speed and acceleration, or ``path_speed``."""
        table = config.scenario.document().get("reference", {})
        if table.get("kind") == "waypoints":
            return {k: table[k] for k in ("speed", "accel") if k in table}
        return {"speed": config.path_speed}

    # -- helpers ------------------------------------------------------------

    def _open_log(self, config: NodeConfig) -> BagWriter:
        """The log's bag, its topics declared with the QoS they are published with."""
        assert config.log is not None
        command_line = " ".join(shlex.quote(a) for a in ["delaytrack", *sys.argv[1:]])
        bag = BagWriter(config.log, {SCENARIO: scenario_toml(config.scenario.document()), COMMAND_LINE: command_line})
        bag.add_topic(config.pose_topic, self._pose_type, QOS_SENSOR)
        bag.add_topic(config.cmd_topic, msgs.TwistStamped if config.stamped else msgs.Twist)
        for topic, kind in (
            (logdata.PREDICTED_POSE_TOPIC, msgs.PoseStamped),
            (logdata.REFERENCE_POSE_TOPIC, msgs.PoseStamped),
            (logdata.TRACKING_ERROR_TOPIC, msgs.Vector3Stamped),
        ):
            bag.add_topic(topic, kind)
        bag.add_topic(logdata.REFERENCE_PATH_TOPIC, msgs.Path, QOS_LATCHED)
        bag.add_topic(logdata.REFUSED_POSE_TOPIC, self._pose_type, QOS_SENSOR)
        bag.add_topic(logdata.ROSOUT, msgs.Log, QOS_ROSOUT)
        if config.following is not None:
            bag.add_topic(follow.FOLLOW_REFERENCE_TOPIC, msgs.PoseStamped)
        return bag

    def _rosout(self, level: int, message: str, now_ns: int | None = None) -> None:
        if self.log:
            now_ns = time.time_ns() if now_ns is None else now_ns
            stamp = msgs.Time(sec=now_ns // 1_000_000_000, nanosec=now_ns % 1_000_000_000)
            line = msgs.Log(stamp=stamp, level=level, name=logdata.NODE_NAME, msg=message, file="", function="", line=0)
            self.log.write(logdata.ROSOUT, line, now_ns)

    def _event(self, message: str, level: int = msgs.Log.INFO) -> None:
        self._rosout(level, message)
        if self.live is not None:
            self.live.log(level, message, time.time())

    def _warn(self, message: str, kind: str | None = None) -> None:
        """On stderr (through :attr:`console`, never waiting; at most one
        line a second of ``kind`` when given) and in the log."""
        if kind is None:
            self.console.say(message)
        else:
            self.console.limited(kind, message)
        self._event(message, msgs.Log.WARN)

    def _publish(self, v: float, omega: float, reason: str, computed: float | None = None) -> None:
        """Publishes (v, ω); ``computed``: when the tracker computed it
        (monotonic clock, s), for the live estimate's injected delay."""
        twist = msgs.twist(v, omega)
        self.motion.command(time.monotonic(), float(twist.linear.x), float(twist.angular.z))
        cmd: msgs.Twist | msgs.TwistStamped = twist
        if self.config.stamped:
            header = msgs.Header(stamp=msgs.Time.from_seconds(time.time()), frame_id="base_link")
            cmd = msgs.TwistStamped(header=header, twist=twist)
        self._cmd_writer.write(cmd)
        self._echo.sent(twist, time.time())
        self.stats.commands += 1
        if self.window is not None:
            now = time.monotonic()
            self.window.add_command(now, float(twist.linear.x), float(twist.angular.z), None if computed is None else now - computed)
        if self.log:
            now_ns = time.time_ns()
            if reason != self._reason_logged:
                # Same log time as the command, written before it: a reader
                # meets the reason first (load_run keeps equal times in order).
                self._rosout(msgs.Log.DEBUG, logdata.REASON_PREFIX + reason, now_ns)
                self._reason_logged = reason
            self.log.write(self.config.cmd_topic, cmd, now_ns)

    def _stop(self, reason: str) -> None:
        """Zero velocity now, queue dropped; counted once per stop, and
        logged (with its resume) at most once every :data:`STOP_LOG_PERIOD`
        s: a stop that comes sooner is counted in ``stats.stops_unlogged``."""
        self._queue.clear()
        self._publish(0.0, 0.0, reason)
        self._good_ticks = 0
        # A stop is its cause (the reason up to its details in parentheses):
        # the same cause with new numbers is the same stop, neither counted
        # nor logged again.
        cause = reason.split(" (")[0]
        running = self._stopped_for in (None, WAITING)
        if running or cause != cast(str, self._stopped_for).split(" (")[0]:
            if running:
                self.stats.stops += 1
                if cause in self.stats.stop_reasons or len(self.stats.stop_reasons) < 32:
                    self.stats.stop_reasons[cause] += 1
            now = time.monotonic()
            if now - self._stop_logged_at >= STOP_LOG_PERIOD:
                self._stop_logged_at, self._stop_logged = now, True
                self._event(f"stop: {reason}")
            elif running:
                self.stats.stops_unlogged += 1
                self._stop_logged = False
        self._stopped_for = reason

    def _read_poses(self, arrival: float, wall: float) -> str | None:
        """Takes every pose that arrived and screens it (:class:`PoseGate`);
        returns a stop reason (the newest sample refused) or None."""
        problem = None
        gate = self.gate
        for data, info in self._take_poses():
            source = _handle(info.publication_handle)
            if gate.is_foreign(source):
                continue
            try:
                sample = self._pose_type.deserialize(data)
                header = sample.header
                pose = sample.pose.pose if isinstance(sample, msgs.Odometry) else sample.pose
                stamp = header.stamp.to_seconds()
                p, o = pose.position, pose.orientation
                x, y, q = float(p.x), float(p.y), (float(o.x), float(o.y), float(o.z), float(o.w))
            except Exception as e:  # noqa: BLE001 - any decoder failure is a bad sample
                self.stats.undecodable += 1
                if self.stats.undecodable == 1:
                    self._warn(f"pose sample dropped: it does not decode ({type(e).__name__}: {e})")
                continue
            screened = gate.screen(stamp, x, y, q, wall, source)
            self.stats.poses += 1
            if self.log:
                now_ns = time.time_ns()
                self.log.write(self.config.pose_topic, sample, now_ns)
                if screened is None:
                    self.log.write(logdata.REFUSED_POSE_TOPIC, sample, now_ns)
            if screened is None:
                if gate.kind in (gate.CHOOSING, gate.SEVERAL):
                    continue  # nothing accepted yet: the robot is still
                self.stats.invalid_poses += 1
                problem = gate.reason
                if gate.kind != self._refusal_logged:
                    self._event(gate.reason)
                    self._refusal_logged = gate.kind
                continue
            self._refusal_logged = ""
            if self.window is not None:
                # Its capture on the monotonic clock: the receipt less its age.
                self.window.add_pose(arrival - screened.age, screened.x, screened.y, screened.theta)
            self._last_valid_arrival = arrival
            self.motion.pose(arrival, screened.x, screened.y, screened.theta)
            self._frame = header.frame_id
            self._latest = (arrival, screened)
            problem = None
        for message in gate.events:
            self._warn(message)
        gate.events.clear()
        return problem

    def _watch_cmd_publishers(self) -> None:
        """Names each other writer matched on the command topic, once."""
        try:
            matched = self._cmd_monitor.get_matched_publications()
        except Exception as e:  # noqa: BLE001 - a watch that fails must not stop the control
            if not self._watch_failed:
                self._watch_failed = True
                self._warn(f"cannot list the publishers on {self.config.cmd_topic} ({type(e).__name__}: {e})")
            return
        handles = {_handle(h) for h in matched} - {self._own_cmd_writer}
        for h in sorted(handles - self._cmd_publishers):
            self.stats.cmd_publishers += 1
            try:
                data = self._cmd_monitor.get_matched_publication_data(h)
                who = f" of participant {data.participant_key}" if data is not None else ""
            except Exception:  # noqa: BLE001 - only for the message
                who = ""
            self._warn(f"another publisher on {self.config.cmd_topic}: writer {h:#018x}{who}; the robot may obey it")
        for h in sorted(self._cmd_publishers - handles):
            self._event(f"the other publisher on {self.config.cmd_topic} is gone: writer {h:#018x}")
        self._cmd_publishers = handles

    def _tracker_counts(self) -> dict[str, int]:
        return dict(cast(Mapping[str, int], self.tracker.stats))

    def _reset_tracker(self) -> None:
        """The tracker back to its start (its counts kept in ``stats.tracker``);
        a tracker warming up for a new delay takes over now (both restart
        from the measured pose)."""
        if self._warming is not None:
            self._switch(time.monotonic() - (self._t0 or 0.0))
        self.stats.tracker.update(self._tracker_counts())
        self.tracker.reset()
        self._tracker_seen = {}

    def _clock(self, stamp: float) -> float:
        """A ROS time (s) on the reference clock (s)."""
        assert self._t0 is not None
        now = time.monotonic()
        return stamp - time.time() + (now - self._t0)

    def _take_path_samples(self) -> list[tuple[bytes, int, int]]:
        """The path samples that arrived, undecoded: (CDR, writer, source timestamp)."""
        return [
            (data, _handle(info.publication_handle), int(info.source_timestamp))
            for reader in self._path_readers
            for data, info in raw_take.take_raw(reader, 4)
        ]

    def _path_context(self) -> tuple[float | None, Callable[[float], float], float, Mapping[str, Any], str, Scenario]:
        """What a path is read against now (:class:`PathSource`)."""
        now = None if self._t0 is None else time.monotonic() - self._t0
        return now, self._clock, self.scenario.delay, self._timing, self._frame, self.scenario

    def _read_paths(self, t: float) -> None:
        """The path the path source has ready, if any, becomes the reference
        (unless it starts farther than ``max_path_jump`` from the robot);
        its refusals are counted, logged and said at most once a second each."""
        ready, refusals = self.paths.poll()
        for refusal in refusals:
            self.stats.paths_refused += refusal.kind != "foreign"
            self._warn(refusal.message, kind=refusal.kind)
        if ready is None:
            return
        if self._latest is not None:
            robot = self._latest[1]
            jump = math.hypot(ready.first[0] - robot.x, ready.first[1] - robot.y)
            if jump > self.paths.limits.max_jump:
                self.stats.paths_refused += 1
                message = f"path refused: it starts {jump:.3f} m from the robot, more than --max-path-jump {self.paths.limits.max_jump:g} m"
                self._warn(message, kind="path jump")
                return
        start = max(ready.start, t + self.scenario.delay)
        self.tracker.set_prepared_reference(ready.reference, start, PATH_BLEND)
        self._path_reference = (ready.reference, start)
        self.paths.accepted(ready)
        self.stats.paths_accepted += 1
        self._event(f"path accepted: {ready.poses} poses ({ready.table_kind}), from t = {start:.3f} s")
        if self.live is not None:
            self.live.sampled_path(self.tracker.reference, start, PREVIEW_LENGTH, PREVIEW_STEP, self._wall0_ns * 1e-9 + start)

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
        path = msgs.Path(header=header, poses=poses)
        self._preview_writer.write(path)
        if self.live is not None:
            self.live.path(xs, ys, wall)
        if self.log:
            self.log.write(logdata.REFERENCE_PATH_TOPIC, path, time.time_ns())

    def _tick(self) -> None:
        arrival, wall = time.monotonic(), time.time()
        self._control(arrival, wall)
        if self._t0 is not None and arrival - self._t0 >= self._next_preview:
            t = arrival - self._t0
            self._next_preview = max(self._next_preview + PREVIEW_PERIOD, t)
            self._publish_preview(t, wall)
        if self._estimator is not None:
            self._delay_tick(arrival)
        if self.log:
            self.log.flush_due()
        if arrival >= self._next_status:
            self._next_status = max(self._next_status + 1.0, arrival)
            self._console_tick(arrival)

    # -- the console ------------------------------------------------------------

    def _console_tick(self, now: float) -> None:
        """Once a second: the status line (unless ``--quiet``) and, while no
        pose has come for :data:`WAITING_WARN` s, a warning every
        :data:`WAITING_WARN` s naming the topic awaited and the pose-like
        topics the DDS graph holds."""
        g, s = self.gate, self.stats
        accepted, refused, commands = g.accepted, sum(g.refused.values()), s.commands
        last = self._status_counts
        self._status_counts = (accepted, refused, commands)
        if self._t0 is None and now - self._started >= self._next_waiting_warn:
            self._next_waiting_warn += WAITING_WARN
            hint = ""
            if self.graph is not None:
                try:
                    self.graph.poll()
                    hint = "; " + did_you_mean(self.config.pose_topic, self._pose_type_name, self.graph.pose_like())
                except Exception as e:  # noqa: BLE001 - a hint must not stop the node
                    hint = f"; the DDS graph cannot be read ({type(e).__name__})"
            self._warn(
                f"NO POSE for {now - self._started:.0f} s on {self.config.pose_topic} ({self._pose_type_name}){hint}", kind="waiting"
            )
        if self.config.quiet:
            return
        if self._stopped_for is None:
            state = "tracking"
        elif self._stopped_for == WAITING:
            state = f"waiting for a pose on {self.config.pose_topic}"
        else:
            state = f"stopped: {self._stopped_for[:100]}"
        recent = [e2 for t, e2 in self._errors if t >= now - STATUS_RMS_WINDOW]
        rms = f"{math.sqrt(sum(recent) / len(recent)) * 1e3:.1f} mm" if recent else "-"
        delay = f"{self._last_total:.3f} s" if self._last_total is not None else "-"
        self.console.status(
            f"{state} | poses {accepted - last[0]}/s, {refused - last[1]} refused/s | commands {commands - last[2]}/s | "
            f"RMS {STATUS_RMS_WINDOW:g} s {rms} | delay {delay} (h {self.scenario.delay:.3f} s)"
        )

    # -- the live delay estimate ----------------------------------------------

    def _delay_tick(self, now: float) -> None:
        """Once a second, the window to the worker thread; every tick, the
        results it finished (logged, and the monitor's actions taken)."""
        assert self._estimator is not None and self.window is not None and self.monitor is not None
        if self._t0 is not None and now >= self._next_estimate:
            self._next_estimate = max(self._next_estimate + 1.0, now)
            if self.window.full(now) and not self._estimator.submit(self.window.snapshot(now), self.period):
                self.estimates_skipped += 1
        elif self._t0 is not None and self._next_estimate == math.inf:
            self._next_estimate = now + 1.0
        for result in self._estimator.poll():
            self._delay_result(result)

    def _delay_result(self, result: live_delay.Result) -> None:
        assert self.monitor is not None
        if isinstance(result, live_delay.NoEstimate):
            # Once per kind of reason (its text up to the numbers), not every second.
            kind = result.reason.split(":")[0]
            if kind != self._no_estimate_logged:
                self._no_estimate_logged = kind
                self._event(f"{live_delay.ESTIMATE_PREFIX}none ({result.reason})")
        else:
            self._no_estimate_logged = ""
            self._event(live_delay.estimate_text(result, self.scenario.delay))
            self._last_total = result.total
            now_ns = time.time_ns()
            stamp = msgs.Time(sec=now_ns // 1_000_000_000, nanosec=now_ns % 1_000_000_000)
            vector = msgs.Vector3(x=result.delay, y=result.delay_stderr, z=result.total)
            message = msgs.Vector3Stamped(header=msgs.Header(stamp=stamp, frame_id=""), vector=vector)
            self._estimate_writer.write(message)
            if self.log:
                self.log.write(live_delay.DELAY_ESTIMATE_TOPIC, message, now_ns)
        for action in self.monitor.feed(result):
            if action.kind == "warn":
                self._warn(action.message)
            elif action.kind == "agree":
                self._event(action.message)
            elif action.kind == "adapt" and self._warming is None:
                refusal = self._adapt_refusal(action.h, result)
                if refusal is None:
                    self._rebuild(action.h, action.message)
                else:
                    self._warn(f"delay adaptation refused: {refusal}; the chain stays at h = {self.scenario.delay:.3f} s", kind="adapt")
                    self.monitor.rebuilt(self.scenario.delay)

    def _adapt_refusal(self, h: float, result: live_delay.Result) -> str | None:
        """Why ``--adapt-delay`` must not build for ``h`` (s), or None: past
        ``--max-delay``; for poses older than ``--pose-timeout`` by their
        stamps (a chain for them would act on stale poses, and stamps that
        lag more and more would ratchet it up); or a delay whose chain could
        not run before."""
        if h > self.max_delay + 1e-9:
            return f"h = {h:.3f} s is beyond --max-delay {self.max_delay:.3f} s"
        latency = getattr(result, "pose_latency", 0.0)
        if latency > self.config.pose_timeout:
            return f"the poses are {latency:.3f} s old by their stamps, more than --pose-timeout {self.config.pose_timeout:g} s"
        if any(abs(h - bad) < 0.5 * self.period for bad in self._failed_delays):
            return f"a chain for h = {h:.3f} s could not run before"
        return None

    def _rebuild(self, h: float, why: str) -> None:
        """A new tracker for the delay ``h`` (s, on the control grid) with the
        design tool's stages. It starts from the measured pose, as after a
        stop, and runs beside the one in charge, fed the same poses on the
        same reference clock, for :data:`WARM_UP` s plus 2 h before it takes
        over (:meth:`_switch`): a chain started on a moving robot holds no
        commands yet and predicts it standing still, and the law's answer to
        that would reach the wheels. The commands in the injected delay's
        FIFO still go out (the robot gets them either way)."""
        assert self.monitor is not None
        old_h = self.scenario.delay
        try:
            chain = self._chains(h)
            changes: dict[str, Any] = {"delay": chain.input_delay, "stages": chain.stages}
            if self.scenario.predictor_gains and len(self.scenario.predictor_gains) not in (1, chain.stages):
                changes["predictor_gains"] = (self.scenario.predictor_gains[0],)
            scenario = self.scenario.with_(**changes)
            tracker = make_tracker(scenario, self.period, self.config.pose_timeout)
            if self._path_reference is not None:
                tracker.set_prepared_reference(*self._path_reference, PATH_BLEND)
        except (ScenarioError, ValueError) as e:
            self._warn(f"delay adaptation refused: h = {h:.3f} s ({type(e).__name__}: {e}); the chain stays at h = {old_h:.3f} s")
            self.monitor.rebuilt(old_h)
            return
        t = time.monotonic() - (self._t0 or 0.0)
        until = t + WARM_UP + 2.0 * scenario.delay
        self._warming = (tracker, scenario, until, f"(n_min {chain.n_min}); {why}")
        self._event(
            f"delay adaptation: a chain for h = {scenario.delay:.3f} s, n = {scenario.stages} warms up until t = {until:.2f} s; {why}"
        )

    def _switch(self, t: float) -> None:
        """The warmed-up tracker takes over (:meth:`_rebuild`)."""
        assert self._warming is not None and self.monitor is not None
        tracker, scenario, _, why = self._warming
        self._warming = None
        old_h, old_n = self.scenario.delay, self.scenario.stages
        self.stats.tracker.update(self._tracker_counts())
        warm = cast(Mapping[str, int], tracker.stats)
        self.stats.tracker.subtract(warm)  # its warm-up ticks are not the node's
        self._previous = (self.scenario, t)  # the design that tracked, and when it handed over
        self.tracker, self.scenario = tracker, scenario
        self._tracker_seen = dict(warm)
        self.rebuilds.append((t, old_h, old_n, scenario.delay, scenario.stages))
        self.monitor.rebuilt(scenario.delay)
        self._echo.delay(scenario.delay - self.config.inject_delay)
        self.gate.max_age = tracker.horizon
        self.motion.delay = scenario.delay
        self._warn(f"delay adapted: h {old_h:.3f} s, n {old_n} -> h {scenario.delay:.3f} s, n {scenario.stages} {why}")

    def _revert(self, t: float, why: str) -> None:
        """The adapted chain cannot run (``why``): back to the design that
        tracked before it (:meth:`_switch`), restarted from the measured
        pose; that delay is not adapted to again."""
        assert self._previous is not None and self.monitor is not None
        scenario, _ = self._previous
        self._previous = None
        failed, failed_n = self.scenario.delay, self.scenario.stages
        self._failed_delays.append(failed)
        self.stats.tracker.update(self._tracker_counts())
        self.tracker = make_tracker(scenario, self.period, self.config.pose_timeout)
        if self._path_reference is not None:
            self.tracker.set_prepared_reference(*self._path_reference, PATH_BLEND)
        self.scenario = scenario
        self._tracker_seen = {}
        self.monitor.rebuilt(scenario.delay)
        self._echo.delay(scenario.delay - self.config.inject_delay)
        self.gate.max_age = self.tracker.horizon
        self.motion.delay = scenario.delay
        self.rebuilds.append((t, failed, failed_n, scenario.delay, scenario.stages))
        self._warn(f"delay adaptation undone: the chain for h = {failed:.3f} s could not run ({why}); back to h = {scenario.delay:.3f} s")

    def _tracker_zero(self) -> str | None:
        """Why the tracker's last command was its own zero (it stopped, or
        is waiting for a pose it accepts), or None."""
        now = self._tracker_counts()
        seen, self._tracker_seen = self._tracker_seen, dict(now)
        if now["stopped_ticks"] > seen.get("stopped_ticks", 0):
            age = self._latest[1].age if self._latest is not None else 0.0
            horizon = self.tracker.horizon
            if now["too_old"] > seen.get("too_old", 0) or age > horizon:
                # The poses arrive, but too old by their stamps for the chain to use.
                return f"the poses are {age:.3f} s old by their stamps, more than the chain's horizon of {horizon:.3f} s (too_old)"
            return f"the tracker accepted no pose for {self.config.pose_timeout:g} s"
        if now["waiting_ticks"] > seen.get("waiting_ticks", 0):
            refused = [k for k in ("future", "too_old", "out_of_order", "nonfinite") if now[k] > seen.get(k, 0)]
            return f"the tracker refused the pose ({', '.join(refused) or 'none usable'})"
        return None

    def _control(self, arrival: float, wall: float) -> None:
        problem = self._read_poses(arrival, wall)
        self._watch_cmd_publishers()
        if self._t0 is not None and self.follower is None:
            self._read_paths(arrival - self._t0)  # a follower's path is the robot it follows
        if problem is not None:
            self._stop(problem)
            return
        if self._latest is None:
            if self._stopped_for not in (None, WAITING):
                self._stop(self._stopped_for)  # zero until a new valid pose
            return  # nothing seen yet: the robot is still
        if arrival - self._last_valid_arrival > self.config.pose_timeout:
            self._stop(f"no pose for {self.config.pose_timeout:g} s")
            return
        if self._stopped_for is not None and self._stopped_for.startswith(motion_check.REASON):
            frozen, latest = self._frozen_at, self._latest[1]
            if frozen is not None and not MotionCheck.moved_from(frozen, (latest.x, latest.y, latest.theta)):
                self._stop(self._stopped_for)  # the poses still have not moved
                return
        if self._t0 is None:
            self._t0, self._wall0_ns = arrival, round(wall * 1e9)
            # Stamped with the origin's wall time: a reader maps the tick
            # stamps back to the reference clock with it.
            self._rosout(msgs.Log.INFO, "start: first valid pose", self._wall0_ns)
        if self.follower is not None:
            why = self.follower.check(arrival, arrival - self._t0, self.scenario.delay, self._follow_hand_over, self._warn)
            if why is not None:
                self._stop(why)
                return
        if self._stopped_for is not None:
            if self._stopped_for != WAITING:
                # Hysteresis: a few good ticks in a row before the robot moves again.
                self._good_ticks += 1
                if self._good_ticks < RESUME_TICKS:
                    self._publish(0.0, 0.0, self._stopped_for)
                    return
                if self._stop_logged:
                    self._event(f"resume after: {self._stopped_for}")
            self._reset_tracker()
            self._stopped_for = None
            self._frozen_at = None
            self.gate.check_speed = True
            self.motion.clear()
        frozen_reason = self.motion.frozen(arrival) if self.config.motion_check else None
        if frozen_reason is not None:
            # Blind: the commands should have moved the robot and the poses
            # did not. Zero until a pose moves; its jump from the frozen
            # pose is the robot's real motion, not a speed to refuse.
            latest = self._latest[1]
            self._frozen_at = (latest.x, latest.y, latest.theta)
            self.gate.check_speed = False
            self._stop(frozen_reason)
            return
        received, screened = self._latest
        pose = (screened.x, screened.y, screened.theta)
        t = arrival - self._t0
        # The pose's capture time on the reference clock: its receipt less
        # its age, the same on every tick it is held (the tracker counts a
        # held pose once, and as repeated after).
        capture = received - self._t0 - screened.age
        if self._warming is not None:
            if t >= self._warming[2]:
                self._switch(t)
            else:
                self._warming[0].update(t, pose, capture)
        v, w = self.tracker.update(t, pose, capture)
        zero = self._tracker_zero()
        if zero is not None and self._previous is not None and t - self._previous[1] < REVERT_WITHIN:
            self._revert(t, zero)
        if zero is not None:
            self._stop(zero)
            return
        predicted = self._predicted_pose()
        if not (math.isfinite(v) and math.isfinite(w) and all(math.isfinite(c) for c in (*predicted, *self.tracker.stage_states))):
            self._latest = None  # restart from the next pose that arrives
            self._stop("tracker state not finite: reset, restarting from the next valid pose")
            return
        v = max(-self.config.max_linear_speed, min(self.config.max_linear_speed, v))
        w = max(-self.config.max_angular_speed, min(self.config.max_angular_speed, w))
        self._log_state(t, pose, capture, predicted, wall)
        if self.live is not None:
            stamp = self._wall0_ns * 1e-9 + t  # the tick's stamp in the log
            self.live.tick(
                stamp, pose, predicted, self.tracker.reference(t), self.tracker.tracking_error(capture, pose), (v, w), self._last_total, t
            )
        e = self.tracker.tracking_error(capture, pose)
        self._errors.append((arrival, e[0] * e[0] + e[1] * e[1]))
        if self.window is not None:
            # The pose's age at this tick: what the chain's h must cover besides the input delay.
            self.window.add_latency(arrival, arrival - (received - screened.age))
        self._queue.append((arrival + self.config.inject_delay, v, w, screened.stamp, arrival))
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now + 1e-6:
            _, qv, qw, qstamp, computed = self._queue.popleft()
            self._publish(qv, qw, "track", computed)
            if self.config.inject_delay == 0.0:
                self.stats.latencies.append(time.time() - qstamp)
                self.stats.compute.append(time.monotonic() - arrival)
        # For viewers, after the command: the pose the law acted on, at the
        # ROS time it is predicted for.
        h = self.scenario.delay
        predicted_msg = self._stamped(wall + h, *predicted)
        self._predicted_writer.write(predicted_msg)
        if self.log:
            self.log.write(logdata.PREDICTED_POSE_TOPIC, predicted_msg, time.time_ns())

    def _log_state(
        self, t: float, pose: tuple[float, float, float], capture: float, predicted: tuple[float, float, float], wall: float
    ) -> None:
        """The reference at the tick's time and the tracking error (34) of
        the pose against the reference at the time it was measured
        (``capture``, reference clock, s: poses slower than the ticks are
        held over several, and against the tick's reference a held pose
        would read as an error growing until the next), both stamped
        ``t0_wall + t`` (the tick's ROS time on the reference clock)."""
        if not self.log:
            return
        now_ns = time.time_ns()
        # In integer ns: seconds since the epoch in a float keep only 0.2 µs.
        stamp_ns = self._wall0_ns + round(t * 1e9)
        stamp = msgs.Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        xd, yd, thd = self.tracker.reference(t)
        header = msgs.Header(stamp=stamp, frame_id=self._frame)
        reference = msgs.PoseStamped(
            header=header,
            pose=msgs.Pose(position=msgs.Point(x=xd, y=yd), orientation=msgs.quaternion_from_yaw(thd)),
        )
        self.log.write(logdata.REFERENCE_POSE_TOPIC, reference, now_ns)
        e = self.tracker.tracking_error(capture, pose)
        error = msgs.Vector3Stamped(header=header, vector=msgs.Vector3(x=e[0], y=e[1], z=e[2]))
        self.log.write(logdata.TRACKING_ERROR_TOPIC, error, now_ns)
        if self.follower is not None:
            follow.log_reference(self.log, self.tracker, t, self.scenario.delay, self._wall0_ns, self._frame, now_ns)

    def _follow_hand_over(self, reference: PreparedReference, start: float, blend: float) -> None:
        """A reference built from the followed robot becomes the tracker's (:mod:`delaytrack.ros.follow`)."""
        self.tracker.set_prepared_reference(reference, start, blend)
        self._path_reference = (reference, start)

    # -- running ------------------------------------------------------------

    def _tick_failed(self, error: Exception) -> None:
        """A tick raised: named once per kind of error, zero published if
        the writer still works."""
        self.stats.tick_failures += 1
        name = f"{type(error).__name__}: {error}"
        if name not in self._errors_named and len(self._errors_named) < 16:
            self._errors_named.add(name)
            self._warn(f"tick failed ({name}); zero velocity, carrying on")
            for line in traceback.format_exc().rstrip().splitlines()[-16:]:
                self.console.say(line)
        try:
            self._stop(f"tick failed: {type(error).__name__}")
        except Exception:  # noqa: BLE001 - the failure is already counted
            pass

    def _missed(self, count: int, late: float) -> None:
        self.stats.missed_ticks += count
        now = time.monotonic()
        if now - self._missed_logged >= 1.0:  # at most one event a second
            self._missed_logged = now
            self._event(f"missed {count} tick(s): the loop was {late * 1e3:.1f} ms late ({self.stats.missed_ticks} missed in all)")

    def run(self) -> Stats:
        start = time.monotonic()
        next_tick = start
        failing_since: float | None = None
        self._event("node up")
        self._started = time.monotonic()
        self._next_status = self._started + 1.0
        try:
            while not self.stop_event.is_set():
                begun = time.monotonic()
                if self.config.duration is not None and begun - start >= self.config.duration:
                    break
                late = begun - next_tick
                if late >= self.period:
                    skipped = int(late / self.period)
                    self._missed(skipped, late)
                    next_tick += skipped * self.period
                try:
                    self.stats.ticks += 1
                    self._tick()
                    # A tick held back by the stop's hysteresis has not shown
                    # that ticks work again.
                    if not (self._stopped_for or "").startswith("tick failed"):
                        failing_since = None
                except Exception as e:  # noqa: BLE001 - one failing tick must not end the node
                    self._tick_failed(e)
                    failing_since = begun if failing_since is None else failing_since
                    if begun - failing_since >= FAILING_FOR:
                        self.failure = f"every tick failed for {FAILING_FOR:g} s (the last: {type(e).__name__}: {e})"
                        break
                done = time.monotonic()
                self.stats.tick_time.append(done - begun)
                next_tick += self.period
                if done > next_tick:
                    self.stats.overruns += 1
                delay = next_tick - time.monotonic()
                if delay > 0:
                    self.stop_event.wait(delay)
        finally:
            self.shutdown()
        return self.stats

    def summary(self) -> list[str]:
        """What the node did, for stdout and the log's last events."""
        s, g = self.stats, self.gate
        refused = ", ".join(f"{n} {k}" for k, n in sorted(g.refused.items())) or "none"
        lines = [
            # Every pose sample the gate judged, accepted or refused (choosing
            # the source and foreign writers included), so the counts add up.
            f"delaytrack node: {g.accepted + sum(g.refused.values())} poses ({sum(g.refused.values())} refused), {s.commands} commands, "
            f"{s.stops} safety stops ({s.stops_unlogged} not logged: within {STOP_LOG_PERIOD:g} s of the last)",
            f"reference paths: {s.paths_accepted} accepted, {s.paths_refused} refused, {self.paths.repeats} repeats ignored, "
            f"{self.paths.foreign} of foreign writers refused unread, {self.paths.superseded} superseded by a newer one",
            f"pose samples refused: {refused}; {g.foreign_writers} foreign writers, {s.undecodable} undecodable, {g.resyncs} clock resyncs",
            "tracker: " + ", ".join(f"{n} {k}" for k, n in s.tracker.items()),
            "safety stops: " + ("; ".join(f"{n} {k}" for k, n in s.stop_reasons.most_common()) or "none"),
        ]
        ticks = f"ticks: {s.ticks}, missed {s.missed_ticks}, overruns {s.overruns}, failed {s.tick_failures}"
        if s.tick_time:
            tt = s.tick_time.sorted()
            median, p99 = quantile(tt, 0.5) * 1e3, quantile(tt, 0.99) * 1e3
            ticks += f"; tick time median {median:.3f} ms, p99 {p99:.3f} ms, max {tt[-1] * 1e3:.3f} ms"
        lines.append(ticks + f"; other command publishers {s.cmd_publishers}")
        if self.follower is not None:
            lines.append(self.follower.summary())
        if self.monitor is not None:
            m = self.monitor
            lines.append(
                f"delay estimate: {m.estimates} estimates, {m.failures} windows without one, {self.estimates_skipped} skipped (busy), "
                f"{m.warnings} mismatch warnings, {len(self.rebuilds)} rebuilds; "
                f"h = {self.scenario.delay:.3f} s, n = {self.scenario.stages}"
            )
        if s.latencies:
            lat, comp = s.latencies.sorted(), s.compute.sorted()
            lines.append(
                f"latency pose stamp -> cmd_vel: median {quantile(lat, 0.5) * 1e3:.3f} ms, p99 {quantile(lat, 0.99) * 1e3:.3f} ms "
                f"over {len(lat)} commands"
            )
            lines.append(
                f"tick compute (poses taken -> cmd_vel): median {quantile(comp, 0.5) * 1e3:.3f} ms, p99 {quantile(comp, 0.99) * 1e3:.3f} ms"
            )
        return lines

    def shutdown(self) -> None:
        """Zero velocity and the log closed (idempotent)."""
        self._queue.clear()
        self.paths.close()
        if self.follower is not None:
            self.follower.close()
        if self._estimator is not None:
            self._estimator.close()
        if not self._tracker_summed:
            self._tracker_summed = True
            self.stats.tracker.update(self._tracker_counts())
        try:
            self._publish(0.0, 0.0, "shutdown")
        finally:
            if self.log:
                for line in self.summary():
                    self._event(line)
                self._event("shutdown")
                self.log.close()
                self.log = None
            if self.live is not None:
                self.live.close()


def main(config: NodeConfig) -> int:
    node = ControllerNode(config)

    def stop(signum: int, frame: Any) -> None:  # noqa: ARG001 - signal API
        node.stop_event.set()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    node.run()
    for line in node.summary():
        print(line, flush=True)
    if node.failure is not None:
        node.console.say(f"{node.failure}; zero velocity published, exiting")
    node.console.close()
    return 0 if node.failure is None else 1
