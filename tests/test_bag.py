"""rosbag2 MCAP files: the schema texts against ROS 2's definitions, the
writer against an independent reader (the ``rosbags`` library), the reader
on bags that ``rosbags`` wrote, and the reader's integrity checks on files
cut short and corrupted. No DDS: messages are built and serialised in
process.
"""

from __future__ import annotations

import dataclasses
import random
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rosbags")

from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_typestore

from delaytrack.logs import bag, msgdefs
from delaytrack.ros import msgs as m

JAZZY = get_typestore(Stores.ROS2_JAZZY)
HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_765_000_000_000_000_000
"""A log time (ns since the epoch, December 2025)."""


def plain(x: Any) -> Any:
    """A message as nested dicts and lists of its fields (constants and
    rosbags' ``__msgtype__`` left out), for comparing two libraries'
    objects."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x) if not f.name.startswith("__") and not f.name.isupper()}
    if isinstance(x, np.ndarray):
        return [plain(v) for v in x.tolist()]
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _header(i: int, frame: str = "odom") -> m.Header:
    return m.Header(stamp=m.Time(sec=1_765_000_000 + i, nanosec=(i * 12_345_679) % 1_000_000_000), frame_id=frame)


def _pose(i: int) -> m.Pose:
    return m.Pose(position=m.Point(x=0.5 * i, y=-1.25 * i, z=1e-3), orientation=m.quaternion_from_yaw(0.1 * i - 1.0))


def _twist(i: int) -> m.Twist:
    return m.Twist(linear=m.Vector3(x=0.2 + 0.01 * i, y=-0.0, z=3.5), angular=m.Vector3(x=1e-9, y=-2.0, z=0.3 - 0.05 * i))


def samples(i: int) -> dict[str, Any]:
    """One message of every type delaytrack writes, by topic; ``i`` varies
    the values."""
    cov = [float(k) * 0.1 - i for k in range(36)]
    return {
        "/t/time": m.Time(sec=i, nanosec=999_999_999 - i),
        "/t/header": _header(i, frame="ödom/ü"),
        "/t/point": m.Point(x=i, y=-i, z=1e300),
        "/t/quaternion": m.quaternion_from_yaw(0.3 * i),
        "/t/vector3": m.Vector3(x=-1.5, y=i, z=2.0**-40),
        "/t/pose": _pose(i),
        "/pose": m.PoseStamped(header=_header(i, "map"), pose=_pose(i)),
        "/t/pose_cov": m.PoseWithCovariance(pose=_pose(i), covariance=cov),
        "/cmd_vel": _twist(i),
        "/t/twist_stamped": m.TwistStamped(header=_header(i, "base_link"), twist=_twist(i)),
        "/t/twist_cov": m.TwistWithCovariance(twist=_twist(i), covariance=cov[::-1]),
        "/delaytrack/tracking_error": m.Vector3Stamped(header=_header(i, "base_link"), vector=m.Vector3(x=0.01 * i, y=-0.02, z=0.003)),
        "/odom": m.Odometry(
            header=_header(i),
            child_frame_id="base_footprint",
            pose=m.PoseWithCovariance(pose=_pose(i), covariance=cov),
            twist=m.TwistWithCovariance(twist=_twist(i), covariance=cov),
        ),
        "/delaytrack/reference_path": m.Path(
            header=_header(i, "map"), poses=[m.PoseStamped(header=_header(i + k, "map"), pose=_pose(k)) for k in range(i % 4)]
        ),
        "/rosout": m.Log(
            stamp=_header(i).stamp,
            level=m.Log.WARN if i % 2 else m.Log.INFO,
            name="delaytrack",
            msg=f"safety stop {i}: pose stale",
            file="node.py",
            function="tick",
            line=100 + i,
        ),
    }


def write_sample_bag(path: Path, n: int = 12, per_chunk: int = 3, compression: str = "zstd") -> list[tuple[str, int, Any]]:
    """A bag of ``n`` rounds of :func:`samples` (one message per topic per
    round), a chunk closed every ``per_chunk`` rounds; what was written,
    as (topic, log time, message)."""
    written = []
    meta = {bag.SCENARIO: 'name = "paper"\n[trajectory]\nkind = "lemniscate"\n', bag.COMMAND_LINE: "delaytrack node --scenario paper.toml"}
    with bag.BagWriter(path, meta, flush_every=1e9, compression=compression) as w:
        w.add_topic("/rosout", m.Log, bag.QOS_ROSOUT)
        w.add_topic("/odom", "nav_msgs/Odometry", bag.QOS_SENSOR)
        for i in range(n):
            for k, (topic, msg) in enumerate(samples(i).items()):
                t = T0 + i * 50_000_000 + k * 1000
                w.write(topic, msg, t)
                written.append((topic, t, msg))
            if i % per_chunk == per_chunk - 1:
                w.flush()
    return written


# ---------------------------------------------------------------------------
# Schema texts
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(msgdefs.OWN_TEXT))
def test_definition_is_what_rosbags_generates_for_jazzy(name: str) -> None:
    text, _ = JAZZY.generate_msgdef(name, ros_version=2)
    assert msgdefs.DEFINITIONS[name] == text
    assert msgdefs.TYPE_HASHES[name] == JAZZY.hash_rihs01(name)


@pytest.mark.parametrize("store", [JAZZY, HUMBLE], ids=["jazzy", "humble"])
@pytest.mark.parametrize("name", sorted(msgdefs.OWN_TEXT))
def test_fields_agree_with_ros2(store: Any, name: str) -> None:
    """Field names and types of every type and of each of its dependencies
    against the typestore's field definitions (Humble's Log differs from
    Jazzy's in its constants' type only)."""
    own = bag._fields(msgdefs.DEFINITIONS[name], name)
    for typ, fields in [(name, own[""])] + [(dep, own[dep]) for dep in msgdefs.dependencies(name)]:
        consts, fielddefs = store.fielddefs[typ]
        assert [f for _, f in fields] == [f for f, _ in fielddefs]
        theirs = []
        for _, (kind, desc) in fielddefs:
            if kind.name == "BASE":
                theirs.append(desc[0])
            elif kind.name == "NAME":
                pkg, _, short = desc.split("/")
                theirs.append(f"{pkg}/{short}")
            else:  # an array or a sequence of (kind, desc)
                (sub_kind, sub), count = desc
                base = sub[0] if sub_kind.name == "BASE" else "/".join(sub.split("/")[::2])
                theirs.append(f"{base}[{count or ''}]")
        assert [t for t, _ in fields] == theirs
        assert [c[0] for c in consts] == [line.split()[1].split("=")[0] for line in msgdefs.OWN_TEXT[typ].splitlines() if "=" in line]


@pytest.mark.parametrize("name", sorted(bag.ROS_TYPES))
def test_message_classes_have_the_definitions_fields_in_order(name: str) -> None:
    """CDR is positional: each class's fields are the .msg fields, in order."""
    cls = bag.ROS_TYPES[name]
    assert [f.name for f in dataclasses.fields(cls)] == [f for _, f in bag._fields(msgdefs.DEFINITIONS[name], name)[""]]


def test_real_rosbag2_schema_text_is_accepted() -> None:
    """rosbag2 stores the .msg files as written: comments, same-package
    names without their package, default values."""
    sep = "=" * 80
    text = (
        "# A Pose with reference coordinate frame and timestamp\n\n"
        "std_msgs/Header header\n"
        "Pose pose  # the pose\n"
        f"{sep}\nMSG: geometry_msgs/Pose\n# A representation of pose in free space\n"
        "Point position\nQuaternion orientation\n"
        f"{sep}\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    )
    assert bag._schema_problem("geometry_msgs/msg/PoseStamped", text) is None
    assert bag._schema_problem("geometry_msgs/msg/PoseStamped", text.replace("Pose pose", "Pose other")) is not None
    assert bag._schema_problem("geometry_msgs/msg/PoseStamped", text.replace("float64 w 1", "float32 w 1")) is not None


# ---------------------------------------------------------------------------
# Round trip, and the independent reader
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_round_trip_every_type(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "run.mcap"
    written = write_sample_bag(path, compression=compression)
    data = bag.read_bag(path)
    assert data.cut is None and data.skipped == {}
    assert data.profile == "ros2" and data.library == "delaytrack"
    assert [(x.topic, x.log_time, x.msg) for x in data.messages] == written
    assert data.chunks == 4  # 12 rounds, a flush every 3
    assert set(data.topics) == set(samples(0))
    for name, info in data.topics.items():
        assert info.count == 12 and info.known and info.message_encoding == "cdr"
        assert info.type == bag.type_name(samples(0)[name])
    assert "durability: transient_local" in data.topics["/rosout"].qos
    assert "reliability: best_effort" in data.topics["/odom"].qos
    assert data.scenario is not None and 'kind = "lemniscate"' in data.scenario
    assert data.command_line == "delaytrack node --scenario paper.toml"
    assert [x.msg for x in data.on("/cmd_vel")] == [samples(i)["/cmd_vel"] for i in range(12)]
    assert data.topics_of_type("geometry_msgs/PoseStamped", "nav_msgs/msg/Odometry") == ["/odom", "/pose"]


def test_topics_filter_decodes_only_those(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_sample_bag(path)
    data = bag.read_bag(path, topics=["/cmd_vel", "/odom"])
    assert {x.topic for x in data.messages} == {"/cmd_vel", "/odom"}
    assert len(data.messages) == 24 and len(data.topics) == len(samples(0))


def test_rosbags_reads_every_message_with_the_same_values(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    written = write_sample_bag(path)
    got = []
    with AnyReader([path], default_typestore=JAZZY) as reader:
        for conn in reader.connections:
            name = conn.msgtype
            assert conn.msgdef.data == msgdefs.DEFINITIONS[name]
            (qos,) = conn.ext.offered_qos_profiles
            assert qos.reliability.name == ("BEST_EFFORT" if conn.topic == "/odom" else "RELIABLE")
        for conn, t, raw in reader.messages():
            got.append((conn.topic, t, plain(reader.deserialize(raw, conn.msgtype))))
    assert got == [(topic, t, plain(msg)) for topic, t, msg in written]
    # The payloads are the bytes rosbags' own serialiser gives.
    with Rosbag2Reader(path) as reader:
        assert reader.message_count == len(written)
        for conn, _, raw in reader.messages():
            assert bytes(JAZZY.serialize_cdr(JAZZY.deserialize_cdr(raw, conn.msgtype), conn.msgtype)) == raw


def test_rosbag2_metadata_record_has_what_metadata_yaml_holds(tmp_path: Path) -> None:
    """The ``rosbag2`` metadata record has the keys rosbags' writer puts in
    metadata.yaml (bag version 9), with our counts."""
    path = tmp_path / "run.mcap"
    write_sample_bag(path, n=4)
    from ruamel.yaml import YAML

    text = bag.read_bag(path).metadata["rosbag2"]["serialized_metadata"]
    assert text.startswith('version: 9\nstorage_identifier: "mcap"\n')
    info = YAML(typ="safe").load(text)
    ref_dir = tmp_path / "ref"
    with Writer(ref_dir, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=JAZZY)
    ref = YAML(typ="safe").load((ref_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert set(info) == set(ref)
    assert set(info["topics_with_message_count"][0]["topic_metadata"]) == set(ref["topics_with_message_count"][0]["topic_metadata"])
    assert info["message_count"] == 4 * len(samples(0))
    assert info["duration"]["nanoseconds"] == 3 * 50_000_000 + (len(samples(0)) - 1) * 1000
    counts = {x["topic_metadata"]["name"]: x["message_count"] for x in info["topics_with_message_count"]}
    assert counts == dict.fromkeys(samples(0), 4)
    (qos,) = info["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"]
    assert qos == bag.QOS_ROSOUT.as_dict() and qos["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    # Names that look like YAML syntax stay strings.
    odd = {"a": "x: [1]", "b": [{"c": "- d", "e": {}}], "f": True, "g": "ü #"}
    assert YAML(typ="safe").load("\n".join(bag._yaml(odd))) == odd


@pytest.mark.parametrize("cls", sorted(bag._FAST, key=lambda c: c.__name__), ids=lambda c: c.__name__)
def test_fast_decoders_give_what_cyclonedds_gives(cls: type) -> None:
    """On every sample, and on bytes mutated from them (a byte changed, cut
    short, bytes appended): where the struct decoder gives a message, it is
    the one cyclonedds's deserialize gives."""
    fast = bag._FAST[cls]
    payloads = [msg.serialize() for i in range(8) for msg in samples(i).values() if type(msg) is cls]
    assert len(payloads) >= 8
    for raw in payloads:
        assert fast(raw) == cls.deserialize(raw) == bag.decode(cls, raw)
    rng = random.Random(5)
    taken = 0
    for _ in range(400):
        raw = bytearray(rng.choice(payloads))
        kind = rng.randrange(3)
        if kind == 0:
            raw[rng.randrange(4, len(raw))] = rng.randrange(256)
        elif kind == 1:
            del raw[rng.randrange(4, len(raw)) :]
        else:
            raw += bytes(rng.randrange(1, 12))
        try:
            got = fast(bytes(raw))
        except (bag._NotFast, struct.error, UnicodeDecodeError):
            continue
        taken += 1
        assert got == m.decode(cls, bytes(raw)), bytes(raw).hex()
    assert taken > 100


@pytest.mark.parametrize("cls", sorted(bag._FAST_ENCODE, key=lambda c: c.__name__), ids=lambda c: c.__name__)
def test_fast_encoders_write_what_cyclonedds_writes(cls: type) -> None:
    """Byte for byte, on every sample and on random values: frame ids of
    every length mod 8 (the padding before the float64s), non-ASCII text,
    infinities, extreme stamps; a value struct cannot pack goes to
    cyclonedds."""
    fast = bag._FAST_ENCODE[cls]
    msgs_ = [msg for i in range(8) for msg in samples(i).values() if type(msg) is cls]
    rng = random.Random(11)
    for _ in range(200):
        frame = "".join(rng.choice("aZ_/ü€") for _ in range(rng.randrange(0, 19)))
        stamp = m.Time(sec=rng.choice([0, -1, 2**31 - 1, -(2**31), rng.randrange(-(2**31), 2**31)]), nanosec=rng.randrange(2**32))
        vals = [rng.choice([0.0, -0.0, float("inf"), -1e308, 5e-324, rng.uniform(-1e3, 1e3)]) for _ in range(85)]
        h = m.Header(stamp=stamp, frame_id=frame)
        pose = m.Pose(position=m.Point(*vals[:3]), orientation=m.Quaternion(*vals[3:7]))
        tw = m.Twist(linear=m.Vector3(*vals[7:10]), angular=m.Vector3(*vals[10:13]))
        msgs_ += [
            {
                m.Twist: tw,
                m.PoseStamped: m.PoseStamped(header=h, pose=pose),
                m.TwistStamped: m.TwistStamped(header=h, twist=tw),
                m.Vector3Stamped: m.Vector3Stamped(header=h, vector=m.Vector3(*vals[13:16])),
                m.Odometry: m.Odometry(
                    header=h,
                    child_frame_id=frame[::-1] + "x" * rng.randrange(4),
                    pose=m.PoseWithCovariance(pose=pose, covariance=vals[16:52]),
                    twist=m.TwistWithCovariance(twist=tw, covariance=vals[49:85]),
                ),
            }[cls]
        ]
    for msg in msgs_:
        assert fast(msg) == msg.serialize() == bag.encode(msg)
    if cls is not m.Twist:
        out_of_range = msgs_[0]
        out_of_range.header.stamp.sec = 2**31
        with pytest.raises(struct.error):
            fast(out_of_range)
        with pytest.raises(Exception):  # noqa: B017 - whatever cyclonedds raises, encode raises too
            bag.encode(out_of_range)


# ---------------------------------------------------------------------------
# Bags other programs wrote
# ---------------------------------------------------------------------------


def _rosbags_twist(i: int) -> Any:
    T = JAZZY.types
    v3 = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/Twist"](linear=v3(x=0.1 * i, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=-0.2 * i))


def _rosbags_odometry(i: int) -> Any:
    T = JAZZY.types
    stamp = T["builtin_interfaces/msg/Time"](sec=1_765_000_000 + i, nanosec=500)
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=1.0 * i, y=2.0, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.2, w=0.98),
    )
    return T["nav_msgs/msg/Odometry"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="odom"),
        child_frame_id="base_footprint",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.arange(36, dtype=np.float64) * i),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=_rosbags_twist(i), covariance=np.zeros(36)),
    )


@pytest.mark.parametrize("compressed", [False, True], ids=["plain", "zstd"])
def test_bag_written_by_rosbags_is_read(tmp_path: Path, compressed: bool) -> None:
    """A Turtlebot-like recording: /cmd_vel and /odom, and a topic of a type
    delaytrack does not know, which is listed and skipped."""
    out = tmp_path / "recording"
    expected = []
    w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=JAZZY)
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=JAZZY)
        imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=JAZZY)
        imu_msg = JAZZY.types["sensor_msgs/msg/Imu"]
        for i in range(40):
            t = T0 + i * 10_000_000
            # Written out of log-time order: the reader sorts.
            w.write(odom, t + 7, JAZZY.serialize_cdr(_rosbags_odometry(i), "nav_msgs/msg/Odometry"))
            w.write(cmd, t, JAZZY.serialize_cdr(_rosbags_twist(i), "geometry_msgs/msg/Twist"))
            expected += [("/cmd_vel", t, plain(_rosbags_twist(i))), ("/odom", t + 7, plain(_rosbags_odometry(i)))]
            if i % 5 == 0:
                fields = _rosbags_odometry(i)
                w.write(
                    imu,
                    t + 3,
                    JAZZY.serialize_cdr(
                        imu_msg(
                            header=fields.header,
                            orientation=fields.pose.pose.orientation,
                            orientation_covariance=np.zeros(9),
                            angular_velocity=fields.twist.twist.angular,
                            angular_velocity_covariance=np.zeros(9),
                            linear_acceleration=fields.twist.twist.linear,
                            linear_acceleration_covariance=np.zeros(9),
                        ),
                        "sensor_msgs/msg/Imu",
                    ),
                )
    data = bag.read_bag(out / "recording.mcap")
    assert data.cut is None
    assert data.library.startswith("rosbags")
    assert [(x.topic, x.log_time, plain(x.msg)) for x in data.messages] == expected
    assert isinstance(data.messages[1].msg, m.Odometry) and isinstance(data.messages[0].msg, m.Twist)
    assert data.topics["/imu"].count == 8 and not data.topics["/imu"].known
    assert "sensor_msgs/msg/Imu" in data.skipped["/imu"] and "not decoded" in data.skipped["/imu"]
    assert data.topics_of_type("nav_msgs/Odometry") == ["/odom"]
    # The bag directory (metadata.yaml beside the .mcap) reads the same.
    whole = bag.read_bag(out)
    assert whole.messages == data.messages and whole.topics == data.topics


def test_split_bag_directory_is_merged_and_other_storages_refused(tmp_path: Path) -> None:
    out = tmp_path / "split"
    out.mkdir()
    # Files named as rosbag2 splits them; number order, not text order.
    for k, first in [(0, 0), (1, 10), (2, 20), (10, 30)]:
        with bag.BagWriter(out / f"split_{k}.mcap") as w:
            for i in range(first, first + 10):
                w.write("/cmd_vel", _twist(i), T0 + i)
    data = bag.read_bag(out)
    assert [x.msg for x in data.messages] == [_twist(i) for i in range(40)]
    assert data.topics["/cmd_vel"].count == 40 and data.chunks == 4 and data.cut is None
    (out / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n")
    with pytest.raises(bag.BagError, match="storage 'sqlite3'"):
        bag.read_bag(out)
    (out / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: mcap\n  compression_mode: FILE\n")
    with pytest.raises(bag.BagError, match="compressed per file"):
        bag.read_bag(out)
    with pytest.raises(bag.BagError, match="without .mcap files"):
        bag.read_bag(tmp_path)


def test_foreign_bag_with_a_wrong_schema_for_a_known_name_is_skipped(tmp_path: Path) -> None:
    out = tmp_path / "odd"
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", msgdef="float64 speed\nfloat64 turn\n", rihs01="RIHS01_" + "0" * 64)
        w.write(c, T0, b"\x00\x01\x00\x00" + bytes(16))
    data = bag.read_bag(out / "odd.mcap")
    assert data.messages == [] and "are not ROS 2's geometry_msgs/msg/Twist" in data.skipped["/cmd_vel"]


def test_payload_that_does_not_decode_is_corrupt(tmp_path: Path) -> None:
    out = tmp_path / "bad"
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=JAZZY)
        w.write(c, T0, JAZZY.serialize_cdr(_rosbags_twist(1), "geometry_msgs/msg/Twist"))
        w.write(c, T0 + 1, b"\x00\x01\x00\x00\x01\x02")
    with pytest.raises(bag.BagCorrupt, match=r"/cmd_vel message 1 does not decode as geometry_msgs/msg/Twist") as e:
        bag.read_bag(out / "bad.mcap")
    # A chunk is kept whole or not at all: the good message shares the chunk.
    assert e.value.messages == 0 and e.value.bag.messages == []
    with (out / "bad.mcap").open("rb") as f:
        (chunk,) = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    assert chunk.chunk_start_offset < e.value.offset < chunk.chunk_start_offset + chunk.chunk_length


def test_json_flight_log_and_non_mcap_are_refused(tmp_path: Path) -> None:
    from delaytrack.logs.log import FlightLog

    log = FlightLog(tmp_path / "old.mcap")
    log.write("/event", t=0.0, message="start")
    log.close()
    with pytest.raises(bag.NotABag, match="a delaytrack JSON flight log") as e:
        bag.read_bag(tmp_path / "old.mcap")
    assert e.value.profile == "" and e.value.library == "delaytrack"
    (tmp_path / "x.csv").write_text("t,x\n0,1\n")
    with pytest.raises(bag.NotABag, match="not an MCAP file"):
        bag.read_bag(tmp_path / "x.csv")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(bag.NotABag, match="empty file"):
        bag.read_bag(tmp_path / "empty.mcap")
    with pytest.raises(bag.BagError, match="cannot read"):
        bag.read_bag(tmp_path / "missing.mcap")


# ---------------------------------------------------------------------------
# Flushing, cuts and corruption
# ---------------------------------------------------------------------------


def test_flush_timer_closes_chunks_and_an_unclosed_bag_reads_to_its_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    w = bag.BagWriter(path, {bag.SCENARIO: "x = 1\n"}, flush_every=0.0)
    for i in range(5):
        w.write("/cmd_vel", _twist(i), T0 + i)
    assert bag.read_bag(path).chunks == 5  # flush_every 0: a chunk per message
    w._flush_every = 1e9
    for i in range(5, 9):
        w.write("/cmd_vel", _twist(i), T0 + i)
    # As a SIGKILL would leave it: what the last flush wrote, no footer.
    data = bag.read_bag(path)
    assert [x.msg for x in data.messages] == [_twist(i) for i in range(5)]
    assert data.cut is not None and "5 messages read" in data.cut and data.cut_offset == path.stat().st_size
    assert data.scenario == "x = 1\n"
    w.close()
    assert len(bag.read_bag(path).messages) == 9


def test_flush_without_mcap_writer_flush(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """mcap before 1.5 has no Writer.flush: chunks still close on flush."""
    import mcap.writer

    monkeypatch.delattr(mcap.writer.Writer, "flush")
    path = tmp_path / "old-mcap.mcap"
    w = bag.BagWriter(path, flush_every=1e9)
    for i in range(6):
        w.write("/cmd_vel", _twist(i), T0 + i)
        if i % 2:
            w.flush()
    assert bag.read_bag(path).chunks == 3
    w.close()
    assert [x.msg for x in bag.read_bag(path).messages] == [_twist(i) for i in range(6)]


_CHILD = """
import sys
from delaytrack.logs import bag
from delaytrack.ros import msgs as m
w = bag.BagWriter(sys.argv[1], {bag.COMMAND_LINE: "child"}, flush_every=1e9)
i = 0
while True:
    w.write("/cmd_vel", m.twist(i * 1e-3, -1.0), int(sys.argv[2]) + i)
    i += 1
    if i % 40 == 0:
        w.flush()
        print(i, flush=True)
"""


def test_sigkill_loses_only_what_followed_the_last_flush(tmp_path: Path) -> None:
    """A writer killed with SIGKILL mid-stream: its bag reads, says it was
    cut, and holds every message up to its last flush (and no other)."""
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path), str(T0)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    flushed = 0
    deadline = time.monotonic() + 60
    while flushed < 400 and time.monotonic() < deadline:
        line = child.stdout.readline()
        if not line:
            break
        flushed = int(line)
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL and flushed >= 400
    data = bag.read_bag(path)
    assert data.cut is not None and data.command_line == "child"
    n = len(data.messages)
    assert n >= flushed and n % 40 == 0  # whole flushes only
    assert [x.msg for x in data.messages] == [m.twist(i * 1e-3, -1.0) for i in range(n)]


def _chunks(path: Path, written: list[tuple[str, int, Any]]) -> list[tuple[int, int, int]]:
    """(start offset, end offset, messages) of each chunk, from the mcap
    library's chunk index (the sample bags' log times are all different,
    so a chunk's messages are those within its time range)."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [
        (
            ci.chunk_start_offset,
            ci.chunk_start_offset + ci.chunk_length,
            sum(ci.message_start_time <= t <= ci.message_end_time for _, t, _ in written),
        )
        for ci in summary.chunk_indexes
    ]


@pytest.mark.parametrize("compression", ["zstd", ""])
def test_truncated_bag_reads_its_complete_chunks_and_says_it_was_cut(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "run.mcap"
    written = write_sample_bag(path, n=8, per_chunk=2, compression=compression)
    full = path.read_bytes()
    chunks = _chunks(path, written)
    assert len(chunks) == 4 and sum(n for *_, n in chunks) == len(written)
    header_end = 8 + 9 + int.from_bytes(full[9:17], "little")
    rng = random.Random(21)
    points = {rng.randrange(header_end, len(full)) for _ in range(60)}
    points |= {p + d for s, e, _ in chunks for p in (s, e) for d in (-1, 0, 1)}
    for p in sorted(points):
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(full[:p])
        data = bag.read_bag(cut)
        complete = sum(n for _, e, n in chunks if e <= p)
        assert [(x.topic, x.log_time, x.msg) for x in data.messages] == written[:complete], p
        assert data.cut is not None and f"cut short at byte {data.cut_offset} of {p}" in data.cut, p
        assert f"{complete} messages read" in data.cut
        assert data.cut_offset is not None and data.cut_offset <= p
        assert data.scenario is not None  # written before the first chunk
    for p in range(1, header_end):
        (tmp_path / "cut.mcap").write_bytes(full[:p])
        with pytest.raises(bag.NotABag):
            bag.read_bag(tmp_path / "cut.mcap")


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_flipped_byte_in_a_chunk_names_its_offset(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "run.mcap"
    written = write_sample_bag(path, n=6, per_chunk=2, compression=compression)
    full = path.read_bytes()
    chunks = _chunks(path, written)
    (s, e, _), before = chunks[1], chunks[0][2]
    bad = tmp_path / "bad.mcap"
    ignored: list[int] = []
    # Every byte of the record's fields and the records' first bytes, and a
    # sample of the rest (each read decodes the whole bag).
    positions = list(range(s, s + 80)) + random.Random(7).sample(range(s + 80, e), 120)
    for p in positions:
        flipped = bytearray(full)
        flipped[p] ^= 0x10
        bad.write_bytes(bytes(flipped))
        with pytest.raises(bag.BagCorrupt) as err:
            bag.read_bag(bad)
        if p == s:  # the opcode: the record is then another kind altogether
            continue
        if err.value.reason == "data section CRC does not match":
            # A bit the decompressor ignores (a reserved bit of the zstd
            # frame header): the records are intact, the file's CRC is not.
            assert compression and [(x.topic, x.log_time, x.msg) for x in err.value.bag.messages] == written, p
            ignored.append(p)
            continue
        assert s <= err.value.offset <= e, (p, err.value)
        assert err.value.messages == before, (p, err.value)
        assert [(x.topic, x.log_time, x.msg) for x in err.value.bag.messages] == written[:before]
        assert f"corrupt at byte {err.value.offset}" in str(err.value) and f"{before} messages read" in str(err.value)
    assert len(ignored) <= len(positions) // 20
    # A byte of the compressed or stored records: the chunk's CRC (or its
    # decompression) fails, and the chunk's own offset is named.
    flipped = bytearray(full)
    flipped[e - 5] ^= 0xFF
    bad.write_bytes(bytes(flipped))
    with pytest.raises(bag.BagCorrupt, match=r"chunk") as err:
        bag.read_bag(bad)
    assert err.value.offset == s


def test_flip_anywhere_in_a_closed_bag_is_detected(tmp_path: Path) -> None:
    """Every byte after the Header record (whose two strings no CRC covers),
    flipped in turn, is reported as corruption."""
    path = tmp_path / "small.mcap"
    with bag.BagWriter(path, {bag.COMMAND_LINE: "x"}, flush_every=1e9) as w:
        for i in range(3):
            w.write("/cmd_vel", _twist(i), T0 + i)
            w.flush()
    full = path.read_bytes()
    header_end = 8 + 9 + int.from_bytes(full[9:17], "little")
    # Inside the text of rosbag2's metadata record (a third of the file),
    # every 16th byte is enough.
    yaml_start = full.index(b"version: 9\n")
    yaml_end = full.index(b'ros_distro: ""', yaml_start)
    positions = [p for p in range(header_end, len(full)) if not yaml_start < p < yaml_end or p % 16 == 0]
    bad = tmp_path / "bad.mcap"
    missed = []
    for p in positions:
        flipped = bytearray(full)
        flipped[p] ^= 0x01
        bad.write_bytes(bytes(flipped))
        try:
            data = bag.read_bag(bad)
        except bag.BagError:
            continue
        missed.append((p, data.cut))
    assert missed == []


# ---------------------------------------------------------------------------
# What the tools take from a bag
# ---------------------------------------------------------------------------


def test_choose_topic_finds_the_usual_names_and_refuses_ambiguity(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_sample_bag(path, n=2)
    data = bag.read_bag(path)
    # /pose and /odom are both poses; /delaytrack/* never count.
    with pytest.raises(bag.BagError, match=r"2 pose topics \(/odom, /pose\)"):
        bag.choose_topic(data, "pose", bag.POSE_TYPES)
    assert bag.choose_topic(data, "pose", bag.POSE_TYPES, preferred=["/odom"]) == "/odom"
    assert bag.choose_topic(data, "pose", ["geometry_msgs/PoseStamped"]) == "/pose"
    # /cmd_vel (Twist) and /t/twist_stamped: the preferred name wins.
    assert bag.choose_topic(data, "command", bag.COMMAND_TYPES, preferred=["/cmd_vel"]) == "/cmd_vel"
    assert bag.choose_topic(data, "command", bag.COMMAND_TYPES, given="/t/twist_stamped") == "/t/twist_stamped"
    with pytest.raises(bag.BagError, match=r"/rosout is rcl_interfaces/msg/Log, not a command"):
        bag.choose_topic(data, "command", bag.COMMAND_TYPES, given="/rosout")
    with pytest.raises(bag.BagError, match=r"no topic /nope; its topics: /cmd_vel \(geometry_msgs/msg/Twist\)"):
        bag.choose_topic(data, "command", bag.COMMAND_TYPES, given="/nope")
    only_error = tmp_path / "err.mcap"
    with bag.BagWriter(only_error) as w:
        w.write("/delaytrack/predicted_pose", m.PoseStamped(), T0)
    with pytest.raises(bag.BagError, match="no pose topic"):
        bag.choose_topic(bag.read_bag(only_error), "pose", bag.POSE_TYPES)


def test_planar_pose_command_stamp_and_flatten() -> None:
    s = samples(3)
    x, y, th = bag.planar_pose(s["/odom"])
    assert (x, y) == (1.5, -3.75) and th == pytest.approx(0.3 - 1.0)
    assert bag.planar_pose(s["/pose"]) == bag.planar_pose(s["/t/pose"]) == (x, y, th)
    assert bag.planar_command(s["/cmd_vel"]) == bag.planar_command(s["/t/twist_stamped"]) == (0.2 + 0.01 * 3, 0.3 - 0.05 * 3)
    with pytest.raises(TypeError):
        bag.planar_pose(s["/cmd_vel"])
    with pytest.raises(TypeError):
        bag.planar_command(s["/pose"])
    assert bag.stamp_seconds(s["/odom"]) == pytest.approx(1_765_000_003.037037, abs=1e-6)
    assert bag.stamp_seconds(s["/rosout"]) == bag.stamp_seconds(s["/odom"])
    assert bag.stamp_seconds(s["/cmd_vel"]) is None
    row = bag.flatten(s["/odom"])
    assert list(row)[:5] == ["header.stamp.sec", "header.stamp.nanosec", "header.frame_id", "child_frame_id", "pose.pose.position.x"]
    assert row["pose.covariance[35]"] == s["/odom"].pose.covariance[35] and len(row) == 3 + 1 + 7 + 36 + 6 + 36
    path_row = bag.flatten(s["/delaytrack/reference_path"])
    assert path_row["poses[2].pose.position.x"] == 1.0 and "poses[3].header.frame_id" not in path_row


def test_sequence_gap_in_a_delaytrack_bag_is_corrupt(tmp_path: Path) -> None:
    """delaytrack's bags number each topic's messages from 0: a message
    missing from a chunk shows as a gap."""
    path = tmp_path / "gap.mcap"
    with bag.BagWriter(path, flush_every=1e9) as w:
        for i in range(6):
            w.write("/cmd_vel", _twist(i), T0 + i)
            if i == 2:
                w.flush()
                w.counts["/cmd_vel"] += 1  # as if a message had gone
    with pytest.raises(bag.BagCorrupt, match=r"/cmd_vel message 3 has sequence 4: messages are missing") as e:
        bag.read_bag(path)
    assert e.value.messages == 3 and [x.msg for x in e.value.bag.messages] == [_twist(i) for i in range(3)]
