"""rosbag2 MCAP files: the one writer and the one reader of ROS 2 bags.

A rosbag2 MCAP file (the ``mcap`` storage plugin of ``ros2 bag``, the default
since ROS 2 Iron) is an MCAP file of profile ``ros2``: one schema per message
type, named ``pkg/msg/Type``, of encoding ``ros2msg`` (the ``.msg`` text with
its dependencies, :mod:`delaytrack.logs.msgdefs`); one channel per topic,
under its ROS name, of message encoding ``cdr``, whose metadata holds
``offered_qos_profiles`` (the publishers' QoS, YAML) and, from ROS 2 Jazzy
on, ``topic_type_hash``; and messages whose data is the CDR of the message
with its 4-byte encapsulation header (what the DDS wire carries and what
``msg.serialize()`` of :mod:`delaytrack.ros.msgs` gives; :func:`encode` and
:func:`decode` make and read those bytes, with struct for the commonest
types and cyclonedds for the rest). Each message has a log time (when it
was received or published, ns since the epoch) and a publish time.

Writing (:class:`BagWriter`, from one thread). Messages go into zstd-compressed chunks, each
with the CRC-32 of its records; the chunk in progress is closed, written and
the file flushed at least every ``flush_every`` seconds (1 s), so a process
killed at any moment loses only the messages of its last second. Closing
adds the data section's CRC-32 and the summary (statistics, chunk and
metadata indexes) with its own CRC-32. The scenario and the command line
go in as MCAP metadata records (:data:`SCENARIO`, :data:`COMMAND_LINE`) at
the start of the file, so that even a cut file says what produced it.

Reading (:func:`read_bag`: a file, or a bag directory as ``ros2 bag
record`` leaves it) walks the records itself (:mod:`delaytrack.logs.walker`:
opcode u8, length u64 LE, body) and is strict; it reads any rosbag2 MCAP
file, delaytrack's own and other programs'. It streams: each message is
decoded as it is met and kept in :attr:`BagData.messages`, or handed to a
:class:`MessageSink` that keeps what it needs and lets the message go,
within a :class:`delaytrack.logs.walker.Budget` (messages, bytes of a chunk
and of the file, poses of a path); over it, :class:`BagTooLarge`.


* a file cut short at its end (no footer: the writer was killed) is read up
  to its last whole chunk; :attr:`BagData.cut` says where it ends and how
  many messages were read. This is not an error;
* a corrupt record (a chunk whose CRC or size does not match, a length that
  runs past the end of a closed file or disagrees with the record's own
  fields, an unknown opcode, a message index that does not describe its
  chunk, a gap in a delaytrack bag's per-channel sequence, a data-section
  or summary CRC that does not match, message counts that disagree with the
  statistics, a CDR payload that does not decode) stops reading with
  :class:`BagCorrupt`, which names the byte offset and the number of
  messages read and carries them;
* topics of a type delaytrack does not know (a camera, a laser scan), or
  whose schema text disagrees with the ROS 2 definition, are listed in
  :attr:`BagData.skipped` with a note, not decoded, and are not an error.
"""

from __future__ import annotations

import dataclasses
import json
import math
import mmap
import re
import struct
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple, Protocol

from mcap.writer import CompressionType, Writer

from delaytrack.logs import msgdefs, walker
from delaytrack.ros import msgs

SCENARIO = "delaytrack.scenario"
"""Name of the MCAP metadata record that holds the scenario (TOML text, key
``text``)."""
COMMAND_LINE = "delaytrack.command_line"
"""Name of the MCAP metadata record that holds the command line that wrote
the bag (key ``text``)."""

PROFILE = "ros2"
LIBRARY = "delaytrack"
"""The Header record's library string; bags that carry it promise
per-channel sequences counting from 0 and a CRC on every chunk."""

ROS_TYPES: dict[str, type[Any]] = {
    "builtin_interfaces/msg/Time": msgs.Time,
    "std_msgs/msg/Header": msgs.Header,
    "geometry_msgs/msg/Point": msgs.Point,
    "geometry_msgs/msg/Quaternion": msgs.Quaternion,
    "geometry_msgs/msg/Vector3": msgs.Vector3,
    "geometry_msgs/msg/Pose": msgs.Pose,
    "geometry_msgs/msg/PoseStamped": msgs.PoseStamped,
    "geometry_msgs/msg/PoseWithCovariance": msgs.PoseWithCovariance,
    "geometry_msgs/msg/Twist": msgs.Twist,
    "geometry_msgs/msg/TwistStamped": msgs.TwistStamped,
    "geometry_msgs/msg/TwistWithCovariance": msgs.TwistWithCovariance,
    "geometry_msgs/msg/Vector3Stamped": msgs.Vector3Stamped,
    "nav_msgs/msg/Odometry": msgs.Odometry,
    "nav_msgs/msg/Path": msgs.Path,
    "rcl_interfaces/msg/Log": msgs.Log,
}
"""The message class of each ROS 2 type delaytrack reads and writes."""

_TYPE_NAMES: dict[type[Any], str] = {cls: name for name, cls in ROS_TYPES.items()}

_CHUNK_BYTES = 1 << 22
"""Largest chunk (uncompressed bytes) before the writer closes it on its own;
larger than a second of messages, so chunks close on the flush timer."""


# --------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------

_INFINITE = (9223372036, 854775807)
"""RMW_DURATION_INFINITE (s, ns), as rosbag2 writes an unset deadline."""


@dataclass(frozen=True)
class Qos:
    """The QoS a topic was published with, as rosbag2 records it.

    ``history`` is ``keep_last`` or ``keep_all``; ``reliability``
    ``reliable`` or ``best_effort``; ``durability`` ``volatile`` or
    ``transient_local``; ``lifespan`` in seconds (``None``: infinite).
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    lifespan: float | None = None

    def to_yaml(self) -> str:
        """One entry of ``offered_qos_profiles`` in rosbag2's format of
        bag version 9 (ROS 2 Jazzy): enum names, durations as sec/nsec."""
        if self.lifespan is None:
            life = _INFINITE
        else:
            ns = round(self.lifespan * 1e9)
            life = (ns // 1_000_000_000, ns % 1_000_000_000)
        return (
            f"- history: {self.history}\n"
            f"  depth: {self.depth}\n"
            f"  reliability: {self.reliability}\n"
            f"  durability: {self.durability}\n"
            f"  deadline:\n    sec: {_INFINITE[0]}\n    nsec: {_INFINITE[1]}\n"
            f"  lifespan:\n    sec: {life[0]}\n    nsec: {life[1]}\n"
            "  liveliness: automatic\n"
            f"  liveliness_lease_duration:\n    sec: {_INFINITE[0]}\n    nsec: {_INFINITE[1]}\n"
            "  avoid_ros_namespace_conventions: false"
        )

    def as_dict(self) -> dict[str, Any]:
        """The same entry as a mapping (the form of rosbag2's metadata)."""
        life = _INFINITE if self.lifespan is None else divmod(round(self.lifespan * 1e9), 1_000_000_000)
        inf = {"sec": _INFINITE[0], "nsec": _INFINITE[1]}
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": dict(inf),
            "lifespan": {"sec": life[0], "nsec": life[1]},
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(inf),
            "avoid_ros_namespace_conventions": False,
        }


QOS_DEFAULT = Qos()
"""rclcpp's default publisher QoS: reliable, volatile, keep last 10."""
QOS_SENSOR = Qos(depth=5, reliability="best_effort")
"""rclcpp's SensorDataQoS: best effort, keep last 5."""
QOS_ROSOUT = Qos(depth=1000, durability="transient_local", lifespan=10.0)
"""rcl's ``/rosout`` QoS: reliable, transient local, keep last 1000, 10 s lifespan."""
QOS_LATCHED = Qos(depth=1, durability="transient_local")
"""A latched topic's QoS (``/map``, the node's reference paths): reliable,
transient local, keep last 1."""


# --------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------


def type_name(msg_or_class: Any) -> str:
    """``pkg/msg/Type`` of a message (or class) of :mod:`delaytrack.ros.msgs`."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    try:
        return _TYPE_NAMES[cls]
    except KeyError:
        raise TypeError(f"{cls.__name__} is not a ROS 2 message type delaytrack writes") from None


# Encoders of the commonest types written with struct, byte for byte what
# cyclonedds's ``serialize`` writes (``tests/test_bag.py`` compares them),
# several times faster; anything they cannot pack goes to ``serialize``.
_HEAD_LE = b"\x00\x01\x00\x00"
_TIME = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_W3, _W6, _W7 = struct.Struct("<3d"), struct.Struct("<6d"), struct.Struct("<7d")
_W85 = struct.Struct("<85d")


def _put_string(b: bytearray, text: str) -> None:
    b += bytes(-(len(b) - 4) % 4)
    raw = text.encode("utf-8")
    b += _U32.pack(len(raw) + 1)
    b += raw
    b += b"\x00"


def _put_header(h: msgs.Header, pad: bool = True) -> bytearray:
    """Encapsulation and Header; ``pad``: then aligned for a float64."""
    b = bytearray(_HEAD_LE)
    b += _TIME.pack(h.stamp.sec, h.stamp.nanosec)
    _put_string(b, h.frame_id)
    if pad:
        b += bytes(-(len(b) - 4) % 8)
    return b


def _pose_values(p: msgs.Pose) -> tuple[float, ...]:
    q = p.orientation
    return (p.position.x, p.position.y, p.position.z, q.x, q.y, q.z, q.w)


def _twist_values(t: msgs.Twist) -> tuple[float, ...]:
    return (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)


def _enc_twist(msg: Any) -> bytes:
    return _HEAD_LE + _W6.pack(*_twist_values(msg))


def _enc_pose_stamped(msg: Any) -> bytes:
    return bytes(_put_header(msg.header) + _W7.pack(*_pose_values(msg.pose)))


def _enc_twist_stamped(msg: Any) -> bytes:
    return bytes(_put_header(msg.header) + _W6.pack(*_twist_values(msg.twist)))


def _enc_vector3_stamped(msg: Any) -> bytes:
    v = msg.vector
    return bytes(_put_header(msg.header) + _W3.pack(v.x, v.y, v.z))


def _enc_odometry(msg: Any) -> bytes:
    b = _put_header(msg.header, pad=False)
    _put_string(b, msg.child_frame_id)
    b += bytes(-(len(b) - 4) % 8)
    pose, twist = msg.pose, msg.twist
    if len(pose.covariance) != 36 or len(twist.covariance) != 36:
        raise ValueError("covariance of 36")
    b += _W85.pack(*_pose_values(pose.pose), *pose.covariance, *_twist_values(twist.twist), *twist.covariance)
    return bytes(b)


_FAST_ENCODE: dict[type[Any], Any] = {
    msgs.Twist: _enc_twist,
    msgs.PoseStamped: _enc_pose_stamped,
    msgs.TwistStamped: _enc_twist_stamped,
    msgs.Vector3Stamped: _enc_vector3_stamped,
    msgs.Odometry: _enc_odometry,
}


def encode(msg: Any) -> bytes:
    """The CDR payload of ``msg`` (encapsulation header first), as
    ``msg.serialize()`` gives it."""
    fast = _FAST_ENCODE.get(type(msg))
    if fast is not None:
        try:
            return bytes(fast(msg))
        except (struct.error, ValueError, TypeError, AttributeError):
            pass
    return bytes(msg.serialize())


class BagWriter:
    """Writes a rosbag2 MCAP file (see the module's docstring).

    Parameters
    ----------
    path
        The ``.mcap`` file to create (replaced if it exists).
    metadata
        MCAP metadata records to write first, name → text (each a record of
        that name with one key, ``text``); :data:`SCENARIO` and
        :data:`COMMAND_LINE` by convention.
    flush_every
        Longest time (s) a written message waits in memory: :meth:`write`
        closes the chunk in progress once the last flush is this old. A
        caller whose messages may pause calls :meth:`flush` from a timer.
    compression
        ``"zstd"`` (default), ``"lz4"`` or ``""`` (none).
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, str] | None = None,
        *,
        flush_every: float = 1.0,
        compression: str = "zstd",
    ) -> None:
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
        if compression not in kinds:
            raise ValueError(f"compression {compression!r}: one of 'zstd', 'lz4', ''")
        self.path = Path(path)
        self._file: IO[bytes] = self.path.open("wb")
        self._writer = Writer(
            self._file,
            chunk_size=_CHUNK_BYTES,
            compression=kinds[compression],
            use_chunking=True,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        for name, text in (metadata or {}).items():
            self._writer.add_metadata(name, {"text": text})
        # Magic, header and metadata on disk at once: a bag killed before
        # its first message still reads as an (empty) bag that says what
        # wrote it.
        self._file.flush()
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, tuple[int, str, Qos]] = {}
        self.counts: dict[str, int] = {}
        """Messages written, by topic."""
        self._flush_every = flush_every
        self._last_flush = time.monotonic()
        self._start_ns: int | None = None
        self._end_ns = 0
        self._closed = False

    def add_topic(self, topic: str, msgtype: str | type[Any], qos: Qos = QOS_DEFAULT) -> None:
        """Declares ``topic`` (its ROS name) of ``msgtype`` (``pkg/msg/Type``
        or a class of :mod:`delaytrack.ros.msgs`) with the QoS it is
        published with. :meth:`write` declares an undeclared topic with
        :data:`QOS_DEFAULT`."""
        name = msgdefs.normalize(msgtype) if isinstance(msgtype, str) else type_name(msgtype)
        if name not in ROS_TYPES:
            raise TypeError(f"{name} is not a ROS 2 message type delaytrack writes")
        if topic in self._topics:
            if self._topics[topic][1] != name:
                raise ValueError(f"{topic} is declared as {self._topics[topic][1]}, not {name}")
            return
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name=name, encoding="ros2msg", data=msgdefs.DEFINITIONS[name].encode())
        cid = self._writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=self._schemas[name],
            metadata={"offered_qos_profiles": qos.to_yaml(), "topic_type_hash": msgdefs.TYPE_HASHES[name]},
        )
        self._topics[topic] = (cid, name, qos)
        self.counts[topic] = 0

    def write(self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Writes ``msg`` on ``topic`` at ``log_time_ns`` (ns since the epoch:
        when it was received or published; ``publish_time_ns`` defaults to
        it). The message keeps its own header stamp."""
        if self._closed:
            return
        name = type_name(msg)
        if topic not in self._topics:
            self.add_topic(topic, name)
        cid, declared, _ = self._topics[topic]
        if declared != name:
            raise TypeError(f"{topic} carries {declared}, not {name}")
        log_time_ns = int(log_time_ns)
        publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        self._writer.add_message(cid, log_time=log_time_ns, data=encode(msg), publish_time=publish, sequence=self.counts[topic])
        self.counts[topic] += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)
        if time.monotonic() - self._last_flush >= self._flush_every:
            self.flush()

    def flush(self) -> None:
        """Closes the chunk in progress, writes it and flushes the file."""
        if self._closed:
            return
        flush = getattr(self._writer, "flush", None)
        if flush is not None:
            flush()
        else:
            # mcap before 1.5 has no Writer.flush; its private chunk closer
            # (the one finish() calls) writes the chunk and its indexes.
            self._writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
            self._file.flush()
        self._last_flush = time.monotonic()

    def flush_due(self) -> None:
        """:meth:`flush` when the last flush is ``flush_every`` old (for a
        caller's timer: messages may pause, the flush must not)."""
        if time.monotonic() - self._last_flush >= self._flush_every:
            self.flush()

    def close(self) -> None:
        """Writes the last chunk, rosbag2's own metadata record and the
        summary, and closes the file (idempotent)."""
        if self._closed:
            return
        self._writer.add_metadata("rosbag2", {"serialized_metadata": self._rosbag2_metadata()})
        self._writer.finish()
        self._file.close()
        self._closed = True

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _rosbag2_metadata(self) -> str:
        """The bag's ``rosbag2_bagfile_information`` (what ``metadata.yaml``
        holds, bag version 9), which rosbag2 also stores in the file, as
        block YAML."""
        start = self._start_ns or 0
        duration = self._end_ns - start if self._start_ns is not None else 0
        count = sum(self.counts.values())
        topics = [
            {
                "topic_metadata": {
                    "name": topic,
                    "type": name,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": [qos.as_dict()],
                    "type_description_hash": msgdefs.TYPE_HASHES[name],
                },
                "message_count": self.counts[topic],
            }
            for topic, (_, name, qos) in self._topics.items()
        ]
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.path.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self.path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": {},
            "ros_distro": "",
        }
        return "\n".join(_yaml(info))


def _yaml(value: Any, indent: int = 0) -> list[str]:
    """Block YAML of nested mappings and lists of mappings, as rosbag2
    writes ``metadata.yaml``; every string double-quoted (JSON's quoting,
    which YAML shares), so that no name can change the structure."""
    pad = " " * indent
    lines: list[str] = []
    items = value.items() if isinstance(value, dict) else enumerate(value)
    for key, v in items:
        lead = f"{pad}{key}:" if isinstance(value, dict) else f"{pad}-"
        if isinstance(v, dict | list) and v:
            if isinstance(value, list) and isinstance(v, dict):
                sub = _yaml(v, indent + 2)
                lines.append(f"{pad}- {sub[0].lstrip()}")
                lines += sub[1:]
            else:
                lines.append(lead)
                lines += _yaml(v, indent + 2)
        else:
            lines.append(f"{lead} {json.dumps(v, ensure_ascii=False)}")
    return lines


# --------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------


class BagError(ValueError):
    """A file that is not a readable rosbag2 MCAP file (the message names
    the file)."""


class NotABag(BagError):
    """An MCAP file whose profile is not ``ros2`` (:attr:`profile`,
    :attr:`library` say what it is: delaytrack's older JSON flight logs have
    profile ``""`` and library ``delaytrack``), or not an MCAP file at all
    (both ``None``)."""

    def __init__(self, message: str, profile: str | None = None, library: str | None = None):
        super().__init__(message)
        self.profile, self.library = profile, library


class BagCorrupt(BagError):
    """A corrupt record: reading stopped at byte :attr:`offset`.

    :attr:`bag` holds the :attr:`messages` messages read before it (a
    :class:`BagData`; with a :class:`MessageSink`, the sink has them)."""

    def __init__(self, path: Path, offset: int, reason: str, bag: BagData, messages: int | None = None):
        self.path, self.offset, self.reason, self.bag = path, offset, reason, bag
        self.messages = len(bag.messages) if messages is None else messages
        super().__init__(f"{path}: corrupt at byte {offset}: {reason}; {self.messages} messages read before it")


class BagTooLarge(BagError):
    """A file over a reading budget (:class:`delaytrack.logs.walker.Budget`):
    :attr:`budget` names which (``messages``, ``chunk_bytes``,
    ``total_bytes``, ``path_poses``)."""

    def __init__(self, message: str, budget: str):
        super().__init__(message)
        self.budget = budget


class BagMessage(NamedTuple):
    """One message: its topic, log time (ns since the epoch) and the
    decoded message (a class of :mod:`delaytrack.ros.msgs`)."""

    topic: str
    log_time: int
    msg: Any

    @property
    def t(self) -> float:
        """The log time in seconds."""
        return self.log_time * 1e-9


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: its ROS name, type (``pkg/msg/Type``), message
    count, the channel's message encoding and ``offered_qos_profiles``
    (YAML, ``""`` when the writer gave none), and whether delaytrack
    decodes its type (:attr:`BagData.skipped` says why not)."""

    name: str
    type: str
    count: int
    message_encoding: str
    qos: str
    known: bool


@dataclass
class BagData:
    """What :func:`read_bag` gives.

    Attributes
    ----------
    messages
        Every decoded message of the topics asked for, in log-time order
        (messages of equal log time in the order of the file).
    topics
        Every topic of the bag, by name (decoded or not).
    metadata
        The MCAP metadata records, name → key → value.
    skipped
        Topics not decoded, name → one line saying why (type unknown to
        delaytrack, a schema that disagrees with ROS 2's, not CDR).
    cut
        ``None`` for a closed bag whose summary and CRCs were checked; for
        a bag cut short at its end (the writer was killed), one line saying
        where it ends and how many messages were read.
    cut_offset
        The byte at which the cut file's unread tail begins (``None`` when
        not cut).
    profile, library
        The Header record's strings.
    chunks
        Chunks read.
    delivered
        Messages decoded (in :attr:`messages`, or handed to the sink).
    """

    path: Path
    messages: list[BagMessage] = field(default_factory=list)
    topics: dict[str, TopicInfo] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    cut: str | None = None
    cut_offset: int | None = None
    profile: str = ""
    library: str = ""
    chunks: int = 0
    delivered: int = 0

    def on(self, topic: str) -> list[BagMessage]:
        """The messages of ``topic``, in log-time order."""
        return [m for m in self.messages if m.topic == topic]

    def topics_of_type(self, *types: str) -> list[str]:
        """The topics whose type is one of ``types`` (``pkg/msg/Type`` or
        ``pkg/Type``), in name order."""
        want = {msgdefs.normalize(t) for t in types}
        return sorted(name for name, info in self.topics.items() if info.type in want)

    @property
    def scenario(self) -> str | None:
        """The scenario text the writer stored (:data:`SCENARIO`), if any."""
        return self.metadata.get(SCENARIO, {}).get("text")

    @property
    def command_line(self) -> str | None:
        """The command line the writer stored (:data:`COMMAND_LINE`), if any."""
        return self.metadata.get(COMMAND_LINE, {}).get("text")


_PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}


def _fields(text: str, type_name: str) -> dict[str, list[tuple[str, str]]]:
    """The fields (type, name) of each type a ``ros2msg`` schema text of
    ``type_name`` defines, by ``pkg/msg/Type``; the first section (the type
    itself) under the key ``""``. Comments, constants and default values
    are left out; type names are written in full (``pkg/Type``, a name
    without a package being of the package of the type it is in), as in
    :mod:`delaytrack.logs.msgdefs`."""
    out: dict[str, list[tuple[str, str]]] = {}
    current, package = "", type_name.split("/")[0]
    out[current] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or line == msgdefs.SEPARATOR:
            continue
        if line.startswith("MSG:"):
            current = msgdefs.normalize(line[4:].strip())
            package = current.split("/")[0]
            out[current] = []
            continue
        if "=" in line:
            continue  # a constant
        parts = line.split()
        if len(parts) < 2:
            continue
        ftype, name = parts[0], parts[1]
        base, bracket, rest = ftype.partition("[")
        base = base.split("<=")[0]
        if "/" in base:
            pkg, *_, short = base.split("/")
            base = f"{pkg}/{short}"
        elif base == "Header":
            base = "std_msgs/Header"
        elif base not in _PRIMITIVES:
            base = f"{package}/{base}"
        out[current].append((base + bracket + rest, name))
    return out


def _schema_problem(type_name: str, text: str) -> str | None:
    """Why a bag's ``ros2msg`` text for ``type_name`` (one delaytrack
    knows) does not describe the CDR its class decodes; ``None`` when it
    does. Its dependencies are checked where the text includes them."""
    theirs = _fields(text, type_name)
    ours_text = _fields(msgdefs.DEFINITIONS[type_name], type_name)
    top = theirs.pop("")
    if top != ours_text.pop(""):
        return f"its schema's fields {[n for _, n in top]} are not ROS 2's {type_name}"
    for dep, fields in theirs.items():
        if dep in ours_text and fields != ours_text[dep]:
            return f"its schema's {dep} is not ROS 2's"
    return None


# Decoders of the commonest types written with struct: 5 to 10 times
# faster than cyclonedds's generic ``deserialize``, which stays the decoder
# of every other type and of anything these do not take (another
# encapsulation, a string without its NUL, bytes left over): what they
# give is what it gives (``tests/test_bag.py`` compares the two).
# Plain CDR (XCDR1, little endian): after the 4-byte encapsulation header,
# each primitive is aligned to its size counted from the header's end.
_CDR_LE = b"\x00\x01"
_TIME_LEN = struct.Struct("<iII")
_D3, _D6, _D7 = struct.Struct("<3d"), struct.Struct("<6d"), struct.Struct("<7d")
_D36 = struct.Struct("<36d")


class _NotFast(Exception):
    """The bytes are not the plain layout: leave them to cyclonedds."""


def _align8(pos: int) -> int:
    return 4 + ((pos - 4 + 7) & ~7)


def _string(b: bytes, pos: int) -> tuple[str, int]:
    pos = 4 + ((pos - 4 + 3) & ~3)
    (n,) = struct.unpack_from("<I", b, pos)
    pos += 4
    end = pos + n
    if n == 0 or end > len(b) or b[end - 1] != 0:
        raise _NotFast
    return b[pos : end - 1].decode("utf-8"), end


def _header(b: bytes) -> tuple[msgs.Header, int]:
    sec, nanosec, _ = _TIME_LEN.unpack_from(b, 4)
    frame, pos = _string(b, 12)
    return msgs.Header(stamp=msgs.Time(sec=sec, nanosec=nanosec), frame_id=frame), pos


def _pose(v: tuple[float, ...]) -> msgs.Pose:
    return msgs.Pose(position=msgs.Point(x=v[0], y=v[1], z=v[2]), orientation=msgs.Quaternion(x=v[3], y=v[4], z=v[5], w=v[6]))


def _twist(v: tuple[float, ...]) -> msgs.Twist:
    return msgs.Twist(linear=msgs.Vector3(x=v[0], y=v[1], z=v[2]), angular=msgs.Vector3(x=v[3], y=v[4], z=v[5]))


def _end(b: bytes, pos: int) -> None:
    if not 0 <= len(b) - pos < 8:
        raise _NotFast


def _fast_twist(b: bytes) -> Any:
    _end(b, 4 + 48)
    return _twist(_D6.unpack_from(b, 4))


def _fast_pose_stamped(b: bytes) -> Any:
    header, pos = _header(b)
    pos = _align8(pos)
    _end(b, pos + 56)
    return msgs.PoseStamped(header=header, pose=_pose(_D7.unpack_from(b, pos)))


def _fast_twist_stamped(b: bytes) -> Any:
    header, pos = _header(b)
    pos = _align8(pos)
    _end(b, pos + 48)
    return msgs.TwistStamped(header=header, twist=_twist(_D6.unpack_from(b, pos)))


def _fast_vector3_stamped(b: bytes) -> Any:
    header, pos = _header(b)
    pos = _align8(pos)
    _end(b, pos + 24)
    x, y, z = _D3.unpack_from(b, pos)
    return msgs.Vector3Stamped(header=header, vector=msgs.Vector3(x=x, y=y, z=z))


def _fast_odometry(b: bytes) -> Any:
    header, pos = _header(b)
    child, pos = _string(b, pos)
    pos = _align8(pos)
    _end(b, pos + 8 * (7 + 36 + 6 + 36))
    pose = _pose(_D7.unpack_from(b, pos))
    pose_cov = list(_D36.unpack_from(b, pos + 56))
    twist = _twist(_D6.unpack_from(b, pos + 56 + 288))
    twist_cov = list(_D36.unpack_from(b, pos + 56 + 288 + 48))
    # cyclonedds's IDL array annotation (element type, length) is not a Python type.
    return msgs.Odometry(
        header=header,
        child_frame_id=child,
        pose=msgs.PoseWithCovariance(pose=pose, covariance=pose_cov),  # type: ignore[arg-type]
        twist=msgs.TwistWithCovariance(twist=twist, covariance=twist_cov),  # type: ignore[arg-type]
    )


_FAST: dict[type[Any], Any] = {
    msgs.Twist: _fast_twist,
    msgs.PoseStamped: _fast_pose_stamped,
    msgs.TwistStamped: _fast_twist_stamped,
    msgs.Vector3Stamped: _fast_vector3_stamped,
    msgs.Odometry: _fast_odometry,
}


def _plain_pose(b: bytes, odometry: bool) -> tuple[float, ...]:
    sec, nanosec, _ = _TIME_LEN.unpack_from(b, 4)
    _, pos = _string(b, 12)
    if odometry:
        _, pos = _string(b, pos)
    pos = _align8(pos)
    _end(b, pos + (8 * (7 + 36 + 6 + 36) if odometry else 56))
    x, y, _, qx, qy, qz, qw = _D7.unpack_from(b, pos)
    # The yaw as msgs.yaw_from_quaternion computes it, operation for operation.
    return sec, nanosec, x, y, math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _plain_twist(b: bytes, stamped: bool) -> tuple[float, ...]:
    pos = 4
    if stamped:
        _, pos = _string(b, 12)
        pos = _align8(pos)
    _end(b, pos + 48)
    v, _, _, _, _, w = _D6.unpack_from(b, pos)
    return v, w


_PLANAR: dict[type[Any], Callable[[bytes], tuple[float, ...]]] = {
    msgs.PoseStamped: lambda b: _plain_pose(b, False),
    msgs.Odometry: lambda b: _plain_pose(b, True),
    msgs.Twist: lambda b: _plain_twist(b, False),
    msgs.TwistStamped: lambda b: _plain_twist(b, True),
}


def _raw_header(b: bytes) -> tuple[tuple[Any, ...], int]:
    sec, nanosec, _ = _TIME_LEN.unpack_from(b, 4)
    frame, pos = _string(b, 12)
    return (sec, nanosec, frame), pos


def _raw_stamped(doubles: struct.Struct, child: bool) -> Callable[[bytes], tuple[Any, ...]]:
    def read(b: bytes) -> tuple[Any, ...]:
        head, pos = _raw_header(b)
        if child:
            frame, pos = _string(b, pos)
            head = (*head, frame)
        pos = _align8(pos)
        _end(b, pos + doubles.size)
        return head + doubles.unpack_from(b, pos)

    return read


def _raw_twist(b: bytes) -> tuple[Any, ...]:
    _end(b, 4 + 48)
    return _D6.unpack_from(b, 4)


_FLAT_RAW: dict[type[Any], Callable[[bytes], tuple[Any, ...]]] = {
    msgs.Twist: _raw_twist,
    msgs.PoseStamped: _raw_stamped(_D7, False),
    msgs.TwistStamped: _raw_stamped(_D6, False),
    msgs.Vector3Stamped: _raw_stamped(_D3, False),
    msgs.Odometry: _raw_stamped(struct.Struct("<85d"), True),
}
"""The fields of the commonest fixed-shape types straight from plain CDR,
in :func:`flatten`'s order (which is the CDR's: it is positional)."""


def flat_values(cls: type[Any], payload: bytes) -> tuple[Any, ...] | None:
    """The values of :func:`flat_getter`'s fields of a message of ``cls``,
    read straight from its plain CDR without building it (the same values:
    ``tests/test_log_budgets.py`` compares them); ``None`` for another class
    or bytes not in the plain layout."""
    fast = _FLAT_RAW.get(cls)
    if fast is None or payload[:2] != _CDR_LE:
        return None
    try:
        return fast(payload)
    except (_NotFast, struct.error, UnicodeDecodeError):
        return None


def planar_values(cls: type[Any], payload: bytes) -> tuple[float, ...] | None:
    """What :func:`planar_pose` and :func:`stamp_seconds` (or
    :func:`planar_command`) take from a message, read straight from its
    plain CDR without building it: (stamp sec, stamp nanosec, x, y, θ) of
    a PoseStamped or Odometry, (v, ω) of a Twist or TwistStamped; the same
    values, bit for bit. ``None`` for another class, or bytes not in the
    plain layout (:func:`decode` them)."""
    fast = _PLANAR.get(cls)
    if fast is None or payload[:2] != _CDR_LE:
        return None
    try:
        return fast(payload)
    except (_NotFast, struct.error, UnicodeDecodeError):
        return None


def decode(cls: type[Any], payload: bytes) -> Any:
    """``cls`` (a class of :data:`ROS_TYPES`) from a CDR payload; raises
    :class:`delaytrack.ros.msgs.DecodeError` for bytes that are not one."""
    fast = _FAST.get(cls)
    if fast is not None and payload[:2] == _CDR_LE:
        try:
            return fast(payload)
        except (_NotFast, struct.error, UnicodeDecodeError):
            pass
    return msgs.decode(cls, payload)


class MessageSink(Protocol):
    """Where :func:`read_bag` delivers the messages it decodes, one at a
    time in file order, instead of keeping them (:attr:`BagData.messages`
    stays empty): what a reader that builds arrays as it goes gives it.
    A chunk is read whole or not at all: :meth:`rollback` undoes what was
    added since :meth:`mark` when a chunk turns out corrupt."""

    def add(self, topic: str, log_time: int, msg: Any) -> None:
        """One decoded message: its topic, log time (ns) and message. (A
        sink with a method ``add_planar(topic, log_time, cls, values)`` is
        given a pose's or command's :func:`planar_values` there instead,
        when the payload is plain CDR; one with ``add_flat(topic, log_time,
        cls, values)``, the :func:`flat_values` of the commonest types.)"""

    def mark(self) -> Any:
        """A point :meth:`rollback` can return to."""

    def rollback(self, mark: Any) -> None:
        """Forgets every message added since ``mark``."""


class _ListSink:
    """The messages kept in a list (what :attr:`BagData.messages` holds)."""

    def __init__(self, into: list[BagMessage]):
        self.into = into

    def add(self, topic: str, log_time: int, msg: Any) -> None:
        self.into.append(BagMessage(topic, log_time, msg))

    def mark(self) -> int:
        return len(self.into)

    def rollback(self, mark: int) -> None:
        del self.into[mark:]


TopicFilter = Callable[[str, str], bool]
"""Whether to decode a topic, from its name and type (``pkg/msg/Type``)."""


def _path_poses(payload: bytes) -> int | None:
    """The number of poses a ``nav_msgs/Path`` CDR payload declares (its
    sequence length, after the header), read before anything is decoded;
    ``None`` when the bytes are too short to say."""
    try:
        (n,) = struct.unpack_from("<I", payload, 12)
        at = 4 + ((16 + n - 4 + 3) & ~3)
        return int(struct.unpack_from("<I", payload, at)[0])
    except struct.error:
        return None


_POSE_STAMPED_MIN = 8 + 4 + 1 + 56
"""The fewest CDR bytes one PoseStamped of a Path takes (stamp, a frame_id
of length 1, the pose's seven float64; padding left out)."""


class _Reader(walker.Walker):
    """One pass over a whole file (mapped into memory)."""

    def __init__(
        self,
        path: Path,
        data: bytes | mmap.mmap,
        topics: set[str] | TopicFilter | None,
        budget: walker.Budget = walker.DEFAULT_BUDGET,
        sink: MessageSink | None = None,
    ):
        super().__init__(path, data, budget)
        self.want = topics
        self.bag = BagData(path)
        self.sink: MessageSink = sink if sink is not None else _ListSink(self.bag.messages)
        self.decoders: dict[int, type[Any] | None] = {}
        self.routes: dict[int, tuple[str, type[Any] | None, Callable[[bytes], tuple[float, ...]] | None]] = {}
        self.delivered = 0
        # A sink that takes planar values (add_planar) is given them for the
        # poses and commands, one that takes flat values (add_flat) the
        # fields of the commonest types, read without building the message.
        self.raw: Callable[[str, int, type[Any], tuple[Any, ...]], None] | None = getattr(sink, "add_planar", None)
        self.readers: dict[type[Any], Callable[[bytes], tuple[Any, ...]]] = _PLANAR
        if self.raw is None:
            self.raw = getattr(sink, "add_flat", None)
            self.readers = _FLAT_RAW

    def decoder(self, cid: int) -> type[Any] | None:
        """The class that decodes channel ``cid``'s messages, or ``None``
        (the topic is skipped, with its reason in ``bag.skipped``)."""
        if cid in self.decoders:
            return self.decoders[cid]
        sid, topic, encoding, _ = self.channels[cid]
        schema = self.schemas.get(sid)
        tname = msgdefs.normalize(schema[0]) if schema else ""
        cls = ROS_TYPES.get(tname)
        why = None
        if encoding != "cdr":
            why = f"message encoding {encoding!r}, not cdr"
        elif schema is None:
            why = "no schema"
        elif cls is None:
            why = f"type {schema[0]} is not one delaytrack decodes"
        elif schema[1] != "ros2msg":
            why = f"schema encoding {schema[1]!r}, which delaytrack does not read (it reads ros2msg)"
        else:
            try:
                why = _schema_problem(tname, schema[2].decode("utf-8"))
            except UnicodeDecodeError:
                why = "its schema text is not UTF-8"
        if why is not None:
            self.bag.skipped[topic] = f"{topic}: {why}; not decoded"
            cls = None
        self.decoders[cid] = cls
        return cls

    def message_found(self, cid: int, log_time: int, payload: bytes, offset: int) -> None:
        """Decodes a message of a topic asked for and not skipped."""
        route = self.routes.get(cid)
        if route is None:
            route = self.routes[cid] = self._route(cid)
        topic, cls, raw = route
        if cls is None:
            return
        if cls is msgs.Path:
            self._path_budget(cid, topic, payload, offset)
        if raw is not None and payload[:2] == _CDR_LE:
            try:
                values = raw(payload)
            except (_NotFast, struct.error, UnicodeDecodeError):
                pass
            else:
                self.raw(topic, log_time, cls, values)  # type: ignore[misc]
                self.delivered += 1
                return
        try:
            msg = decode(cls, payload)
        except msgs.DecodeError as e:
            index = self.per_channel[cid] - 1
            raise walker.Corrupt(offset, f"{topic} message {index} does not decode as {_TYPE_NAMES[cls]} ({e})") from None
        self.sink.add(topic, log_time, msg)
        self.delivered += 1

    def _route(self, cid: int) -> tuple[str, type[Any] | None, Callable[[bytes], tuple[float, ...]] | None]:
        """A channel's topic, the class that decodes it (``None``: not asked
        for, or skipped) and its planar reader, if the sink takes one."""
        topic = self.channels[cid][1]
        cls = self.decoder(cid) if self._wanted(cid, topic) else None
        raw = self.readers.get(cls) if cls is not None and self.raw is not None else None
        return topic, cls, raw

    def _wanted(self, cid: int, topic: str) -> bool:
        if self.want is None:
            return True
        if callable(self.want):
            schema = self.schemas.get(self.channels[cid][0])
            return bool(self.want(topic, msgdefs.normalize(schema[0]) if schema else ""))
        return topic in self.want

    def _path_budget(self, cid: int, topic: str, payload: bytes, offset: int) -> None:
        """A path's poses counted against the budget before they are decoded."""
        n = _path_poses(payload)
        if n is None:
            return  # too short: the decoder says how
        index = self.per_channel[cid] - 1
        if n > self.budget.path_poses:
            raise walker.OverBudget(
                offset,
                "path_poses",
                f"{self.path}: {topic} message {index} is a path of {n} poses, over the budget of {self.budget.path_poses} poses a path",
            )
        if n * _POSE_STAMPED_MIN > len(payload):
            raise walker.Corrupt(offset, f"{topic} message {index} declares {n} poses in {len(payload)} bytes")
        self.count_messages(n, offset, "messages and path poses")

    def mark(self) -> tuple[Any, int]:
        return self.sink.mark(), self.delivered

    def rollback(self, mark: tuple[Any, int]) -> None:
        self.sink.rollback(mark[0])
        self.delivered = mark[1]

    def metadata(self, b: walker.Body, offset: int) -> None:
        name = b.string()
        values = b.string_map()
        b.done()
        self.bag.metadata[name] = values

    def read(self) -> BagData:
        data, path = self.data, self.path
        try:
            self.bag.profile, self.bag.library, pos = walker.read_header(data)
        except walker.NotMcap as e:
            raise NotABag(f"{path}: not an MCAP file ({e.reason})") from None
        if self.bag.profile != PROFILE:
            lib = self.bag.library
            what = "a delaytrack JSON flight log" if lib == LIBRARY and self.bag.profile == "" else f"library {lib!r}"
            raise NotABag(
                f"{path}: an MCAP file of profile {self.bag.profile!r} ({what}), not a rosbag2 bag (profile 'ros2')",
                self.bag.profile,
                lib,
            )
        self.ours = self.bag.library.split()[0] == LIBRARY if self.bag.library else False
        try:
            self.walk(pos)
        except walker.Tail as t:
            self.bag.cut_offset = t.offset
            self.bag.cut = (
                f"{path}: cut short at byte {t.offset} of {len(data)} ({t.what}, no footer: "
                f"the writer did not close it); {self.delivered} messages read"
            )
        except walker.Corrupt as c:
            self._finish()
            raise BagCorrupt(path, c.offset, c.reason, self.bag, self.delivered) from None
        except walker.OverBudget as e:
            raise BagTooLarge(e.message, e.what) from None
        self._finish()
        return self.bag

    def _finish(self) -> None:
        """Topics listed, messages in log-time order."""
        self.bag.chunks = self.chunks
        self.bag.delivered = self.delivered
        for cid, (sid, topic, encoding, meta) in self.channels.items():
            schema = self.schemas.get(sid)
            count = self.per_channel.get(cid, 0)
            known = self.decoder(cid) is not None
            prev = self.bag.topics.get(topic)
            if prev is not None:  # one topic on several channels
                count += prev.count
                known = known and prev.known
            self.bag.topics[topic] = TopicInfo(
                name=topic,
                type=msgdefs.normalize(schema[0]) if schema else "",
                count=count,
                message_encoding=encoding,
                qos=meta.get("offered_qos_profiles", ""),
                known=known,
            )
        # Python's sort is stable: equal log times keep the file's order.
        self.bag.messages.sort(key=lambda m: m.log_time)


def read_bag(
    path: str | Path,
    topics: Iterable[str] | TopicFilter | None = None,
    budget: walker.Budget = walker.DEFAULT_BUDGET,
    sink: MessageSink | None = None,
) -> BagData:
    """Every message of a rosbag2 MCAP file, decoded, in log-time order (see
    the module's docstring for what is checked). ``topics``: decode only
    these (names, or a :data:`TopicFilter`; the others are still checked,
    counted and listed). ``budget``: what the reading may hold
    (:class:`delaytrack.logs.walker.Budget`). ``sink``: hand each decoded
    message to it, in file order, and keep none (:class:`MessageSink`).

    ``path`` is an ``.mcap`` file or a bag directory as ``ros2 bag record``
    writes it (``metadata.yaml`` and one or more ``.mcap`` files, read in
    their split order and merged). A bag cut short at its end is read up to
    its last whole chunk, and its :attr:`BagData.cut` says so.

    Raises
    ------
    BagCorrupt
        A corrupt record or payload: names its byte offset and carries what
        was read.
    NotABag
        Not an MCAP file, or one whose profile is not ``ros2`` (such as
        delaytrack's older JSON flight logs).
    BagTooLarge
        The file is over a budget (it names which).
    BagError
        The file cannot be read; a bag directory of another storage
        (sqlite3) or compressed per file or message.
    """
    path = Path(path)
    want: set[str] | TopicFilter | None = topics if topics is None or callable(topics) else set(topics)
    if path.is_dir():
        return _read_directory(path, want, budget, sink)
    return _read_file(path, want, budget, sink)


def _read_file(path: Path, want: set[str] | TopicFilter | None, budget: walker.Budget, sink: MessageSink | None) -> BagData:
    try:
        with path.open("rb") as f:
            if path.stat().st_size == 0:
                return _Reader(path, b"", want, budget, sink).read()
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
                return _Reader(path, data, want, budget, sink).read()
    except OSError as e:
        raise BagError(f"{path}: cannot read ({e.strerror})") from None


def _split_index(p: Path) -> tuple[int, str]:
    """Sort key of a split bag's files: ``name_0.mcap``, ``name_1.mcap``, …
    ``name_10.mcap`` in number order."""
    stem, _, n = p.stem.rpartition("_")
    return (int(n), stem) if n.isdigit() else (-1, p.stem)


def _read_directory(path: Path, want: set[str] | TopicFilter | None, budget: walker.Budget, sink: MessageSink | None) -> BagData:
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            text = meta.read_text(encoding="utf-8", errors="replace")
        except OSError as e:
            raise BagError(f"{meta}: cannot read ({e.strerror})") from None
        # Two keys of rosbag2's metadata, read without a YAML parser.
        storage = re.search(r"^\s*storage_identifier:\s*['\"]?(\w*)", text, re.M)
        if storage and storage.group(1) not in ("", "mcap"):
            raise BagError(f"{path}: a rosbag2 bag of storage {storage.group(1)!r}; convert it to mcap (ros2 bag convert) to read it")
        mode = re.search(r"^\s*compression_mode:\s*['\"]?(\w*)", text, re.M)
        if mode and mode.group(1).lower() not in ("", "none"):
            raise BagError(f"{path}: a rosbag2 bag compressed per {mode.group(1).lower()}; decompress it (ros2 bag convert) to read it")
    files = sorted(path.glob("*.mcap"), key=_split_index)
    if not files:
        raise BagError(f"{path}: is a directory without .mcap files, not a rosbag2 bag")
    merged = BagData(path)
    for f in files:
        # The budget is the whole bag's: each file gets what is left of it.
        left = dataclasses.replace(
            budget,
            messages=budget.messages - sum(t.count for t in merged.topics.values()),
        )
        try:
            part = _read_file(f, want, left, sink)
        except BagCorrupt as e:
            _merge(merged, e.bag)
            raise BagCorrupt(f, e.offset, e.reason, merged, merged.delivered) from None
        _merge(merged, part)
    merged.messages.sort(key=lambda m: m.log_time)
    return merged


def _merge(into: BagData, part: BagData) -> None:
    """Adds one file of a split bag to ``into`` (a file cut short says so,
    even when later files were read whole)."""
    if not into.profile:
        into.profile, into.library = part.profile, part.library
    into.messages.extend(part.messages)
    for name, info in part.topics.items():
        prev = into.topics.get(name)
        if prev is None:
            into.topics[name] = info
        else:
            into.topics[name] = dataclasses.replace(prev, count=prev.count + info.count, known=prev.known and info.known)
    into.metadata.update(part.metadata)
    into.skipped.update(part.skipped)
    into.chunks += part.chunks
    into.delivered += part.delivered
    if part.cut is not None:
        into.cut, into.cut_offset = part.cut, part.cut_offset


# --------------------------------------------------------------------------
# What the tools take from a bag
# --------------------------------------------------------------------------

POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry")
"""Types a robot's pose arrives in (a motion-capture pose, odometry)."""
COMMAND_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
"""Types a velocity command is published in."""
OWN_NAMESPACE = "/delaytrack/"
"""The node's own topics (predicted and reference poses, tracking error,
reference path): never taken for the robot's pose or commands."""


def choose_topic(
    data: BagData,
    what: str,
    types: Iterable[str],
    given: str | None = None,
    preferred: Iterable[str] = (),
) -> str:
    """The topic to take ``what`` (``"pose"``, ``"command"``: for messages)
    from: ``given`` if named (it must exist and be of one of ``types``);
    else the first of ``preferred`` that the bag holds messages on; else the
    one topic of one of ``types`` outside :data:`OWN_NAMESPACE` with
    messages that delaytrack decodes (not one skipped for its schema).

    Raises :class:`BagError` (one line: the candidates, or the bag's topics
    with their types) when there is none, or several and none preferred.
    """
    want = [msgdefs.normalize(t) for t in types]
    listing = ", ".join(f"{n} ({i.type or i.message_encoding})" for n, i in sorted(data.topics.items())) or "none"
    if given is not None:
        info = data.topics.get(given)
        if info is None:
            raise BagError(f"{data.path}: no topic {given}; its topics: {listing}")
        if info.type not in want:
            raise BagError(f"{data.path}: {given} is {info.type or info.message_encoding}, not a {what} ({' or '.join(want)})")
        if not info.known and given in data.skipped:
            raise BagError(f"{data.path}: {data.skipped[given]}; it cannot be the {what} topic")
        return given
    candidates = [
        t for t in data.topics_of_type(*want) if not t.startswith(OWN_NAMESPACE) and data.topics[t].count > 0 and data.topics[t].known
    ]
    for name in preferred:
        if name in candidates:
            return name
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise BagError(f"{data.path}: no {what} topic ({' or '.join(want)}) with messages; its topics: {listing}")
    raise BagError(f"{data.path}: {len(candidates)} {what} topics ({', '.join(candidates)}); name the one to use")


def planar_pose(msg: Any) -> tuple[float, float, float]:
    """(x, y, θ) of a PoseStamped, Odometry or Pose: position in m, yaw in
    rad in (−π, π] (roll and pitch ignored)."""
    if isinstance(msg, msgs.PoseStamped):
        pose = msg.pose
    elif isinstance(msg, msgs.Odometry):
        pose = msg.pose.pose
    elif isinstance(msg, msgs.Pose):
        pose = msg
    else:
        raise TypeError(f"{type(msg).__name__} is not a pose")
    return float(pose.position.x), float(pose.position.y), msgs.yaw_from_quaternion(pose.orientation)


def planar_command(msg: Any) -> tuple[float, float]:
    """(v, ω) of a Twist or TwistStamped: linear x in m/s, angular z in rad/s."""
    twist = msg.twist if isinstance(msg, msgs.TwistStamped) else msg
    if not isinstance(twist, msgs.Twist):
        raise TypeError(f"{type(msg).__name__} is not a velocity command")
    return float(twist.linear.x), float(twist.angular.z)


def stamp_seconds(msg: Any) -> float | None:
    """The header stamp of a stamped message (s since the epoch, or since
    whatever clock the publisher stamps with), or ``None`` for a message
    without a header."""
    header = getattr(msg, "header", None)
    if isinstance(header, msgs.Header):
        return header.stamp.to_seconds()
    stamp = getattr(msg, "stamp", None)
    if isinstance(stamp, msgs.Time):
        return stamp.to_seconds()
    return None


def flatten(msg: Any, prefix: str = "") -> dict[str, Any]:
    """A message's leaves by dotted field name (``pose.position.x``; an
    array's elements as ``covariance[0]`` …, a sequence of messages as
    ``poses[0].pose.position.x`` …), in field order: one row of a table."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                if dataclasses.is_dataclass(v):
                    out.update(flatten(v, f"{name}[{i}]."))
                else:
                    out[f"{name}[{i}]"] = v
        else:
            out[name] = value
    return out


def _fixed_shape(cls: type[Any]) -> bool:
    """Whether every message of ``cls`` flattens to the same fields: no
    sequence (a field whose default is an empty list) anywhere in it."""
    for f in dataclasses.fields(cls):
        if f.default_factory is list:
            return False
        if isinstance(f.type, type) and dataclasses.is_dataclass(f.type) and not _fixed_shape(f.type):
            return False
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default) and not _fixed_shape(type(default)):
            return False
    return True


_FLAT: dict[type[Any], tuple[tuple[str, ...], Callable[[Any], tuple[Any, ...]]] | None] = {}


def flat_getter(cls: type[Any]) -> tuple[tuple[str, ...], Callable[[Any], tuple[Any, ...]]] | None:
    """For a message class of fixed shape, the names :func:`flatten` gives
    its fields and a function that gives their values (in that order)
    straight from a message, without building the dict; ``None`` for a
    class with a sequence (its fields vary: :func:`flatten` each)."""
    if cls in _FLAT:
        return _FLAT[cls]
    got = None
    if dataclasses.is_dataclass(cls) and _fixed_shape(cls):
        names = tuple(flatten(cls()))
        # Each name is a path of the class's own field names and indexes
        # (``pose.covariance[3]``): an attribute chain, compiled once.
        getter = eval("lambda m: (" + "".join(f"m.{n}, " for n in names) + ")")  # noqa: S307
        got = (names, getter)
    _FLAT[cls] = got
    return got
