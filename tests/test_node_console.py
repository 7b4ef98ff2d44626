"""What the node says while it runs (docs/deploying.md, "The console"): a
status line once a second, and a loud warning, naming the topics it can
see, when no pose comes. With sim-robot over loopback DDS."""

from __future__ import annotations

import time

from delaytrack.ros.graph import did_you_mean, ros_name, ros_type
from test_ros import SCENARIO, domain_for, finish, start

ROBOT_START = "0.7,0.0,1.5707963267948966"


def test_names_are_read_as_ros_2_writes_them() -> None:
    assert ros_name("rt/vrpn_mocap/turtlebot3/pose") == "/vrpn_mocap/turtlebot3/pose" and ros_name("DCPSParticipant") is None
    assert ros_type("nav_msgs::msg::dds_::Odometry_") == "nav_msgs/msg/Odometry"
    hint = did_you_mean("/pose", "geometry_msgs/msg/PoseStamped", [("/odom", "nav_msgs/msg/Odometry")])
    assert hint.endswith("did you mean --pose-topic /odom with --pose-type odom?")


def test_a_wrong_pose_topic_is_warned_of_within_three_seconds_naming_the_one_that_exists() -> None:
    domain = domain_for("console")
    robot = start(["sim-robot", "--initial-pose", ROBOT_START, "--duration", "30"], domain)
    try:
        time.sleep(1.0)
        began = time.monotonic()
        node = start(["node", "--scenario", str(SCENARIO), "--pose-topic", "/wrong", "--duration", "3.5"], domain)
        rc, _, err = finish(node, 60)
        quiet = start(["node", "--scenario", str(SCENARIO), "--quiet", "--duration", "2.5"], domain)
        quiet_rc, _, quiet_err = finish(quiet, 60)
    finally:
        robot.terminate()
        finish(robot, 10)
    assert rc == 0 and quiet_rc == 0, err + quiet_err
    assert time.monotonic() - began < 60
    warnings = [line for line in err.splitlines() if "NO POSE" in line]
    # At 2 s, and kept up (every 2 s) while no pose comes.
    assert warnings and "on /wrong (geometry_msgs/msg/PoseStamped)" in warnings[0], err
    assert "did you mean --pose-topic /vrpn_mocap/turtlebot3/pose?" in warnings[0], err
    status = [line for line in err.splitlines() if " | poses " in line]
    assert len(status) >= 2 and status[0].startswith("delaytrack node: waiting for a pose on /wrong"), err
    # Quiet: no status line, and a node that tracks says nothing of a missing pose.
    assert not any(" | poses " in line for line in quiet_err.splitlines()), quiet_err
    assert "NO POSE" not in quiet_err
