"""The one MCAP record walker, behind both readers of
:mod:`delaytrack.logs.bag` (rosbag2) and :mod:`delaytrack.logs.log` (the
node's older JSON flight log).

An MCAP file is the magic, a Header record, the data section (schemas,
channels, chunks each followed by its message indexes, metadata,
attachments, then DataEnd with the data section's CRC-32), the summary
(schemas, channels, statistics, indexes), a Footer and the magic again.
Every record is an opcode (u8), a body length (u64, little endian) and the
body. :class:`Walker` makes one strict pass over those records, in file
order, and hands each message (channel, log time, payload) to
:meth:`Walker.message_found` as it meets it: nothing but the chunk being
read is held in memory.

Offsets. A problem is reported at a byte offset of the file: the offset
of the record it is in (the record's opcode byte), or, for a record
inside a compressed chunk (whose bytes are not the file's), the offset of
that chunk, the reason saying "in the chunk's compressed records".

Budgets (:class:`Budget`). A file may say anything about its own sizes;
the walker checks what it is about to hold against the budget before it
holds it: a chunk's declared uncompressed size before decompressing (and
the decompressor is bounded by that size, so a chunk whose compressed
data expands past what it declared is stopped there, not expanded), the
total of uncompressed bytes, the number of messages (counted as they are
met, and first from the summary's statistics when the file is closed, so
that a file over the budget is refused before it is read). Over a budget:
:class:`OverBudget`, naming the budget and its value.
"""

from __future__ import annotations

import io
import mmap
import struct
import zlib
from array import array
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MAGIC = b"\x89MCAP0\r\n"

# MCAP opcodes (the MCAP specification's record table).
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX, STATISTICS, METADATA = 0x08, 0x09, 0x0A, 0x0B, 0x0C
METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0D, 0x0E, 0x0F
NAMES = {
    HEADER: "Header",
    FOOTER: "Footer",
    SCHEMA: "Schema",
    CHANNEL: "Channel",
    MESSAGE: "Message",
    CHUNK: "Chunk",
    MESSAGE_INDEX: "MessageIndex",
    CHUNK_INDEX: "ChunkIndex",
    ATTACHMENT: "Attachment",
    ATTACHMENT_INDEX: "AttachmentIndex",
    STATISTICS: "Statistics",
    METADATA: "Metadata",
    METADATA_INDEX: "MetadataIndex",
    SUMMARY_OFFSET: "SummaryOffset",
    DATA_END: "DataEnd",
}
SUMMARY_RECORDS = {SCHEMA, CHANNEL, STATISTICS, CHUNK_INDEX, ATTACHMENT_INDEX, METADATA_INDEX, SUMMARY_OFFSET}
FIXED = {DATA_END: 4, FOOTER: 20, SUMMARY_OFFSET: 17}
"""Body lengths of the records whose length is fixed (bytes)."""
MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A Message record's channel id, sequence, log and publish times."""
_LENGTH = struct.Struct("<Q")

MiB = 1 << 20


@dataclass(frozen=True)
class Budget:
    """What one reading of a log may hold or walk through; a file over any
    of them is refused (:class:`OverBudget`) rather than read.

    The defaults take hours of a robot's run (docs/safety.md, "Reading
    budgets"): the node's own bag at a 50 Hz control period, with
    sim-robot's poses (86 a second), holds 288 messages a second while it
    tracks, so 5,000,000
    messages are 4.8 hours of it; a bag of a pose and a command topic at
    100 Hz each, 6.9 hours.

    Attributes
    ----------
    messages
        Messages in the file, every topic, plus each pose of a decoded
        ``nav_msgs/Path`` (counted from the sequence length before the
        poses are decoded).
    chunk_bytes
        Uncompressed bytes of one chunk, as its header declares it (bytes).
    total_bytes
        Uncompressed bytes of all chunks and records together (bytes).
    path_poses
        Poses of one ``nav_msgs/Path`` message.
    """

    messages: int = 5_000_000
    chunk_bytes: int = 64 * MiB
    total_bytes: int = 8192 * MiB
    path_poses: int = 100_000


DEFAULT_BUDGET = Budget()


class OverBudget(Exception):
    """The file asks for more than :attr:`budget` allows (``what``: which
    of its attributes; ``message``: one line naming it and its value)."""

    def __init__(self, offset: int, what: str, message: str):
        super().__init__(message)
        self.offset, self.what, self.message = offset, what, message


class Corrupt(Exception):
    """A corrupt record at file offset ``offset``."""

    def __init__(self, offset: int, reason: str):
        super().__init__(reason)
        self.offset, self.reason = offset, reason


class Tail(Exception):
    """The file ends inside the record at ``offset``: a cut, not corruption."""

    def __init__(self, offset: int, what: str):
        super().__init__(what)
        self.offset, self.what = offset, what


class NotMcap(Exception):
    """Not an MCAP file: ``reason`` says what is there instead."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


Buffer = bytes | memoryview | mmap.mmap


class Body:
    """A cursor over the body of the record at file offset ``offset``;
    every read is bounds-checked and must end exactly at the body's end
    (:meth:`done`). Errors name the record's offset."""

    __slots__ = ("buf", "pos", "end", "name", "offset")

    def __init__(self, buf: Buffer, start: int, end: int, name: str, offset: int):
        self.buf, self.pos, self.end, self.name, self.offset = buf, start, end, name, offset

    def _take(self, n: int) -> int:
        if n < 0 or self.pos + n > self.end:
            raise Corrupt(self.offset, f"{self.name} record shorter than its fields")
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
            raise Corrupt(self.offset, f"{self.name} record holds a string that is not UTF-8") from None

    def string_map(self) -> dict[str, str]:
        n = self.u32()
        end = self._take(n) + n
        sub = Body(self.buf, end - n, end, self.name, self.offset)
        out = {}
        while sub.pos < sub.end:
            key = sub.string()
            out[key] = sub.string()
        return out

    def done(self) -> None:
        if self.pos != self.end:
            raise Corrupt(self.offset, f"{self.name} record is {self.end - self.pos} bytes longer than its fields")


def records(buf: Buffer, start: int, end: int, base: int | None, private: bool, chunk: int = 0) -> Iterator[tuple[int, int, Body]]:
    """(file offset, opcode, body) of each record in ``buf[start:end]``.
    ``base`` maps a position in ``buf`` to a file offset; ``None`` for the
    records of a compressed chunk, whose errors name the chunk's offset
    ``chunk``. A record running past ``end`` raises :class:`Tail` (the
    caller decides whether that is a cut); an opcode the specification does
    not define, :class:`Corrupt` (with ``private``, opcodes from 0x80 on
    are private records, which readers skip)."""
    pos = start
    while pos < end:
        at = chunk if base is None else base + pos
        op = buf[pos]
        if op not in NAMES and (op < 0x80 or not private):
            raise Corrupt(at, f"unknown record opcode 0x{op:02x}")
        name = NAMES.get(op) or f"private (0x{op:02x})"
        if end - pos < 9:
            raise Tail(at, f"an incomplete {name} record")
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if length > end - pos - 9:
            raise Tail(at, f"an incomplete {name} record")
        yield at, op, Body(buf, pos + 9, pos + 9 + length, name, at)
        pos += 9 + length


def plausible_tail(data: Buffer, pos: int) -> bool:
    """Whether the record at ``pos``, which runs past the end of the file,
    agrees with its own inner lengths as far as they were written (a real
    cut), rather than carrying a corrupt length."""
    if len(data) - pos < 9:
        return True
    op = data[pos]
    length = int(struct.unpack_from("<Q", data, pos + 1)[0])
    if op in FIXED:
        return length == FIXED[op]
    at = pos + 9
    have = len(data) - at
    if op == CHUNK:
        if have < 32:
            return True
        (usize,) = struct.unpack_from("<Q", data, at + 16)
        (clen,) = struct.unpack_from("<I", data, at + 28)
        if clen > 16:
            return False
        if have < 32 + clen + 8:
            return bool(32 + clen <= length)
        (rlen,) = struct.unpack_from("<Q", data, at + 32 + clen)
        compression = data[at + 32 : at + 32 + clen]
        return bool(length == 32 + clen + 8 + rlen and (compression != b"" or usize == rlen))
    if op == MESSAGE_INDEX:
        if have < 6:
            return True
        (rlen,) = struct.unpack_from("<I", data, at + 2)
        return bool(length == 6 + rlen and rlen % 16 == 0)
    return True


def crc(data: Buffer, start: int, end: int) -> int:
    """CRC-32 of ``data[start:end]``, 16 MiB at a time (a file may be larger
    than is wise to copy at once)."""
    value = 0
    for at in range(start, end, 1 << 24):
        value = zlib.crc32(data[at : min(end, at + (1 << 24))], value)
    return value


def decompress(compression: str, data: bytes, size: int, offset: int) -> bytes:
    """A chunk's records: ``data`` decompressed to at most ``size`` bytes
    (its header's uncompressed size, already checked against the budget)
    and one more, so that data that expands past ``size`` is stopped one
    byte past it (and found corrupt by the caller), never expanded."""
    if compression == "":
        return data
    try:
        if compression == "zstd":
            import zstandard

            # A stream reader, not ``decompress``: that one believes the
            # frame's own content size, which a hostile file sets at will.
            with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True) as r:
                out = r.read(size + 1)
        elif compression == "lz4":
            import lz4.frame  # type: ignore[import-not-found, import-untyped, unused-ignore]

            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
        else:
            raise Corrupt(offset, f"chunk compression {compression!r} unknown")
    except ImportError:
        raise Corrupt(offset, f"chunk compression {compression!r} needs a module not installed") from None
    except Corrupt:
        raise
    except Exception as e:  # the decompressors raise their own types
        raise Corrupt(offset, f"chunk does not decompress ({type(e).__name__})") from None
    return bytes(out)


def frame_size(compression: str, head: Buffer) -> int | None:
    """The uncompressed size a compressed chunk's first frame states in its
    header (``head``: its first bytes), or ``None`` where it states none
    (or cannot be read: decompressing will tell)."""
    try:
        if compression == "zstd":
            import zstandard

            size = int(zstandard.frame_content_size(bytes(head)))
            return size if size >= 0 else None
        if compression == "lz4":
            import lz4.frame  # type: ignore[import-not-found, import-untyped, unused-ignore]

            size = int(lz4.frame.get_frame_info(bytes(head))["content_size"])
            return size or None
    except Exception:  # the decompressors raise their own types
        return None
    return None


def _count_messages(records: bytes) -> int:
    """The Message records among a chunk's records (as far as they frame)."""
    n, pos, end = 0, 0, len(records)
    unpack = _LENGTH.unpack_from
    while pos + 9 <= end:
        if records[pos] == MESSAGE:
            n += 1
        pos += 9 + unpack(records, pos + 1)[0]
    return n


def is_closed(data: Buffer) -> bool:
    """Whether the file ends in a footer and the magic (it was closed:
    nothing in it may run past its end)."""
    end = len(data) - len(MAGIC) - 29
    return (
        len(data) >= 2 * len(MAGIC) + 29
        and data[len(data) - len(MAGIC) :] == MAGIC
        and data[end] == FOOTER
        and data[end + 1 : end + 9] == (20).to_bytes(8, "little")
    )


def read_header(data: Buffer) -> tuple[str, str, int]:
    """The Header record's profile and library, and the offset after it;
    :class:`NotMcap` when the file does not start with the magic and a
    whole Header record."""
    if data[: len(MAGIC)] != MAGIC:
        raise NotMcap("an empty file" if not len(data) else "no MCAP magic at its start")
    pos = len(MAGIC)
    if len(data) > pos and data[pos] != HEADER:
        raise NotMcap(f"no header record: the first record is opcode 0x{data[pos]:02x}")
    if len(data) < pos + 9:
        raise NotMcap("no header record: the file ends after the magic")
    (length,) = struct.unpack_from("<Q", data, pos + 1)
    if length > len(data) - pos - 9:
        raise NotMcap("no header record: the file ends inside it")
    try:
        h = Body(data, pos + 9, pos + 9 + length, "Header", pos)
        profile, library = h.string(), h.string()
        h.done()
    except Corrupt as c:
        raise NotMcap(f"header record: {c.reason}") from None
    return profile, library, pos + 9 + length


def summary_message_count(data: Buffer) -> int | None:
    """The message count a closed file's summary states (its Statistics
    record), read before anything else so that a file over the message
    budget is refused at once; ``None`` when the file is not closed or its
    summary has no readable Statistics record (the walk checks the
    summary strictly later)."""
    if not is_closed(data):
        return None
    foot = len(data) - len(MAGIC) - 20
    (start,) = struct.unpack_from("<Q", data, foot)
    if not 0 < start < foot:
        return None
    try:
        for _, op, b in records(data, start, foot - 9, 0, private=True):
            if op == STATISTICS:
                return b.u64()
    except (Corrupt, Tail):
        return None
    return None


class Walker:
    """One strict pass over the records of an MCAP file (see the module's
    docstring): the schemas and channels as they are defined, each message
    handed to :meth:`message_found` in file order, chunks checked (size,
    CRC, times, message indexes) and read whole or not at all
    (:meth:`mark` and :meth:`rollback` undo what a chunk delivered when
    its records turn out corrupt), the data-section and summary CRCs, the
    summary's statistics against what was read.

    Subclasses give what to do with messages and metadata. ``ours``: the
    writer promises per-channel sequences counting from 0 and CRCs on
    every chunk. ``private``: opcodes from 0x80 on are private records,
    skipped (else corruption).
    """

    private = True
    strict_counts = False
    """Whether the summary's schema, channel and chunk counts are checked too."""

    def __init__(self, path: Path, data: Buffer, budget: Budget = DEFAULT_BUDGET):
        self.path, self.data, self.budget = path, data, budget
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, tuple[int, str, str, dict[str, str]]] = {}
        self.per_channel: dict[int, int] = {}
        self.ours = False
        self.closed = is_closed(data)
        self.chunks = 0
        self.seen = 0
        """Messages met, every channel, and the path poses counted with them (the budget's count)."""
        self.met_count = 0
        """Message records met."""
        self.declared: int | None = None
        """The message count a closed file's summary states."""
        self.unpacked = 0
        """Uncompressed bytes of the chunks met (bytes)."""
        # The last chunk's messages by channel: (log_time, offset in the
        # chunk's records) — what its message index records must say.
        self.index_due: dict[int, tuple[array[int], array[int]]] = {}
        self.index_seen: set[int] = set()

    # -- what subclasses give -------------------------------------------
    def message_found(self, cid: int, log_time: int, payload: bytes, offset: int) -> None:
        """One message, in file order (``offset``: its record's, as errors name it)."""

    def metadata(self, b: Body, offset: int) -> None:
        """A Metadata record of the data section (not read unless overridden)."""

    def mark(self) -> Any:
        """What :meth:`rollback` needs to undo the messages delivered after now."""
        return None

    def rollback(self, mark: Any) -> None:
        """Undoes the messages delivered since :meth:`mark` gave ``mark``."""

    # -- budgets -----------------------------------------------------------
    def count_messages(self, n: int, offset: int, what: str = "messages") -> None:
        """``n`` more messages (or decoded path poses) against the budget."""
        self.seen += n
        if self.seen > self.budget.messages:
            raise OverBudget(
                offset,
                "messages",
                f"{self.path}: over {self.budget.messages} {what} (the message budget; raise it with --max-messages)",
            )

    def check_summary_budget(self, pos: int) -> None:
        """Refuses a file of more messages than the budget before reading
        it: from a closed file's statistics, or else (a cut file, a file
        without a summary) from a count of its Message records, chunks
        decompressed, that stops at the first record it cannot frame (the
        walk then says what is wrong there)."""
        count = summary_message_count(self.data)
        if count is not None:
            # Believed only as far as the walk bears it out: a message past
            # the count is corruption, so the walk never goes further.
            self.declared = count
            if count > self.budget.messages:
                raise OverBudget(
                    0,
                    "messages",
                    f"{self.path}: its summary counts {count} messages, over the budget of {self.budget.messages} "
                    "(raise it with --max-messages)",
                )
            return
        counted = self._count_ahead(pos)
        if counted > self.budget.messages:
            raise OverBudget(
                0,
                "messages",
                f"{self.path}: holds over {self.budget.messages} messages, the message budget (raise it with --max-messages)",
            )

    def _count_ahead(self, pos: int) -> int:
        """Message records from ``pos`` on, until more than the budget, the
        DataEnd record or the first record that cannot be framed."""
        data, limit = self.data, self.budget.messages
        end = len(data)
        n = 0
        try:
            while pos + 9 <= end and n <= limit:
                op = data[pos]
                (length,) = _LENGTH.unpack_from(data, pos + 1)
                body = pos + 9
                if length > end - body or op == DATA_END:
                    break
                if op == MESSAGE:
                    n += 1
                elif op == CHUNK:
                    (usize,) = _LENGTH.unpack_from(data, body + 16)
                    (clen,) = struct.unpack_from("<I", data, body + 28)
                    compression = bytes(data[body + 32 : body + 32 + clen]).decode("utf-8")
                    (rlen,) = _LENGTH.unpack_from(data, body + 32 + clen)
                    at = body + 32 + clen + 8
                    if usize > self.budget.chunk_bytes or at + rlen > body + length:
                        break
                    n += _count_messages(decompress(compression, bytes(data[at : at + rlen]), usize, pos))
                pos = body + length
        except (Corrupt, struct.error, UnicodeDecodeError):
            pass
        return n

    # -- records -----------------------------------------------------------
    def schema(self, b: Body, offset: int) -> None:
        sid, name, enc = b.u16(), b.string(), b.string()
        body = b.raw(b.u32())
        b.done()
        if sid == 0:
            raise Corrupt(offset, "Schema record with id 0")
        if self.schemas.setdefault(sid, (name, enc, body)) != (name, enc, body):
            raise Corrupt(offset, f"schema {sid} redefined")

    def channel(self, b: Body, offset: int) -> None:
        cid, sid, topic, enc = b.u16(), b.u16(), b.string(), b.string()
        meta = b.string_map()
        b.done()
        if sid != 0 and sid not in self.schemas:
            raise Corrupt(offset, f"channel {cid} names schema {sid}, which no record defines")
        if self.channels.setdefault(cid, (sid, topic, enc, meta)) != (sid, topic, enc, meta):
            raise Corrupt(offset, f"channel {cid} redefined")

    def message(self, b: Body, offset: int) -> tuple[int, int, bytes]:
        """(channel id, log time, payload) of a Message record, its
        sequence checked (in the writer's own files) and counted."""
        if b.end - b.pos < MESSAGE_HEAD.size:
            raise Corrupt(offset, "Message record shorter than its fields")
        cid, seq, log_time, _ = MESSAGE_HEAD.unpack_from(b.buf, b.pos)
        self.met(cid, seq, offset)
        return cid, log_time, bytes(b.buf[b.pos + MESSAGE_HEAD.size : b.end])

    def met(self, cid: int, seq: int, offset: int) -> None:
        """A message on channel ``cid`` of sequence ``seq``: its channel and
        (in the writer's own files) sequence checked, counted."""
        if cid not in self.channels:
            raise Corrupt(offset, f"message on channel {cid}, which no record defines")
        expected = self.per_channel.get(cid, 0)
        if self.ours and seq != expected:
            topic = self.channels[cid][1]
            raise Corrupt(offset, f"{topic} message {expected} has sequence {seq}: messages are missing or corrupt")
        self.per_channel[cid] = expected + 1
        self.met_count += 1
        if self.declared is not None and self.met_count > self.declared:
            raise Corrupt(offset, f"more messages than the {self.declared} the summary counts")
        self.seen += 1
        if self.seen > self.budget.messages:
            self.seen -= 1
            self.count_messages(1, offset)

    def chunk(self, b: Body, offset: int) -> None:
        start_time, end_time, usize, want_crc = b.u64(), b.u64(), b.u64(), b.u32()
        compression = b.string()
        n = b.u64()
        at = b.pos
        if compression == "" and usize != n:
            raise Corrupt(offset, f"chunk holds {n} bytes, its header says {usize}")
        framed = frame_size(compression, b.buf[at : at + min(n, 32)])
        if framed is not None and framed != usize:
            raise Corrupt(offset, f"chunk's header says {usize} bytes uncompressed, its compressed frame {framed}")
        if usize > self.budget.chunk_bytes:
            raise OverBudget(
                offset,
                "chunk_bytes",
                f"{self.path}: the chunk at byte {offset} holds {usize} bytes uncompressed, "
                f"over the budget of {self.budget.chunk_bytes} bytes a chunk",
            )
        self.unpacked += usize
        if self.unpacked > self.budget.total_bytes:
            raise OverBudget(
                offset,
                "total_bytes",
                f"{self.path}: over {self.budget.total_bytes} bytes of uncompressed records (the budget of bytes a log)",
            )
        stored = b.raw(n)
        b.done()
        records_ = decompress(compression, stored, usize, offset)
        del stored
        if len(records_) > usize:
            raise Corrupt(offset, f"chunk expands to more than the {usize} bytes its header says")
        if len(records_) != usize:
            raise Corrupt(offset, f"chunk expands to {len(records_)} bytes, its header says {usize}")
        if want_crc != 0 and zlib.crc32(records_) != want_crc:
            raise Corrupt(offset, "chunk CRC does not match its records")
        if want_crc == 0 and self.ours:
            raise Corrupt(offset, "chunk without a CRC")
        # Inside an uncompressed chunk offsets are the file's; inside a
        # compressed one, a problem is given the chunk's.
        base = at if compression == "" else None
        due: dict[int, tuple[array[int], array[int]]] = {}
        counts, seen, met_count = dict(self.per_channel), self.seen, self.met_count
        lo, hi = None, None
        saved = dict(self.schemas), dict(self.channels)
        mark = self.mark()
        buf, end = records_, len(records_)
        head, length_of = MESSAGE_HEAD.unpack_from, _LENGTH.unpack_from
        found, met = self.message_found, self.met
        try:
            # The records() walk, with a Message handled inline: most records
            # are messages, and each costs what this loop does.
            pos = 0
            while pos < end:
                where = offset if base is None else base + pos
                op = buf[pos]
                if end - pos < 9 or (length := length_of(buf, pos + 1)[0]) > end - pos - 9:
                    if op not in NAMES and (op < 0x80 or not self.private):
                        raise Corrupt(where, f"unknown record opcode 0x{op:02x}")
                    raise Tail(where, f"an incomplete {NAMES.get(op) or f'private (0x{op:02x})'} record")
                start = pos + 9
                pos = start + length
                if op == MESSAGE:
                    if length < MESSAGE_HEAD.size:
                        raise Corrupt(where, "Message record shorter than its fields")
                    cid, seq, log_time, _ = head(buf, start)
                    met(cid, seq, where)
                    d = due.get(cid)
                    if d is None:
                        d = due[cid] = (array("Q"), array("q"))  # log times are u64
                    d[0].append(log_time)
                    d[1].append(start - 9)
                    if lo is None or log_time < lo:
                        lo = log_time
                    if hi is None or log_time > hi:
                        hi = log_time
                    found(cid, log_time, buf[start + MESSAGE_HEAD.size : pos], where)
                    continue
                if op not in NAMES and (op < 0x80 or not self.private):
                    raise Corrupt(where, f"unknown record opcode 0x{op:02x}")
                rb = Body(buf, start, pos, NAMES.get(op) or f"private (0x{op:02x})", where)
                if op == SCHEMA:
                    self.schema(rb, where)
                elif op == CHANNEL:
                    self.channel(rb, where)
                elif op < 0x80:
                    raise Corrupt(where, f"a {NAMES[op]} record inside a chunk")
        except (Tail, Corrupt) as e:
            self.schemas, self.channels, self.per_channel, self.seen, self.met_count = saved[0], saved[1], counts, seen, met_count
            self.rollback(mark)
            reason = f"{e.what} inside the chunk" if isinstance(e, Tail) else e.reason
            if compression:
                raise Corrupt(offset, f"{reason} (in the chunk's compressed records)") from None
            raise Corrupt(e.offset, reason) from None
        except BaseException:
            self.rollback(mark)
            raise
        if lo is not None and (lo != start_time or hi != end_time):
            self.schemas, self.channels, self.per_channel, self.seen, self.met_count = saved[0], saved[1], counts, seen, met_count
            self.rollback(mark)
            raise Corrupt(offset, "chunk's message times disagree with its header")
        self.chunks += 1
        self.index_due, self.index_seen = due, set()

    def message_index(self, b: Body, offset: int) -> None:
        cid = b.u16()
        n = b.u32()
        if n % 16:
            raise Corrupt(offset, "MessageIndex entries are not 16 bytes each")
        due = self.index_due.get(cid, (array("Q"), array("q")))
        if n // 16 != len(due[0]):
            raise Corrupt(offset, f"MessageIndex for channel {cid} does not describe the chunk before it")
        entries = [(b.u64(), b.u64()) for _ in range(n // 16)]
        b.done()
        if cid in self.index_seen or sorted(zip(due[0], due[1], strict=True)) != sorted(entries):
            raise Corrupt(offset, f"MessageIndex for channel {cid} does not describe the chunk before it")
        self.index_seen.add(cid)

    def indexes_complete(self, offset: int) -> None:
        """After a chunk's message indexes: all or none of its channels."""
        if self.index_seen and self.index_seen != set(self.index_due):
            raise Corrupt(offset, "the chunk before has message indexes for some of its channels only")
        self.index_due, self.index_seen = {}, set()

    # -- the file --------------------------------------------------------
    def walk(self, pos: int) -> None:
        """Reads from ``pos`` (the record after the Header) to the end.
        Raises :class:`Tail` for a file cut short (the caller reports the
        cut), :class:`Corrupt` for a corrupt record, :class:`OverBudget`."""
        self.check_summary_budget(pos)
        self._data_section(pos)

    def _data_section(self, pos: int) -> None:
        data = self.data
        summary = None
        try:
            for offset, op, b in records(data, pos, len(data), 0, self.private):
                if op != MESSAGE_INDEX:
                    self.indexes_complete(offset)
                if op == SCHEMA:
                    self.schema(b, offset)
                elif op == CHANNEL:
                    self.channel(b, offset)
                elif op == MESSAGE:
                    cid, log_time, payload = self.message(b, offset)
                    self.message_found(cid, log_time, payload, offset)
                elif op == CHUNK:
                    self.chunk(b, offset)
                elif op == MESSAGE_INDEX:
                    self.message_index(b, offset)
                elif op == METADATA:
                    self.metadata(b, offset)
                elif op == ATTACHMENT or op >= 0x80:
                    pass  # not read; the framing was checked
                elif op == DATA_END:
                    value = b.u32()
                    b.done()
                    if value != 0 and crc(data, 0, offset) != value:
                        raise Corrupt(offset, "data section CRC does not match")
                    summary = offset + 9 + 4
                    break
                else:
                    raise Corrupt(offset, f"a {NAMES[op]} record in the data section")
        except Tail as t:
            if self.closed or not plausible_tail(data, t.offset):
                raise Corrupt(t.offset, f"{t.what.removeprefix('an incomplete ')} record's length runs past the end of the file") from None
            raise
        if summary is None:
            if self.closed:
                raise Corrupt(len(data), "the data section has no DataEnd record")
            raise Tail(len(data), "the file ends after a whole record")
        self._summary(summary)

    def _summary(self, start: int) -> None:
        data = self.data
        stats: tuple[int, dict[int, int], int, int, int] | None = None
        try:
            for offset, op, b in records(data, start, len(data), 0, self.private):
                if op == FOOTER:
                    summary_start, offsets_start, value = b.u64(), b.u64(), b.u32()
                    b.done()
                    if summary_start not in (0, start) or (summary_start == 0 and offset != start):
                        raise Corrupt(offset, f"footer says the summary starts at byte {summary_start}, it starts at {start}")
                    if not (offsets_start == 0 or start <= offsets_start <= offset):
                        raise Corrupt(offset, f"footer's summary offset {offsets_start} lies outside the summary")
                    if value != 0 and crc(data, start, offset + 1 + 8 + 8 + 8) != value:
                        raise Corrupt(offset, "summary CRC does not match")
                    end = offset + 9 + 20
                    tail = data[end:]
                    if tail != MAGIC:
                        if len(tail) < len(MAGIC) and MAGIC.startswith(tail):
                            raise Tail(end, "an incomplete closing magic")
                        raise Corrupt(end, "no MCAP magic after the footer")
                    if stats is not None:
                        self._check_statistics(offset, *stats)
                    return
                if op not in SUMMARY_RECORDS and op < 0x80:
                    raise Corrupt(offset, f"a {NAMES[op]} record in the summary")
                if op == SCHEMA:
                    self.schema(b, offset)
                elif op == CHANNEL:
                    self.channel(b, offset)
                elif op == STATISTICS:
                    count, nschemas, nchannels = b.u64(), b.u16(), b.u32()
                    b.u32(), b.u32()
                    nchunks = b.u32()
                    b.u64(), b.u64()
                    n = b.u32()
                    if n % 10:
                        raise Corrupt(offset, "Statistics channel counts are not 10 bytes each")
                    per = {}
                    for _ in range(n // 10):
                        cid = b.u16()
                        per[cid] = b.u64()
                    b.done()
                    stats = (count, per, nschemas, nchannels, nchunks)
        except Tail as t:
            if self.closed or not plausible_tail(data, t.offset):
                raise Corrupt(t.offset, f"{t.what.removeprefix('an incomplete ')} record's length runs past the end of the file") from None
            raise Tail(t.offset, f"{t.what} in the summary, after every message") from None
        raise Tail(len(data), "the file ends in the summary, after every message")

    def _check_statistics(self, offset: int, count: int, per: dict[int, int], nschemas: int, nchannels: int, nchunks: int) -> None:
        read = {cid: n for cid, n in self.per_channel.items() if n}
        total = sum(read.values())
        if count != total or {c: n for c, n in per.items() if n} != read:
            raise Corrupt(offset, f"the summary counts {count} messages, {total} were read")
        if self.strict_counts and (nschemas, nchannels, nchunks) != (len(self.schemas), len(self.channels), self.chunks):
            raise Corrupt(offset, "the summary's schema, channel or chunk counts disagree with the records read")
