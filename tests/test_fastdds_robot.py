"""Another DDS vendor on the wire: the node (Cyclone DDS, PyPI binding 11)
tracks a robot on eProsima Fast DDS 2.9, the DDS a Turtlebot3 on Humble or
Jazzy runs by default.

The robot is ``tests/fastdds_robot`` (C++ against Debian's libfastrtps,
built by ``make fastdds-robot``): a unicycle publishing PoseStamped at
100 Hz and obeying Twist 0.12 s after it arrives. It binds every interface,
so it and the node run only inside a network namespace of the test's own
(``unshare -n``: loopback alone), as tests/test_lab_configs.py runs the
quickstart's Cyclone files.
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

from delaytrack.scenario import load_scenario
from test_ros import SCENARIO, domain_for, read_log, rms_last

ROOT = Path(__file__).resolve().parent.parent
ROBOT = ROOT / "tests" / "fastdds_robot" / "build" / "fastdds_robot"
#: The robot's delay from a command's arrival to its effect, s: the
#: scenario's delay.input, so the node runs with no delay injected.
DELAY = 0.12
#: Node run length and the window its RMS is taken over (the last seconds).
RUN, WINDOW = 12.0, 6.0
#: The bound on that RMS, m. Measured over the last 6 s of 12 s: 2.42 to
#: 3.40 mm against this robot (27 runs of the two tests on a shared 2-core
#: host), as against the Cyclone sim-robot in the same loop (its
#: --network-delay 0.12 for the robot's delay: 2.79 to 3.08 mm, 5 runs); the
#: bound leaves room for that host's load.
BOUND = 0.006

#: Cyclone on loopback with multicast: a plain configuration for the namespace.
CYCLONE_MULTICAST = (
    '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo" multicast="true"/>'
    "</Interfaces></General></Domain></CycloneDDS>"
)

# Not a skip: make test builds the robot first (make fastdds-robot).
assert ROBOT.exists(), f"{ROBOT} is missing; make fastdds-robot builds it"


@dataclass
class Loop:
    """What one run in the namespace left: the node's stdout, the robot's
    summary line and the node's log."""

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


def run_in_namespace(
    tmp: Path,
    domain: int,
    cyclone: str,
    robot_args: list[str],
    *,
    multicast: bool,
    node_args: tuple[str, ...] = (),
    env: dict[str, str] | None = None,
    run: float = RUN,
) -> Loop:
    """The robot (started first) and the node (this Python's) for ``run`` s
    on ``domain`` in a network namespace holding only loopback (with
    multicast on it or not); the node's Cyclone configuration is the text
    ``cyclone``, its environment ``env`` (default this process's)."""
    config = tmp / "cyclone.xml"
    config.write_text(cyclone)
    log, poses, robot_out = tmp / "run.mcap", tmp / "poses.csv", tmp / "robot.out"
    robot = [str(ROBOT), "--domain", str(domain), "--delay", str(DELAY), "--duration", str(run + 20), "--csv", str(poses), *robot_args]
    node = [sys.executable, "-m", "delaytrack.cli", "node", "--scenario", str(SCENARIO), "--duration", str(run), "--quiet"]
    node += ["--log", str(log), *node_args]
    q = shlex.join
    script = "\n".join(
        [
            "set -e",
            "ip link set lo up",
            "ip link set lo multicast " + ("on" if multicast else "off"),
            f"{q(robot)} >{shlex.quote(str(robot_out))} 2>&1 &",
            "robot=$!",
            "sleep 1",
            "set +e",
            q(node),
            "rc=$?",
            f"sleep {DELAY + 0.5}",  # the node's last commands obeyed
            "kill -INT $robot",
            "wait $robot",
            'robot_rc=$?; [ $robot_rc -eq 0 ] || { echo "robot exited $robot_rc" >&2; exit 3; }',
            "exit $rc",
        ]
    )
    environ = {**(os.environ if env is None else env), "CYCLONEDDS_URI": f"file://{config}", "ROS_DOMAIN_ID": str(domain)}
    p = subprocess.run(["unshare", "-n", "sh", "-c", script], env=environ, capture_output=True, text=True, timeout=run + 60)
    robot_stdout = robot_out.read_text() if robot_out.exists() else ""
    return Loop(p.returncode, p.stdout, p.stderr, robot_stdout, log, poses)


def check_tracked(loop: Loop) -> None:
    """The robot obeyed every command the node sent, the node heard the
    robot's own poses, and tracked it within BOUND."""
    assert loop.returncode == 0, str(loop)
    sent, received = loop.node_commands(), loop.robot_commands()
    # 50 Hz for 12 s once the first pose came: about 500 commands, all
    # delivered (reliable); at most the last one still in flight at exit.
    assert sent > 400 and sent - 1 <= received <= sent, (sent, received, str(loop))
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


def test_the_node_tracks_a_fast_dds_robot(tmp_path: Path) -> None:
    # Both on their defaults but the interface: Fast DDS as a robot runs it
    # (no profile: multicast discovery, every interface), Cyclone on lo with
    # multicast.
    check_tracked(run_in_namespace(tmp_path, domain_for("fastdds-multicast"), CYCLONE_MULTICAST, [], multicast=True))


def test_the_quickstart_peers_files_discover_across_vendors(tmp_path: Path) -> None:
    # Multicast off: the robot on dds/fastdds-peers.xml, the node on
    # dds/lab-peers.xml, their addresses and interface set to loopback.
    fastdds = (ROOT / "dds" / "fastdds-peers.xml").read_text()
    assert "192.168.1.10" in fastdds
    profile = tmp_path / "fastdds-peers.xml"
    profile.write_text(fastdds.replace("192.168.1.10", "127.0.0.1"))
    cyclone = (ROOT / "dds" / "lab-peers.xml").read_text()
    assert 'name="wlan0"' in cyclone and "192.168.1.20" in cyclone
    cyclone = cyclone.replace('name="wlan0"', 'name="lo"').replace("192.168.1.20", "127.0.0.1")
    check_tracked(run_in_namespace(tmp_path, domain_for("fastdds-peers"), cyclone, ["--profile", str(profile)], multicast=False))
