"""MCAP files written byte by byte, as a hostile (or merely careless)
program may write them: the records the specification defines, with
whatever sizes and counts the caller asks for. Used by
``tests/test_log_budgets.py`` (small files) and ``bench/log_memory.py``
(the full-size ones).

Every file is closed (DataEnd, a Footer of summary offset 0, the magic)
unless ``close=False``, and carries no summary (so nothing but the walk
itself can tell how many messages it holds) unless ``statistics`` is given.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import BinaryIO

from delaytrack.logs import msgdefs

MAGIC = b"\x89MCAP0\r\n"
T0 = 1_700_000_000_000_000_000
"""The first log time, ns since the epoch."""
HEAD = b"\x00\x01\x00\x00"
"""CDR encapsulation, little endian."""


def record(op: int, body: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def string(text: str) -> bytes:
    b = text.encode("utf-8")
    return struct.pack("<I", len(b)) + b


def header(profile: str = "ros2", library: str = "hostile") -> bytes:
    return record(0x01, string(profile) + string(library))


def schema(sid: int, name: str, encoding: str = "ros2msg", data: bytes | None = None) -> bytes:
    text = msgdefs.DEFINITIONS[name].encode() if data is None else data
    return record(0x03, struct.pack("<H", sid) + string(name) + string(encoding) + struct.pack("<I", len(text)) + text)


def channel(cid: int, sid: int, topic: str, encoding: str = "cdr") -> bytes:
    return record(0x04, struct.pack("<HH", cid, sid) + string(topic) + string(encoding) + struct.pack("<I", 0))


def message(cid: int, seq: int, log_time: int, payload: bytes) -> bytes:
    return record(0x05, struct.pack("<HIQQ", cid, seq, log_time, log_time) + payload)


def compress(compression: str, data: bytes) -> bytes:
    if compression == "zstd":
        import zstandard

        return bytes(zstandard.ZstdCompressor().compress(data))
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.compress(data))
    return data


def chunk(records: bytes, t0: int, t1: int, compression: str = "zstd", stored: bytes | None = None, size: int | None = None) -> bytes:
    """A Chunk of ``records`` (their times t0 … t1), compressed, its CRC
    right; ``stored``/``size`` replace what it holds and says it expands to."""
    data = compress(compression, records) if stored is None else stored
    usize = len(records) if size is None else size
    body = struct.pack("<QQQI", t0, t1, usize, zlib.crc32(records)) + string(compression) + struct.pack("<Q", len(data)) + data
    return record(0x06, body)


def twist(v: float, w: float) -> bytes:
    """geometry_msgs/Twist CDR: linear (v, 0, 0), angular (0, 0, w)."""
    return HEAD + struct.pack("<6d", v, 0.0, 0.0, 0.0, 0.0, w)


def pose_stamped(stamp_ns: int, x: float, y: float, frame: str = "map") -> bytes:
    """geometry_msgs/PoseStamped CDR, yaw 0."""
    f = frame.encode() + b"\0"
    b = HEAD + struct.pack("<iI", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000) + struct.pack("<I", len(f)) + f
    b += b"\0" * ((-(len(b) - 4)) % 8)
    return b + struct.pack("<7d", x, y, 0.0, 0.0, 0.0, 0.0, 1.0)


def path(poses: int, frame: str = "odom_xy") -> bytes:
    """nav_msgs/Path CDR of ``poses`` equal poses (each frame ``frame``)."""
    f = frame.encode() + b"\0"
    b = bytearray(HEAD + struct.pack("<iI", 0, 0) + struct.pack("<I", len(f)) + f)
    b += b"\0" * ((-(len(b) - 4)) % 4)
    b += struct.pack("<I", poses)
    one = bytearray(struct.pack("<iI", 0, 0) + struct.pack("<I", len(f)) + f)
    start = len(b)
    pad = (-(start + len(one) - 4)) % 8
    one += b"\0" * pad + struct.pack("<7d", 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    if (len(one)) % 8:
        raise ValueError("frame length gives poses of unequal padding")
    return bytes(b) + bytes(one) * poses


TOPICS = {
    1: ("/cmd_vel", "geometry_msgs/msg/Twist"),
    2: ("/pose", "geometry_msgs/msg/PoseStamped"),
    3: ("/plan", "nav_msgs/msg/Path"),
}


def preamble(topics: Iterable[int] = (1, 2), encoding: str = "ros2msg") -> bytes:
    out = MAGIC + header()
    for cid in topics:
        topic, name = TOPICS[cid]
        out += schema(cid, name, encoding) + channel(cid, cid, topic)
    return out


def closing() -> bytes:
    return record(0x0F, struct.pack("<I", 0)) + record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC


def stream_messages(n: int) -> Iterator[tuple[int, int, bytes]]:
    """``n`` messages alternating /cmd_vel and /pose, 1 ms apart: (channel,
    log time, payload); the robot does not move."""
    tw = twist(0.0, 0.0)
    for k in range(n):
        t = T0 + k * 1_000_000
        if k % 2 == 0:
            yield 1, t, tw
        else:
            yield 2, t, pose_stamped(t, 0.0, 0.0)


def write_messages(
    out: BinaryIO,
    messages: Iterable[tuple[int, int, bytes]],
    per_chunk: int = 50_000,
    compression: str = "zstd",
    progress: Callable[[int], None] | None = None,
) -> int:
    """Writes ``messages`` in chunks of ``per_chunk``; returns how many."""
    seq: dict[int, int] = {}
    batch: list[bytes] = []
    times: list[int] = []
    count = 0

    def flush() -> None:
        if batch:
            out.write(chunk(b"".join(batch), times[0], times[-1], compression))
            batch.clear()
            times.clear()
            if progress is not None:
                progress(count)

    for cid, t, payload in messages:
        s = seq.get(cid, 0)
        seq[cid] = s + 1
        batch.append(message(cid, s, t, payload))
        times.append(t)
        count += 1
        if len(batch) >= per_chunk:
            flush()
    flush()
    return count


def many_messages(path: Path, n: int, per_chunk: int = 50_000) -> Path:
    """A closed bag of ``n`` messages on /cmd_vel and /pose, zstd chunks,
    no summary."""
    with path.open("wb") as f:
        f.write(preamble())
        write_messages(f, stream_messages(n), per_chunk)
        f.write(closing())
    return path


def huge_paths(p: Path, count: int = 3, poses: int = 1_000_000) -> Path:
    """A bag of ``count`` nav_msgs/Path messages of ``poses`` poses each on
    /plan, one zstd chunk each: a few KB on disk per million poses."""
    payload = path(poses)
    with p.open("wb") as f:
        f.write(preamble((3,)))
        for k in range(count):
            t = T0 + k * 1_000_000_000
            f.write(chunk(message(3, k, t, payload), t, t, "zstd"))
        f.write(closing())
    return p


def lying_lz4(p: Path, claimed: int = 1000, expands_to: int = 1 << 30) -> Path:
    """A bag whose one lz4 chunk says it expands to ``claimed`` bytes and
    expands to ``expands_to`` (zeros; the frame states no content size)."""
    import lz4.frame

    c = lz4.frame.LZ4FrameCompressor()
    parts = [c.begin()]
    block = bytes(1 << 24)
    left = expands_to
    while left > 0:
        parts.append(c.compress(block[: min(left, len(block))]))
        left -= len(block)
    parts.append(c.flush())
    stored = b"".join(parts)
    real = message(1, 0, T0, twist(0.1, 0.1))
    with p.open("wb") as f:
        f.write(preamble((1,)))
        f.write(chunk(real, T0, T0, "lz4", stored=stored, size=claimed))
        f.write(closing())
    return p


def json_log(p: Path, n: int, per_chunk: int = 5_000) -> Path:
    """An old-format JSON flight log (profile "", library delaytrack) of
    ``n`` /pose messages, zstd chunks, no summary."""
    import json

    with p.open("wb") as f:
        f.write(MAGIC + header("", "delaytrack"))
        f.write(record(0x03, struct.pack("<H", 1) + string("delaytrack.pose") + string("jsonschema") + struct.pack("<I", 0)))
        f.write(channel(1, 1, "/pose", "json"))
        batch: list[bytes] = []
        for k in range(n):
            body = json.dumps({"t": k * 0.01, "stamp": k * 0.01, "x": 0.001 * k, "y": 0.0, "theta": 0.0, "valid": True}).encode()
            batch.append(message(1, k, T0 + k, body))
            if len(batch) == per_chunk or k == n - 1:
                f.write(chunk(b"".join(batch), T0 + k - len(batch) + 1, T0 + k))
                batch = []
        f.write(closing())
    return p
