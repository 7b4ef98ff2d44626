"""A third DDS vendor on the wire: the node (Cyclone DDS, PyPI binding 11)
tracks a robot on Dust DDS 0.16, whose writers carry XTypes type
information that Cyclone cannot resolve (it asks by type lookup and gets no
answer). The node's default, other vendors' type information ignored
(delaytrack.ros.topics.ignore_foreign_type_information, docs/deploying.md
"Other DDS vendors"), is what makes them match.

The robot is ``tests/dustdds_robot`` (Rust, its own Cargo project, built by
``make dustdds-robot``): a unicycle publishing PoseStamped at 100 Hz and
obeying Twist 0.12 s after it arrives. Dust DDS binds every interface and
announces its participant by multicast only, so it and the node run only
inside a network namespace of the test's own (``unshare -n``: loopback
alone, multicast on it), the node on the tests' loopback file with
multicast discovery allowed, as tests/test_lab_configs.py runs the
quickstart's files.
"""

from __future__ import annotations

import csv
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delaytrack.ros import topics
from delaytrack.scenario import load_scenario
from test_ros import SCENARIO, domain_for, read_log, rms_last

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = ROOT / "dds" / "loopback.xml"
ROBOT = ROOT / "tests" / "dustdds_robot" / "target" / "release" / "dustdds-robot"
#: The robot's delay from a command's arrival to its effect, s: the
#: scenario's delay.input, so the node runs with no delay injected.
DELAY = 0.12
#: Node run length and the window its RMS is taken over (the last seconds).
RUN, WINDOW = 12.0, 6.0
#: The bound on that RMS, m. Measured over the last 6 s of 12 s against this
#: robot: 2.75 to 3.34 mm (7 runs of the first test on a shared 2-core host
#: under a load of 5 to 6, ``pytest -s -k tracks_a_dust``); the bound leaves
#: room for that host's load.
BOUND = 0.006
#: The tests' loopback file and multicast discovery allowed (Dust DDS sends
#: its participant's announcements to 239.255.0.1 only): discovery only,
#: nothing about types.
MULTICAST = "<CycloneDDS><Domain><General><AllowMulticast>spdp</AllowMulticast></General></Domain></CycloneDDS>"
#: A user's configuration that says otherwise: type information ignored
#: from no vendor (the element empty), so the node keeps Cyclone's own
#: assignability check for every writer.
NO_IGNORE = "<CycloneDDS><Domain><Compatibility><IgnoreTypeInformation></IgnoreTypeInformation></Compatibility></Domain></CycloneDDS>"

# Not a skip: make test builds the robot first (make dustdds-robot).
assert ROBOT.exists(), f"{ROBOT} is missing; make dustdds-robot builds it"

SUMMARY = re.compile(
    r"dustdds-robot: (\d+) commands received \((\d+) not finite\).*; (\d+) poses published; "
    r"pose writer matched (\d+) readers, command reader matched (\d+) writers"
)


@dataclass
class Loop:
    """What one run in the namespace left: the node's stdout, the robot's
    summary line, the node's log and the robot's poses."""

    node_stdout: str
    robot_stdout: str
    log: Path
    poses_csv: Path

    def node_counts(self) -> tuple[int, int]:
        """Poses the node took (refused ones included), commands it sent."""
        m = re.search(r"delaytrack node: (\d+) poses \(\d+ refused\), (\d+) commands", self.node_stdout)
        assert m, self.node_stdout
        return int(m.group(1)), int(m.group(2))

    def robot(self) -> dict[str, int]:
        m = SUMMARY.search(self.robot_stdout)
        assert m, self.robot_stdout
        keys = ("received", "nonfinite", "published", "writer_matched", "reader_matched")
        return dict(zip(keys, map(int, m.groups()), strict=True))


def run_in_namespace(tmp: Path, name: str, uri: str, robot_args: list[str], run: float = RUN) -> Loop:
    """The robot (started first) and the node for ``run`` s in a network
    namespace holding only loopback, multicast on; the node's
    ``CYCLONEDDS_URI`` is ``uri``."""
    domain = domain_for(name)
    log, poses, robot_out = tmp / "run.mcap", tmp / "poses.csv", tmp / "robot.out"
    robot = [str(ROBOT), "--domain", str(domain), "--delay", str(DELAY), "--duration", str(run + 30), "--poses", str(poses), *robot_args]
    node = [sys.executable, "-m", "delaytrack.cli", "node", "--scenario", str(SCENARIO), "--duration", str(run), "--quiet"]
    node += ["--log", str(log)]
    q = shlex.join
    script = "\n".join(
        [
            "set -e",
            "ip link set lo up",
            "ip link set lo multicast on",
            f"{q(robot)} >{shlex.quote(str(robot_out))} 2>&1 &",
            "robot=$!",
            "sleep 0.5",
            "set +e",
            q(node),
            "rc=$?",
            "kill -INT $robot",
            "wait $robot",
            'robot_rc=$?; [ $robot_rc -eq 0 ] || { echo "robot exited $robot_rc" >&2; exit 3; }',
            "exit $rc",
        ]
    )
    env = {**os.environ, "CYCLONEDDS_URI": uri, "ROS_DOMAIN_ID": str(domain)}
    p = subprocess.run(["unshare", "-n", "sh", "-c", script], env=env, capture_output=True, text=True, timeout=run + 60)
    robot_stdout = robot_out.read_text() if robot_out.exists() else ""
    assert p.returncode == 0, f"exit {p.returncode}: {p.stderr}\nrobot: {robot_stdout}"
    return Loop(p.stdout, robot_stdout, log, poses)


def plain_uri(*extra: str) -> str:
    return ",".join([f"file://{LOOPBACK}", MULTICAST, *extra])


def test_the_node_tracks_a_dust_dds_robot_on_its_default_configuration(tmp_path: Path) -> None:
    loop = run_in_namespace(tmp_path, "dustdds-default", plain_uri(), [])
    _, sent = loop.node_counts()
    robot = loop.robot()
    # 50 Hz for 12 s once the first pose came: about 550 commands, all
    # delivered (reliable); at most the last one still in flight at exit.
    assert sent > 400 and sent - 1 <= robot["received"] <= sent, (sent, robot, loop.node_stdout)
    assert robot["nonfinite"] == 0 and robot["writer_matched"] == 1 and robot["reader_matched"] == 1, robot
    # Every pose the node logged is one the robot wrote, to the digit.
    with loop.poses_csv.open() as f:
        rows = list(csv.DictReader(f))
    stamp = np.array([float(r["t"]) for r in rows])
    xy = np.array([(float(r["x"]), float(r["y"])) for r in rows])
    logged = [p for p in read_log(loop.log)["/pose"] if p["valid"]]
    assert len(logged) > 800, len(logged)
    for p in logged:
        i = int(np.argmin(np.abs(stamp - float(p["stamp"]))))
        assert abs(stamp[i] - float(p["stamp"])) < 1e-6, p
        assert np.allclose((p["x"], p["y"]), xy[i], atol=1e-8), (p, xy[i])
    rms = rms_last(read_log(loop.log), load_scenario(SCENARIO), WINDOW)
    print(f"RMS over the last {WINDOW:g} s: {rms * 1e3:.3f} mm; {sent} commands sent, {robot['received']} received")
    assert rms < BOUND, f"RMS {rms * 1e3:.3f} mm"


def test_without_the_default_the_dust_dds_writer_stays_unmatched(tmp_path: Path) -> None:
    # The user's configuration says otherwise (no vendor's type information
    # ignored): the node adds nothing, and Cyclone's assignability check
    # leaves the robot's writer and reader unmatched on its side.
    loop = run_in_namespace(tmp_path, "dustdds-no-ignore", plain_uri(NO_IGNORE), [], run=5.0)
    poses, _ = loop.node_counts()
    robot = loop.robot()
    print(f"{poses} poses in, {robot['received']} commands received; the robot: {robot}")
    assert poses == 0 and robot["received"] == 0, (loop.node_stdout, robot)
    # Discovery itself worked: Dust DDS, which ignores the node's type
    # information, matched the node's reader and writer on its side.
    assert robot["published"] > 300 and robot["writer_matched"] == 1 and robot["reader_matched"] == 1, robot


def test_the_type_information_is_what_keeps_them_apart(tmp_path: Path) -> None:
    # The same configuration, the robot sending no type information (Dust
    # DDS's enable_type_information off): Cyclone falls back to the type
    # names and matches, so the type information alone was in the way.
    loop = run_in_namespace(tmp_path, "dustdds-no-typeinfo", plain_uri(NO_IGNORE), ["--type-information", "off"], run=5.0)
    poses, sent = loop.node_counts()
    robot = loop.robot()
    print(f"{poses} poses in, {sent} commands sent, {robot['received']} received")
    assert poses > 200 and sent > 100 and sent - 1 <= robot["received"] <= sent, (loop.node_stdout, robot)


# -- the default itself, without DDS ------------------------------------------


def test_the_default_is_added_once_after_the_users_configuration(monkeypatch) -> None:
    monkeypatch.setenv("CYCLONEDDS_URI", f"file://{LOOPBACK}")
    assert topics.ignore_foreign_type_information()
    uri = os.environ["CYCLONEDDS_URI"]
    first, fragment = uri.split(",", 1)
    assert first == f"file://{LOOPBACK}"
    vendors = re.search(r"<IgnoreTypeInformation>([^<]*)</IgnoreTypeInformation>", fragment)
    assert vendors and "<Compatibility>" in fragment
    listed = vendors.group(1).split(",")
    # Every vendor id Cyclone can list (1.2 to 1.32) but its own, 1.16; Dust DDS is 1.20.
    assert listed == [f"1.{n}" for n in range(2, 33) if n != 16] and "1.20" in listed and "1.16" not in listed
    # A second node in the process adds nothing more.
    assert not topics.ignore_foreign_type_information()
    assert os.environ["CYCLONEDDS_URI"] == uri


def test_a_users_own_setting_stands(monkeypatch, tmp_path: Path) -> None:
    own = tmp_path / "own.xml"
    own.write_text(
        "<CycloneDDS><Domain><Compatibility><ignoretypeinformation>1.15</ignoretypeinformation></Compatibility></Domain></CycloneDDS>"
    )
    commented = tmp_path / "commented.xml"
    commented.write_text("<CycloneDDS><!-- <IgnoreTypeInformation>1.20</IgnoreTypeInformation> --></CycloneDDS>")
    for uri in (f"file://{own}", f"{own}", f"file://{LOOPBACK},{NO_IGNORE}", f"file://{LOOPBACK},file://{own}"):
        monkeypatch.setenv("CYCLONEDDS_URI", uri)
        assert not topics.ignore_foreign_type_information(), uri
        assert os.environ["CYCLONEDDS_URI"] == uri
    # A commented-out element, or a file that cannot be read, says nothing.
    for uri in (f"file://{commented}", f"file://{tmp_path / 'missing.xml'}", ""):
        monkeypatch.setenv("CYCLONEDDS_URI", uri)
        assert topics.ignore_foreign_type_information(), uri
        assert os.environ["CYCLONEDDS_URI"].endswith("</CycloneDDS>")


def start_participant(uri: str, add_default: bool) -> subprocess.CompletedProcess[str]:
    """A Cyclone participant started in a process of its own on ``uri``
    (the node's default added first, or not); its stdout and stderr."""
    code = "\n".join(
        [
            "import os",
            "from delaytrack.ros import topics",
            f"assert topics.ignore_foreign_type_information() is {add_default}",
            "from cyclonedds.domain import DomainParticipant",
            "DomainParticipant(int(os.environ['ROS_DOMAIN_ID']))",
            "print('started')",
        ]
    )
    env = {**os.environ, "CYCLONEDDS_URI": uri, "ROS_DOMAIN_ID": str(domain_for("dust-config"))}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)


def test_the_wheels_cyclone_knows_the_element_and_starts_with_it() -> None:
    # Cyclone refuses a configuration with an element it does not know (an
    # error on stderr and no participant: what Cyclone 0.10 does with this
    # one), so a participant that starts without a word on stderr is the C
    # library's own acceptance of the default.
    assert topics._library_knows("IgnoreTypeInformation")
    p = start_participant(f"file://{LOOPBACK}", True)
    assert p.returncode == 0 and p.stdout == "started\n" and p.stderr == "", (p.stdout, p.stderr)
    # For contrast, the same fragment with a name Cyclone does not know.
    unknown = "<CycloneDDS><Domain><Compatibility><IgnoreTypeInfo_>1.20</IgnoreTypeInfo_></Compatibility></Domain></CycloneDDS>"
    p = start_participant(f"file://{LOOPBACK},{unknown}", True)
    assert p.returncode != 0 and "IgnoreTypeInfo_: unknown element" in p.stderr, (p.stdout, p.stderr)
