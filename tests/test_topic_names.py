"""ROS 2 topic names: checked as ROS 2 checks them, on the command line
before any DDS participant exists (a bad name is one line and exit 2, not a
DDS exception)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from delaytrack.ros.names import TopicNameError, ros_topic_name
from delaytrack.ros.topics import dds_topic_name

SCENARIO = str(Path(__file__).resolve().parent.parent / "scenarios" / "turtlebot3.toml")


@pytest.mark.parametrize(
    ("given", "name"),
    [
        ("/cmd_vel", "/cmd_vel"),
        ("cmd_vel", "/cmd_vel"),  # relative: this node's namespace is the root
        ("/vrpn_mocap/turtlebot3/pose", "/vrpn_mocap/turtlebot3/pose"),
        ("/_private/a1_b2", "/_private/a1_b2"),
    ],
)
def test_valid_names_are_made_absolute(given: str, name: str) -> None:
    assert ros_topic_name(given) == name
    assert dds_topic_name(given) == "rt" + name


@pytest.mark.parametrize(
    ("given", "rule"),
    [
        ("", "empty"),
        ("/", "names no topic"),
        ("bad topic", "only letters, digits"),
        ("/odom\n", "only letters, digits"),
        ("/pösé", "only letters, digits"),
        ("/a//b", "'//'"),
        ("/cmd_vel/", "end with '/'"),
        ("9abc", "start with a digit"),
        ("/robot/2/pose", "start with a digit"),
        ("~/pose", "substitutions"),
        ("/{node}/pose", "substitutions"),
    ],
)
def test_names_ros_2_refuses_are_refused_with_the_rule(given: str, rule: str) -> None:
    with pytest.raises(TopicNameError, match=rule):
        ros_topic_name(given)
    with pytest.raises(TopicNameError):
        dds_topic_name(given)


@pytest.mark.parametrize(
    "args",
    [
        ["node", "--scenario", SCENARIO, "--pose-topic", "bad topic"],
        ["node", "--scenario", SCENARIO, "--cmd-topic", ""],
        ["sim-robot", "--odom-topic", "/a//b"],
        ["sim-robot", "--cmd-topic", "9cmd"],
        ["plot", "missing.mcap", "--out", "figs", "--pose-topic", "~/pose"],
    ],
)
def test_a_bad_topic_option_is_one_line_and_exit_2(args: list[str], tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "delaytrack.cli", *args], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "invalid ROS topic name" in lines[0], p.stderr
