"""The node's older flight log: an MCAP file of JSON messages.

The node now logs a rosbag2 MCAP (:class:`delaytrack.logs.bag.BagWriter`;
its topics are listed in docs/deploying.md). This module stays so that the
logs written before are still read, strictly (:func:`read_log`, which
:func:`delaytrack.logs.logdata.load_run` calls for them), and so that tests
can write one (:class:`FlightLog`).

Channels (one JSON object per message, times in seconds):

==================  ==============================================================
``/pose``           every pose received: ``t`` (receipt, node clock), ``stamp``
                    (the message's header), ``x, y, theta``, ``valid``
``/cmd_vel``        every command published: ``t``, ``v``, ``omega``, ``reason``
                    (``track`` or the safety stop's cause)
``/prediction``     the pose the law acted on, world frame: ``t, x, y, theta``
``/tracking_error`` ``t, e1, e2, e3`` (the law's error definition) and
                    ``x_ref, y_ref, theta_ref``
``/event``          ``t``, ``message``: safety stops, resumes, start and end,
                    reference paths accepted and refused
``/reference_path`` the next 10 s of the reference, every second: ``t``, and
                    ``stamp``, ``x``, ``y`` (arrays: the ROS time of each
                    point, its position)
``/predicted_pose`` the chain's prediction of the pose at t + h, world frame,
                    every tick: ``t``, ``stamp`` (the ROS time of t + h),
                    ``x, y, theta``
==================  ==============================================================

The last two are written when the node publishes them; :func:`read_log`
gives them only when a log holds them (logs older than they are do not).

Writing. Messages go into uncompressed chunks, each with the CRC-32 of its
records; every ``flush_every`` seconds (1 s) the chunk in progress is
closed, written and the file flushed, so a killed process loses at most the
messages of the last second. Closing the log adds the data section's CRC-32
(in DataEnd) and the summary (statistics: message counts per channel) with
its own CRC-32. Each channel's MCAP ``sequence`` counts its messages from 0.

Reading (:func:`read_log`, the one place that parses the file) walks the
records itself (opcode u8, length u64 LE, body) and is strict:

* a file cut short at its end (no footer: the writer was killed) is read up
  to its last whole chunk; the result's :attr:`FlightLogData.cut` says
  where it ended. This is not an error;
* a corrupt record (a chunk whose CRC does not match, a length that does
  not agree with the record's own fields, an unknown opcode, a message
  index that does not describe its chunk, a sequence gap, a data-section or
  summary CRC that does not match, counts that disagree with the
  statistics) stops reading with :class:`LogCut`, which names the byte
  offset and the number of messages read and carries them;
* a message without one of its channel's fields, or with a field of the
  wrong type, raises :class:`LogFieldError` naming the channel, the
  message's index on it and the field.

What is detected, measured by ``tests/test_log_integrity.py`` (each byte
of a small log, 2 chunks of 6 messages, changed in its lowest bit in
turn): in the closed log (5807 bytes) every one of the 5807 changes; in
the same log cut short by a kill (3501 bytes) all but the 10 inside the
Header record's library string, which no CRC covers and which leave the
messages as they were. A length that runs past the end of a cut file is
taken for the cut when it agrees with the record's inner lengths (a
chunk's, a message index's) and is corruption otherwise; in a closed file
(one that ends in a footer and the magic) it is always corruption.
Logs written before chunking (unchunked messages, no CRC) are still read;
for them a change inside a message body is detected only when it breaks
the JSON or a field's type.
"""

from __future__ import annotations

import json
import mmap
import time
from pathlib import Path
from typing import IO, Any, Protocol

from mcap.writer import CompressionType, Writer

from delaytrack.logs import walker

CHANNELS: dict[str, list[str]] = {
    "/pose": ["t", "stamp", "x", "y", "theta", "valid"],
    "/cmd_vel": ["t", "v", "omega", "reason"],
    "/prediction": ["t", "x", "y", "theta"],
    "/tracking_error": ["t", "e1", "e2", "e3", "x_ref", "y_ref", "theta_ref"],
    "/event": ["t", "message"],
    "/reference_path": ["t", "stamp", "x", "y"],
    "/predicted_pose": ["t", "stamp", "x", "y", "theta"],
}

#: Channels :func:`read_log` lists only when the log holds messages on them.
OPTIONAL_CHANNELS = ("/reference_path", "/predicted_pose")

_TYPES = {"reason": "string", "message": "string", "valid": "boolean"}
_ARRAYS = {"/reference_path": ("stamp", "x", "y")}
"""Fields that hold an array of numbers, by channel."""


def _schema(topic: str, fields: list[str]) -> bytes:
    props: dict[str, Any] = {f: {"type": _TYPES.get(f, "number")} for f in fields}
    for f in _ARRAYS.get(topic, ()):
        props[f] = {"type": "array", "items": {"type": "number"}}
    return json.dumps({"type": "object", "properties": props}).encode()


class FlightLog:
    """Writes the node's MCAP log; closes a chunk and flushes the file at
    most every ``flush_every`` s (and on :meth:`flush`)."""

    def __init__(self, path: str | Path, flush_every: float = 1.0):
        self.path = Path(path)
        self._file: IO[bytes] = self.path.open("wb")
        # Chunks larger than a second of messages, so that a chunk closes on
        # the flush timer, not in between: what is on disk is always whole
        # chunks, each with its CRC.
        self._writer = Writer(
            self._file,
            chunk_size=_CHUNK_BYTES,
            compression=CompressionType.NONE,
            use_chunking=True,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile="", library=LIBRARY)
        self._channels: dict[str, int] = {}
        for topic, fields in CHANNELS.items():
            sid = self._writer.register_schema(
                name=f"delaytrack{topic.replace('/', '.')}", encoding="jsonschema", data=_schema(topic, fields)
            )
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        # Magic and header on disk at once: a log killed before its first
        # message still reads as an (empty) log.
        self._file.flush()
        self.counts = dict.fromkeys(CHANNELS, 0)
        self._flush_every = flush_every
        self._last_flush = time.monotonic()
        self._closed = False

    def write(self, topic: str, **values: Any) -> None:
        """Logs one message on ``topic`` (a key of :data:`CHANNELS`)."""
        if self._closed:
            return
        now_ns = time.time_ns()
        data = json.dumps(values, allow_nan=True).encode()
        self._writer.add_message(self._channels[topic], log_time=now_ns, data=data, publish_time=now_ns, sequence=self.counts[topic])
        self.counts[topic] += 1
        if time.monotonic() - self._last_flush >= self._flush_every:
            self.flush()

    def flush(self) -> None:
        """Closes the chunk in progress, writes it and flushes the file."""
        if self._closed:
            return
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Writes the last chunk and the summary and closes the file
        (idempotent)."""
        if not self._closed:
            self._writer.finish()
            self._file.close()
            self._closed = True


LIBRARY = "delaytrack"
"""The Header record's library string; logs that carry it promise
per-channel sequences counting from 0."""

_CHUNK_BYTES = 1 << 22


class LogError(ValueError):
    """A file that is not a readable flight log (the message names the file)."""


class LogCut(LogError):
    """A corrupt record: reading stopped at byte :attr:`offset`, leaving
    :attr:`unread` bytes of the file unread.

    :attr:`log` holds the :attr:`messages` messages read before it (a
    :class:`FlightLogData`)."""

    def __init__(self, path: Path, offset: int, reason: str, log: FlightLogData, size: int):
        self.path, self.offset, self.reason, self.log = path, offset, reason, log
        self.messages, self.unread = log.messages, size - offset
        super().__init__(
            f"{path}: log cut at byte {offset}: {reason}; {self.messages} messages read before it, the last {self.unread} bytes not read"
        )


class LogTooLarge(LogError):
    """A log over a reading budget (:class:`delaytrack.logs.walker.Budget`):
    :attr:`budget` names which."""

    def __init__(self, message: str, budget: str):
        super().__init__(message)
        self.budget = budget


class LogFieldError(LogError):
    """A message without one of its channel's fields, or with one of the
    wrong type: :attr:`topic`, :attr:`index` (the message's index on its
    channel, from 0) and :attr:`field` say which."""

    def __init__(self, path: Path, topic: str, index: int, field: str, problem: str):
        self.path, self.topic, self.index, self.field = path, topic, index, field
        super().__init__(f"{path}: {topic} message {index}: field {field!r} {problem}")


class FlightLogData(dict[str, list[dict[str, Any]]]):
    """What :func:`read_log` gives: the messages by topic, in order, and
    how reading ended.

    Attributes
    ----------
    messages
        Messages read, all channels.
    cut
        ``None`` for a closed log whose summary and CRCs were checked; for a
        log cut short at its end (the writer was killed), one line saying
        where it ends and why.
    """

    def __init__(self, path: Path):
        super().__init__({topic: [] for topic in CHANNELS if topic not in OPTIONAL_CHANNELS})
        self.path = path
        self.messages = 0
        self.cut: str | None = None


_KINDS: dict[str, frozenset[type]] = {
    "number": frozenset({int, float}),
    "string": frozenset({str}),
    "boolean": frozenset({bool}),
    "array": frozenset({list}),
}


def _kind(topic: str, name: str) -> str:
    return "array" if name in _ARRAYS.get(topic, ()) else _TYPES.get(name, "number")


_FIELDS: dict[str, tuple[tuple[str, str, frozenset[type]], ...]] = {
    topic: tuple((name, _kind(topic, name), _KINDS[_kind(topic, name)]) for name in fields) for topic, fields in CHANNELS.items()
}
"""Each channel's fields: name, JSON kind and the Python types that kind
decodes to (``bool`` is not a number here)."""
_NUMBERS = _KINDS["number"]
_JSON = json.JSONDecoder()


def _check_fields(path: Path, topic: str, index: int, msg: Any) -> None:
    """Raises :class:`LogFieldError` unless ``msg`` holds every field of
    ``topic``'s schema with its type."""
    if type(msg) is not dict:
        raise LogFieldError(path, topic, index, "(message)", f"is a JSON {type(msg).__name__}, not an object")
    for name, kind, types in _FIELDS[topic]:
        value = msg.get(name, _FIELDS)
        if value is _FIELDS:
            raise LogFieldError(path, topic, index, name, "missing")
        if type(value) not in types or (kind == "array" and not all(type(v) in _NUMBERS for v in value)):
            what = "an array of numbers" if kind == "array" else f"a {kind}"
            raise LogFieldError(path, topic, index, name, f"is {json.dumps(value)[:40]}, not {what}")


class LogSink(Protocol):
    """Where :func:`read_log` delivers each message (its channel and the
    decoded JSON object, its fields checked) instead of keeping it; a
    chunk's messages are taken back (:meth:`rollback` to :meth:`mark`) when
    the chunk turns out corrupt."""

    def add(self, topic: str, msg: dict[str, Any]) -> None:
        """One message of ``topic``."""

    def mark(self) -> Any:
        """A point :meth:`rollback` can return to."""

    def rollback(self, mark: Any) -> None:
        """Forgets every message added since ``mark``."""


class _Reader(walker.Walker):
    """One pass over a whole file (mapped into memory, or bytes)."""

    private = False
    strict_counts = True

    def __init__(self, path: Path, data: bytes | mmap.mmap, budget: walker.Budget = walker.DEFAULT_BUDGET, sink: LogSink | None = None):
        super().__init__(path, data, budget)
        self.log = FlightLogData(path)
        self.sink = sink

    def message_found(self, cid: int, log_time: int, payload: bytes, offset: int) -> None:
        _, topic, enc, _ = self.channels[cid]
        if enc != "json":
            raise LogError(f"{self.path}: channel {topic} is {enc!r}, not a delaytrack flight log (json messages)")
        index = self.per_channel[cid] - 1
        try:
            msg = _JSON.decode(payload.decode("utf-8"))
        except (ValueError, RecursionError):
            raise walker.Corrupt(offset, f"{topic} message {index} is not JSON") from None
        if topic in CHANNELS:
            _check_fields(self.path, topic, index, msg)
        if self.sink is not None:
            self.sink.add(topic, msg)
        else:
            self.log.setdefault(topic, []).append(msg)
        self.log.messages += 1

    def mark(self) -> tuple[int, Any]:
        if self.sink is not None:
            return self.log.messages, self.sink.mark()
        return self.log.messages, {topic: len(rows) for topic, rows in self.log.items()}

    def rollback(self, mark: tuple[int, Any]) -> None:
        self.log.messages, lengths = mark
        if self.sink is not None:
            self.sink.rollback(lengths)
            return
        for topic in list(self.log):
            if topic not in lengths:
                del self.log[topic]
            else:
                del self.log[topic][lengths[topic] :]

    def read(self) -> FlightLogData:
        data, path = self.data, self.path
        try:
            _, library, pos = walker.read_header(data)
        except walker.NotMcap as e:
            raise LogError(f"{path}: not an MCAP file ({e.reason})") from None
        self.ours = library == LIBRARY
        try:
            self.walk(pos)
        except walker.Tail as t:
            self.log.cut = (
                f"{path}: cut short at byte {t.offset} of {len(data)} ({t.what}, no footer: "
                f"the writer did not close it); {self.log.messages} messages read"
            )
        except walker.Corrupt as c:
            raise LogCut(path, c.offset, c.reason, self.log, len(data)) from None
        except walker.OverBudget as e:
            raise LogTooLarge(e.message, e.what) from None
        return self.log


def read_log(path: str | Path, budget: walker.Budget = walker.DEFAULT_BUDGET, sink: LogSink | None = None) -> FlightLogData:
    """Every message of a flight log by topic, in order (see the module's
    docstring for what is checked). A log cut short at its end is read up
    to its last whole chunk, and its :attr:`FlightLogData.cut` says so.
    ``budget``: what the reading may hold; ``sink``: hand each message to
    it and keep none (the result's lists stay empty).

    Raises
    ------
    LogTooLarge
        Over the budget (it names which).
    LogCut
        A corrupt record: names its byte offset and carries what was read.
    LogFieldError
        A message without one of its channel's fields or with a wrong type.
    LogError
        The file is not MCAP (no magic and header record), or not a
        delaytrack flight log.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            if path.stat().st_size == 0:
                return _Reader(path, b"", budget, sink).read()
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
                return _Reader(path, data, budget, sink).read()
    except OSError as e:
        raise LogError(f"{path}: cannot read ({e.strerror})") from None
