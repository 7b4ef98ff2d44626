"""Property tests of the CDR decoders the node and the robot use (PoseStamped
and Odometry on the pose topic, Twist and TwistStamped on /cmd_vel, Path on
the reference topic): random bytes, and valid encodings of random messages
mutated, decode to a message of the type or fail with a decode error
(msgs.DecodeError from msgs.decode; one of msgs.DECODE_ERRORS from
cyclonedds's Type.deserialize), within a bounded time; never another
exception, never a hang. Unmutated encodings decode to themselves.
"""

from __future__ import annotations

import math
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from delaytrack.ros import msgs
from fuzzing import examples

EXAMPLES = examples(200)
"""Hypothesis examples per property (``make fuzz`` sets a large number)."""

TYPES = [msgs.PoseStamped, msgs.Odometry, msgs.Twist, msgs.TwistStamped, msgs.Path]
LIMIT_S = 1.0
"""Longest a decode may take; measured under 30 ms for any input here on a loaded 2-core machine."""

floats = st.floats(allow_nan=True, allow_infinity=True)
text = st.text(max_size=12)


def times() -> st.SearchStrategy[msgs.Time]:
    return st.builds(msgs.Time, sec=st.integers(-(2**31), 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))


def headers() -> st.SearchStrategy[msgs.Header]:
    return st.builds(msgs.Header, stamp=times(), frame_id=text)


def poses() -> st.SearchStrategy[msgs.Pose]:
    return st.builds(
        msgs.Pose,
        position=st.builds(msgs.Point, x=floats, y=floats, z=floats),
        orientation=st.builds(msgs.Quaternion, x=floats, y=floats, z=floats, w=floats),
    )


def twists() -> st.SearchStrategy[msgs.Twist]:
    v3 = st.builds(msgs.Vector3, x=floats, y=floats, z=floats)
    return st.builds(msgs.Twist, linear=v3, angular=v3)


def pose_stamped() -> st.SearchStrategy[msgs.PoseStamped]:
    return st.builds(msgs.PoseStamped, header=headers(), pose=poses())


covariance = st.lists(floats, min_size=36, max_size=36)
MESSAGES = {
    msgs.PoseStamped: pose_stamped(),
    msgs.Odometry: st.builds(
        msgs.Odometry,
        header=headers(),
        child_frame_id=text,
        pose=st.builds(msgs.PoseWithCovariance, pose=poses(), covariance=covariance),
        twist=st.builds(msgs.TwistWithCovariance, twist=twists(), covariance=covariance),
    ),
    msgs.Twist: twists(),
    msgs.TwistStamped: st.builds(msgs.TwistStamped, header=headers(), twist=twists()),
    msgs.Path: st.builds(msgs.Path, header=headers(), poses=st.lists(pose_stamped(), max_size=4)),
}
message = st.sampled_from(TYPES).flatmap(lambda t: st.tuples(st.just(t), MESSAGES[t]))

# Lengths and counts a hostile writer would try: CDR strings and sequences
# are prefixed by a u32.
BOUNDARY_U32 = st.sampled_from([0, 1, 2, 3, 4, 0x7F, 0xFF, 0x100, 0xFFFF, 0x10000, 2**31 - 1, 2**31, 2**32 - 2, 2**32 - 1])
mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 4096), st.integers(1, 255)),
    st.tuples(st.just("u32"), st.integers(0, 4096), BOUNDARY_U32 | st.integers(0, 2**32 - 1)),
    st.tuples(st.just("insert"), st.integers(0, 4096), st.binary(min_size=1, max_size=12)),
    st.tuples(st.just("delete"), st.integers(0, 4096), st.integers(1, 16)),
    st.tuples(st.just("truncate"), st.integers(0, 4096), st.just(0)),
)


def mutate(data: bytes, changes: list) -> bytes:
    b = bytearray(data)
    for kind, where, what in changes:
        i = where % (len(b) + 1)
        if kind == "flip" and i < len(b):
            b[i] ^= what
        elif kind == "u32" and i + 4 <= len(b):
            struct.pack_into("<I", b, i, what)
        elif kind == "insert":
            b[i:i] = what
        elif kind == "delete":
            del b[i : i + what]
        elif kind == "truncate":
            del b[i:]
    return bytes(b)


def decodes_or_refuses(cls: type, data: bytes) -> None:
    """Both decoders, on the same bytes: a message of ``cls`` or the typed
    error, within LIMIT_S."""
    start = time.perf_counter()
    try:
        got = msgs.decode(cls, data)
    except msgs.DecodeError as e:
        assert cls.__name__ in str(e)
    else:
        assert type(got) is cls
    try:
        raw = cls.deserialize(data)
    except msgs.DECODE_ERRORS:
        pass
    else:
        assert type(raw) is cls
    assert time.perf_counter() - start < LIMIT_S


@settings(max_examples=EXAMPLES, deadline=None)
@given(cls=st.sampled_from(TYPES), data=st.binary(max_size=512))
def test_random_bytes_decode_or_are_refused(cls, data):
    decodes_or_refuses(cls, data)


@settings(max_examples=EXAMPLES, deadline=None)
@given(cls=st.sampled_from(TYPES), body=st.binary(max_size=256), little=st.booleans())
def test_random_bodies_behind_a_valid_header_decode_or_are_refused(cls, body, little):
    # Past the encapsulation header (CDR_LE 00 01, CDR_BE 00 00), so that
    # the fields themselves are what is random.
    decodes_or_refuses(cls, (b"\x00\x01\x00\x00" if little else b"\x00\x00\x00\x00") + body)


@settings(max_examples=EXAMPLES, deadline=None)
@given(typed=message, changes=st.lists(mutation, min_size=1, max_size=4))
def test_mutated_messages_decode_or_are_refused(typed, changes):
    cls, m = typed
    decodes_or_refuses(cls, mutate(m.serialize(), changes))


@settings(max_examples=EXAMPLES, deadline=None)
@given(typed=message)
def test_a_valid_encoding_decodes_to_itself(typed):
    cls, m = typed
    data = m.serialize()
    got = msgs.decode(cls, data)
    # Compared through the bytes: NaN fields are equal only so.
    assert got.serialize() == data


@pytest.mark.parametrize("cls", TYPES, ids=lambda t: t.__name__)
def test_lengths_and_counts_at_every_offset_are_refused_quickly(cls):
    # Every u32 of a valid encoding (with a frame id and, for a path, poses)
    # set in turn to the largest counts: a string or sequence length that
    # runs past the end must fail at once, not allocate or loop.
    if cls is msgs.Path:
        m = msgs.Path(header=msgs.Header(frame_id="map"), poses=[msgs.PoseStamped(header=msgs.Header(frame_id="odom"))] * 2)
    elif cls is msgs.Twist:
        m = msgs.twist(0.1, -0.2)
    else:
        m = cls(header=msgs.Header(frame_id="mocap"))
    data = m.serialize()
    refused = 0
    for i in range(4, len(data) - 3):
        for count in (2**31 - 1, 2**32 - 1):
            b = bytearray(data)
            struct.pack_into("<I", b, i, count)
            start = time.perf_counter()
            try:
                msgs.decode(cls, bytes(b))
            except msgs.DecodeError:
                refused += 1
            assert time.perf_counter() - start < LIMIT_S, (i, count)
    if cls is not msgs.Twist:  # a Twist holds no length at all
        assert refused > 0


def test_decode_error_names_the_type_and_the_cause():
    with pytest.raises(msgs.DecodeError, match=r"PoseStamped: 3 bytes do not decode \(error: "):
        msgs.decode(msgs.PoseStamped, b"\x00\x01\x00")
    bad_utf8 = bytearray(msgs.PoseStamped(header=msgs.Header(frame_id="ab")).serialize())
    bad_utf8[16] = 0xFF  # the frame id's first byte (after the header, stamp and its length)
    with pytest.raises(msgs.DecodeError, match="UnicodeDecodeError"):
        msgs.decode(msgs.PoseStamped, bytes(bad_utf8))
    assert issubclass(msgs.DecodeError, ValueError)
    assert math.isnan(msgs.decode(msgs.Twist, msgs.twist(math.nan, 0.0).serialize()).linear.x)
