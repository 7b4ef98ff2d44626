"""The ROS 2 side over loopback DDS: messages, the node and the simulated
robot as separate processes, safety stops and the flight log.

Every participant here runs with CYCLONEDDS_URI pointing at the project's
loopback-only configuration (dds/loopback.xml), on a domain of its own.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dds_domains import domain_for

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = ROOT / "dds" / "loopback.xml"
os.environ["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"

from delaytrack.logs.logdata import flight_rows, load_run  # noqa: E402
from delaytrack.ros import msgs  # noqa: E402
from delaytrack.ros.sim_robot import truncate_command  # noqa: E402
from delaytrack.ros.topics import dds_topic_name  # noqa: E402
from delaytrack.scenario import load_scenario  # noqa: E402


def read_log(path):
    """The node's log (a rosbag2 MCAP) in the old flight log's channels
    (delaytrack.logs.logdata.flight_rows: t on the node's reference clock)."""
    return flight_rows(load_run(path))


SCENARIO = ROOT / "scenarios" / "turtlebot3.toml"
EXE = [sys.executable, "-m", "delaytrack.cli"]


def env(domain: int) -> dict[str, str]:
    e = dict(os.environ)
    e["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"
    e["ROS_DOMAIN_ID"] = str(domain)
    return e


def test_topic_names_are_mangled_as_ros2_does():
    assert dds_topic_name("/cmd_vel") == "rt/cmd_vel"
    assert dds_topic_name("/vrpn_mocap/turtlebot3/pose") == "rt/vrpn_mocap/turtlebot3/pose"
    assert msgs.Twist.__idl_typename__ == "geometry_msgs::msg::dds_::Twist_"
    assert msgs.Odometry.__idl_typename__ == "nav_msgs::msg::dds_::Odometry_"


def test_pose_stamped_is_plain_little_endian_cdr():
    # Written out by hand from the CDR rules: encapsulation CDR_LE (00 01 00 00);
    # stamp sec = 12 (int32), nanosec = 5e8 (uint32); frame_id "" = length 1
    # and its NUL; padding to 8; then 7 float64 (position 0, orientation w = 1).
    m = msgs.PoseStamped(header=msgs.Header(stamp=msgs.Time.from_seconds(12.5)))
    expected = bytes.fromhex("000100000c0000000065cd1d0100000000000000") + bytes(8 * 6) + bytes.fromhex("000000000000f03f")
    assert m.serialize() == expected


def test_quaternion_yaw_round_trip():
    for yaw in (-3.0, -0.5, 0.0, 1.2, 3.1):
        assert msgs.yaw_from_quaternion(msgs.quaternion_from_yaw(yaw)) == pytest.approx(yaw, abs=1e-12)


def test_waffle_pi_truncation_and_limits():
    # turtlebot3_node sends int32(v*100), int32(w*100): truncation toward 0.
    assert truncate_command(0.1234, -0.5678) == (0.12, -0.56)
    assert truncate_command(0.5, 3.0) == (0.26, 1.82)
    assert truncate_command(-0.5, -3.0) == (-0.26, -1.82)
    assert truncate_command(0.009, -0.009) == (0.0, 0.0)


def reference_pose(scenario, t: float) -> tuple[float, float, float]:
    """The lemniscate's desired pose at t (docs/numerics.md, "Reference and
    preview"), computed here independently of the core."""
    A, B, p = scenario.reference.A, scenario.reference.B, scenario.reference.p
    dx, dy = -A * p * math.sin(p * t), 2 * B * p * math.cos(2 * p * t)
    return A * math.cos(p * t), B * math.sin(2 * p * t), math.atan2(dy, dx)


def rms_last(log: dict, scenario, seconds: float) -> float:
    poses = [p for p in log["/pose"] if p["valid"]]
    t = np.array([p["t"] for p in poses])
    err = [math.hypot(p["x"] - r[0], p["y"] - r[1]) for p, r in zip(poses, (reference_pose(scenario, p["t"]) for p in poses), strict=True)]
    err = np.array(err)
    window = t >= t[-1] - seconds
    return float(np.sqrt(np.mean(err[window] ** 2)))


def start(args: list[str], domain: int) -> subprocess.Popen:
    return subprocess.Popen([*EXE, *args], env=env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen, timeout: float) -> tuple[int, str, str]:
    """Waits for a process started by `start`, reading its pipes as it goes
    (a child blocked on a full pipe never exits); one that outlives
    `timeout` is killed and the test fails with what it printed."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"{proc.args[len(EXE) :]} still running after {timeout} s; stdout: {out!r}; stderr: {err!r}") from None
    return proc.returncode, out, err


def test_lemniscate_over_dds_converges_and_the_log_holds_every_command(clean_lemniscate_run):
    # The run (conftest.clean_lemniscate_run): 31 s of the node at 50 Hz
    # with 0.12 s injected, sim-robot from (0.7, 0, π/2).
    node = clean_lemniscate_run
    assert node.rc == 0, node.err
    data = node.log
    scenario = load_scenario(SCENARIO)
    rms = rms_last(data, scenario, 10.0)
    # Measured 1.4 mm here (two runs: 1.46, 1.35), with the tracker sending
    # commands onto the robot's 0.01 grid and feeding its chain the grid
    # value; 2.1 mm when only the sending was rounded, 18 mm when the robot's
    # int32(v·100) truncation biased every command toward zero. Pinned at
    # 1 cm, with room for a loaded machine's timing.
    assert rms < 0.01, f"RMS over the last 10 s: {rms * 1e3:.1f} mm"
    assert len([p for p in data["/pose"] if p["valid"]]) > 2000  # 100 Hz for 30 s
    # Every command sent is in the log: the node's own count matches.
    sent = int(node.out.split(" commands")[0].rsplit(" ", 1)[-1])
    assert len(data["/cmd_vel"]) == sent > 1400
    assert data["/cmd_vel"][-1]["reason"] == "shutdown" and data["/cmd_vel"][-1]["v"] == 0.0


def test_pose_stream_stopped_gives_zero_command_within_two_timeouts(tmp_path):
    domain = domain_for("stop")
    log = tmp_path / "stop.mcap"
    robot = start(["sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "4"], domain)
    node = start(["node", "--scenario", str(SCENARIO), "--rate", "50", "--duration", "7", "--log", str(log)], domain)
    rc, _, err = finish(node, 60)
    finish(robot, 30)
    assert rc == 0, err
    data = read_log(log)
    last_pose = max(p["t"] for p in data["/pose"] if p["valid"])
    stops = [c for c in data["/cmd_vel"] if c["reason"].startswith("no pose")]
    assert stops, "no safety stop was published"
    assert stops[0]["t"] - last_pose <= 2 * 0.2
    assert stops[0]["v"] == 0.0 and stops[0]["omega"] == 0.0
    # And nothing but zero after it.
    after = [c for c in data["/cmd_vel"] if c["t"] >= stops[0]["t"]]
    assert all(c["v"] == 0.0 and c["omega"] == 0.0 for c in after)
    # The log says why: the node's own timeout, or the tracker's, which runs
    # from the pose's capture and so may come a few ms first (a stop is
    # logged once, not again when its cause changes within a second).
    assert any(m.startswith(("stop: no pose", "stop: the tracker accepted no pose")) for m in (e["message"] for e in data["/event"]))


def test_sigterm_stops_the_robot_and_closes_the_log(tmp_path):
    domain = domain_for("sigterm")
    log = tmp_path / "term.mcap"
    robot = start(["sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "20"], domain)
    node = start(["node", "--scenario", str(SCENARIO), "--log", str(log)], domain)
    # The node opens its log just before it takes SIGTERM over; wait for
    # that (a loaded machine starts Python slowly), then let it track.
    deadline = time.monotonic() + 60
    while not log.exists() and time.monotonic() < deadline and node.poll() is None:
        time.sleep(0.1)
    time.sleep(3.0)
    node.send_signal(signal.SIGTERM)
    rc, _, err = finish(node, 30)
    assert rc == 0, err
    robot.send_signal(signal.SIGINT)
    finish(robot, 10)
    data = read_log(log)
    assert data["/cmd_vel"][-1]["reason"] == "shutdown" and data["/cmd_vel"][-1]["v"] == 0.0
    assert data["/event"][-1]["message"] == "shutdown"
    assert any(c["reason"] == "track" and c["v"] != 0.0 for c in data["/cmd_vel"])


def test_plot_draws_the_figures_from_a_log_cut_short(tmp_path):
    # A log whose writer never finished (the process was killed): flushed
    # messages are still read, and `delaytrack plot` draws from them.
    # An old JSON flight log (plot still reads them).
    from delaytrack.logs.log import FlightLog

    log = FlightLog(tmp_path / "cut.mcap")
    for k in range(50):
        t = 0.02 * k
        log.write("/pose", t=t, stamp=t, x=0.7, y=0.01 * k, theta=1.57, valid=True)
        log.write("/cmd_vel", t=t, v=0.1, omega=0.0, reason="track")
        log.write("/tracking_error", t=t, e1=0.0, e2=0.0, e3=0.0, x_ref=0.7, y_ref=0.01 * k, theta_ref=1.57)
    log.flush()  # no close(): no summary, no footer
    cut = tmp_path / "copy.mcap"
    cut.write_bytes((tmp_path / "cut.mcap").read_bytes())
    assert len(read_log(cut)["/cmd_vel"]) == 50
    p = subprocess.run([*EXE, "plot", str(cut), "--out", str(tmp_path / "fig")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    for name in ("xy.png", "tracking_errors.png", "commands.png"):
        assert (tmp_path / "fig" / name).read_bytes()[:4] == b"\x89PNG"


def test_read_log_refuses_a_file_that_is_not_mcap(tmp_path):
    # A cut-short tail is tolerated (above); a file that never was MCAP is
    # an error naming it, not an empty log.
    from delaytrack.logs.log import FlightLog, LogError, read_log

    bad = tmp_path / "garbage.mcap"
    for data in (b"garbage\n", b"", b"\x89MCA", b"\x89MCAP0\r\n" + b"x" * 40):
        bad.write_bytes(data)
        with pytest.raises(LogError, match="garbage.mcap: not an MCAP file"):
            read_log(bad)
    assert issubclass(LogError, ValueError)
    # Magic and header alone (killed before any message): an empty log.
    log = FlightLog(tmp_path / "empty.mcap")
    log.flush()
    assert read_log(tmp_path / "empty.mcap") == {topic: [] for topic in ("/pose", "/cmd_vel", "/prediction", "/tracking_error", "/event")}
    log.close()


def test_mujoco_sim_robot_obeys_cmd_vel(tmp_path):
    # The MuJoCo robot on the same topics: a node drives it and it moves.
    domain = domain_for("mujoco")
    log = tmp_path / "mj.mcap"
    robot = start(["sim-robot", "--plant", "mujoco", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "15"], domain)
    try:
        time.sleep(1.0)
        node = subprocess.run(
            [*EXE, "node", "--scenario", str(SCENARIO), "--duration", "6", "--log", str(log)],
            env=env(domain),
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        robot.send_signal(signal.SIGINT)
        finish(robot, 10)
    assert node.returncode == 0, node.stderr
    poses = [p for p in read_log(log)["/pose"] if p["valid"]]
    assert len(poses) > 300
    moved = math.hypot(poses[-1]["x"] - poses[0]["x"], poses[-1]["y"] - poses[0]["y"])
    # The reference moves at about 0.126 m/s; after 6 s the robot is ~0.5 m on.
    assert 0.3 < moved < 1.0, moved
