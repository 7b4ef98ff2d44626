"""The node in the ROS 2 graph (delaytrack.ros.discovery): the type hashes
of REP-2016 against rosbags' own computation, and ros_discovery_info read
by independent readers of each distribution's layout, over loopback DDS."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_typestore

from delaytrack.logs.msgdefs import OWN_TEXT
from delaytrack.ros.type_hash import EXTRA_TEXT, rihs01
from test_ros import SCENARIO, domain_for, env, finish, start

READER = Path(__file__).with_name("graph_reader.py")


@pytest.mark.parametrize("type_name", sorted([*OWN_TEXT, *EXTRA_TEXT]))
def test_type_hashes_are_rosbags_hashes(type_name: str) -> None:
    # rosbags (hash_rihs01) implements REP-2016 independently, from its own
    # copy of ROS 2 Jazzy's message definitions.
    assert rihs01(type_name) == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(type_name)


def read_graph(domain: int, distro: str, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(READER), distro, str(seconds)], env=env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


@pytest.mark.parametrize("distro", ["jazzy", "humble"])
def test_the_node_is_in_the_graph_of_its_distribution_only(distro: str) -> None:
    domain = domain_for(f"graph-{distro}")
    robot = start(["sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "30"], domain)
    try:
        time.sleep(0.5)
        node = start(["node", "--scenario", str(SCENARIO), "--ros-distro", distro, "--quiet", "--duration", "6"], domain)
        time.sleep(1.0)
        readers = {d: read_graph(domain, d, 3.0) for d in ("jazzy", "humble")}
        seen = {}
        for d, proc in readers.items():
            out, err = proc.communicate(timeout=60)
            assert proc.returncode == 0, err
            seen[d] = json.loads(out)
        rc, _, err = finish(node, 60)
    finally:
        robot.terminate()
        finish(robot, 10)
    assert rc == 0, err
    other = "humble" if distro == "jazzy" else "jazzy"
    mine = [n for n in seen[distro]["nodes"] if n["name"] == "delaytrack"]
    assert mine and mine[0]["namespace"] == "/", seen
    # The other layout's reader never matches the node's writer.
    assert not [n for n in seen[other]["nodes"] if n["name"] == "delaytrack"], seen
    node_info = mine[0]
    length = 16 if distro == "jazzy" else 24
    assert all(len(bytes.fromhex(g)) == length for g in [node_info["participant"], *node_info["writers"], *node_info["readers"]])
    # The real /cmd_vel writer, as DDS discovery names it, is among the node's writers.
    gids = {g[:32] for g in node_info["writers"]}
    cmd = [w for w in seen[distro]["cmd_writers"] if w[:24] == node_info["participant"][:24]]
    assert cmd and cmd[0] in gids, (cmd, gids)
    # cmd_vel, the reference path, the predicted pose, the delay estimate, and for followers ~/command and ~/input_delay.
    assert len(node_info["writers"]) == 6 and len(node_info["readers"]) == 3
    # Its type hash from Iron on (ros2 topic info -v shows it); none in Humble.
    twist = f"typehash={rihs01('geometry_msgs/msg/Twist')};"
    assert seen[distro]["cmd_user_data"] == ([twist] if distro == "jazzy" else [""]), seen[distro]["cmd_user_data"]
