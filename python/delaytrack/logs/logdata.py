"""One run's data, from any log a delaytrack tool reads: the one reader
behind ``delaytrack plot``, ``export`` and ``identify``.

:func:`load_run` reads

* the node's own logs (rosbag2 MCAP, :mod:`delaytrack.logs.bag`; the topics
  are listed in docs/deploying.md);
* any other rosbag2 MCAP (a file or a ``ros2 bag record`` directory) with
  a pose or odometry topic and a velocity-command topic, found with
  :func:`delaytrack.logs.bag.choose_topic` (``/cmd_vel``, ``/odom``,
  ``/pose`` … preferred) or named;
* the node's older JSON flight logs (MCAP of profile ``""``,
  :mod:`delaytrack.logs.log`).

Times are seconds of log time: for a bag, when the message was received or
published (s since the epoch); for an old JSON log, the node's clock (s
since its first valid pose). Header stamps are seconds of whatever clock
the publisher stamps with.

How the node's bag says why each command was published: before the first
command of each new reason (``track``, or the safety stop's cause), a
``/rosout`` message of level DEBUG whose text is :data:`REASON_PREFIX`
followed by the reason, with the command's log time. Every other
``/rosout`` message of the node (name :data:`NODE_NAME`) is an event.
Poses the node refused are written, as received, on
:data:`REFUSED_POSE_TOPIC` with the log time they have on the pose topic.
"""

from __future__ import annotations

import collections
import csv
import io
import math
import os
import stat
import tempfile
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from delaytrack.logs import bag as rosbag
from delaytrack.logs import msgdefs, walker
from delaytrack.ros import msgs

FloatArray = npt.NDArray[np.float64]

NODE_NAME = "delaytrack"
"""The node's name on ``/rosout``."""
REASON_PREFIX = "command reason: "
"""Text of the ``/rosout`` message the node writes when the reason for its
commands changes (then the reason: ``track``, or the stop's cause)."""
START_EVENT = "start: "
"""The node's event at its first valid pose (stamped with the wall clock then)."""
PREDICTED_POSE_TOPIC = "/delaytrack/predicted_pose"
REFERENCE_POSE_TOPIC = "/delaytrack/reference_pose"
TRACKING_ERROR_TOPIC = "/delaytrack/tracking_error"
REFERENCE_PATH_TOPIC = "/delaytrack/reference_path"
REFUSED_POSE_TOPIC = "/delaytrack/refused_pose"
ROSOUT = "/rosout"

PREFERRED_POSE_TOPICS = ("/pose", "/odom", "/robot/pose", "/mocap/pose", "/vrpn_mocap/robot/pose", "/odometry/filtered")
PREFERRED_CMD_TOPICS = ("/cmd_vel", "/cmd_vel_nav", "/cmd_vel_smoothed")
POSE_TYPE_NAMES = {
    "pose": "geometry_msgs/msg/PoseStamped",
    "odom": "nav_msgs/msg/Odometry",
    "odometry": "nav_msgs/msg/Odometry",
}
"""``--pose-type`` values and the type each takes (a full type name is taken too)."""


class RunError(ValueError):
    """A log no delaytrack tool can read (one line, naming the file)."""


class RunCorrupt(RunError):
    """A corrupt record: reading stopped at byte :attr:`offset`; :attr:`run`
    holds what was read before it."""

    def __init__(self, message: str, offset: int, run: Run):
        super().__init__(message)
        self.offset, self.run = offset, run


def _empty() -> FloatArray:
    return np.zeros(0)


@dataclass
class Series:
    """Planar poses over time: log time ``t`` (s), header ``stamp`` (s),
    ``x``, ``y`` (m), ``theta`` (rad)."""

    t: FloatArray = field(default_factory=_empty)
    stamp: FloatArray = field(default_factory=_empty)
    x: FloatArray = field(default_factory=_empty)
    y: FloatArray = field(default_factory=_empty)
    theta: FloatArray = field(default_factory=_empty)

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class Run:
    """What :func:`load_run` gives (arrays of equal length per group).

    Attributes
    ----------
    cmd_t, v, omega
        Each command published: log time (s), linear (m/s) and angular
        (rad/s) velocity.
    reason
        Why each command was published (``track`` or the safety stop's
        cause), when the log says (the node's logs); else ``None``.
    pose_t, pose_stamp, x, y, theta
        Each pose received: log time (s), header stamp (s), position (m),
        yaw (rad).
    pose_valid
        Whether the node accepted each pose (all true for other bags).
    predicted, reference
        The node's predicted pose of each tick, and the reference at the
        tick's time (:class:`Series`; empty when the log has none).
    error_t, error
        The tracking error (e1, e2, e3 of the scenario's error definition,
        eq. (34): m, m, rad) at each tick (log time, s): shape (n, 3).
    tick_t
        Each tick's time on the node's reference clock (s, from 0 at its
        first valid pose), exactly (to 1 ns): the time the reference and
        the error rows are for (the reference's argument).
    paths
        The node's reference-path previews: (log time, x array, y array).
    events
        (log time, text) of each event: safety stops, resumes, start, end,
        refusals, foreign writers, resyncs.
    metadata
        ``scenario`` (TOML text) and ``command_line`` when the log holds them.
    cut
        One line when the log was cut short (the writer was killed), else None.
    notes
        One line each about what was not read: a pose or command topic, or
        a topic whose schema delaytrack does not read, skipped (and why);
        ``/rosout`` lines past :data:`MAX_EVENTS`.
    kind
        ``"node"`` (a bag the node wrote), ``"bag"`` (another rosbag2 MCAP)
        or ``"json"`` (an old flight log).
    pose_topic, cmd_topic, pose_type
        The topics read and the pose topic's type (``pkg/msg/Type``).
    origin
        The node's reference clock origin on the log's clock (s): the stamp
        of its ``start`` event (the wall clock at its first valid pose); 0
        for an old JSON log, whose times are the reference clock; None when
        the log does not say. Reference-clock time = log time − origin; the
        reference and error arrays' stamps less the origin are exactly the
        tick's reference-clock time.
    """

    path: Path
    kind: str = "bag"
    cmd_t: FloatArray = field(default_factory=_empty)
    v: FloatArray = field(default_factory=_empty)
    omega: FloatArray = field(default_factory=_empty)
    reason: list[str] | None = None
    pose_t: FloatArray = field(default_factory=_empty)
    pose_stamp: FloatArray = field(default_factory=_empty)
    x: FloatArray = field(default_factory=_empty)
    y: FloatArray = field(default_factory=_empty)
    theta: FloatArray = field(default_factory=_empty)
    pose_valid: npt.NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    predicted: Series = field(default_factory=Series)
    reference: Series = field(default_factory=Series)
    error_t: FloatArray = field(default_factory=_empty)
    error: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    tick_t: FloatArray = field(default_factory=_empty)
    paths: list[tuple[float, FloatArray, FloatArray]] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)
    cut: str | None = None
    notes: list[str] = field(default_factory=list)
    pose_topic: str = ""
    cmd_topic: str = ""
    pose_type: str = ""
    origin: float | None = None

    @property
    def t0(self) -> float:
        """The first command's or pose's log time (s; 0 when neither), the
        origin of the figures' time axes."""
        firsts = [float(a[0]) for a in (self.cmd_t, self.pose_t) if len(a)]
        return min(firsts) if firsts else 0.0

    @property
    def scenario(self) -> str | None:
        """The scenario text the log holds, if any."""
        return self.metadata.get("scenario")


def load_run(
    path: str | Path,
    pose_topic: str | None = None,
    cmd_topic: str | None = None,
    pose_type: str | None = None,
    budget: walker.Budget = walker.DEFAULT_BUDGET,
) -> Run:
    """The run in the log ``path`` (see the module's docstring), read as a
    stream: each message decoded, its values added to growing arrays and
    the message let go, so memory is the arrays' (a few tens of bytes a
    message) and the chunk being read (at most ``budget.chunk_bytes``).

    ``pose_topic``, ``cmd_topic``: the topics to read (default: the node's
    own, else the one pose or odometry topic and the one command topic of
    the bag); ``pose_type``: ``pose`` (PoseStamped), ``odom`` (Odometry) or
    a full type name, to choose among pose topics by type.

    A bag or log cut short (its writer killed) is read up to its last whole
    chunk and :attr:`Run.cut` says so.

    Raises
    ------
    RunCorrupt
        A corrupt record: carries what was read before it (:attr:`RunCorrupt.run`).
    RunError
        Not a log (one line naming the file), no pose or command topic, a
        topic named that the bag lacks, a log over the budget (naming it),
        or (old JSON logs) a message without one of its fields.
    """
    path = Path(path)
    if not path.exists():
        raise RunError(f"{path}: no such file")
    got = _Collector()
    try:
        data = rosbag.read_bag(path, _wanted(pose_topic, cmd_topic, _pose_types(pose_type)), budget, got)
    except rosbag.BagCorrupt as e:
        run = _from_bag(e.bag, got, pose_topic, cmd_topic, pose_type, lenient=True)
        raise RunCorrupt(str(e), e.offset, run) from None
    except rosbag.NotABag as e:
        if e.profile is not None and e.profile != rosbag.PROFILE and not path.is_dir():
            return _from_json(path, budget)
        raise RunError(str(e)) from None
    except rosbag.BagError as e:
        raise RunError(str(e)) from None
    return _from_bag(data, got, pose_topic, cmd_topic, pose_type)


# --------------------------------------------------------------------------
# rosbag2
# --------------------------------------------------------------------------


def _pose_types(pose_type: str | None) -> tuple[str, ...]:
    if pose_type is None:
        return rosbag.POSE_TYPES
    name = POSE_TYPE_NAMES.get(pose_type.lower(), pose_type)
    name = msgdefs.normalize(name)
    if name not in rosbag.POSE_TYPES:
        raise RunError(f"--pose-type {pose_type}: one of pose, odom ({', '.join(rosbag.POSE_TYPES)})")
    return (name,)


def _node_wrote(data: rosbag.BagData) -> bool:
    return data.library == rosbag.LIBRARY and any(t.startswith(rosbag.OWN_NAMESPACE) for t in data.topics)


def _choose(data: rosbag.BagData, what: str, types: tuple[str, ...], given: str | None, preferred: tuple[str, ...], lenient: bool) -> str:
    try:
        return rosbag.choose_topic(data, what, types, given, preferred)
    except rosbag.BagError as e:
        if lenient:  # what a corrupt bag held before the corruption may lack the topic
            return ""
        raise RunError(str(e)) from None


MAX_EVENTS = 100_000
"""The most events (``/rosout`` lines) a run keeps; those after are
counted in :attr:`Run.notes`, not kept."""


class _Columns:
    """One topic's messages as columns grown as they come (``array``, not a
    Python object a message): log time (ns), the message's place in the
    file's order, and its values."""

    __slots__ = ("t", "order", "stamp", "width", "flat")

    def __init__(self, width: int):
        self.t = array("Q")  # log times are u64
        self.order = array("q")
        self.stamp = array("q")
        """Header stamps (ns), exactly, for the topics that have them."""
        self.width = width
        self.flat = array("d")
        """The values, ``width`` a message, one message after another."""

    def __len__(self) -> int:
        return len(self.t)

    def truncate(self, n: int) -> None:
        del self.t[n:], self.order[n:], self.stamp[n:], self.flat[n * self.width :]

    def sorted(self) -> tuple[npt.NDArray[np.uint64], npt.NDArray[np.int64], list[FloatArray]]:
        """The columns in log-time order (messages of equal log time in the
        order of the file, as a stable sort of the file's order gives)."""
        t = _uints(self.t)
        flat = np.frombuffer(self.flat, dtype=np.float64) if len(self.flat) else np.zeros(0)
        rows = flat.reshape(-1, self.width)
        if self.in_order():
            # Views of the arrays as they are (the usual case: a bag is
            # written in log-time order), no copy.
            return t, _ints(self.order), [rows[:, k] for k in range(self.width)]
        order = np.argsort(t, kind="stable")
        rows = rows[order]
        return t[order], _ints(self.order)[order], [rows[:, k].copy() for k in range(self.width)]

    def in_order(self) -> bool:
        t = _uints(self.t)
        return bool(np.all(t[1:] >= t[:-1]))

    def sorted_stamps(self) -> npt.NDArray[np.int64]:
        """The header stamps (ns) in the order of :meth:`sorted`."""
        if self.in_order():
            return _ints(self.stamp)
        return _ints(self.stamp)[np.argsort(_uints(self.t), kind="stable")]


def _ints(a: array[int]) -> npt.NDArray[np.int64]:
    return np.frombuffer(a, dtype=np.int64) if len(a) else np.zeros(0, dtype=np.int64)


def _uints(a: array[int]) -> npt.NDArray[np.uint64]:
    return np.frombuffer(a, dtype=np.uint64) if len(a) else np.zeros(0, dtype=np.uint64)


class _Collector:
    """The :class:`delaytrack.logs.bag.MessageSink` behind :func:`load_run`:
    each pose as (stamp s, stamp ns, x, y, θ), each command as (v, ω), each
    3-vector as (x, y, z), the ``/rosout`` reasons and events, the node's
    reference paths; nothing kept as a message."""

    def __init__(self) -> None:
        self.topics: dict[str, _Columns] = {}
        self.reasons: list[tuple[int, int, str, str]] = []
        self.events: list[tuple[int, int, str, str, int]] = []
        self.dropped_events = 0
        self.paths: list[tuple[int, int, FloatArray, FloatArray]] = []
        self.count = 0

    def _columns(self, topic: str, width: int) -> _Columns:
        c = self.topics.get(topic)
        if c is None:
            c = self.topics[topic] = _Columns(width)
        return c

    def add_planar(self, topic: str, log_time: int, cls: type[Any], values: tuple[float, ...]) -> None:
        """A pose's (stamp sec, nanosec, x, y, θ) or a command's (v, ω),
        read without building the message (:func:`delaytrack.logs.bag.planar_values`)."""
        i = self.count
        self.count += 1
        c = self.topics.get(topic)
        if len(values) == 5:
            sec, nanosec, x, y, th = values
            if c is None:
                c = self._columns(topic, 4)
            c.stamp.append(int(sec) * 1_000_000_000 + int(nanosec))
            # As msgs.Time.to_seconds computes it.
            c.flat.extend((sec + nanosec * 1e-9, x, y, th))
        else:
            if c is None:
                c = self._columns(topic, 2)
            c.flat.extend(values)
        c.t.append(log_time)
        c.order.append(i)

    def add(self, topic: str, log_time: int, msg: Any) -> None:
        i = self.count
        self.count += 1
        if isinstance(msg, msgs.PoseStamped | msgs.Odometry):
            c = self._columns(topic, 4)
            stamp = msg.header.stamp
            x, y, th = rosbag.planar_pose(msg)
            vals: tuple[float, ...] = (stamp.to_seconds(), x, y, th)
            c.stamp.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
        elif isinstance(msg, msgs.Twist | msgs.TwistStamped):
            c = self._columns(topic, 2)
            vals = rosbag.planar_command(msg)
        elif isinstance(msg, msgs.Vector3Stamped):
            c = self._columns(topic, 3)
            vals = (msg.vector.x, msg.vector.y, msg.vector.z)
        elif isinstance(msg, msgs.Log):
            text = msg.msg
            if text.startswith(REASON_PREFIX):
                self.reasons.append((log_time, i, text[len(REASON_PREFIX) :], msg.name))
            elif len(self.events) < MAX_EVENTS:
                self.events.append((log_time, i, msg.name, text, msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec))
            else:
                self.dropped_events += 1
            return
        elif isinstance(msg, msgs.Path):
            xs = np.array([p.pose.position.x for p in msg.poses], dtype=float)
            ys = np.array([p.pose.position.y for p in msg.poses], dtype=float)
            self.paths.append((log_time, i, xs, ys))
            return
        else:
            return
        c.t.append(log_time)
        c.order.append(i)
        c.flat.extend(vals)

    def mark(self) -> tuple[int, dict[str, int], int, int, int, int]:
        """What :meth:`rollback` returns to: the count and each list's length."""
        return (
            self.count,
            {k: len(c) for k, c in self.topics.items()},
            len(self.reasons),
            len(self.events),
            self.dropped_events,
            len(self.paths),
        )

    def rollback(self, mark: tuple[int, dict[str, int], int, int, int, int]) -> None:
        self.count, lengths, nr, ne, self.dropped_events, np_ = mark
        for k in list(self.topics):
            if k in lengths:
                self.topics[k].truncate(lengths[k])
            else:
                del self.topics[k]
        del self.reasons[nr:], self.events[ne:], self.paths[np_:]


def _wanted(pose_topic: str | None, cmd_topic: str | None, types: tuple[str, ...]) -> rosbag.TopicFilter:
    """The topics :func:`load_run` decodes: every pose topic (of ``types``)
    and command topic it may choose (or the ones named), ``/rosout``, and
    the node's own topics."""
    node_topics = {PREDICTED_POSE_TOPIC, REFERENCE_POSE_TOPIC, TRACKING_ERROR_TOPIC, REFERENCE_PATH_TOPIC, REFUSED_POSE_TOPIC}

    def want(topic: str, type_name: str) -> bool:
        if topic in node_topics or topic == ROSOUT:
            return True
        if type_name in types:
            return pose_topic is None or topic == pose_topic
        if type_name in rosbag.COMMAND_TYPES:
            return cmd_topic is None or topic == cmd_topic
        return False

    return want


def _seconds(ns: npt.NDArray[np.uint64] | npt.NDArray[np.int64]) -> FloatArray:
    """Times in ns as seconds."""
    return np.asarray(ns, dtype=np.float64) * 1e-9


def _series(c: _Columns | None) -> tuple[Series, npt.NDArray[np.uint64], npt.NDArray[np.int64]]:
    """A pose topic's columns as a :class:`Series`, with each pose's log
    time and header stamp in ns."""
    if c is None or not len(c):
        return Series(), np.zeros(0, dtype=np.uint64), np.zeros(0, dtype=np.int64)
    t, _, (stamp, x, y, th) = c.sorted()
    return Series(_seconds(t), stamp, x, y, th), t, c.sorted_stamps()


def _from_bag(
    data: rosbag.BagData,
    got: _Collector,
    pose_topic: str | None,
    cmd_topic: str | None,
    pose_type: str | None,
    lenient: bool = False,
) -> Run:
    types = _pose_types(pose_type)
    ours = _node_wrote(data)
    # A bag without messages (a writer killed before its first flush) is an
    # empty run, not a bag without a pose topic.
    lenient = lenient or not any(info.count for info in data.topics.values())
    cmd_pref: tuple[str, ...] = PREFERRED_CMD_TOPICS
    pose_pref: tuple[str, ...] = PREFERRED_POSE_TOPICS
    if ours and data.command_line:
        # The node's own topics, from the command line that wrote the bag.
        words = data.command_line.split()
        for flag, into in (("--pose-topic", "pose"), ("--cmd-topic", "cmd")):
            if flag in words[:-1]:
                name = words[words.index(flag) + 1]
                if into == "pose":
                    pose_pref = (name, *pose_pref)
                else:
                    cmd_pref = (name, *cmd_pref)
    # The node's own bag may hold no pose or command yet (no robot seen).
    ptopic = _choose(data, "pose", types, pose_topic, pose_pref, lenient or (ours and pose_topic is None))
    ctopic = _choose(data, "command", rosbag.COMMAND_TYPES, cmd_topic, cmd_pref, lenient or (ours and cmd_topic is None))
    run = Run(path=data.path, kind="node" if ours else "bag", cut=data.cut, pose_topic=ptopic, cmd_topic=ctopic)
    run.pose_type = data.topics[ptopic].type if ptopic in data.topics else ""
    if data.scenario is not None:
        run.metadata["scenario"] = data.scenario
    if data.command_line is not None:
        run.metadata["command_line"] = data.command_line
    run.notes = [why for topic, why in sorted(data.skipped.items()) if topic in (ptopic, ctopic) or "schema" in why]

    # Commands, and the reason in force at each (the last reason line before
    # it in log-time order, the file's order among equal times).
    cmds = got.topics.get(ctopic) if ctopic else None
    if cmds is not None and len(cmds):
        ct, corder, (v, w) = cmds.sorted()
    else:
        ct, corder, v, w = np.zeros(0, dtype=np.uint64), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
    run.cmd_t, run.v, run.omega = _seconds(ct), v, w
    origin_ns: int | None = None
    events: list[tuple[int, int, str]] = []
    for t_ns, i, name, text, ev_stamp in got.events:
        if ours and name != NODE_NAME:
            continue
        if ours and origin_ns is None and text.startswith(START_EVENT):
            origin_ns = ev_stamp
            run.origin = origin_ns * 1e-9
        events.append((t_ns, i, text))
    events.sort(key=lambda e: e[0])
    run.events = [(t_ns * 1e-9, text) for t_ns, _, text in events]
    if got.dropped_events:
        run.notes.append(f"{data.path}: {got.dropped_events} /rosout lines after the first {MAX_EVENTS} not kept")
    if ours:
        rs = sorted((r for r in got.reasons if r[3] == NODE_NAME), key=lambda r: r[0])
        if rs and len(ct):
            rt = np.array([r[0] for r in rs], dtype=np.uint64)
            ro = np.array([r[1] for r in rs], dtype=np.int64)
            # The reason lines before each command: log time first, then file order.
            keys_t = np.concatenate([rt, ct])
            keys_o = np.concatenate([ro, corder])
            is_reason = np.concatenate([np.ones(len(rt), dtype=bool), np.zeros(len(ct), dtype=bool)])
            order = np.lexsort((keys_o, keys_t))
            seen = np.cumsum(is_reason[order])
            before = np.empty(len(keys_t), dtype=np.int64)
            before[order] = seen
            last = before[len(rt) :] - 1
            names = [r[2] for r in rs]
            run.reason = [names[k] if k >= 0 else "" for k in last.tolist()]
        else:
            run.reason = [""] * len(ct)

    poses, pt_ns, stamp_ns = _series(got.topics.get(ptopic) if ptopic else None)
    run.pose_t, run.pose_stamp, run.x, run.y, run.theta = poses.t, poses.stamp, poses.x, poses.y, poses.theta
    valid = np.ones(len(poses), dtype=bool)
    refused_c = got.topics.get(REFUSED_POSE_TOPIC)
    if refused_c is not None and len(refused_c) and len(poses):
        _, rt_ns, rstamp_ns = _series(refused_c)
        refused = collections.Counter(zip(rt_ns.tolist(), rstamp_ns.tolist(), strict=True))
        for k in np.flatnonzero(np.isin(pt_ns, rt_ns)).tolist():
            key = (int(pt_ns[k]), int(stamp_ns[k]))
            if refused[key] > 0:
                refused[key] -= 1
                valid[k] = False
    run.pose_valid = valid

    if ours:
        run.predicted = _series(got.topics.get(PREDICTED_POSE_TOPIC))[0]
        ref, _, ref_stamp_ns = _series(got.topics.get(REFERENCE_POSE_TOPIC))
        run.reference = ref
        if origin_ns is not None:
            run.tick_t = (ref_stamp_ns - origin_ns).astype(float) * 1e-9
        errs = got.topics.get(TRACKING_ERROR_TOPIC)
        if errs is not None and len(errs):
            et, _, (e1, e2, e3) = errs.sorted()
            run.error_t = _seconds(et)
            run.error = np.column_stack([e1, e2, e3])
        for t_ns, _, xs, ys in sorted(got.paths, key=lambda p: p[0]):
            run.paths.append((t_ns * 1e-9, xs, ys))
    return run


# --------------------------------------------------------------------------
# The node's older JSON flight logs
# --------------------------------------------------------------------------


_JSON_COLUMNS = {
    "/cmd_vel": ("t", "v", "omega"),
    "/pose": ("t", "stamp", "x", "y", "theta"),
    "/predicted_pose": ("t", "stamp", "x", "y", "theta"),
    "/tracking_error": ("t", "e1", "e2", "e3", "x_ref", "y_ref", "theta_ref"),
}
"""The numbers :func:`load_run` takes from an old JSON log's channels."""


def _number(v: Any) -> float:
    """A JSON number as a float; an integer too large for one as ±inf
    (which the tools refuse as not finite), never an OverflowError."""
    try:
        return float(v)
    except OverflowError:
        return math.inf if v > 0 else -math.inf


class _JsonCollector:
    """The :class:`delaytrack.logs.log.LogSink` behind :func:`load_run` for
    an old JSON log: each channel's numbers in one growing array, the
    reasons and validity beside them, events (at most :data:`MAX_EVENTS`)
    and reference paths (each within the pose budget)."""

    def __init__(self, path: Path, budget: walker.Budget):
        self.path, self.budget = path, budget
        self.flat = {topic: array("d") for topic in _JSON_COLUMNS}
        self.reasons: list[str] = []
        self.names: dict[str, str] = {}
        self.valid = array("b")
        self.events: list[tuple[float, str]] = []
        self.dropped_events = 0
        self.paths: list[tuple[float, FloatArray, FloatArray]] = []

    def add(self, topic: str, msg: dict[str, Any]) -> None:
        columns = _JSON_COLUMNS.get(topic)
        if columns is not None:
            self.flat[topic].extend([_number(msg[k]) for k in columns])
            if topic == "/cmd_vel":
                reason = str(msg["reason"])
                self.reasons.append(self.names.setdefault(reason, reason))
            elif topic == "/pose":
                self.valid.append(bool(msg["valid"]))
        elif topic == "/reference_path":
            if len(msg["x"]) > self.budget.path_poses or len(msg["y"]) > self.budget.path_poses:
                raise walker.OverBudget(
                    0, "path_poses", f"{self.path}: a /reference_path of over {self.budget.path_poses} points, the budget of a path"
                )
            xs = np.array([_number(v) for v in msg["x"]], dtype=float)
            self.paths.append((_number(msg["t"]), xs, np.array([_number(v) for v in msg["y"]], dtype=float)))
        elif topic == "/event":
            if len(self.events) < MAX_EVENTS:
                self.events.append((_number(msg["t"]), str(msg["message"])))
            else:
                self.dropped_events += 1

    def mark(self) -> tuple[dict[str, int], int, int, int, int, int]:
        return (
            {k: len(v) for k, v in self.flat.items()},
            len(self.reasons),
            len(self.valid),
            len(self.events),
            self.dropped_events,
            len(self.paths),
        )

    def rollback(self, mark: tuple[dict[str, int], int, int, int, int, int]) -> None:
        lengths, nr, nv, ne, self.dropped_events, npaths = mark
        for k, n in lengths.items():
            del self.flat[k][n:]
        del self.reasons[nr:], self.valid[nv:], self.events[ne:], self.paths[npaths:]

    def columns(self, topic: str) -> list[FloatArray]:
        width = len(_JSON_COLUMNS[topic])
        flat = self.flat[topic]
        rows = (np.frombuffer(flat, dtype=np.float64) if len(flat) else np.zeros(0)).reshape(-1, width)
        return [rows[:, k].copy() for k in range(width)]


def _run_from_json(path: Path, got: _JsonCollector, cut: str | None) -> Run:
    run = Run(path=path, kind="json", origin=0.0, cut=cut, pose_topic="/pose", cmd_topic="/cmd_vel")
    run.pose_type = "geometry_msgs/msg/PoseStamped"
    run.cmd_t, run.v, run.omega = got.columns("/cmd_vel")
    run.reason = got.reasons
    run.pose_t, run.pose_stamp, run.x, run.y, run.theta = got.columns("/pose")
    run.pose_valid = np.frombuffer(got.valid, dtype=np.int8).astype(bool) if len(got.valid) else np.zeros(0, dtype=bool)
    pred = got.columns("/predicted_pose")
    if len(pred[0]):
        run.predicted = Series(*pred)
    et, e1, e2, e3, xr, yr, thr = got.columns("/tracking_error")
    run.reference = Series(et, et.copy(), xr, yr, thr)
    run.error_t, run.tick_t = et, et.copy()
    run.error = np.column_stack([e1, e2, e3]) if len(et) else np.zeros((0, 3))
    run.paths = got.paths
    run.events = got.events
    if got.dropped_events:
        run.notes.append(f"{path}: {got.dropped_events} /event messages after the first {MAX_EVENTS} not kept")
    return run


def _from_json(path: Path, budget: walker.Budget = walker.DEFAULT_BUDGET) -> Run:
    from delaytrack.logs.log import LogCut, LogError, read_log

    got = _JsonCollector(path, budget)
    try:
        log = read_log(path, budget, got)
    except LogCut as e:
        raise RunCorrupt(str(e), e.offset, _run_from_json(path, got, e.log.cut)) from None
    except LogError as e:
        raise RunError(str(e)) from None
    return _run_from_json(path, got, log.cut)


# --------------------------------------------------------------------------
# Rows, for tests and export
# --------------------------------------------------------------------------


def topic_rows(data: rosbag.BagData) -> dict[str, list[dict[str, Any]]]:
    """Each topic's messages as table rows: ``t`` (log time, s) first, then
    the message's flattened fields (:func:`delaytrack.logs.bag.flatten`)."""
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name, info in data.topics.items() if info.known}
    for m in data.messages:
        rows.setdefault(m.topic, []).append({"t": m.t, **rosbag.flatten(m.msg)})
    return rows


def flight_rows(run: Run) -> dict[str, list[dict[str, Any]]]:
    """The run in the form of the old JSON flight log's channels
    (:mod:`delaytrack.logs.log`): ``/pose`` (``t, stamp, x, y, theta,
    valid``), ``/cmd_vel`` (``t, v, omega, reason``), ``/tracking_error``
    (``t, e1, e2, e3, x_ref, y_ref, theta_ref``), ``/predicted_pose``
    (``t, stamp, x, y, theta``), ``/reference_path`` (``t, x, y``) and
    ``/event`` (``t, message``); ``t`` on the node's reference clock (log
    time less :attr:`Run.origin`; the reference and error rows' ``t`` is
    their stamp less it, exactly the tick's time). For scripts written
    against the old log."""
    o = run.origin or 0.0
    reasons = run.reason if run.reason is not None else [""] * len(run.cmd_t)
    ref, pred = run.reference, run.predicted
    ref_t = run.tick_t if len(run.tick_t) == len(ref) else ref.t - o
    return {
        "/pose": [
            {"t": t - o, "stamp": s, "x": x, "y": y, "theta": th, "valid": bool(ok)}
            for t, s, x, y, th, ok in zip(run.pose_t, run.pose_stamp, run.x, run.y, run.theta, run.pose_valid, strict=True)
        ],
        "/cmd_vel": [
            {"t": t - o, "v": v, "omega": w, "reason": r} for t, v, w, r in zip(run.cmd_t, run.v, run.omega, reasons, strict=True)
        ],
        "/tracking_error": [
            {"t": t, "e1": e[0], "e2": e[1], "e3": e[2], "x_ref": x, "y_ref": y, "theta_ref": th}
            for t, e, x, y, th in zip(ref_t, run.error, ref.x, ref.y, ref.theta, strict=True)
        ],
        "/predicted_pose": [
            {"t": t - o, "stamp": s, "x": x, "y": y, "theta": th}
            for t, s, x, y, th in zip(pred.t, pred.stamp, pred.x, pred.y, pred.theta, strict=True)
        ],
        "/reference_path": [{"t": t - o, "x": list(xs), "y": list(ys)} for t, xs, ys in run.paths],
        "/event": [{"t": t - o, "message": m} for t, m in run.events],
    }


_PLAIN = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")
MAX_EXPORT_TOPICS = 256
"""The most topics one export writes (each is written through a file of
its own, open until the end)."""


def csv_name(topic: str) -> str:
    """The CSV file of a topic, one name per topic and back
    (:func:`topic_of_csv_name`): the name without its leading ``/``, each
    further ``/`` written ``.``, the letters, digits, ``_`` and ``-`` as
    they are and every other character as ``%XX`` per byte of its UTF-8
    (``%`` itself ``%25``, ``.`` ``%2E``); a topic that does not start
    with ``/`` (not a ROS 2 name) is prefixed ``%00``. So ``/a/b`` →
    ``a.b.csv``, ``/a_b`` → ``a_b.csv``, ``/a.b`` → ``a%2Eb.csv``,
    ``/delaytrack/tracking_error`` → ``delaytrack.tracking_error.csv``."""
    body, prefix = (topic[1:], "") if topic.startswith("/") else (topic, "%00")
    out = []
    for c in body:
        if c in _PLAIN:
            out.append(c)
        elif c == "/":
            out.append(".")
        else:
            out.append("".join(f"%{b:02X}" for b in c.encode("utf-8")))
    return f"{prefix}{''.join(out)}.csv"


def topic_of_csv_name(name: str) -> str:
    """The topic whose CSV file is ``name`` (the inverse of :func:`csv_name`)."""
    from urllib.parse import unquote_to_bytes

    stem = name.removesuffix(".csv")
    slash = "/"
    if stem.startswith("%00"):
        stem, slash = stem[3:], ""
    return slash + unquote_to_bytes(stem.replace(".", "/")).decode("utf-8")


class ExportError(RunError):
    """An export that would overwrite a file (without ``force``) or write
    through a link or onto something not a regular file: nothing written."""


class _WriteFailed(Exception):
    """A spool could not be written (disk full …): the export's own
    failure, not the log's, raised as the OSError it carries."""

    def __init__(self, error: OSError):
        super().__init__(str(error))
        self.error = error


class _Spool:
    """One topic's rows on disk as they come (a file of the output folder,
    made with O_EXCL), each row's byte offset, log time and field count
    kept in arrays; the CSV is written from it at the end, with the union
    of the rows' columns as its header (in order of first use) and the
    rows in log-time order."""

    def __init__(self, out: Path):
        fd, name = tempfile.mkstemp(dir=out, prefix=".delaytrack-export-", suffix=".rows")
        self.path = Path(name)
        self.file = os.fdopen(fd, "w+b")
        self.columns: dict[str, int] = {"t": 0}
        self.names: tuple[str, ...] | None = None
        """The fixed-shape columns (after ``t``) this topic's rows have had."""
        self.starts = array("q")
        self.times = array("Q")
        self.widths = array("q")
        self.pos = 0

    def add(self, log_time: int, row: dict[str, Any]) -> None:
        try:
            self._add(log_time, row)
        except OSError as e:
            raise _WriteFailed(e) from None

    def _add(self, log_time: int, row: dict[str, Any]) -> None:
        cols = self.columns
        for k in row:
            if k not in cols:
                cols[k] = len(cols)
        values: list[Any] = [""] * len(cols)
        for k, v in row.items():
            values[cols[k]] = v
        line = _csv_line(values)
        self.file.write(line)
        self.starts.append(self.pos)
        self.times.append(log_time)
        self.widths.append(len(cols))
        self.pos += len(line)

    def add_fixed(self, log_time: int, names: tuple[str, ...], values: tuple[Any, ...]) -> bool:
        """A row of a topic whose columns are ``t`` and ``names``, in that
        order (a fixed-shape message), written without a dict; ``False``
        when the topic's columns are others (then :meth:`add` it)."""
        if self.names is not names:
            if len(self.columns) != len(names) + 1 or list(self.columns)[1:] != list(names):
                return False
            self.names = names
        line = _csv_line(values)
        try:
            self.file.write(line)
        except OSError as e:
            raise _WriteFailed(e) from None
        self.starts.append(self.pos)
        self.times.append(log_time)
        self.widths.append(len(values))
        self.pos += len(line)
        return True

    def mark(self) -> tuple[int, int, int]:
        return self.pos, len(self.starts), len(self.columns)

    def rollback(self, mark: tuple[int, int, int]) -> None:
        self.pos, n, ncols = mark
        self.file.truncate(self.pos)
        self.file.seek(self.pos)
        del self.starts[n:], self.times[n:], self.widths[n:]
        self.columns = dict(list(self.columns.items())[:ncols])
        self.names = None

    def __len__(self) -> int:
        return len(self.starts)

    def write_csv(self, into: IO[bytes]) -> None:
        self.file.flush()
        into.write(_csv_line(list(self.columns)))
        width = len(self.columns)
        n = len(self.starts)
        order = np.argsort(np.frombuffer(self.times, dtype=np.uint64), kind="stable") if n else np.zeros(0, dtype=np.int64)
        in_order = bool(np.all(order == np.arange(n)))
        ends = list(self.starts[1:]) + [self.pos]
        self.file.seek(0)
        for k in range(n) if in_order else order.tolist():
            if not in_order:
                self.file.seek(self.starts[k])
            line = self.file.read(ends[k] - self.starts[k])
            pad = width - self.widths[k]
            into.write(line[:-2] + b"," * pad + line[-2:] if pad else line)

    def close(self) -> None:
        self.file.close()
        self.path.unlink(missing_ok=True)


_LINE = io.StringIO()
_WRITER = csv.writer(_LINE)


def _csv_line(values: Sequence[Any]) -> bytes:
    """One CSV row (``\r\n`` ended, as the csv module writes), UTF-8."""
    _LINE.seek(0)
    _LINE.truncate()
    _WRITER.writerow(values)
    return _LINE.getvalue().encode("utf-8")


class _Exporter:
    """The :class:`delaytrack.logs.bag.MessageSink` behind :func:`export_csv`:
    each message flattened into a row of its topic's spool, let go."""

    def __init__(self, out: Path, path: Path):
        self.out, self.path = out, path
        self.spools: dict[str, _Spool] = {}

    def add_flat(self, topic: str, log_time: int, cls: type[Any], values: tuple[Any, ...]) -> None:
        """A message's :func:`delaytrack.logs.bag.flat_values`, read without building it."""
        flat = rosbag.flat_getter(cls)
        assert flat is not None  # the classes flat_values reads are of fixed shape
        names = flat[0]
        spool = self.spools.get(topic)
        row = (log_time * 1e-9, *values)
        if spool is None or not spool.add_fixed(log_time, names, row):
            self.row(topic, log_time, dict(zip(("t", *names), row, strict=True)))

    def add(self, topic: str, log_time: int, msg: Any) -> None:
        flat = rosbag.flat_getter(type(msg))
        if flat is None:
            self.row(topic, log_time, {"t": log_time * 1e-9, **rosbag.flatten(msg)})
            return
        names, values = flat
        spool = self.spools.get(topic)
        if spool is None or not spool.add_fixed(log_time, names, (log_time * 1e-9, *values(msg))):
            self.row(topic, log_time, dict(zip(("t", *names), (log_time * 1e-9, *values(msg)), strict=True)))

    def row(self, topic: str, log_time: int, row: dict[str, Any]) -> None:
        spool = self.spools.get(topic)
        if spool is None:
            if len(self.spools) >= MAX_EXPORT_TOPICS:  # each spool holds a file open
                raise RunError(f"{self.path}: more than {MAX_EXPORT_TOPICS} topics to export (the most one export writes)")
            try:
                spool = self.spools[topic] = _Spool(self.out)
            except OSError as e:
                raise _WriteFailed(e) from None
        spool.add(log_time, row)

    def mark(self) -> dict[str, tuple[int, int, int]]:
        return {topic: sp.mark() for topic, sp in self.spools.items()}

    def rollback(self, mark: dict[str, tuple[int, int, int]]) -> None:
        for topic in list(self.spools):
            if topic in mark:
                self.spools[topic].rollback(mark[topic])
            else:
                self.spools.pop(topic).close()

    def close(self) -> None:
        for sp in self.spools.values():
            sp.close()


class _JsonRows:
    """An old JSON log's messages as the exporter's rows: ``t`` first, the
    fields as they are, an array's elements as ``x[0]`` …"""

    def __init__(self, into: _Exporter):
        self.into = into

    def add(self, topic: str, msg: dict[str, Any]) -> None:
        if not isinstance(msg, dict):  # a channel the log does not define may hold any JSON
            msg = {"value": msg}
        row: dict[str, Any] = {"t": msg.get("t")}
        for k, v in msg.items():
            if isinstance(v, list):
                row.update({f"{k}[{i}]": x for i, x in enumerate(v)})
            elif k != "t":
                row[k] = v
        self.into.row(topic, 0, row)

    def mark(self) -> dict[str, tuple[int, int, int]]:
        return self.into.mark()

    def rollback(self, mark: dict[str, tuple[int, int, int]]) -> None:
        self.into.rollback(mark)


def _check_target(target: Path, force: bool) -> None:
    """Refuses a destination that exists (unless ``force``), and one that
    is a link or not a regular file, even with ``force``."""
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        raise ExportError(f"{target}: is a symbolic link; not written through or replaced (remove it)")
    if not stat.S_ISREG(st.st_mode):
        raise ExportError(f"{target}: exists and is not a regular file; not replaced")
    if not force:
        raise ExportError(f"{target}: exists; not overwritten (--force to replace it)")


def _write_new(target: Path, write: Any) -> None:
    """Writes ``target`` through a new file of its folder (O_EXCL) and
    renames it onto the name (``os.replace``: the name's link, if one
    appeared meanwhile, is replaced, never followed)."""
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".delaytrack-export-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def export_csv(
    path: str | Path,
    out: str | Path,
    force: bool = False,
    budget: walker.Budget = walker.DEFAULT_BUDGET,
) -> tuple[list[tuple[Path, int]], str | None, list[str]]:
    """One CSV per topic of the log ``path`` in ``out`` (named by
    :func:`csv_name`): a header row, then one row per message in log-time
    order, ``t`` (log time, s) first, then the message's flattened fields
    (:func:`delaytrack.logs.bag.flatten`; an old JSON log's fields as they
    are, arrays as ``x[0]`` …), for MATLAB (``readtable``) and
    spreadsheets. A topic whose messages vary in shape (a path's poses) has
    the union of their columns, empty where a message has none. The
    scenario the log holds goes to ``scenario.toml``.

    The log is read as a stream (each message's row goes to a file of
    ``out`` as it is read), within ``budget``. No file is overwritten
    unless ``force``; a destination that is a symbolic link or not a
    regular file is refused even then (the link is neither followed nor
    replaced). Each file is written under a new name in ``out`` (O_EXCL)
    and renamed onto its own at the end.

    Returns (each CSV and its row count, the cut note or None, notes on
    topics not exported). Raises :class:`RunCorrupt` after writing what
    was read before a corrupt record (its ``run`` is empty),
    :class:`ExportError` before writing anything when a destination is
    refused, and :class:`RunError` for a file that is not a log or is over
    the budget.
    """
    path, out = Path(path), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sink = _Exporter(out, path)
    try:
        return _export(path, out, force, budget, sink)
    except _WriteFailed as e:
        raise e.error from None
    finally:
        sink.close()


def _export(
    path: Path, out: Path, force: bool, budget: walker.Budget, sink: _Exporter
) -> tuple[list[tuple[Path, int]], str | None, list[str]]:
    corrupt: RunCorrupt | None = None
    notes: list[str] = []
    scenario: str | None = None
    cut: str | None = None
    try:
        data: rosbag.BagData | None = rosbag.read_bag(path, None, budget, sink)
    except rosbag.BagCorrupt as e:
        corrupt, data = RunCorrupt(str(e), e.offset, Run(path=path)), e.bag
    except rosbag.NotABag as e:
        if e.profile is None or path.is_dir():
            raise RunError(str(e)) from None
        data = None
    except rosbag.BagError as e:
        raise RunError(str(e)) from None
    topics: list[str]
    if data is not None:
        cut = data.cut
        scenario = data.scenario
        notes = [f"{topic}: not exported ({why})" for topic, why in sorted(data.skipped.items())]
        topics = sorted(name for name, info in data.topics.items() if info.known)
    else:
        from delaytrack.logs.log import LogCut, LogError, read_log

        try:
            log = read_log(path, budget, _JsonRows(sink))
        except LogCut as e:
            corrupt, log = RunCorrupt(str(e), e.offset, Run(path=path, kind="json")), e.log
        except LogError as e:
            raise RunError(str(e)) from None
        cut = log.cut
        topics = sorted(set(log) | set(sink.spools))
    empty: dict[str, _Spool | None] = {t: None for t in topics}
    empty.update(sink.spools)
    targets: list[tuple[Path, _Spool | None]] = []
    for topic, spool in sorted(empty.items()):
        name = csv_name(topic)
        if len(name.encode("utf-8")) > 255:
            notes.append(f"{topic}: not exported (its file name, {name[:40]}…, would be over 255 bytes)")
            continue
        targets.append((out / name, spool))
    scenario_target = out / "scenario.toml"
    for target in [t for t, _ in targets] + ([scenario_target] if scenario is not None else []):
        _check_target(target, force)
    written = []
    for target, spool in targets:
        if spool is None:
            _write_new(target, lambda f: f.write(_csv_line(["t"])))
            written.append((target, 0))
        else:
            _write_new(target, spool.write_csv)
            written.append((target, len(spool)))
    if scenario is not None:
        text = scenario.encode("utf-8")
        _write_new(scenario_target, lambda f: f.write(text))
    if corrupt is not None:
        raise corrupt
    return written, cut, notes
