"""The node's live path (``/delaytrack/reference``, nav_msgs/Path): screened
and fitted off the control thread, handed over when ready.

A path is what steers the robot, so it is held to the rules a pose is and a
``--reference`` file is, and it can never make a control tick wait:

- **One source.** The writer of the first path accepted is the path source;
  a path of any other writer is refused unread and that writer named once
  (``any_source`` turns this off). A path the source repeats unchanged (a
  latched topic republished) is ignored without being decoded.
- **Bounded before decoding.** A sample over ``max_bytes`` is refused by its
  length alone; the pose count is read from the CDR sequence's length before
  any pose is decoded, and over ``max_poses`` it is refused. (The DDS layer
  drops samples over :func:`max_sample_size` before they reach the reader,
  see :mod:`delaytrack.ros.topics`.)
- **Checked like a file.** Every ``frame_id`` (the path's, and each pose's,
  which must be empty or the path's) must be the poses' frame; every value
  finite; every point inside ``workspace``; the stamps all zero or all set
  and increasing (:func:`delaytrack.ros.node.reference_from_path`); the
  path's peak ``vd`` and ``|ωd|`` within the robot's limits, refused, not
  clamped.
- **At most one path a second.** A flood keeps the newest sample: the DDS
  readers hold one sample each, and the thread takes a path at most once per
  :data:`MIN_INTERVAL`.
- **Off the control thread.** :class:`PathSource` reads, decodes and fits
  (:func:`delaytrack._core.prepare_reference`, which releases the GIL) in a
  thread of its own; the tick takes a :class:`ReadyPath` from it and hands
  it to the tracker in microseconds
  (``Tracker.set_prepared_reference``), after the one check that needs the
  robot's latest pose: the path's start within ``max_jump`` of it.

Text from a path (a frame id) reaches messages only through
:func:`delaytrack.ros.console.clip`.
"""

from __future__ import annotations

import hashlib
import math
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from delaytrack.ros.console import clip

#: The most poses a path may have (``--max-path-poses``).
MAX_POSES = 10_000
#: The largest path sample read, bytes (``--max-path-bytes``): 10,000 poses
#: with frame ids of up to about 300 characters.
MAX_BYTES = 4_000_000
#: The farthest a path may start from the robot, m (``--max-path-jump``).
MAX_JUMP = 1.0
#: Shortest time between two paths taken, s: a flood keeps the newest.
MIN_INTERVAL = 1.0
#: How often the thread looks for a new path, s.
POLL = 0.02
#: Step of the feasibility check's sampling of a path, s.
PEAK_STEP = 0.005

_POSE_MIN_BYTES = 4 + 4 + 4 + 1 + 56  # stamp, frame_id's length and NUL, 7 doubles


class PathRefused(ValueError):
    """A nav_msgs/Path that cannot be a reference (the message says why)."""


@dataclass(frozen=True)
class PathLimits:
    """The path source's rules (see the module's docs); lengths m, times s."""

    max_poses: int = MAX_POSES
    max_bytes: int = MAX_BYTES
    max_jump: float = MAX_JUMP
    workspace: float = 100.0
    max_linear_speed: float = math.inf
    max_angular_speed: float = math.inf
    any_source: bool = False


@dataclass(frozen=True)
class DecodedPath:
    """A nav_msgs/Path read from its CDR: its frame, each pose's stamp (s)
    and position (m). Orientations are not kept: the heading of a reference
    is its path's tangent."""

    frame_id: str
    stamps: tuple[float, ...]
    x: tuple[float, ...]
    y: tuple[float, ...]

    @property
    def digest(self) -> bytes:
        """What makes two paths the same reference: frame, stamps, points."""
        h = hashlib.blake2b(self.frame_id.encode("utf-8", "surrogatepass"), digest_size=16)
        for column in (self.stamps, self.x, self.y):
            h.update(struct.pack(f"<{len(column)}d", *column))
        return h.digest()


def _string(body: memoryview, pos: int, order: str, what: str) -> tuple[str, int]:
    if pos + 4 > len(body):
        raise PathRefused(f"{what}: cut short")
    (n,) = struct.unpack_from(order + "I", body, pos)
    pos += 4
    if n < 1 or pos + n > len(body):
        raise PathRefused(f"{what}: a string of {n} bytes where {len(body) - pos} remain")
    raw = bytes(body[pos : pos + n - 1])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise PathRefused(f"{what}: not UTF-8") from None
    return text, pos + n


def decode_path(data: bytes, max_poses: int = MAX_POSES, max_bytes: int = MAX_BYTES) -> DecodedPath:
    """A nav_msgs/Path from its serialised form (CDR, either byte order),
    refused by its length and by its pose count before the poses are read.

    Raises
    ------
    PathRefused
        Over ``max_bytes`` bytes or ``max_poses`` poses, a pose count the
        bytes cannot hold, a pose whose ``frame_id`` is neither empty nor
        the path's, a value not finite, or bytes that are not such a path.
    """
    if len(data) > max_bytes:
        raise PathRefused(f"{len(data)} bytes, more than the {max_bytes} allowed (--max-path-bytes)")
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise PathRefused("not a CDR-encoded sample")
    order = "<" if data[1] == 1 else ">"
    body = memoryview(data)[4:]
    if len(body) < 8:
        raise PathRefused("cut short")
    frame, pos = _string(body, 8, order, "frame_id")
    pos = (pos + 3) & ~3
    if pos + 4 > len(body):
        raise PathRefused("cut short before the poses")
    (count,) = struct.unpack_from(order + "I", body, pos)
    pos += 4
    if count > max_poses:
        raise PathRefused(f"{count} poses, more than the {max_poses} allowed (--max-path-poses)")
    if count * _POSE_MIN_BYTES > len(body) - pos:
        raise PathRefused(f"claims {count} poses in {len(body) - pos} bytes")
    stamps, xs, ys = [], [], []
    header, doubles = struct.Struct(order + "iI"), struct.Struct(order + "7d")
    for k in range(count):
        pos = (pos + 3) & ~3
        if pos + 8 > len(body):
            raise PathRefused(f"pose {k}: cut short")
        sec, nanosec = header.unpack_from(body, pos)
        own, pos = _string(body, pos + 8, order, f"pose {k}'s frame_id")
        if own and own != frame:
            raise PathRefused(f"pose {k} is in frame {clip(own)}, the path in {clip(frame)}")
        pos = (pos + 7) & ~7
        if pos + 56 > len(body):
            raise PathRefused(f"pose {k}: cut short")
        values = doubles.unpack_from(body, pos)
        pos += 56
        if not all(math.isfinite(v) for v in values):
            raise PathRefused(f"pose {k} is not finite")
        stamps.append(sec + nanosec * 1e-9)
        xs.append(values[0])
        ys.append(values[1])
    return DecodedPath(frame, tuple(stamps), tuple(xs), tuple(ys))


def reference_table(
    path: DecodedPath, now: float, clock: Callable[[float], float], delay: float, timing: Mapping[str, Any], frame: str
) -> tuple[dict[str, Any], float]:
    """The ``[reference]`` table a path received at ``now`` stands for, and
    the time it takes effect (both on the reference clock, s).

    A command computed at ``now`` acts at ``now + delay`` (h of (3)), the
    earliest a new reference can take effect. Stamps all zero: the points
    timed as ``waypoints`` (``timing``: ``speed`` and optionally ``accel``),
    from rest at ``now + delay``. Otherwise each stamp (ROS time, s; mapped
    by ``clock``) is its point's time: the ``samples`` kind, effective from
    ``max(first stamp, now + delay)`` and at rest at its last point after
    its last stamp.

    Raises
    ------
    PathRefused
        Fewer than 2 poses, stamps zero and not, stamps not increasing, a
        path that ended before ``now``, or a ``frame_id`` that is not the
        poses' ``frame`` (an empty one too, once the poses have a frame).
    """
    n = len(path.stamps)
    if n < 2:
        raise PathRefused(f"{n} poses (at least 2)")
    if frame and path.frame_id != frame:
        said = "no frame_id" if not path.frame_id else f"frame {clip(path.frame_id)}"
        raise PathRefused(f"{said}, but the poses are in {clip(frame)}")
    points = [[x, y] for x, y in zip(path.x, path.y, strict=True)]
    stamps = path.stamps
    if all(s == 0.0 for s in stamps):
        start = now + delay
        return {"kind": "waypoints", "points": points, **timing, "closed": False, "start": start}, start
    if any(s == 0.0 for s in stamps):
        raise PathRefused("some stamps are zero and some not (all zero: the node times the path; none: the stamps do)")
    for k in range(1, n):
        if stamps[k] <= stamps[k - 1]:
            raise PathRefused(f"stamp of pose {k} ({stamps[k]:.6f} s) is not after pose {k - 1}'s ({stamps[k - 1]:.6f} s)")
    t = [clock(s) for s in stamps]
    if t[-1] <= now:
        raise PathRefused(f"stamps in the past: the path ended {now - t[-1]:.3f} s before it arrived")
    start = max(t[0], now + delay)
    return {"kind": "samples", "t": t, "x": list(path.x), "y": list(path.y)}, start


def _end_of(table: Mapping[str, Any], start: float) -> float:
    """When a path's reference comes to rest for good, s (a bound for the
    feasibility check): its last stamp, or for waypoints its polyline at a
    tenth of its cruise speed, plus 10 s."""
    if table["kind"] == "samples":
        return float(table["t"][-1])
    pts = table["points"]
    length = sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))
    return start + 10.0 * length / max(float(table.get("speed", 0.1)), 1e-3) + 10.0


@dataclass(frozen=True)
class ReadyPath:
    """A path screened and fitted (:class:`PathSource`), waiting for a tick:
    its reference, when it takes effect (reference clock, s), where it
    starts (m), its size and kind, and a digest of its bytes."""

    reference: Any  # delaytrack._core.PreparedReference
    table_kind: str
    start: float
    first: tuple[float, float]
    poses: int
    digest: bytes
    source: int


@dataclass(frozen=True)
class Refusal:
    """A path refused by :class:`PathSource` (``kind`` groups the messages
    for the rate limit)."""

    kind: str
    message: str


class PathSource:
    """The thread that reads the path readers (see the module's docs).

    ``take_raw()`` returns the newly arrived samples undecoded, as
    ``(bytes, publication handle, source timestamp)``; ``context()`` returns
    what a path is read against at that moment: ``(now, clock, delay,
    timing, frame, scenario)`` (``now`` None before the reference clock
    starts, and then nothing is read). :meth:`poll` gives the control tick
    what is ready: at most one :class:`ReadyPath` (the newest) and the
    refusals since the last call.
    """

    def __init__(
        self,
        take_raw: Callable[[], list[tuple[bytes, int, int]]],
        context: Callable[[], tuple[float | None, Callable[[float], float], float, Mapping[str, Any], str, Any]],
        limits: PathLimits,
    ):
        self.limits = limits
        self._take_raw = take_raw
        self._context = context
        self._lock = threading.Lock()
        self._ready: ReadyPath | None = None
        self._refusals: list[Refusal] = []
        self._stop = threading.Event()
        #: The path source (a writer's handle) once locked, or None.
        self.source: int | None = None
        self._foreign: set[int] = set()
        self._following: bytes | None = None  # digest of the path last accepted
        self._pending: tuple[bytes, int, int] | None = None
        self._last_taken = -math.inf
        #: Counts: paths taken (decoded), repeats ignored, foreign refused, superseded by a newer one unread.
        self.taken = self.repeats = self.foreign = self.superseded = 0
        self._thread = threading.Thread(target=self._run, name="delaytrack-path-source", daemon=True)
        self._thread.start()

    def poll(self) -> tuple[ReadyPath | None, list[Refusal]]:
        """What is ready for the tick (never waits for the thread's work)."""
        with self._lock:
            ready, self._ready = self._ready, None
            refusals, self._refusals = self._refusals, []
        return ready, refusals

    def accepted(self, ready: ReadyPath) -> None:
        """The tick handed ``ready`` to the tracker: its writer becomes the
        source and its bytes the path being followed."""
        with self._lock:
            if self.source is None and not self.limits.any_source:
                self.source = ready.source
            self._following = ready.digest

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)

    def _refuse(self, kind: str, message: str) -> None:
        with self._lock:
            if len(self._refusals) < 256:
                self._refusals.append(Refusal(kind, message))

    def _run(self) -> None:
        while not self._stop.wait(POLL):
            try:
                self._step()
            except Exception as e:  # noqa: BLE001 - the thread must outlive any one bad sample
                self._refuse("internal", f"path dropped: {type(e).__name__}: {' '.join(str(e).split())[:200]}")

    def _step(self) -> None:
        for data, handle, stamp in self._take_raw():
            if not self.limits.any_source and self.source is not None and handle != self.source:
                self.foreign += 1
                if handle not in self._foreign and len(self._foreign) < 64:
                    self._foreign.add(handle)
                    self._refuse("foreign", f"path refused: foreign writer {handle:#018x} (the path source is {self.source:#018x})")
                continue
            if self._pending is None or stamp > self._pending[2]:
                if self._pending is not None:
                    self.superseded += 1
                self._pending = (data, handle, stamp)
        now = time.monotonic()
        if self._pending is None or now - self._last_taken < MIN_INTERVAL:
            return
        context = self._context()
        if context[0] is None:
            return  # no reference clock yet: the path waits for the first pose
        data, handle, _ = self._pending
        self._pending = None
        try:
            path = decode_path(data, self.limits.max_poses, self.limits.max_bytes)
        except PathRefused as e:
            self._last_taken = now
            self._refuse(_kind(str(e)), f"path refused: {e}")
            return
        with self._lock:
            following = self._following
        if path.digest == following:
            self.repeats += 1
            return
        self._last_taken = now
        self.taken += 1
        try:
            ready = self._prepare(path, handle, context)
        except PathRefused as e:
            self._refuse(_kind(str(e)), f"path refused: {e}")
            return
        with self._lock:
            self._ready = ready

    def _prepare(
        self,
        path: DecodedPath,
        handle: int,
        context: tuple[float | None, Callable[[float], float], float, Mapping[str, Any], str, Any],
    ) -> ReadyPath:
        from delaytrack._core import prepare_reference
        from delaytrack.scenario import ScenarioError

        now, clock, delay, timing, frame, scenario = context
        assert now is not None
        limits = self.limits
        far = max((math.hypot(x, y), k) for k, (x, y) in enumerate(zip(path.x, path.y, strict=True))) if path.x else (0.0, 0)
        if far[0] > limits.workspace:
            raise PathRefused(f"pose {far[1]} is {far[0]:.6g} m from the origin, outside the workspace of {limits.workspace:g} m")
        table, start = reference_table(path, now, clock, delay, timing, frame)
        try:
            prepared = prepare_reference(scenario, table)
        except (ScenarioError, ValueError) as e:
            raise PathRefused(" ".join(str(e).split())[:300]) from None
        peak_v, v_at, peak_w, w_at = prepared.peaks(start, _end_of(table, start), PEAK_STEP)
        for what, peak, at, limit, unit in (
            ("vd", peak_v, v_at, limits.max_linear_speed, "m/s"),
            ("|ωd|", peak_w, w_at, limits.max_angular_speed, "rad/s"),
        ):
            if not peak <= limit:
                raise PathRefused(f"its peak {what} = {peak:.4g} {unit} at t = {at:.3f} s exceeds the robot's limit of {limit:g} {unit}")
        x0, y0, _ = prepared.at(start)
        return ReadyPath(prepared, table["kind"], start, (x0, y0), len(path.stamps), path.digest, handle)


def _kind(message: str) -> str:
    """A refusal's kind for the rate limit: its words up to the first number."""
    words = []
    for word in message.split():
        if any(c.isdigit() for c in word):
            break
        words.append(word)
    return " ".join(words[:6]) or "path"
