"""Platoons in the node over loopback DDS: namespaces, the options a
follower is refused, a three-robot column in one sim-robot process, and a
followed robot whose stream goes stale (docs/platoon.md, "In the node").

Every participant runs with CYCLONEDDS_URI at dds/loopback.xml, on a domain
of its own per test and process (tests/test_ros.py's domain_for).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dds_domains import domain_for

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = ROOT / "dds" / "loopback.xml"
os.environ["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"

from delaytrack.logs.logdata import flight_rows, load_run  # noqa: E402
from delaytrack.ros import msgs  # noqa: E402
from delaytrack.ros import platoon_truth as pt  # noqa: E402
from delaytrack.ros.column_run import ColumnRobot, delayed_scenario, run_column  # noqa: E402
from delaytrack.ros.names import TopicNameError  # noqa: E402
from delaytrack.ros.namespace import NamespaceError, check_namespace, expand_topic  # noqa: E402

SCENARIO = ROOT / "scenarios" / "turtlebot3.toml"
EXE = [sys.executable, "-m", "delaytrack.cli"]
HALF_PI = "1.5707963267948966"


def env(domain: int) -> dict[str, str]:
    e = dict(os.environ)
    e["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"
    e["ROS_DOMAIN_ID"] = str(domain)
    return e


def scenario(directory: Path, delay: float) -> Path:
    """scenarios/turtlebot3.toml with input delay ``delay`` (s)."""
    return delayed_scenario(SCENARIO, directory, delay)


@pytest.mark.parametrize(
    ("name", "namespace", "full"),
    [
        ("cmd_vel", "/", "/cmd_vel"),
        ("cmd_vel", "/r1", "/r1/cmd_vel"),
        ("/cmd_vel", "/r1", "/cmd_vel"),  # absolute: not put in the namespace
        ("vrpn_mocap/turtlebot3/pose", "/lab/r1", "/lab/r1/vrpn_mocap/turtlebot3/pose"),
        ("~/reference", "/", "/delaytrack/reference"),  # private: under the node's name
        ("~/reference", "/r1", "/r1/delaytrack/reference"),
        ("~", "/r1", "/r1/delaytrack"),
        ("{node}/x", "/r1", "/r1/delaytrack/x"),
        ("{ns}/x", "/r1", "/r1/x"),
    ],
)
def test_topic_names_expand_as_ros_2_expands_them(name: str, namespace: str, full: str) -> None:
    assert expand_topic(name, namespace) == full


@pytest.mark.parametrize(
    ("text", "rule"),
    [("", "empty"), ("r-1", "only letters"), ("/a//b", "'//'"), ("/a/", "end with"), ("/1a", "digit"), ("a" * 250, "characters")],
)
def test_bad_namespaces_are_refused_with_the_rule(text: str, rule: str) -> None:
    with pytest.raises(NamespaceError, match=rule):
        check_namespace(text)
    assert check_namespace("r1") == check_namespace("/r1") == "/r1"


@pytest.mark.parametrize(("name", "rule"), [("a/~", "'~'"), ("~x", "'~'"), ("{robot}/x", "unknown substitution"), ("x{", "outside")])
def test_bad_private_and_substituted_names_are_refused(name: str, rule: str) -> None:
    with pytest.raises(TopicNameError, match=rule):
        expand_topic(name, "/r1")


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--namespace", "9r"], "--namespace '9r'"),
        (["--namespace", "r1", "--follow", "r1", "--time-gap", "1"], "follow itself"),
        (
            ["--namespace", "r1", "--follow", "r0", "--time-gap", "0.1"],
            "--time-gap 0.1 s is shorter than this robot's input delay h = 0.12 s",
        ),
        (["--namespace", "r1", "--follow", "r0", "--time-gap", "nan"], "--time-gap"),
        (["--namespace", "r1", "--follow", "r0", "--time-gap", "-1"], "must not be negative"),
        (["--namespace", "r1", "--follow", "r0", "--time-gap", "1", "--offset", "inf"], "--offset"),
        (["--namespace", "r1", "--follow", "r0"], "needs --time-gap"),
        (["--time-gap", "1"], "need --follow"),
        (["--follow", "r0", "--time-gap", "1", "--pose-topic", "/mocap/pose"], "--follow-pose-topic"),
    ],
)
def test_bad_follow_options_are_one_line_and_exit_2(args: list[str], says: str) -> None:
    p = subprocess.run([*EXE, "node", "--scenario", str(SCENARIO), *args], capture_output=True, text=True, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and says in lines[0], p.stderr


def test_a_bad_robot_of_a_fleet_is_one_line_and_exit_2() -> None:
    for args in (
        ["--robot", "r0,0.1,0,0"],
        ["--robot", "r0,-1,0,0,0"],
        ["--robot", "r0,0,0,0,0", "--robot", "r0,0,1,0,0"],
        ["--truth", "t.csv"],
    ):
        p = subprocess.run([*EXE, "sim-robot", *args], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, (args, p.stderr)


def test_a_column_of_three_tracks_within_5_mm_and_keeps_its_spacing(tmp_path: Path) -> None:
    """/r0 on the lemniscate, /r1 follows /r0, /r2 follows /r1 offset 5 cm to
    the left; delays 0.12, 0.2 and 0.1 s in one sim-robot process; τ = 3.5 s:
    the lemniscate's slowest 0.074 m/s gives a chord of 0.254 m over 3.5 s
    (numpy over the path's 40 s; 0.219 m at 3 s)."""
    domain = domain_for("column")
    tau, d, duration = 3.5, 0.05, 32.0
    robots = [
        ColumnRobot("r0", 0.12, f"0.7,0,{HALF_PI}"),
        ColumnRobot("r1", 0.2, f"0.7,-0.25,{HALF_PI}", "r0"),
        ColumnRobot("r2", 0.1, f"0.65,-0.5,{HALF_PI}", "r1", d),
    ]
    run = run_column(tmp_path, robots, lambda h: scenario(tmp_path, h), duration, tau, env(domain))
    true = pt.read_truth(run.truth)
    end = min(t.t[-1] for t in true.values())
    # From 10 s after the leader's start (its path then reaches the followers,
    # 3.5 s on); tracking over its last 10 s.
    since, last = run.leader_started + 10.0, (run.leader_ended - 10.0, run.leader_ended)
    follows = {r.name: (r.follows, r.offset) for r in robots if r.follows is not None}
    for name, (followed, offset) in follows.items():
        me, f = true["/" + name], true["/" + followed]
        tracking = pt.tracking_against_exact(me, f, tau, offset, *last)
        deployed, heading = pt.deployed_against_exact(run.logs[name], f, tau, offset, since, end)
        gap = pt.spacing(me, f, since, end)
        # The follower's summary says what it took in.
        assert f"following /{followed}" in run.summaries[name]
        assert tracking.count > 900 and tracking.rms < 0.005, (name, str(tracking))
        # Measured 0.026-0.040 mm RMS, 0.08-0.10 mm max, three runs (bench/platoon_deployed.py, docs/platoon.md).
        assert deployed.count > 500 and deployed.rms < 1e-4 and heading < 0.01, (name, str(deployed), heading)
        assert gap > 0.2, (name, gap)


def _leader_pose(writer, x: float, theta: float = 0.0) -> None:
    header = msgs.Header(stamp=msgs.Time.from_seconds(time.time()), frame_id="world")
    pose = msgs.Pose(position=msgs.Point(x=x, y=0.0), orientation=msgs.quaternion_from_yaw(theta))
    writer.write(msgs.PoseStamped(header=header, pose=pose))


def test_a_stale_followed_robot_stops_the_follower_and_its_return_resumes_it(tmp_path: Path, monkeypatch) -> None:
    """The test is the followed robot /lead (its poses only, 100 Hz, moving
    at 0.05 m/s along x): 4 s of poses, 1 s of none, 3 s again. The
    follower /f (h = 0.12 s, τ = 1 s, no commands of /lead: its reference
    reaches the newest pose) stops with zero velocity within the pose
    timeout of the last pose, and tracks again soon after the first."""
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from delaytrack.ros.topics import SENSOR_QOS, dds_topic_name

    domain = domain_for("stale")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    log = tmp_path / "f.mcap"
    robot = subprocess.Popen([*EXE, "sim-robot", "--robot", "f,0.12,0,0,0", "--duration", "20"], env=env(domain))
    node = subprocess.Popen(
        [*EXE, "node", "--scenario", str(SCENARIO), "--namespace", "f", "--follow", "lead", "--time-gap", "1", "--duration", "13"]
        + ["--log", str(log), "--quiet"],
        env=env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, dds_topic_name("/lead/vrpn_mocap/turtlebot3/pose"), msgs.PoseStamped), qos=SENSOR_QOS)
    try:
        time.sleep(3.0)  # the node up and reading
        begun = time.time()
        marks = {}
        for phase, (length, on) in enumerate(((4.0, True), (1.0, False), (3.0, True))):
            end = time.time() + length
            while time.time() < end:
                if on:
                    _leader_pose(writer, 0.05 * (time.time() - begun))
                    marks.setdefault(f"first{phase}", time.time())
                    marks[f"last{phase}"] = time.time()
                time.sleep(0.01)
        out, err = node.communicate(timeout=60)
    finally:
        if node.poll() is None:
            node.kill()
        robot.send_signal(signal.SIGINT)
        robot.communicate(timeout=30)
    assert node.returncode == 0, err[-2000:]
    run = load_run(log)
    rows = flight_rows(run)
    wall0 = run.origin or 0.0  # the log time of a command, s since the epoch, less the origin
    cmds = [(c["t"] + wall0, c["reason"], c["v"], c["omega"]) for c in rows["/cmd_vel"]]
    stale = [c for c in cmds if c[1].startswith("followed robot /lead: no pose for 0.2 s")]
    assert stale, sorted({c[1] for c in cmds})
    stop_after = stale[0][0] - marks["last0"]
    assert stale[0][2] == 0.0 and stale[0][3] == 0.0
    tracked_again = [c for c in cmds if c[0] > marks["first2"] and c[1] == "track"]
    assert tracked_again, sorted({c[1] for c in cmds})
    resume_after = tracked_again[0][0] - marks["first2"]
    print(f"stale: zero {stop_after:.3f} s after the last pose; tracking {resume_after:.3f} s after the stream's return")
    # The pose timeout (0.2 s) and a tick or two (20 ms each); the resume:
    # RESUME_TICKS good ticks after a reference built (every 0.1 s) from the new poses.
    assert 0.15 < stop_after < 0.35, stop_after
    assert 0.0 < resume_after < 0.6, resume_after
    assert any(m["message"].startswith("stop: followed robot /lead: no pose") for m in rows["/event"])
    assert math.isfinite(stop_after)
