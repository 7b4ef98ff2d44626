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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from delaytrack.logs import bag as rosbag
from delaytrack.logs import msgdefs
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
) -> Run:
    """The run in the log ``path`` (see the module's docstring).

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
        topic named that the bag lacks, or (old JSON logs) a message
        without one of its fields.
    """
    path = Path(path)
    if not path.exists():
        raise RunError(f"{path}: no such file")
    try:
        data = rosbag.read_bag(path)
    except rosbag.BagCorrupt as e:
        run = _from_bag(e.bag, pose_topic, cmd_topic, pose_type, lenient=True)
        raise RunCorrupt(str(e), e.offset, run) from None
    except rosbag.NotABag as e:
        if e.profile is not None and e.profile != rosbag.PROFILE and not path.is_dir():
            return _from_json(path)
        raise RunError(str(e)) from None
    except rosbag.BagError as e:
        raise RunError(str(e)) from None
    return _from_bag(data, pose_topic, cmd_topic, pose_type)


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


def _series(messages: list[rosbag.BagMessage]) -> Series:
    rows = [(m.t, rosbag.stamp_seconds(m.msg) or 0.0, *rosbag.planar_pose(m.msg)) for m in messages]
    a = np.array(rows, dtype=float).reshape(-1, 5)
    return Series(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def _from_bag(data: rosbag.BagData, pose_topic: str | None, cmd_topic: str | None, pose_type: str | None, lenient: bool = False) -> Run:
    types = _pose_types(pose_type)
    ours = _node_wrote(data)
    # A bag without messages (a writer killed before its first flush) is an
    # empty run, not a bag without a pose topic.
    lenient = lenient or not data.messages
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

    by_topic: dict[str, list[rosbag.BagMessage]] = collections.defaultdict(list)
    reasons: list[str] = []
    reason = ""
    origin_ns: int | None = None
    cmd_rows: list[tuple[float, float, float]] = []
    for m in data.messages:
        if m.topic == ctopic:
            cmd_rows.append((m.t, *rosbag.planar_command(m.msg)))
            reasons.append(reason)
        elif m.topic == ROSOUT and isinstance(m.msg, msgs.Log):
            if ours and m.msg.name != NODE_NAME:
                continue
            if m.msg.msg.startswith(REASON_PREFIX):
                reason = m.msg.msg[len(REASON_PREFIX) :]
            else:
                if ours and origin_ns is None and m.msg.msg.startswith(START_EVENT):
                    origin_ns = m.msg.stamp.sec * 1_000_000_000 + m.msg.stamp.nanosec
                    run.origin = origin_ns * 1e-9
                run.events.append((m.t, m.msg.msg))
        else:
            by_topic[m.topic].append(m)
    c = np.array(cmd_rows, dtype=float).reshape(-1, 3)
    run.cmd_t, run.v, run.omega = c[:, 0], c[:, 1], c[:, 2]
    if ours:
        run.reason = reasons

    poses = _series(by_topic.get(ptopic, []))
    run.pose_t, run.pose_stamp, run.x, run.y, run.theta = poses.t, poses.stamp, poses.x, poses.y, poses.theta
    refused = collections.Counter((m.log_time, rosbag.stamp_seconds(m.msg)) for m in by_topic.get(REFUSED_POSE_TOPIC, []))
    valid = []
    for m in by_topic.get(ptopic, []):
        key = (m.log_time, rosbag.stamp_seconds(m.msg))
        if refused[key] > 0:
            refused[key] -= 1
            valid.append(False)
        else:
            valid.append(True)
    run.pose_valid = np.array(valid, dtype=bool)

    if ours:
        run.predicted = _series(by_topic.get(PREDICTED_POSE_TOPIC, []))
        refs = by_topic.get(REFERENCE_POSE_TOPIC, [])
        run.reference = _series(refs)
        if origin_ns is not None:
            ns = [m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec - origin_ns for m in refs]
            run.tick_t = np.array(ns, dtype=float) * 1e-9
        errs = by_topic.get(TRACKING_ERROR_TOPIC, [])
        run.error_t = np.array([m.t for m in errs], dtype=float)
        run.error = np.array([(m.msg.vector.x, m.msg.vector.y, m.msg.vector.z) for m in errs], dtype=float).reshape(-1, 3)
        for m in by_topic.get(REFERENCE_PATH_TOPIC, []):
            xs = np.array([p.pose.position.x for p in m.msg.poses], dtype=float)
            ys = np.array([p.pose.position.y for p in m.msg.poses], dtype=float)
            run.paths.append((m.t, xs, ys))
    return run


# --------------------------------------------------------------------------
# The node's older JSON flight logs
# --------------------------------------------------------------------------


def _column(rows: list[dict[str, Any]], key: str) -> FloatArray:
    return np.array([r[key] for r in rows], dtype=float)


def _run_from_json(path: Path, log: Any) -> Run:
    run = Run(path=path, kind="json", origin=0.0, cut=log.cut, pose_topic="/pose", cmd_topic="/cmd_vel")
    run.pose_type = "geometry_msgs/msg/PoseStamped"
    cmds = log.get("/cmd_vel", [])
    run.cmd_t, run.v, run.omega = _column(cmds, "t"), _column(cmds, "v"), _column(cmds, "omega")
    run.reason = [str(c["reason"]) for c in cmds]
    poses = log.get("/pose", [])
    run.pose_t, run.pose_stamp = _column(poses, "t"), _column(poses, "stamp")
    run.x, run.y, run.theta = _column(poses, "x"), _column(poses, "y"), _column(poses, "theta")
    run.pose_valid = np.array([bool(p["valid"]) for p in poses], dtype=bool)
    pred = log.get("/predicted_pose") or []
    if pred:
        run.predicted = Series(_column(pred, "t"), _column(pred, "stamp"), _column(pred, "x"), _column(pred, "y"), _column(pred, "theta"))
    errs = log.get("/tracking_error", [])
    et = _column(errs, "t")
    run.reference = Series(et, et.copy(), _column(errs, "x_ref"), _column(errs, "y_ref"), _column(errs, "theta_ref"))
    run.error_t, run.tick_t = et, et.copy()
    run.error = np.column_stack([_column(errs, k) for k in ("e1", "e2", "e3")]) if errs else np.zeros((0, 3))
    for p in log.get("/reference_path") or []:
        run.paths.append((float(p["t"]), np.array(p["x"], dtype=float), np.array(p["y"], dtype=float)))
    run.events = [(float(e["t"]), str(e["message"])) for e in log.get("/event", [])]
    return run


def _from_json(path: Path) -> Run:
    from delaytrack.logs.log import LogCut, LogError, read_log

    try:
        log = read_log(path)
    except LogCut as e:
        raise RunCorrupt(str(e), e.offset, _run_from_json(path, e.log)) from None
    except LogError as e:
        raise RunError(str(e)) from None
    return _run_from_json(path, log)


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


def csv_name(topic: str) -> str:
    """The CSV file of a topic: its name without the leading slash, the
    others replaced by ``_`` (``/delaytrack/tracking_error`` →
    ``delaytrack_tracking_error.csv``)."""
    stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in topic.strip("/").replace("/", "_"))
    return f"{stem or 'topic'}.csv"


def export_csv(path: str | Path, out: str | Path) -> tuple[list[tuple[Path, int]], str | None, list[str]]:
    """One CSV per topic of the log ``path`` in ``out``: a header row, then
    one row per message, ``t`` (log time, s) first, then the message's
    flattened fields (:func:`delaytrack.logs.bag.flatten`; an old JSON log's
    fields as they are, arrays as ``x[0]`` …), for MATLAB
    (``readtable``) and spreadsheets. A topic whose messages vary in shape
    (a path's poses) has the union of their columns, empty where a
    message has none. The scenario the log holds goes to ``scenario.toml``.

    Returns (each CSV and its row count, the cut note or None, notes on
    topics not exported). Raises :class:`RunCorrupt` after writing what
    was read before a corrupt record (its ``run`` is empty), and
    :class:`RunError` for a file that is not a log.
    """
    import csv

    path, out = Path(path), Path(out)
    corrupt: rosbag.BagCorrupt | None = None
    notes: list[str] = []
    scenario: str | None = None
    try:
        data = rosbag.read_bag(path)
    except rosbag.BagCorrupt as e:
        corrupt, data = e, e.bag
    except rosbag.NotABag as e:
        if e.profile is None or path.is_dir():
            raise RunError(str(e)) from None
        data = None
    except rosbag.BagError as e:
        raise RunError(str(e)) from None
    if data is not None:
        tables = topic_rows(data)
        cut = data.cut
        scenario = data.scenario
        notes = [f"{topic}: not exported ({why})" for topic, why in sorted(data.skipped.items())]
    else:
        from delaytrack.logs.log import LogCut, LogError, read_log

        json_corrupt: LogCut | None = None
        try:
            log = read_log(path)
        except LogCut as e:
            json_corrupt, log = e, e.log
        except LogError as e:
            raise RunError(str(e)) from None
        tables = {}
        for topic, rows in log.items():
            flat = []
            for r in rows:
                row: dict[str, Any] = {"t": r.get("t")}
                for k, v in r.items():
                    if isinstance(v, list):
                        row.update({f"{k}[{i}]": x for i, x in enumerate(v)})
                    elif k != "t":
                        row[k] = v
                flat.append(row)
            tables[topic] = flat
        cut = log.cut
        if json_corrupt is not None:
            _write_tables(tables, out, csv)
            raise RunCorrupt(str(json_corrupt), json_corrupt.offset, Run(path=path, kind="json"))
    written = _write_tables(tables, out, csv)
    if scenario is not None:
        (out / "scenario.toml").write_text(scenario, encoding="utf-8")
    if corrupt is not None:
        raise RunCorrupt(str(corrupt), corrupt.offset, Run(path=path))
    return written, cut, notes


def _write_tables(tables: dict[str, list[dict[str, Any]]], out: Path, csv: Any) -> list[tuple[Path, int]]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for topic, rows in sorted(tables.items()):
        columns: dict[str, None] = {"t": None}
        for r in rows:
            columns.update(dict.fromkeys(r))
        target = out / csv_name(topic)
        with target.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=list(columns), restval="")
            w.writeheader()
            w.writerows(rows)
        written.append((target, len(rows)))
    return written
