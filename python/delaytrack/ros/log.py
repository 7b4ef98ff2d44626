"""The node's flight log: an MCAP file (JSON messages) that Foxglove opens.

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

Messages are written unchunked and the file is flushed every second, so a
killed process loses at most the last second; :func:`read_log` reads a file
cut short like that, and raises :class:`LogError` for a file that is not
MCAP at all.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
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
    """Writes the node's MCAP log; flushes at most every ``flush_every`` s."""

    def __init__(self, path: str | Path, flush_every: float = 1.0):
        self.path = Path(path)
        self._file: IO[bytes] = self.path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.NONE, use_chunking=False)
        self._writer.start(profile="", library="delaytrack")
        self._channels: dict[str, int] = {}
        for topic, fields in CHANNELS.items():
            sid = self._writer.register_schema(
                name=f"delaytrack{topic.replace('/', '.')}", encoding="jsonschema", data=_schema(topic, fields)
            )
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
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
        self._file.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Writes the summary and closes the file (idempotent)."""
        if not self._closed:
            self._writer.finish()
            self._file.close()
            self._closed = True


class LogError(ValueError):
    """A file that is not an MCAP flight log (the message names the file)."""


def read_log(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every message of a flight log by topic, in order; a file cut short
    (the process was killed) is read up to its last whole message.

    Raises
    ------
    LogError
        The file does not start with the MCAP magic and header record.
    """
    path = Path(path)
    out: dict[str, list[dict[str, Any]]] = {topic: [] for topic in CHANNELS if topic not in OPTIONAL_CHANNELS}
    topics: dict[int, str] = {}
    with path.open("rb") as f:
        head = f.read(len(_MAGIC))
        if head != _MAGIC:
            what = "an empty file" if not head else "no MCAP magic at its start"
            raise LogError(f"{path}: not an MCAP file ({what})")
        f.seek(0)
        records = StreamReader(f).records
        # Magic and header reach the file in the writer's first flush, so a
        # log cut short by a crash still has them: without a header it is
        # not a log, while anything failing after it is a truncated tail.
        try:
            first = next(records)
        except (McapError, EOFError, ValueError) as e:
            why = str(e) or "the file ends after the magic"
            raise LogError(f"{path}: not an MCAP file (no header record: {why})") from None
        if type(first).__name__ != "Header":
            raise LogError(f"{path}: not an MCAP file (first record is a {type(first).__name__}, not a Header)")
        try:
            for record in records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message) and record.channel_id in topics:
                    out.setdefault(topics[record.channel_id], []).append(json.loads(record.data))
        except (McapError, EOFError, ValueError):
            pass  # truncated tail: keep what was read
    return out
