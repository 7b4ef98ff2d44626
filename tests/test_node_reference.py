"""The node's reference over loopback DDS: a live nav_msgs/Path on
/delaytrack/reference (followed, or refused with the old reference kept),
``--reference`` files, and /delaytrack/reference_path and
/delaytrack/predicted_pose for viewers.

The node and ``sim-robot`` run as separate processes (tests/test_ros.py's
helpers, on a domain per test); this process publishes the paths and reads
what the node and the robot send.
"""

from __future__ import annotations

import math
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from delaytrack.logs.logdata import flight_rows, load_run
from delaytrack.ros import msgs
from delaytrack.ros.node import PATH_BLEND
from delaytrack.ros.path_source import PathRefused, decode_path, reference_table
from delaytrack.ros.topics import (
    PATH_QOS,
    PATH_TOPIC,
    PREDICTED_POSE_TOPIC,
    REFERENCE_PATH_TOPIC,
    SENSOR_QOS,
    STATE_QOS,
    dds_topic_name,
)
from delaytrack.scenario import load_scenario
from test_ros import SCENARIO, domain_for, finish, reference_pose, start


def read_log(path):
    """The node's log (a rosbag2 MCAP) in the old flight log's channels
    (delaytrack.logs.logdata.flight_rows: t on the node's reference clock)."""
    return flight_rows(load_run(path))


ROBOT_START = "0.7,0.0,1.5707963267948966"  # the lemniscate's start, scenarios/turtlebot3.toml
H = 0.12  # s, scenarios/turtlebot3.toml's delay


def pose_msg(stamp: float, x: float, y: float, yaw: float = 0.0, frame: str = "world") -> msgs.PoseStamped:
    header = msgs.Header(stamp=msgs.Time.from_seconds(stamp), frame_id=frame)
    return msgs.PoseStamped(header=header, pose=msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(yaw)))


def path_msg(points: list[tuple[float, float]], stamps: list[float], frame: str = "world") -> msgs.Path:
    return msgs.Path(
        header=msgs.Header(frame_id=frame), poses=[pose_msg(s, x, y, frame=frame) for s, (x, y) in zip(stamps, points, strict=True)]
    )


class Bus:
    """This process on the test's domain: writes paths (and poses, if asked),
    reads the robot's poses and the node's two topics for viewers."""

    def __init__(self, domain: int):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        dp = DomainParticipant(domain)
        self._dp = dp
        path_topic = Topic(dp, dds_topic_name(PATH_TOPIC), msgs.Path)
        self.path_writer = DataWriter(dp, path_topic, qos=PATH_QOS)
        # ROS 2's default QoS, as a planner's /plan has it.
        self.volatile_path_writer = DataWriter(dp, path_topic, qos=STATE_QOS)
        pose_topic = Topic(dp, dds_topic_name("/vrpn_mocap/turtlebot3/pose"), msgs.PoseStamped)
        self.pose_writer = DataWriter(dp, pose_topic, qos=SENSOR_QOS)
        self._pose_reader = DataReader(dp, pose_topic, qos=SENSOR_QOS)
        self._preview_reader = DataReader(dp, Topic(dp, dds_topic_name(REFERENCE_PATH_TOPIC), msgs.Path), qos=PATH_QOS)
        self._predicted_reader = DataReader(dp, Topic(dp, dds_topic_name(PREDICTED_POSE_TOPIC), msgs.PoseStamped), qos=STATE_QOS)
        self.poses: list[tuple[float, float, float, float]] = []  # the robot's: stamp, x, y, θ
        self.predicted: list[tuple[float, float, float, str]] = []  # stamp, x, y, frame
        self.previews: list[tuple[float, msgs.Path]] = []  # receipt (wall clock), path

    def poll(self) -> None:
        for p in self._pose_reader.take(N=1000):
            if isinstance(p, msgs.PoseStamped):
                self.poses.append(
                    (p.header.stamp.to_seconds(), p.pose.position.x, p.pose.position.y, msgs.yaw_from_quaternion(p.pose.orientation))
                )
        for p in self._predicted_reader.take(N=1000):
            if isinstance(p, msgs.PoseStamped):
                self.predicted.append((p.header.stamp.to_seconds(), p.pose.position.x, p.pose.position.y, p.header.frame_id))
        for p in self._preview_reader.take(N=100):
            if isinstance(p, msgs.Path):
                self.previews.append((time.time(), p))

    def wait(self, until: Callable[[], bool], timeout: float, node: subprocess.Popen[str]) -> None:
        """Polls until ``until()``; fails if the node exits or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        while not until():
            if node.poll() is not None:
                raise AssertionError(f"the node exited early: {node.communicate()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s")
            time.sleep(0.01)
            self.poll()

    def tracking_for(self, seconds: float) -> Callable[[], bool]:
        """True once the node has published predicted poses for ``seconds``."""
        return lambda: bool(self.predicted) and self.predicted[-1][0] - self.predicted[0][0] >= seconds


@dataclass
class Circle:
    """The point c + R(cos(φ + ω(t − t0)), sin(…)) at ROS time t (s)."""

    cx: float
    cy: float
    radius: float
    rate: float
    phase: float
    t0: float
    end: float = math.inf  # the path's last stamp

    def at(self, t: float | np.ndarray) -> tuple[Any, Any]:
        a = self.phase + self.rate * (np.asarray(t) - self.t0)
        return self.cx + self.radius * np.cos(a), self.cy + self.radius * np.sin(a)


@dataclass
class Run:
    rc: int
    out: str
    err: str
    log: dict[str, list[dict[str, Any]]]
    bus: Bus
    marks: dict[str, Any] = field(default_factory=dict)


def stop_all(node: subprocess.Popen[str] | None, robot: subprocess.Popen[str]) -> tuple[int, str, str]:
    rc, out, err = -1, "", ""
    if node is not None:
        node.send_signal(signal.SIGINT)
        rc, out, err = finish(node, 30)
    robot.send_signal(signal.SIGINT)
    finish(robot, 10)
    return rc, out, err


def node_args(log: Path, *extra: str) -> list[str]:
    return ["node", "--scenario", str(SCENARIO), "--inject-delay", str(H), "--duration", "45", "--log", str(log), *extra]


# -- a path published mid-run, and what viewers see ---------------------------


@pytest.fixture(scope="module")
def circle_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The lemniscate for 3 s, then a timed circle, effective 1.5 s after it
    is sent, leaving the lemniscate where the robot is then, along it and at
    its speed; then 12 s more."""
    domain = domain_for("live-path")
    bus = Bus(domain)
    log = tmp_path_factory.mktemp("live") / "live.mcap"
    robot = start(["sim-robot", "--initial-pose", ROBOT_START, "--duration", "60"], domain)
    node = None
    try:
        time.sleep(1.0)
        node = start(node_args(log), domain)
        bus.wait(bus.tracking_for(3.0), 60, node)
        sent = time.time()
        # The node's t = 0 is its first tick, whose prediction is stamped t + h.
        effective = sent + 1.5
        scenario = load_scenario(SCENARIO)
        w0 = bus.predicted[0][0] - H
        t_e = effective - w0
        x, y, th = reference_pose(scenario, t_e)
        A, B, p = scenario.reference.A, scenario.reference.B, scenario.reference.p
        speed = math.hypot(A * p * math.sin(p * t_e), 2 * B * p * math.cos(2 * p * t_e))
        # Counter-clockwise: the velocity at phase φ points along φ + π/2 = θ.
        radius, phase = 0.35, th - math.pi / 2
        circle = Circle(x - radius * math.cos(phase), y - radius * math.sin(phase), radius, speed / radius, phase, effective)
        stamps = [circle.t0 + 0.1 * k for k in range(181)]
        circle.end = stamps[-1]
        points = [(float(cx), float(cy)) for cx, cy in zip(*circle.at(np.array(stamps)), strict=True)]
        bus.path_writer.write(path_msg(points, stamps))
        bus.wait(lambda: bool(bus.poses) and bus.poses[-1][0] > circle.t0 + 12.0, 40, node)
    finally:
        rc, out, err = stop_all(node, robot)
    return Run(rc, out, err, read_log(log), bus, {"sent": sent, "circle": circle, "w0": w0})


def test_a_path_published_mid_run_is_followed_within_1_cm_10_s_after_it_takes_effect(circle_run: Run) -> None:
    r, circle = circle_run, circle_run.marks["circle"]
    assert r.rc == 0, r.err
    assert "reference paths: 1 accepted, 0 refused" in r.out
    poses = np.array([p[:3] for p in r.bus.poses])
    cx, cy = circle.at(poses[:, 0])
    err = np.hypot(poses[:, 1] - cx, poses[:, 2] - cy)
    late = poses[:, 0] >= circle.t0 + 10.0
    assert late.sum() > 100  # 2 s of poses at 100 Hz, with room for a loaded machine
    assert err[late].max() < 0.01, f"max distance to the path 10 s on: {err[late].max() * 1e3:.1f} mm"
    # Where the lemniscate would have had it: far off.
    scenario = load_scenario(SCENARIO)
    away = [math.hypot(x - lx, y - ly) for (s, x, y) in poses[late] for lx, ly, _ in [reference_pose(scenario, s - r.marks["w0"])]]
    assert min(away) > 0.05
    assert any(e["message"].startswith("path accepted: 181 poses (samples)") for e in r.log["/event"])


def on_lemniscate(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance-like residual of the lemniscate (35) with A = 0.7, B = 0.4:
    x = A cos s, y = B sin 2s give y² = 4B²u²(1 − u²), u = x/A."""
    u = x / 0.7
    return np.abs(y**2 - 4 * 0.4**2 * u**2 * (1 - u**2))


def test_d_reference_path_is_the_next_10_s_of_the_reference_at_1_hz(circle_run: Run) -> None:
    r, circle, sent = circle_run, circle_run.marks["circle"], circle_run.marks["sent"]
    previews = r.bus.previews
    assert len(previews) >= 10
    gaps = np.diff([p[1].header.stamp.to_seconds() for p in previews])
    assert np.median(gaps) == pytest.approx(1.0, abs=0.05)
    before = after = rests = 0
    for _, path in previews:
        assert path.header.frame_id == "world" and len(path.poses) == 101
        assert all(p.header.frame_id == "world" for p in path.poses)
        t = np.array([p.header.stamp.to_seconds() for p in path.poses])
        assert np.diff(t) == pytest.approx(np.full(100, 0.1), abs=1e-6)
        x = np.array([p.pose.position.x for p in path.poses])
        y = np.array([p.pose.position.y for p in path.poses])
        if t[0] < sent - 0.1:  # sent before the circle arrived: all lemniscate
            assert on_lemniscate(x, y).max() < 1e-9
            before += 1
        elif t[0] >= circle.t0 + PATH_BLEND:  # the blend is over: the circle, on time
            on = t <= circle.end
            cx, cy = circle.at(t[on])
            assert np.hypot(x[on] - cx, y[on] - cy).max() < 1e-3
            # After the path's last stamp: at rest at its last point.
            last = circle.at(circle.end)
            assert np.all(np.hypot(x[~on] - last[0], y[~on] - last[1]) < 1e-6)
            after += 1
            rests += int((~on).any())
    assert before >= 2 and after >= 8 and rests >= 2


def test_d_predicted_pose_is_the_robots_pose_h_later(circle_run: Run) -> None:
    r, circle, sent = circle_run, circle_run.marks["circle"], circle_run.marks["sent"]
    pred = r.bus.predicted
    assert len(pred) > 500  # 50 Hz for > 10 s
    assert {p[3] for p in pred} == {"world"}
    poses = np.array([p[:3] for p in r.bus.poses])
    s = np.array([p[0] for p in pred])
    # Away from the switch to the circle, inside the span of the robot's
    # poses, and not the last h (the node stopped the robot then).
    keep = ((s < sent) | (s > circle.t0 + 5.0)) & (s > poses[0, 0] + H) & (s < poses[-1, 0]) & (s < s[-1] - H)
    px, py = np.array([p[1] for p in pred])[keep], np.array([p[2] for p in pred])[keep]

    def distance(at: np.ndarray) -> np.ndarray:
        return np.hypot(px - np.interp(at, poses[:, 0], poses[:, 1]), py - np.interp(at, poses[:, 0], poses[:, 2]))

    ahead, now = distance(s[keep]), distance(s[keep] - H)
    assert keep.sum() > 300
    # The robot moves about 14 mm in h; the prediction is within a few mm of
    # the pose h on (median 0.6 mm, max 0.8 mm in a 12 s run on the lemniscate).
    assert np.median(ahead) < 3e-3 and ahead.max() < 1e-2, (np.median(ahead), ahead.max())
    assert np.median(now) > 3 * np.median(ahead)
    # The log holds the same stream.
    assert len(r.log["/predicted_pose"]) >= len(pred) and len(r.log["/reference_path"]) >= len(r.bus.previews)


# -- malformed paths refused, then one with zero stamps ----------------------

#: Each malformed path and the words its refusal must contain.
REFUSALS = {
    "not increasing": "is not after pose 1's",
    "not finite": "pose 1 is not finite",
    "in the past": "stamps in the past",
    "one pose": "1 poses (at least 2)",
    "other frame": "frame 'map', but the poses are in 'world'",
    "zero and not": "some stamps are zero and some not",
    "same point": "reference.points: points 1 and 2 are the same point",  # the core's refusal
}


def malformed(kind: str, now: float) -> msgs.Path:
    points = [(0.5, 0.0), (0.6, 0.1), (0.7, 0.2)]
    stamps = [now + 1.0, now + 2.0, now + 3.0]
    if kind == "not increasing":
        stamps = [now + 1.0, now + 2.0, now + 2.0]
    elif kind == "not finite":
        points[1] = (math.nan, 0.1)
    elif kind == "in the past":
        stamps = [now - 100.0, now - 99.0, now - 98.0]
    elif kind == "one pose":
        points, stamps = points[:1], stamps[:1]
    elif kind == "other frame":
        return path_msg(points, stamps, frame="map")
    elif kind == "zero and not":
        stamps[1] = 0.0
    elif kind == "same point":
        points[1], stamps = points[0], [0.0, 0.0, 0.0]
    return path_msg(points, stamps)


@pytest.fixture(scope="module")
def refusal_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The lemniscate; every malformed path sent 1.2 s apart (transient
    local; the node takes at most one path a second); 3 s more; then a path with zero stamps ahead of the robot (from
    a volatile writer); 8 s more."""
    domain = domain_for("refusals")
    bus = Bus(domain)
    log = tmp_path_factory.mktemp("refusals") / "refusals.mcap"
    robot = start(["sim-robot", "--initial-pose", ROBOT_START, "--duration", "60"], domain)
    node = None
    marks: dict[str, Any] = {}
    try:
        time.sleep(1.0)
        node = start(node_args(log), domain)
        bus.wait(bus.tracking_for(2.0), 60, node)
        marks["first_bad"] = time.time()
        for kind in REFUSALS:
            bus.path_writer.write(malformed(kind, time.time()))
            end = time.monotonic() + 1.2
            bus.wait(lambda: time.monotonic() > end, 5, node)  # noqa: B023 - used at once
        end = time.monotonic() + 3.0
        bus.wait(lambda: time.monotonic() > end, 10, node)
        marks["sent"] = time.time()
        _, x, y, th = bus.poses[-1]
        # Ahead of the robot along its heading (it moves on while the node
        # blends), then a turn to the left: 0.5 m in all.
        c, s = math.cos(th), math.sin(th)
        points = [(x + 0.05 * c, y + 0.05 * s), (x + 0.35 * c, y + 0.35 * s), (x + 0.35 * c - 0.2 * s, y + 0.35 * s + 0.2 * c)]
        marks["points"] = points
        bus.volatile_path_writer.write(path_msg(points, [0.0, 0.0, 0.0]))
        end = time.monotonic() + 1.0
        bus.wait(lambda: time.monotonic() > end, 5, node)
        bus.volatile_path_writer.write(path_msg(points, [0.0, 0.0, 0.0]))  # a repeat: ignored, not restarted
        bus.wait(lambda: bool(bus.poses) and bus.poses[-1][0] > marks["sent"] + 8.0, 30, node)
    finally:
        rc, out, err = stop_all(node, robot)
    return Run(rc, out, err, read_log(log), bus, marks)


def test_b_malformed_paths_are_refused_logged_and_the_old_reference_kept(refusal_run: Run) -> None:
    r = refusal_run
    assert r.rc == 0, r.err
    # Each path once, though the node's two readers both take a transient-local one.
    assert f"reference paths: 1 accepted, {len(REFUSALS)} refused, 1 repeats ignored" in r.out
    lines = [line for line in r.err.splitlines() if "path refused" in line]
    events = [e["message"] for e in r.log["/event"] if e["message"].startswith("path refused")]
    assert len(lines) == len(events) == len(REFUSALS), (lines, events)
    for kind, words in REFUSALS.items():
        assert any(words in line for line in lines), (kind, lines)
        assert any(words in e for e in events), (kind, events)
    # From the first refusal to the good path: the lemniscate, to the core's
    # last digit in the log, and the robot on it.
    scenario = load_scenario(SCENARIO)
    window = [p for p in r.log["/pose"] if p["valid"] and r.marks["first_bad"] <= p["stamp"] < r.marks["sent"]]
    assert len(window) > 300  # about 4.8 s at 100 Hz
    ref = [e for e in r.log["/tracking_error"] if window[0]["t"] <= e["t"] <= window[-1]["t"]]
    assert (
        max(math.hypot(e["x_ref"] - reference_pose(scenario, e["t"])[0], e["y_ref"] - reference_pose(scenario, e["t"])[1]) for e in ref)
        < 1e-9
    )
    err = max(math.hypot(p["x"] - reference_pose(scenario, p["t"])[0], p["y"] - reference_pose(scenario, p["t"])[1]) for p in window)
    assert err < 0.01, f"{err * 1e3:.1f} mm off the lemniscate"


def test_path_with_zero_stamps_is_timed_by_the_node_and_ends_at_rest(refusal_run: Run) -> None:
    r, points, sent = refusal_run, refusal_run.marks["points"], refusal_run.marks["sent"]
    assert any(e["message"].startswith("path accepted: 3 poses (waypoints)") for e in r.log["/event"])
    # The reference reaches the last point and stays: 0.5 m at 0.15 m/s
    # (the default --path-speed) and 0.5 m/s² is 3.6 s from rest to rest.
    ref = [(e["t"], e["x_ref"], e["y_ref"]) for e in r.log["/tracking_error"]]
    at_end = [t for t, x, y in ref if math.hypot(x - points[-1][0], y - points[-1][1]) < 1e-6]
    start_t = next(e["t"] for e in r.log["/event"] if e["message"].startswith("path accepted: 3 poses"))
    assert at_end and at_end[-1] == ref[-1][0]
    assert 3.0 < at_end[0] - start_t < 5.5, at_end[0] - start_t
    # And the robot stops there.
    last = [p for p in r.bus.poses if p[0] > sent + 7.0]
    assert len(last) > 50
    assert max(math.hypot(x - points[-1][0], y - points[-1][1]) for _, x, y, _ in last) < 0.01
    assert math.hypot(last[-1][1] - last[0][1], last[-1][2] - last[0][2]) < 1e-3


# -- --reference ---------------------------------------------------------------

ARC_CSV = "t,x,y\n" + "".join(
    f"{0.25 * k:.2f},{0.4 + 0.3 * math.cos(0.3 * 0.25 * k)!r},{0.3 * math.sin(0.3 * 0.25 * k)!r}\n" for k in range(49)
)
"""A circle of radius 0.3 m about (0.4, 0) from the robot's start, 0.3 rad/s,
sampled every 0.25 s for 12 s: the circle kind below is the same path."""

ARC_TOML = """\
name = "ignored"
[robot]
initial_pose = [9.0, 9.0, 0.0]
[reference]
kind = "circle"
center = [0.4, 0.0]
radius = 0.3
rate = 0.3
phase = 0.0
"""


def arc(t: float) -> tuple[float, float]:
    return 0.4 + 0.3 * math.cos(0.3 * t), 0.3 * math.sin(0.3 * t)


def run_with_a_still_pose(args: list[str], domain: int, bus: Bus | None = None) -> tuple[int, str, str]:
    """The node with a pose published at 100 Hz from here (the robot at the
    reference's start, not moving) until it ends (give it ``--duration``)."""
    bus = bus or Bus(domain)
    # The pose never moves: the node's check that poses follow the commands is off.
    node = start(["node", "--scenario", str(SCENARIO), "--no-motion-check", *args], domain)
    try:
        deadline = time.monotonic() + 60
        while node.poll() is None and time.monotonic() < deadline:
            bus.pose_writer.write(pose_msg(time.time(), 0.7, 0.0, math.pi / 2))
            time.sleep(0.01)
    finally:
        node.send_signal(signal.SIGINT)
        rc, out, err = finish(node, 30)
    return rc, out, err


@pytest.mark.parametrize("kind", ["csv", "toml"])
def test_c_reference_file_replaces_the_scenarios_from_the_first_pose(tmp_path: Path, kind: str) -> None:
    ref = tmp_path / ("arc.csv" if kind == "csv" else "arc.toml")
    ref.write_text(ARC_CSV if kind == "csv" else ARC_TOML)
    log = tmp_path / "ref.mcap"
    rc, _, err = run_with_a_still_pose(["--reference", str(ref), "--duration", "3", "--log", str(log)], domain_for(f"ref-{kind}"))
    assert rc == 0, err
    rows = read_log(log)["/tracking_error"]
    assert len(rows) > 50 and rows[-1]["t"] > 1.0
    # The spline through the samples is the circle to well under a mm; the
    # circle kind is it exactly.
    tol = 1e-3 if kind == "csv" else 1e-9
    assert max(math.hypot(e["x_ref"] - arc(e["t"])[0], e["y_ref"] - arc(e["t"])[1]) for e in rows) < tol


def test_a_path_published_before_the_node_starts_still_arrives(tmp_path: Path) -> None:
    domain = domain_for("before")
    bus = Bus(domain)
    bus.path_writer.write(path_msg([(0.7, 0.0), (0.7, 0.3)], [0.0, 0.0]))
    log = tmp_path / "before.mcap"
    rc, out, err = run_with_a_still_pose(["--duration", "3", "--log", str(log)], domain, bus)
    assert rc == 0, err
    assert "reference paths: 1 accepted, 0 refused" in out
    # The reference left the lemniscate (x = 0.7 cos(pt), 0.63 m at 2.9 s)
    # for the segment up x = 0.7.
    rows = read_log(log)["/tracking_error"]
    assert rows[-1]["t"] > 2.0 and rows[-1]["x_ref"] == pytest.approx(0.7, abs=1e-9) and 0.1 < rows[-1]["y_ref"] <= 0.3 + 1e-9


def test_c_reference_file_kind_file_is_read_relative_to_the_toml(tmp_path: Path) -> None:
    (tmp_path / "arc.csv").write_text(ARC_CSV)
    (tmp_path / "ref.toml").write_text('[reference]\nkind = "file"\npath = "arc.csv"\n')
    log = tmp_path / "file.mcap"
    rc, _, err = run_with_a_still_pose(
        ["--reference", str(tmp_path / "ref.toml"), "--duration", "3", "--log", str(log)], domain_for("ref-file")
    )
    assert rc == 0, err
    rows = read_log(log)["/tracking_error"]
    assert len(rows) > 50
    assert max(math.hypot(e["x_ref"] - arc(e["t"])[0], e["y_ref"] - arc(e["t"])[1]) for e in rows) < 1e-3


def test_c_a_path_ending_between_control_periods_is_tracked_to_its_end_and_held(tmp_path: Path) -> None:
    # The arc, t = 0, 0.05, ..., 1.95 s. Before, the node refused it: the
    # duration fitted to it (1.83 s, whole 1 ms steps) was not a whole number
    # of the scenario's 0.02 s control periods. Now 1.82 s, and the node
    # follows the path to its last row and holds that point.
    ref = tmp_path / "short_arc.csv"
    ref.write_text("t,x,y\n" + "".join(f"{0.05 * k:.2f},{arc(0.05 * k)[0]!r},{arc(0.05 * k)[1]!r}\n" for k in range(40)))
    log = tmp_path / "end.mcap"
    rc, _, err = run_with_a_still_pose(["--reference", str(ref), "--duration", "3", "--log", str(log)], domain_for("ref-end"))
    assert rc == 0, err
    rows = read_log(log)["/tracking_error"]
    before = [e for e in rows if e["t"] <= 1.95]
    after = [e for e in rows if e["t"] >= 1.96]
    assert len(before) > 50 and len(after) > 10 and after[-1]["t"] > 2.2, (len(before), len(after))
    assert max(math.hypot(e["x_ref"] - arc(e["t"])[0], e["y_ref"] - arc(e["t"])[1]) for e in before) < 1e-3
    end = arc(1.95)
    assert max(math.hypot(e["x_ref"] - end[0], e["y_ref"] - end[1]) for e in after) < 1e-9


BAD_FILES = {
    "missing.csv": (None, "missing.csv: cannot read: No such file or directory"),
    # A CSV is read by the core, as the file kind (its messages: reference/samples.rs).
    "row.csv": ("t,x,y\n0,0.7,0\n1,0.7\n", "row.csv row 3: needs 3 columns t, x, y, not 2"),
    "order.csv": ("0,0.7,0\n1,0.7,0.1\n1,0.7,0.2\n", "order.csv row 3: t = 1 s does not increase (after 1 s)"),
    "short.csv": ("t,x,y\n0,0.7,0\n", "short.csv has 1 rows of samples; a path takes at least 6"),
    "nan.csv": ("0,0.7,0\n1,nan,0\n", 'nan.csv row 2: x = "nan" is not a finite number'),
    "bom.csv": ("\ufeff" + ARC_CSV, "bom.csv: starts with a UTF-8 byte-order mark"),
    "none.toml": ("[robot]\ninitial_pose = [0.0, 0.0, 0.0]\n", "none.toml: no [reference] table"),
    "broken.toml": ("[reference\n", "broken.toml: not valid TOML"),
    "radius.toml": ('[reference]\nkind = "circle"\ncenter = [0.0, 0.0]\nradius = -1.0\nrate = 0.3\n', "radius.toml: reference.radius"),
}


def test_c_a_bad_reference_file_exits_2_with_one_line(tmp_path: Path) -> None:
    procs = {}
    for name, (text, _) in BAD_FILES.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        procs[name] = start(
            ["node", "--scenario", str(SCENARIO), "--reference", str(tmp_path / name), "--duration", "1"], domain_for("bad")
        )
    for name, proc in procs.items():
        rc, _, err = finish(proc, 60)
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, (name, rc, err)
        assert lines[0].startswith("delaytrack: error: ") and BAD_FILES[name][1] in lines[0], (name, lines[0])


# -- how a path becomes a reference (no DDS) -------------------------------------


def clock(stamp: float) -> float:
    return stamp - 1000.0  # ROS time 1000 s is t = 0


def reference_from_path(path: msgs.Path, now: float, clock, delay: float, timing, frame: str = "") -> tuple[dict[str, Any], float]:
    """The node's reading of a path as it arrives: its CDR decoded
    (bounded), then turned into a reference table."""
    return reference_table(decode_path(path.serialize()), now, clock, delay, timing, frame)


TIMING = {"speed": 0.15}


def test_zero_stamps_give_waypoints_from_rest_h_after_arrival() -> None:
    ref, start_t = reference_from_path(path_msg([(0, 0), (1, 0), (1, 1)], [0, 0, 0]), 10.0, clock, H, TIMING, "world")
    assert start_t == pytest.approx(10.0 + H)
    assert ref == {"kind": "waypoints", "points": [[0, 0], [1, 0], [1, 1]], "speed": 0.15, "closed": False, "start": start_t}


def test_stamps_give_samples_effective_at_the_first_stamp_or_h_after_arrival() -> None:
    ref, start_t = reference_from_path(path_msg([(0, 0), (1, 0), (1, 1)], [1011.0, 1012.0, 1013.5]), 10.0, clock, H, TIMING)
    assert ref == {"kind": "samples", "t": [11.0, 12.0, 13.5], "x": [0, 1, 1], "y": [0, 0, 1]}
    assert start_t == 11.0
    # Partly past (or too soon for a command to act on): from arrival + h.
    _, start_t = reference_from_path(path_msg([(0, 0), (1, 0)], [1009.0, 1012.0]), 10.0, clock, H, TIMING)
    assert start_t == pytest.approx(10.0 + H)


@pytest.mark.parametrize("kind", [k for k in REFUSALS if k != "same point"])
def test_each_malformed_path_is_refused_with_its_reason(kind: str) -> None:
    with pytest.raises(PathRefused, match=REFUSALS[kind].replace("(", r"\(").replace(")", r"\)")):
        reference_from_path(malformed(kind, 1010.0), 10.0, clock, H, TIMING, "world")
    # An unnamed frame on either side is not checked.
    if kind == "other frame":
        reference_from_path(malformed(kind, 1010.0), 10.0, clock, H, TIMING, "")
