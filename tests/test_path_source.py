"""The live path's reader (delaytrack.ros.path_source) without DDS: the
bounded CDR decoder against cyclonedds's own, its refusals before decoding,
random and mutated bytes, and the thread's rules (one source, one path a
second, the newest of a flood, repeats ignored)."""

from __future__ import annotations

import math
import struct
import time
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from delaytrack.ros import msgs
from delaytrack.ros.path_source import MIN_INTERVAL, PathLimits, PathRefused, PathSource, decode_path
from delaytrack.scenario import load_scenario
from fuzzing import examples
from test_ros import SCENARIO

EXAMPLES = examples(200)


def path(
    points: list[tuple[float, float]], stamps: list[float] | None = None, frame: str = "world", pose_frame: str | None = None
) -> bytes:
    stamps = stamps or [0.0] * len(points)
    poses = [
        msgs.PoseStamped(
            header=msgs.Header(stamp=msgs.Time.from_seconds(s), frame_id=frame if pose_frame is None else pose_frame),
            pose=msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(0.0)),
        )
        for (x, y), s in zip(points, stamps, strict=True)
    ]
    return msgs.Path(header=msgs.Header(frame_id=frame), poses=poses).serialize()


def test_the_decoder_reads_what_cyclonedds_writes() -> None:
    data = path([(0.5, 0.25), (1.0, -2.0), (1.5, 3.0)], [10.0, 10.5, 11.25], frame="map")
    p = decode_path(data)
    assert p.frame_id == "map" and p.x == (0.5, 1.0, 1.5) and p.y == (0.25, -2.0, 3.0) and p.stamps == (10.0, 10.5, 11.25)


def test_too_many_poses_or_bytes_are_refused_before_a_pose_is_read() -> None:
    # The count is read from the sequence's length: a sample claiming 10⁹
    # poses in a few bytes is refused without reading them.
    head = path([(0.0, 0.0)])
    count_at = 4 + 8 + 4 + 6 + 2  # CDR header, stamp, frame_id's length, "world\0", padding
    claims = head[:count_at] + struct.pack("<I", 10**9) + head[count_at + 4 :]
    with pytest.raises(PathRefused, match="1000000000 poses, more than the 10000 allowed"):
        decode_path(claims)
    with pytest.raises(PathRefused, match="claims 20 poses in 80 bytes"):
        decode_path(head[:count_at] + struct.pack("<I", 20) + head[count_at + 4 :], max_poses=100)
    with pytest.raises(PathRefused, match="more than the 100 allowed"):
        decode_path(path([(0.0, 0.0)] * 3), max_bytes=100)


def test_a_pose_in_another_frame_and_a_value_not_finite_are_refused() -> None:
    with pytest.raises(PathRefused, match="pose 0 is in frame 'odom', the path in 'map'"):
        decode_path(path([(0.0, 0.0), (1.0, 0.0)], frame="map", pose_frame="odom"))
    assert decode_path(path([(0.0, 0.0), (1.0, 0.0)], frame="map", pose_frame="")).frame_id == "map"
    with pytest.raises(PathRefused, match="pose 1 is not finite"):
        decode_path(path([(0.0, 0.0), (math.inf, 0.0)]))


def test_a_long_frame_id_is_cut_to_80_characters_in_the_message() -> None:
    with pytest.raises(PathRefused) as e:
        decode_path(path([(0.0, 0.0)], frame="x" * 5000, pose_frame="y\n" * 10))
    assert len(str(e.value)) < 250 and "\n" not in str(e.value) and "(5000 characters)" in str(e.value)


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_give_a_path_or_a_refusal(data: bytes) -> None:
    began = time.monotonic()
    try:
        p = decode_path(data)
    except PathRefused:
        pass
    else:
        assert len(p.x) == len(p.y) == len(p.stamps) <= 10_000
    assert time.monotonic() - began < 1.0


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.data())
def test_mutated_paths_give_a_path_or_a_refusal(data: st.DataObject) -> None:
    good = bytearray(path([(0.1, 0.2), (0.3, 0.4), (0.5, 0.6)], [1.0, 2.0, 3.0]))
    for _ in range(data.draw(st.integers(1, 8))):
        good[data.draw(st.integers(0, len(good) - 1))] = data.draw(st.integers(0, 255))
    try:
        p = decode_path(bytes(good))
    except PathRefused:
        return
    assert all(math.isfinite(v) for v in (*p.x, *p.y))


class Feed:
    """Samples for a PathSource: (CDR, writer, source timestamp) per take."""

    def __init__(self) -> None:
        self.samples: list[tuple[bytes, int, int]] = []
        self.now = 0.0

    def take(self) -> list[tuple[bytes, int, int]]:
        out, self.samples = self.samples, []
        return out

    def context(self) -> tuple[Any, ...]:
        return self.now, (lambda s: s), 0.12, {"speed": 0.15}, "world", load_scenario(SCENARIO)


def ready(source: PathSource, timeout: float = 3.0) -> tuple[Any, list[Any]]:
    """What the source has ready within ``timeout`` s: (the path or None, refusals)."""
    deadline, refusals = time.monotonic() + timeout, []
    while time.monotonic() < deadline:
        got, more = source.poll()
        refusals += more
        if got is not None:
            return got, refusals
        time.sleep(0.01)
    return None, refusals


def test_the_first_accepted_writer_is_the_source_and_a_flood_is_taken_newest_once_a_second() -> None:
    feed = Feed()
    source = PathSource(feed.take, feed.context, PathLimits(max_linear_speed=0.26, max_angular_speed=1.82))
    try:
        feed.samples = [(path([(0.0, 0.0), (0.3, 0.0)]), 1, 1)]
        got, refused = ready(source)
        assert got is not None and got.source == 1 and got.table_kind == "waypoints" and not refused
        source.accepted(got)
        # Another writer: refused unread, named once.
        feed.samples = [(path([(0.0, 0.0), (0.0, 0.3)]), 2, 2), (b"not even CDR", 2, 3)]
        got, refused = ready(source, 1.5)
        assert got is None and [r.kind for r in refused] == ["foreign"] and source.foreign == 2
        # The source floods: only the newest of what arrived is taken.
        feed.samples = [(path([(0.0, 0.0), (0.1 * k, 0.3)]), 1, 10 + k) for k in range(1, 50)]
        got, _ = ready(source)
        assert got is not None and source.superseded == 48
        x, y, _ = got.reference.at(1e4)  # at rest at its last point
        assert (x, y) == pytest.approx((4.9, 0.3))
        source.accepted(got)
        # And no sooner than a second after the path before it.
        taken = time.monotonic()
        feed.samples = [(path([(0.0, 0.0), (0.2, 0.2)]), 1, 80)]
        got, _ = ready(source)
        assert got is not None and time.monotonic() - taken >= MIN_INTERVAL - 0.1
        source.accepted(got)
        # The same path again (a latched topic republished): ignored without a refusal.
        feed.samples = [(path([(0.0, 0.0), (0.2, 0.2)]), 1, 99)]
        got, refused = ready(source, 2.5)
        assert got is None and not refused and source.repeats == 1
    finally:
        source.close()


def test_a_path_over_the_robots_limits_or_outside_the_workspace_is_refused_not_clamped() -> None:
    feed = Feed()
    feed.now = 100.0
    source = PathSource(feed.take, feed.context, PathLimits(max_linear_speed=0.26, max_angular_speed=1.82, workspace=10.0))
    try:
        feed.samples = [(path([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], [101.0, 102.0, 103.0]), 1, 1)]  # 1 m/s
        got, refused = ready(source, 2.0)
        assert got is None and len(refused) == 1 and "exceeds the robot's limit of 0.26 m/s" in refused[0].message
        time.sleep(MIN_INTERVAL)
        feed.samples = [(path([(0.0, 0.0), (20.0, 0.0)]), 1, 2)]
        got, refused = ready(source, 2.0)
        assert got is None and "outside the workspace of 10 m" in refused[0].message
    finally:
        source.close()
