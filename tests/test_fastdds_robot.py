"""Another DDS vendor on the wire: the node (Cyclone DDS, PyPI binding 11)
tracks a robot on eProsima Fast DDS 2.9, the DDS a Turtlebot3 on Humble or
Jazzy runs by default.

The robot is ``tests/fastdds_robot`` (C++ against Debian's libfastrtps,
built by ``make fastdds-robot``): a unicycle publishing PoseStamped at
100 Hz and obeying Twist 0.12 s after it arrives. It binds every interface,
so it and the node run only inside network namespaces of the test's own
(``unshare -n``, as tests/test_lab_configs.py runs the quickstart's Cyclone
files): each in one of its own, joined by a veth pair, as a robot and a PC
on one network with multicast or without, for the quickstart's files
(dds/lab-multicast.xml, lab-peers.xml, fastdds-peers.xml); both in one
holding only loopback for the secured runs of tests/test_security_dds.py.
"""

from __future__ import annotations

import csv
import math
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from delaytrack.scenario import load_scenario
from test_ros import SCENARIO, domain_for, read_log, rms_last

ROOT = Path(__file__).resolve().parent.parent
ROBOT = ROOT / "tests" / "fastdds_robot" / "build" / "fastdds_robot"
#: The robot's delay from a command's arrival to its effect, s: the
#: scenario's delay.input, so the node runs with no delay injected.
DELAY = 0.12
#: Node run length and the window its RMS is taken over (the last seconds).
RUN, WINDOW = 12.0, 6.0
#: The bound on that RMS, m. Measured over the last 6 s of 12 s on a shared
#: 2-core host: 2.51 to 3.50 mm against this robot across the link (15 runs
#: of the two tracking tests), 2.42 to 3.40 mm with both on one loopback (27
#: runs), as against the Cyclone sim-robot on one loopback (its
#: --network-delay 0.12 for the robot's delay: 2.79 to 3.08 mm, 5 runs); the
#: bound leaves room for that host's load.
BOUND = 0.006
#: Commands the node sent that the robot may not have received (see check_tracked).
LOST = 50

#: Cyclone on loopback with multicast: a plain configuration for the namespace.
CYCLONE_MULTICAST = (
    '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo" multicast="true"/>'
    "</Interfaces></General></Domain></CycloneDDS>"
)

# Not a skip: make test builds the robot first (make fastdds-robot).
assert ROBOT.exists(), f"{ROBOT} is missing; make fastdds-robot builds it"


@dataclass
class Loop:
    """What one run left: the exit status, the node's output, the robot's
    summary line, the node's log and the robot's CSV of its poses."""

    returncode: int
    node_stdout: str
    node_stderr: str
    robot_stdout: str
    log: Path
    poses_csv: Path

    def node_commands(self) -> int:
        m = re.search(r"delaytrack node: \d+ poses \(\d+ refused\), (\d+) commands", self.node_stdout)
        assert m, self.node_stdout
        return int(m.group(1))

    def robot_commands(self) -> int:
        m = re.search(r"fastdds robot: (\d+) commands received \((\d+) not finite, (\d+) queued at exit\)", self.robot_stdout)
        assert m, self.robot_stdout
        assert m.group(2) == m.group(3) == "0", self.robot_stdout  # every command finite and obeyed
        return int(m.group(1))

    def __str__(self) -> str:
        return f"exit {self.returncode}; node:\n{self.node_stdout}\n{self.node_stderr[-2000:]}\nrobot:\n{self.robot_stdout}"

    def rms(self) -> float:
        return rms_last(read_log(self.log), load_scenario(SCENARIO), WINDOW)


#: The two ends of the link between the robot's namespace and the node's.
ROBOT_ADDRESS, NODE_ADDRESS = "10.0.0.1", "10.0.0.2"
#: How long a namespace waits for the other, s.
SETUP_TIMEOUT = 10


def run_in_namespace(
    tmp: Path,
    domain: int,
    cyclone: str,
    robot_args: list[str],
    *,
    multicast: bool,
    link: bool = False,
    link_late: float = 0.0,
    node_args: tuple[str, ...] = (),
    env: dict[str, str] | None = None,
    run: float = RUN,
) -> Loop:
    """The robot (started first) and the node (this Python's) for ``run`` s
    on ``domain``, both in a network namespace holding only loopback, or
    with ``link`` each in a namespace of its own, joined by a veth pair
    (the robot at :data:`ROBOT_ADDRESS` on ``va``, the node at
    :data:`NODE_ADDRESS` on ``vb``) as two machines on one network; with
    multicast on that network or not. The robot starts once the link is
    up, or with ``link_late`` that many seconds before it comes up. The node's Cyclone configuration is
    the text ``cyclone``, its environment ``env`` (default this process's)."""
    config = tmp / "cyclone.xml"
    config.write_text(cyclone)
    log, poses, robot_out, ready = tmp / "run.mcap", tmp / "poses.csv", tmp / "robot.out", tmp / "ready"
    robot = [str(ROBOT), "--domain", str(domain), "--delay", str(DELAY), "--duration", str(run + 20), "--csv", str(poses), *robot_args]
    node = [sys.executable, "-m", "delaytrack.cli", "node", "--scenario", str(SCENARIO), "--duration", str(run), "--quiet"]
    node += ["--log", str(log), *node_args]
    q, mc = shlex.join, "on" if multicast else "off"
    tries = int(SETUP_TIMEOUT / 0.05)
    finish = [
        f"sleep {DELAY + 0.5}",  # the node's last commands obeyed
        "kill -INT $robot",
        "wait $robot",
        'robot_rc=$?; [ $robot_rc -eq 0 ] || { echo "robot exited $robot_rc" >&2; exit 3; }',
        "exit $rc",
    ]
    start_robot = [f"{q(robot)} >{shlex.quote(str(robot_out))} 2>&1 &", "robot=$!"]
    if not link:
        lines = ["set -e", "ip link set lo up", f"ip link set lo multicast {mc}", *start_robot, "sleep 1", "set +e", q(node), "rc=$?"]
    else:
        # The node's namespace says it exists (ready), waits for its end of
        # the link, then starts the node a second after the robot.
        inner = "\n".join(
            [
                "set -e",
                f"touch {shlex.quote(str(ready))}",
                f"i=0; until ip link show vb >/dev/null 2>&1; do sleep 0.05; i=$((i+1)); [ $i -lt {tries} ] || exit 4; done",
                "ip link set lo up",
                f"ip addr add {NODE_ADDRESS}/24 dev vb",
                f"ip link set vb multicast {mc}",
                f"sleep {link_late}",
                "ip link set vb up",
                "sleep 1",
                "set +e",
                f"exec {q(node)}",
            ]
        )
        lines = [
            "set -e",
            "ip link set lo up",
            f"unshare -n sh -c {shlex.quote(inner)} &",
            "node=$!",
            f"i=0; until [ -e {shlex.quote(str(ready))} ]; do sleep 0.05; i=$((i+1)); [ $i -lt {tries} ] || exit 4; done",
            "ip link add va type veth peer name vb",
            "ip link set vb netns $node",
            f"ip addr add {ROBOT_ADDRESS}/24 dev va",
            f"ip link set va multicast {mc}",
            "ip link set va up",
            # A robot starts on a network that is up: Fast DDS announces the
            # addresses of the interfaces running when its participant starts.
            *(
                []
                if link_late
                else [f"i=0; until ip link show va | grep -q LOWER_UP; do sleep 0.05; i=$((i+1)); [ $i -lt {tries} ] || exit 4; done"]
            ),
            *start_robot,
            "set +e",
            "wait $node",
            "rc=$?",
        ]
    script = "\n".join([*lines, *finish])
    environ = {**(os.environ if env is None else env), "CYCLONEDDS_URI": f"file://{config}", "ROS_DOMAIN_ID": str(domain)}
    p = subprocess.run(["unshare", "-n", "sh", "-c", script], env=environ, capture_output=True, text=True, timeout=run + 60)
    robot_stdout = robot_out.read_text() if robot_out.exists() else ""
    return Loop(p.returncode, p.stdout, p.stderr, robot_stdout, log, poses)


def check_tracked(loop: Loop) -> None:
    """The robot received the node's commands (all but LOST at most), the
    node heard the robot's own poses, and tracked it within BOUND."""
    assert loop.returncode == 0, str(loop)
    sent, received = loop.node_commands(), loop.robot_commands()
    # 50 Hz for 12 s once the first pose came: about 500 commands, reliable.
    # Measured: every one received in all runs but one of over 40, which
    # lost 19 of 575, the cause not seen (sent before the robot's reader
    # matched the node's writer, or the robot's process stalled past its
    # reader's history of 10, 0.2 s). So up to a second's worth (50) may be
    # missing.
    assert sent > 400 and sent - LOST <= received <= sent, (sent, received, str(loop))
    # Every pose the node logged is one the robot wrote (its stamp within
    # 0.1 ms: a wall-clock stamp as a double resolves 0.24 µs), to the digit.
    with loop.poses_csv.open() as f:
        rows = np.array([[float(r["stamp"]), float(r["x"]), float(r["y"])] for r in csv.DictReader(f)])
    logged = [p for p in read_log(loop.log)["/pose"] if p["valid"]]
    # 100 Hz for 12 s, less the half second the node takes to choose its source.
    assert len(logged) > 800, (len(logged), str(loop))
    for p in logged:
        i = int(np.argmin(np.abs(rows[:, 0] - p["stamp"])))
        stamp, x, y = rows[i]
        assert abs(stamp - p["stamp"]) < 1e-4, (p, stamp)
        assert math.isclose(p["x"], x, abs_tol=1e-8) and math.isclose(p["y"], y, abs_tol=1e-8), (p, x, y)
    rms = loop.rms()
    print(f"RMS over the last {WINDOW:g} s: {rms * 1e3:.3f} mm; {sent} commands sent, {received} received")
    assert rms < BOUND, f"RMS {rms * 1e3:.3f} mm\n{loop}"


def quickstart_files(tmp: Path) -> tuple[str, str, Path]:
    """The quickstart's dds/lab-multicast.xml and dds/lab-peers.xml for the
    node (interface vb, the robot at ROBOT_ADDRESS) and dds/fastdds-peers.xml
    for the robot (the node at NODE_ADDRESS), as the quickstart says to edit
    them."""
    multicast, peers = (ROOT / "dds" / "lab-multicast.xml").read_text(), (ROOT / "dds" / "lab-peers.xml").read_text()
    fastdds = (ROOT / "dds" / "fastdds-peers.xml").read_text()
    assert 'name="wlan0"' in multicast and 'name="wlan0"' in peers and "192.168.1.20" in peers and "192.168.1.10" in fastdds
    multicast = multicast.replace('name="wlan0"', 'name="vb"')
    peers = peers.replace('name="wlan0"', 'name="vb"').replace("192.168.1.20", ROBOT_ADDRESS)
    profile = tmp / "fastdds-peers.xml"
    profile.write_text(fastdds.replace("192.168.1.10", NODE_ADDRESS))
    return multicast, peers, profile


def test_the_node_tracks_a_fast_dds_robot_on_its_defaults(tmp_path: Path) -> None:
    # Multicast on the link: the robot's Fast DDS as a robot runs it (no
    # profile: multicast discovery, every interface), the node on the
    # quickstart's dds/lab-multicast.xml ("nothing changes on the robot").
    multicast, _, _ = quickstart_files(tmp_path)
    check_tracked(run_in_namespace(tmp_path, domain_for("fastdds-multicast"), multicast, [], multicast=True, link=True))


def test_the_quickstart_peers_files_discover_across_vendors(tmp_path: Path) -> None:
    # Multicast off: the robot on dds/fastdds-peers.xml, the node on dds/lab-peers.xml.
    _, peers, profile = quickstart_files(tmp_path)
    check_tracked(run_in_namespace(tmp_path, domain_for("fastdds-peers"), peers, ["--profile", str(profile)], multicast=False, link=True))


@pytest.mark.parametrize(("robot_file", "node_file"), [(False, False), (True, False), (False, True)])
def test_with_multicast_off_discovery_needs_a_peers_file_on_either_side(tmp_path: Path, robot_file: bool, node_file: bool) -> None:
    # Without either file nothing is found; each alone is enough (the other
    # side answers the participant that found it). Measured: 0 poses and 0
    # commands without; over 200 poses and commands in 6 s with either.
    _, peers, profile = quickstart_files(tmp_path)
    if not node_file:
        peers = re.sub(r"\s*<Peers>.*?</Peers>", "", peers, flags=re.S)
        assert "<Peer " not in peers
    domain = domain_for(f"fastdds-peers-{robot_file}-{node_file}")
    loop = run_in_namespace(tmp_path, domain, peers, ["--profile", str(profile)] if robot_file else [], multicast=False, link=True, run=6.0)
    m = re.search(r"delaytrack node: (\d+) poses \((\d+) refused\)", loop.node_stdout)
    assert m, str(loop)
    accepted, received = int(m.group(1)) - int(m.group(2)), loop.robot_commands()
    if robot_file or node_file:
        assert accepted > 200 and received > 100, str(loop)
    else:
        assert accepted == 0 and received == 0, str(loop)


def test_a_fast_dds_robot_started_before_its_link_is_up_is_not_found(tmp_path: Path) -> None:
    # Fast DDS 2.9 announces the addresses of the interfaces up when its
    # participant starts: started 2 s before the link came up, the robot
    # (on the quickstart's peers files, multicast off) is never found.
    _, peers, profile = quickstart_files(tmp_path)
    domain = domain_for("fastdds-late-link")
    loop = run_in_namespace(tmp_path, domain, peers, ["--profile", str(profile)], multicast=False, link=True, link_late=2.0, run=6.0)
    assert "delaytrack node: 0 poses" in loop.node_stdout and loop.robot_commands() == 0, str(loop)
