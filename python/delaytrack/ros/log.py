"""The node's older flight log: an MCAP file of JSON messages.

The node now logs a rosbag2 MCAP (:class:`delaytrack.ros.bag.BagWriter`;
its topics are listed in docs/deploying.md). This module stays so that the
logs written before are still read, strictly (:func:`read_log`, which
:func:`delaytrack.ros.logdata.load_run` calls for them), and so that tests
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
import struct
import time
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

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

_MAGIC = b"\x89MCAP0\r\n"
"""The eight bytes every MCAP file starts with."""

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


# MCAP opcodes (the MCAP specification's record table).
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_CHUNK_INDEX, _ATTACHMENT, _ATTACHMENT_INDEX, _STATISTICS, _METADATA = 0x08, 0x09, 0x0A, 0x0B, 0x0C
_METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 0x0D, 0x0E, 0x0F
_NAMES = {
    _HEADER: "Header",
    _FOOTER: "Footer",
    _SCHEMA: "Schema",
    _CHANNEL: "Channel",
    _MESSAGE: "Message",
    _CHUNK: "Chunk",
    _MESSAGE_INDEX: "MessageIndex",
    _CHUNK_INDEX: "ChunkIndex",
    _ATTACHMENT: "Attachment",
    _ATTACHMENT_INDEX: "AttachmentIndex",
    _STATISTICS: "Statistics",
    _METADATA: "Metadata",
    _METADATA_INDEX: "MetadataIndex",
    _SUMMARY_OFFSET: "SummaryOffset",
    _DATA_END: "DataEnd",
}
_SUMMARY_RECORDS = {_SCHEMA, _CHANNEL, _STATISTICS, _CHUNK_INDEX, _ATTACHMENT_INDEX, _METADATA_INDEX, _SUMMARY_OFFSET}
_FIXED = {_DATA_END: 4, _FOOTER: 20, _SUMMARY_OFFSET: 17}
"""Body lengths of the records whose length is fixed (bytes)."""
_MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A Message record's channel id, sequence, log and publish times."""
_MAX_UNCOMPRESSED = 1 << 30
"""Largest chunk a compressed chunk may claim to expand to (bytes)."""


class _Corrupt(Exception):
    def __init__(self, offset: int, reason: str):
        super().__init__(reason)
        self.offset, self.reason = offset, reason


class _Tail(Exception):
    """The file ends inside the record at ``offset``: a cut, not corruption."""

    def __init__(self, offset: int, what: str):
        super().__init__(what)
        self.offset, self.what = offset, what


class _Body:
    """A cursor over the body of the record at file offset ``offset``;
    every read is bounds-checked and must end exactly at the body's end
    (:meth:`done`). Errors name the record's offset."""

    def __init__(self, buf: bytes | memoryview, start: int, end: int, name: str, offset: int):
        self.buf, self.pos, self.end, self.name, self.offset = buf, start, end, name, offset

    def _take(self, n: int) -> int:
        if n < 0 or self.pos + n > self.end:
            raise _Corrupt(self.offset, f"{self.name} record shorter than its fields")
        at = self.pos
        self.pos += n
        return at

    def u16(self) -> int:
        return int(struct.unpack_from("<H", self.buf, self._take(2))[0])

    def u32(self) -> int:
        return int(struct.unpack_from("<I", self.buf, self._take(4))[0])

    def u64(self) -> int:
        return int(struct.unpack_from("<Q", self.buf, self._take(8))[0])

    def raw(self, n: int) -> bytes:
        at = self._take(n)
        return bytes(self.buf[at : at + n])

    def string(self) -> str:
        n = self.u32()
        try:
            return self.raw(n).decode("utf-8")
        except UnicodeDecodeError:
            raise _Corrupt(self.offset, f"{self.name} record holds a string that is not UTF-8") from None

    def done(self) -> None:
        if self.pos != self.end:
            raise _Corrupt(self.offset, f"{self.name} record is {self.end - self.pos} bytes longer than its fields")


def _records(buf: bytes | memoryview, start: int, end: int, base: int) -> Iterator[tuple[int, int, _Body]]:
    """(file offset, opcode, body) of each record in ``buf[start:end]``;
    ``base`` maps a position in ``buf`` to a file offset. A record running
    past ``end`` raises :class:`_Tail` (the caller decides whether that is
    a cut); an unknown opcode, :class:`_Corrupt`."""
    pos = start
    while pos < end:
        op = buf[pos]
        if op not in _NAMES:
            raise _Corrupt(base + pos, f"unknown record opcode 0x{op:02x}")
        if end - pos < 9:
            raise _Tail(base + pos, f"an incomplete {_NAMES[op]} record")
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if length > end - pos - 9:
            raise _Tail(base + pos, f"an incomplete {_NAMES[op]} record")
        yield base + pos, op, _Body(buf, pos + 9, pos + 9 + length, _NAMES[op], base + pos)
        pos += 9 + length


def _plausible_tail(data: bytes, pos: int) -> bool:
    """Whether the record at ``pos``, which runs past the end of the file,
    agrees with its own inner lengths as far as they were written (a real
    cut), rather than carrying a corrupt length."""
    if len(data) - pos < 9:
        return True
    op = data[pos]
    length = int(struct.unpack_from("<Q", data, pos + 1)[0])
    if op in _FIXED:
        return length == _FIXED[op]
    at = pos + 9
    have = len(data) - at
    if op == _CHUNK:
        if have < 32:
            return True
        (usize,) = struct.unpack_from("<Q", data, at + 16)
        (clen,) = struct.unpack_from("<I", data, at + 28)
        if have < 32 + clen + 8:
            return bool(clen <= 16 and 32 + clen <= length)
        (rlen,) = struct.unpack_from("<Q", data, at + 32 + clen)
        compression = data[at + 32 : at + 32 + clen]
        return bool(length == 32 + clen + 8 + rlen and (compression != b"" or usize == rlen))
    if op == _MESSAGE_INDEX:
        if have < 6:
            return True
        (rlen,) = struct.unpack_from("<I", data, at + 2)
        return bool(length == 6 + rlen and rlen % 16 == 0)
    return True


def _decompress(compression: str, data: bytes, size: int, offset: int) -> bytes:
    if compression == "":
        return data
    if size > _MAX_UNCOMPRESSED:
        raise _Corrupt(offset, f"chunk claims {size} uncompressed bytes")
    try:
        if compression == "zstd":
            import zstandard

            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame  # type: ignore[import-not-found, import-untyped, unused-ignore]

            out = lz4.frame.decompress(data)
        else:
            raise _Corrupt(offset, f"chunk compression {compression!r} unknown")
    except ImportError:
        raise _Corrupt(offset, f"chunk compression {compression!r} needs a module not installed") from None
    except _Corrupt:
        raise
    except Exception as e:  # the decompressors raise their own types
        raise _Corrupt(offset, f"chunk does not decompress ({type(e).__name__})") from None
    return bytes(out)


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


class _Reader:
    """One pass over a whole file held in memory."""

    def __init__(self, path: Path, data: bytes):
        self.path, self.data = path, data
        self.log = FlightLogData(path)
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, tuple[int, str, str, bytes]] = {}
        self.per_channel: dict[int, int] = {}
        self.ours = False
        # A file that ends in a footer and the magic was closed: nothing in
        # it may run past its end.
        end = len(data) - len(_MAGIC) - 29
        self.closed = data.endswith(_MAGIC) and end >= 0 and data[end] == _FOOTER and data[end + 1 : end + 9] == (20).to_bytes(8, "little")
        self.chunks = 0
        # The last chunk's messages by channel: (log_time, offset in the
        # chunk's records) — what its message index records must say.
        self.index_due: dict[int, list[tuple[int, int]]] = {}
        self.index_seen: set[int] = set()

    # -- records -------------------------------------------------------
    def schema(self, b: _Body, offset: int) -> None:
        sid, name, enc = b.u16(), b.string(), b.string()
        body = b.raw(b.u32())
        b.done()
        if sid == 0:
            raise _Corrupt(offset, "Schema record with id 0")
        if self.schemas.setdefault(sid, (name, enc, body)) != (name, enc, body):
            raise _Corrupt(offset, f"schema {sid} redefined")

    def channel(self, b: _Body, offset: int) -> None:
        cid, sid, topic, enc = b.u16(), b.u16(), b.string(), b.string()
        meta = b.raw(b.u32())
        b.done()
        if sid != 0 and sid not in self.schemas:
            raise _Corrupt(offset, f"channel {cid} names schema {sid}, which no record defines")
        if self.channels.setdefault(cid, (sid, topic, enc, meta)) != (sid, topic, enc, meta):
            raise _Corrupt(offset, f"channel {cid} redefined")

    def message(self, b: _Body, offset: int) -> tuple[int, int, int, bytes]:
        if b.end - b.pos < _MESSAGE_HEAD.size:
            raise _Corrupt(offset, "Message record shorter than its fields")
        cid, seq, log_time, _ = _MESSAGE_HEAD.unpack_from(b.buf, b.pos)
        payload = bytes(b.buf[b.pos + _MESSAGE_HEAD.size : b.end])
        if cid not in self.channels:
            raise _Corrupt(offset, f"message on channel {cid}, which no record defines")
        expected = self.per_channel.get(cid, 0)
        if self.ours and seq != expected:
            topic = self.channels[cid][1]
            raise _Corrupt(offset, f"{topic} message {expected} has sequence {seq}: messages are missing or corrupt")
        return cid, seq, log_time, payload

    def accept(self, cid: int, payload: bytes, offset: int) -> None:
        _, topic, enc, _ = self.channels[cid]
        if enc != "json":
            raise LogError(f"{self.path}: channel {topic} is {enc!r}, not a delaytrack flight log (json messages)")
        index = self.per_channel.get(cid, 0)
        try:
            msg = _JSON.decode(payload.decode("utf-8"))
        except (ValueError, RecursionError):
            raise _Corrupt(offset, f"{topic} message {index} is not JSON") from None
        if topic in CHANNELS:
            _check_fields(self.path, topic, index, msg)
        self.log.setdefault(topic, []).append(msg)
        self.per_channel[cid] = index + 1
        self.log.messages += 1

    def chunk(self, b: _Body, offset: int) -> None:
        start_time, end_time, usize, crc = b.u64(), b.u64(), b.u64(), b.u32()
        compression = b.string()
        n = b.u64()
        at = b.pos
        stored = b.raw(n)
        b.done()
        if compression == "" and usize != n:
            raise _Corrupt(offset, f"chunk holds {n} bytes, its header says {usize}")
        records = _decompress(compression, stored, usize, offset)
        if len(records) != usize:
            raise _Corrupt(offset, f"chunk expands to {len(records)} bytes, its header says {usize}")
        if crc != 0 and zlib.crc32(records) != crc:
            raise _Corrupt(offset, "chunk CRC does not match its records")
        if crc == 0 and self.ours:
            raise _Corrupt(offset, "chunk without a CRC")
        # Decode the whole chunk before keeping any of it: a chunk is read
        # whole or not at all.
        base = at if compression == "" else offset
        pending: list[tuple[int, bytes, int]] = []
        due: dict[int, list[tuple[int, int]]] = {}
        counts = dict(self.per_channel)
        times: list[int] = []
        saved = dict(self.schemas), dict(self.channels)
        try:
            for roff, op, rb in _records(records, 0, len(records), base):
                if op == _SCHEMA:
                    self.schema(rb, roff)
                elif op == _CHANNEL:
                    self.channel(rb, roff)
                elif op == _MESSAGE:
                    cid, _, log_time, payload = self.message(rb, roff)
                    self.per_channel[cid] = self.per_channel.get(cid, 0) + 1
                    due.setdefault(cid, []).append((log_time, roff - base))
                    times.append(log_time)
                    pending.append((cid, payload, roff))
                else:
                    raise _Corrupt(roff, f"a {_NAMES[op]} record inside a chunk")
        except _Tail as t:
            self.schemas, self.channels = saved
            raise _Corrupt(t.offset, f"{t.what} inside a chunk") from None
        except _Corrupt:
            self.schemas, self.channels = saved
            raise
        finally:
            self.per_channel = counts
        if times and (min(times) != start_time or max(times) != end_time):
            raise _Corrupt(offset, "chunk's message times disagree with its header")
        for cid, payload, roff in pending:
            self.accept(cid, payload, roff)
        self.chunks += 1
        self.index_due, self.index_seen = due, set()

    def message_index(self, b: _Body, offset: int) -> None:
        cid = b.u16()
        n = b.u32()
        if n % 16:
            raise _Corrupt(offset, "MessageIndex entries are not 16 bytes each")
        entries = [(b.u64(), b.u64()) for _ in range(n // 16)]
        b.done()
        if cid in self.index_seen or self.index_due.get(cid) != entries:
            raise _Corrupt(offset, f"MessageIndex for channel {cid} does not describe the chunk before it")
        self.index_seen.add(cid)

    def indexes_complete(self, offset: int) -> None:
        """After a chunk's message indexes: all or none of its channels."""
        if self.index_seen and self.index_seen != set(self.index_due):
            raise _Corrupt(offset, "the chunk before has message indexes for some of its channels only")
        self.index_due, self.index_seen = {}, set()

    # -- the file --------------------------------------------------------
    def read(self) -> FlightLogData:
        data, path = self.data, self.path
        if data[: len(_MAGIC)] != _MAGIC:
            what = "an empty file" if not data else "no MCAP magic at its start"
            raise LogError(f"{path}: not an MCAP file ({what})")
        pos = len(_MAGIC)
        if len(data) > pos and data[pos] != _HEADER:
            raise LogError(f"{path}: not an MCAP file (no header record: the first record is opcode 0x{data[pos]:02x})")
        if len(data) < pos + 9:
            raise LogError(f"{path}: not an MCAP file (no header record: the file ends after the magic)")
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if length > len(data) - pos - 9:
            raise LogError(f"{path}: not an MCAP file (no header record: the file ends inside it)")
        try:
            h = _Body(data, pos + 9, pos + 9 + length, "Header", pos)
            h.string()
            self.ours = h.string() == LIBRARY
            h.done()
        except _Corrupt as c:
            raise LogError(f"{path}: not an MCAP file (header record: {c.reason})") from None
        pos += 9 + length
        try:
            self._data_section(pos)
        except _Tail as t:
            self.log.cut = (
                f"{path}: cut short at byte {t.offset} of {len(data)} ({t.what}, no footer: "
                f"the writer did not close it); {self.log.messages} messages read"
            )
        except _Corrupt as c:
            raise LogCut(path, c.offset, c.reason, self.log, len(data)) from None
        return self.log

    def _data_section(self, pos: int) -> None:
        data = self.data
        summary = None
        try:
            for offset, op, b in _records(data, pos, len(data), 0):
                if op != _MESSAGE_INDEX:
                    self.indexes_complete(offset)
                if op == _SCHEMA:
                    self.schema(b, offset)
                elif op == _CHANNEL:
                    self.channel(b, offset)
                elif op == _MESSAGE:
                    cid, _, _, payload = self.message(b, offset)
                    self.accept(cid, payload, offset)
                elif op == _CHUNK:
                    self.chunk(b, offset)
                elif op == _MESSAGE_INDEX:
                    self.message_index(b, offset)
                elif op in (_ATTACHMENT, _METADATA):
                    pass  # neither is read; their framing was checked
                elif op == _DATA_END:
                    crc = b.u32()
                    b.done()
                    if crc != 0 and zlib.crc32(data[:offset]) != crc:
                        raise _Corrupt(offset, "data section CRC does not match")
                    summary = offset + 9 + 4
                    break
                else:
                    raise _Corrupt(offset, f"a {_NAMES[op]} record in the data section")
        except _Tail as t:
            if self.closed or not _plausible_tail(data, t.offset):
                raise _Corrupt(t.offset, f"{t.what.removeprefix('an incomplete ')} record's length runs past the end of the file") from None
            raise
        if summary is None:
            if self.closed:
                raise _Corrupt(len(data), "the data section has no DataEnd record")
            raise _Tail(len(data), "the file ends after a whole record")
        self._summary(summary)

    def _summary(self, start: int) -> None:
        data = self.data
        stats: tuple[int, dict[int, int], int, int, int] | None = None
        try:
            for offset, op, b in _records(data, start, len(data), 0):
                if op == _FOOTER:
                    summary_start, offsets_start, crc = b.u64(), b.u64(), b.u32()
                    b.done()
                    if summary_start not in (0, start) or (summary_start == 0 and offset != start):
                        raise _Corrupt(offset, f"footer says the summary starts at byte {summary_start}, it starts at {start}")
                    if not (offsets_start == 0 or start <= offsets_start <= offset):
                        raise _Corrupt(offset, f"footer's summary offset {offsets_start} lies outside the summary")
                    if crc != 0 and zlib.crc32(data[start : offset + 1 + 8 + 8 + 8]) != crc:
                        raise _Corrupt(offset, "summary CRC does not match")
                    end = offset + 9 + 20
                    tail = data[end:]
                    if tail != _MAGIC:
                        if len(tail) < len(_MAGIC) and _MAGIC.startswith(tail):
                            raise _Tail(end, "an incomplete closing magic")
                        raise _Corrupt(end, "no MCAP magic after the footer")
                    if stats is not None:
                        self._check_statistics(offset, *stats)
                    return
                if op not in _SUMMARY_RECORDS:
                    raise _Corrupt(offset, f"a {_NAMES[op]} record in the summary")
                if op == _SCHEMA:
                    self.schema(b, offset)
                elif op == _CHANNEL:
                    self.channel(b, offset)
                elif op == _STATISTICS:
                    count, nschemas, nchannels = b.u64(), b.u16(), b.u32()
                    b.u32(), b.u32()
                    nchunks = b.u32()
                    b.u64(), b.u64()
                    n = b.u32()
                    if n % 10:
                        raise _Corrupt(offset, "Statistics channel counts are not 10 bytes each")
                    per = {}
                    for _ in range(n // 10):
                        cid = b.u16()
                        per[cid] = b.u64()
                    b.done()
                    stats = (count, per, nschemas, nchannels, nchunks)
        except _Tail as t:
            if self.closed or not _plausible_tail(data, t.offset):
                raise _Corrupt(t.offset, f"{t.what.removeprefix('an incomplete ')} record's length runs past the end of the file") from None
            raise _Tail(t.offset, f"{t.what} in the summary, after every message") from None
        raise _Tail(len(data), "the file ends in the summary, after every message")

    def _check_statistics(self, offset: int, count: int, per: dict[int, int], nschemas: int, nchannels: int, nchunks: int) -> None:
        read = {cid: n for cid, n in self.per_channel.items() if n}
        if count != self.log.messages or {c: n for c, n in per.items() if n} != read:
            raise _Corrupt(offset, f"the summary counts {count} messages, {self.log.messages} were read")
        if (nschemas, nchannels, nchunks) != (len(self.schemas), len(self.channels), self.chunks):
            raise _Corrupt(offset, "the summary's schema, channel or chunk counts disagree with the records read")


def read_log(path: str | Path) -> FlightLogData:
    """Every message of a flight log by topic, in order (see the module's
    docstring for what is checked). A log cut short at its end is read up
    to its last whole chunk, and its :attr:`FlightLogData.cut` says so.

    Raises
    ------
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
        data = path.read_bytes()
    except OSError as e:
        raise LogError(f"{path}: cannot read ({e.strerror})") from None
    return _Reader(path, data).read()
