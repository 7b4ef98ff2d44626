"""The node's log as a rosbag2 MCAP: written by the node over loopback DDS
(CYCLONEDDS_URI = dds/loopback.xml) against the simulated robot, read back
message for message by an independent reader (``rosbags``' AnyReader),
loaded (delaytrack.logs.logdata), plotted and exported; and a bag another
program wrote (``rosbags``' Writer, ROS names, no delaytrack topics)
plotted, with and without a scenario.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import subprocess
import time
import tomllib
from pathlib import Path
from typing import Any

import mcap.reader
import numpy as np
import pytest

pytest.importorskip("rosbags")

ROOT = Path(__file__).resolve().parent.parent
os.environ["CYCLONEDDS_URI"] = f"file://{ROOT / 'dds' / 'loopback.xml'}"

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from delaytrack.logs import bag, logdata  # noqa: E402
from delaytrack.logs.logdata import load_run  # noqa: E402
from delaytrack.logs.logplot import scenario_errors  # noqa: E402
from delaytrack.scenario import Scenario, load_scenario  # noqa: E402
from test_ros import EXE, SCENARIO, domain_for, finish, reference_pose, start  # noqa: E402

JAZZY = get_typestore(Stores.ROS2_JAZZY)
POSE_TOPIC = "/vrpn_mocap/turtlebot3/pose"
NODE_TOPICS = {
    POSE_TOPIC: "geometry_msgs/msg/PoseStamped",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/delaytrack/predicted_pose": "geometry_msgs/msg/PoseStamped",
    "/delaytrack/reference_pose": "geometry_msgs/msg/PoseStamped",
    "/delaytrack/tracking_error": "geometry_msgs/msg/Vector3Stamped",
    "/delaytrack/reference_path": "nav_msgs/msg/Path",
    "/delaytrack/refused_pose": "geometry_msgs/msg/PoseStamped",
    "/rosout": "rcl_interfaces/msg/Log",
}


def plain(x: Any) -> Any:
    """A message as nested dicts and lists of its fields (constants and
    rosbags' ``__msgtype__`` left out), for comparing two libraries' objects."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x) if not f.name.startswith("__") and not f.name.isupper()}
    if isinstance(x, np.ndarray):
        return [plain(v) for v in x.tolist()]
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def node_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s of the node at 50 Hz against sim-robot, whose poses stop after
    4 s: tracking, then a safety stop (no pose), then the shutdown."""
    domain = domain_for("rosbag-log")
    log = tmp_path_factory.mktemp("bag") / "node.mcap"
    robot = start(["sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "5"], domain)
    time.sleep(1.0)
    node = start(["node", "--scenario", str(SCENARIO), "--rate", "50", "--duration", "6", "--log", str(log)], domain)
    rc, _, err = finish(node, 60)
    finish(robot, 30)
    assert rc == 0, err
    return log


def test_rosbags_reads_every_message_the_node_wrote_with_the_same_values(node_log: Path) -> None:
    ours = bag.read_bag(node_log)
    assert ours.cut is None and ours.profile == "ros2"
    got = []
    with AnyReader([node_log], default_typestore=JAZZY) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == NODE_TOPICS
        for conn, t, raw in reader.messages():
            got.append((conn.topic, t, plain(reader.deserialize(raw, conn.msgtype))))
    assert len(got) == len(ours.messages) > 1000
    # rosbags orders by log time like read_bag; messages of equal log time
    # (a reason line and its command) may come in either's own order.
    assert sorted(got, key=repr) == sorted(((x.topic, x.log_time, plain(x.msg)) for x in ours.messages), key=repr)
    counts = {topic: sum(1 for g in got if g[0] == topic) for topic in NODE_TOPICS}
    assert counts["/cmd_vel"] > 150 and counts[POSE_TOPIC] > 300 and counts["/delaytrack/reference_path"] >= 3
    # What produced it: the scenario (TOML that reads back to the same
    # scenario) and the command line.
    doc = tomllib.loads(ours.scenario or "")
    assert doc == load_scenario(SCENARIO).document() and Scenario(doc).name == "turtlebot3"
    assert ours.command_line is not None and ours.command_line.startswith("delaytrack node --scenario")


def test_the_run_holds_every_command_with_its_reason_and_the_reference_on_the_node_clock(node_log: Path) -> None:
    run = load_run(node_log)
    data = bag.read_bag(node_log)
    assert run.kind == "node" and run.pose_topic == POSE_TOPIC and run.cmd_topic == "/cmd_vel" and run.cut is None
    assert len(run.cmd_t) == data.topics["/cmd_vel"].count and len(run.pose_t) == data.topics[POSE_TOPIC].count
    assert run.reason is not None and len(run.reason) == len(run.cmd_t)
    # Tracking, then the stop when the robot's poses ended, then the shutdown's zero.
    changes = [r for k, r in enumerate(run.reason) if k == 0 or r != run.reason[k - 1]]
    assert changes[0] == "track" and changes[-1] == "shutdown", changes
    assert any(r.startswith("no pose") for r in changes), changes
    stopped = np.array([r != "track" for r in run.reason])
    assert np.all(run.v[stopped] == 0.0) and np.any(run.v[~stopped] != 0.0)
    texts = [e for _, e in run.events]
    # The stop is for want of poses: "no pose for 0.2 s", or "the tracker
    # accepted no pose for 0.2 s" when the last poses came but were not taken.
    assert texts[-1] == "shutdown" and "start: first valid pose" in texts
    assert any(e.startswith("stop: ") and "no pose for" in e for e in texts), texts
    # The reference is the scenario's lemniscate at each tick's time on the
    # node's clock, recovered from the stamps to the last digit.
    scenario = load_scenario(SCENARIO)
    assert len(run.tick_t) == len(run.reference) == len(run.error) == len(run.predicted) > 100
    off = max(
        np.hypot(x - reference_pose(scenario, t)[0], y - reference_pose(scenario, t)[1])
        for t, x, y in zip(run.tick_t, run.reference.x, run.reference.y, strict=True)
    )
    assert off < 1e-9, off
    assert np.all(np.diff(run.cmd_t) >= 0) and run.pose_valid.sum() > 200


def test_the_node_log_is_plotted_and_exported_one_csv_row_per_message(node_log: Path, tmp_path: Path) -> None:
    p = cli("plot", str(node_log), "--out", str(tmp_path / "fig"))
    assert p.returncode == 0 and p.stderr == "", p.stderr
    for name in ("xy.png", "tracking_errors.png", "commands.png"):
        assert (tmp_path / "fig" / name).read_bytes()[:4] == b"\x89PNG"
    p = cli("export", str(node_log), "--out", str(tmp_path / "csv"))
    assert p.returncode == 0, p.stderr
    data = bag.read_bag(node_log)
    for topic, info in data.topics.items():
        with (tmp_path / "csv" / logdata.csv_name(topic)).open(newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0][0] == "t" and len(rows) - 1 == info.count > 0, topic
    with (tmp_path / "csv" / "cmd_vel.csv").open(newline="") as f:
        cmds = list(csv.DictReader(f))
    run = load_run(node_log)
    assert [float(r["linear.x"]) for r in cmds] == list(run.v) and [float(r["t"]) for r in cmds] == list(run.cmd_t)
    assert tomllib.loads((tmp_path / "csv" / "scenario.toml").read_text()) == load_scenario(SCENARIO).document()
    print(f"node bag: {len(data.messages)} messages on {len(data.topics)} topics, {len(cmds)} commands exported")


def test_a_corrupt_node_log_is_plotted_up_to_the_corruption_and_a_cut_one_to_its_last_chunk(node_log: Path, tmp_path: Path) -> None:
    raw = node_log.read_bytes()
    assert bag.read_bag(node_log).chunks >= 4
    # A byte inside the third chunk's compressed records, flipped.
    with node_log.open("rb") as f:
        offsets = [c.chunk_start_offset for c in mcap.reader.make_reader(f).get_summary().chunk_indexes]
    bad = bytearray(raw)
    bad[offsets[2] + 200] ^= 0x10
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    p = cli("plot", str(tmp_path / "bad.mcap"), "--out", str(tmp_path / "fig"))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and f"corrupt at byte {offsets[2]}" in p.stderr, p.stderr
    assert (tmp_path / "fig" / "commands.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(logdata.RunCorrupt) as e:
        load_run(tmp_path / "bad.mcap")
    assert 0 < len(e.value.run.cmd_t) < len(load_run(node_log).cmd_t) and e.value.offset == offsets[2]
    # Cut half-way through its last chunk (a writer killed there): the
    # chunks before read whole, a note, exit 0.
    (tmp_path / "cut.mcap").write_bytes(raw[: offsets[-1] + 100])
    p = cli("plot", str(tmp_path / "cut.mcap"), "--out", str(tmp_path / "fig2"))
    assert p.returncode == 0 and p.stderr.startswith("delaytrack: note: ") and "cut short at byte" in p.stderr, p.stderr


# --- a bag another program wrote -------------------------------------------------


T0 = 1_765_000_000_000_000_000
"""A log time (ns since the epoch, December 2025)."""


def write_turtlebot_bag(out: Path, scenario: Scenario, seconds: float = 8.0, rate: float = 20.0) -> int:
    """A recording as ``ros2 bag record /cmd_vel /odom`` leaves it: Twist
    commands and Odometry poses on the scenario's reference, the reference
    timed from the first command (at T0); returns the message count of each."""
    T = JAZZY.types
    n = round(seconds * rate)
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=JAZZY)
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=JAZZY)
        for i in range(n):
            t_ns = T0 + round(i * 1e9 / rate)
            ref = scenario.reference_at([i / rate])
            x, y, th = float(ref.x[0]), float(ref.y[0]), float(ref.theta[0])
            twist = T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=float(ref.v[0]), y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=float(ref.omega[0])),
            )
            w.write(cmd, t_ns, JAZZY.serialize_cdr(twist, "geometry_msgs/msg/Twist"))
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="odom"
            )
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(th / 2)), w=float(np.cos(th / 2))),
            )
            msg = T["nav_msgs/msg/Odometry"](
                header=header,
                child_frame_id="base_footprint",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
            )
            w.write(odom, t_ns + 1000, JAZZY.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
    return n


def test_a_bag_recorded_by_another_program_is_plotted_and_its_error_taken_against_a_scenario(tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIO)
    n = write_turtlebot_bag(tmp_path / "rec", scenario)
    run = load_run(tmp_path / "rec")  # the bag directory
    assert run.kind == "bag" and run.pose_topic == "/odom" and run.cmd_topic == "/cmd_vel" and run.pose_type == "nav_msgs/msg/Odometry"
    assert len(run.cmd_t) == len(run.pose_t) == n and run.reason is None and not len(run.error_t) and run.pose_valid.all()
    assert run.cmd_t[0] == T0 * 1e-9 and run.pose_stamp[1] == pytest.approx(run.cmd_t[1], abs=1e-6)
    # Poses on the reference: the errors (34) against it are zero.
    t, ref, err = scenario_errors(run, scenario)
    assert len(t) == n and np.max(np.abs(err)) < 1e-5, np.max(np.abs(err))
    assert np.max(np.hypot(ref[:, 0] - run.x, ref[:, 1] - run.y)) < 1e-5
    for extra in ([], ["--scenario", str(SCENARIO)], ["--pose-type", "odom", "--cmd-topic", "/cmd_vel"]):
        out = tmp_path / f"fig{len(extra)}"
        p = cli("plot", str(tmp_path / "rec" / "rec.mcap"), "--out", str(out), *extra)
        assert p.returncode == 0 and p.stderr == "", (extra, p.stderr)
        assert all((out / name).read_bytes()[:4] == b"\x89PNG" for name in ("xy.png", "tracking_errors.png", "commands.png"))
    p = cli("export", str(tmp_path / "rec"), "--out", str(tmp_path / "csv"))
    assert p.returncode == 0, p.stderr
    for name in ("cmd_vel.csv", "odom.csv"):
        with (tmp_path / "csv" / name).open(newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0][0] == "t" and len(rows) == n + 1
    # A topic it lacks, a type it lacks: one line each, exit 2, no figures.
    for extra, words in ((["--pose-topic", "/pose"], "no topic /pose"), (["--pose-type", "pose"], "no pose topic")):
        p = cli("plot", str(tmp_path / "rec"), "--out", str(tmp_path / "none"), *extra)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and words in p.stderr, p.stderr
    assert not (tmp_path / "none" / "xy.png").exists()


def test_the_foxglove_layout_shows_the_node_topics(node_log: Path) -> None:
    """docs/foxglove-layout.json: a 3D panel on the reference path and the
    poses, plots of the tracking error and the commands, each on a topic and
    field the node's log holds."""
    import json

    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    data = bag.read_bag(node_log)
    scene = next(v for k, v in panels.items() if k.startswith("3D!"))
    shown = set(scene["topics"])
    assert {"/delaytrack/reference_path", "/delaytrack/predicted_pose", POSE_TOPIC} <= shown
    # Every topic it names is the node's, but for the other --pose-type's default.
    assert shown - set(data.topics) == {"/odom"}
    fields = {topic: set(bag.flatten(data.on(topic)[0].msg)) for topic in data.topics if data.on(topic)}
    plotted = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    found = [v for v in plotted if v.split(".", 1)[0] in fields and v.split(".", 1)[1] in fields[v.split(".", 1)[0]]]
    wanted = {"/delaytrack/tracking_error.vector.x", "/delaytrack/tracking_error.vector.z", "/cmd_vel.linear.x", "/cmd_vel.angular.z"}
    assert wanted <= set(found)
    # The rest are the --stamped command's fields.
    assert set(plotted) - set(found) == {"/cmd_vel.twist.linear.x", "/cmd_vel.twist.angular.z"}

    # The layout's mosaic places each panel once.
    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
