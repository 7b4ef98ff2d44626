"""Authenticated DDS on the secure stack (``make test-secure``): the node and
the sim-robot in their own enclaves of an SROS2 keystore, and the
participants that must be refused.

These run under ``.venv-secure`` (Debian's Cyclone DDS 0.10.2 with the DDS
Security plugins, the Python binding 0.10.2 built against it), which
``make install-secure`` makes; the neighbour without security and the
wire check use ``.venv``'s PyPI binding 11. ``tests/conftest.py`` collects
this file only with ``DELAYTRACK_SECURE_TESTS=1`` (set by ``make
test-secure``). Every participant runs with CYCLONEDDS_URI pointing at the
project's loopback-only configuration (dds/loopback.xml), on a domain of
its own, but the Fast DDS robot (tests/fastdds_robot), which binds every
interface, and the node beside it: they run in a network namespace of their
own, holding only loopback; every process here is bounded in time.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import test_fastdds_robot as fastdds
from delaytrack import keystore
from delaytrack.ros import security
from delaytrack.scenario import load_scenario
from test_ros import EXE, SCENARIO, domain_for, env, finish, read_log, rms_last

ROOT = Path(__file__).resolve().parent.parent
PEERS = [str(ROOT / "tests" / "security_peers.py")]
#: The PyPI binding 11 (make install): a neighbour without security plugins.
PY11 = str(ROOT / ".venv" / "bin" / "python")
START = "0.7,0.0,1.5707963267948966"
#: Node run length, s, and the window its RMS is taken over (the last seconds).
#: The RMS of one run of this loop (about 3 mm) moves from run to run with
#: the node's ticks against the robot's 100 Hz steps and the 0.01 grid of its
#: commands: two runs side by side differed by 0.01 to 0.9 mm on this 2-core
#: host (22 pairs), one after the other by 0.04 to 0.39 mm (6 pairs, a flood
#: beside the second); a longer run, a longer window or a faster node does not
#: narrow it (20 s and 10 s; 100 Hz). So a comparison runs the two loops in
#: turn, twice each, A B B A (:func:`run_alone`), and compares their means.
RUN, WINDOW = 12.0, 6.0
#: The comparisons' bound on the mean RMS, m (the issue's "within 0.5 mm").
SAME_RMS = 0.0005

# Not a skip: this file is collected only for the secure stack, and must fail loudly elsewhere.
assert security.has_plugins(), f"{sys.executable}: this Cyclone DDS has no security plugins; run make test-secure"
assert Path(PY11).exists(), f"{PY11} is missing; make install makes it"


def lab(root: Path, domain: int) -> Path:
    """A keystore for ``domain`` with the node's and the sim-robot's enclaves."""
    keystore.create_keystore(root, domain=domain)
    keystore.create_enclave(root, "/delaytrack/node", keystore.node_grants(), domain=domain)
    keystore.create_enclave(root, "/delaytrack/sim_robot", keystore.robot_grants(), domain=domain)
    return root


def secured(domain: int, store: Path | None, enclave: str | None = None) -> dict[str, str]:
    """The test's environment for ``domain``: SROS2's variables for
    ``store`` (Enforce) or none of them."""
    e = env(domain)
    for var in (security.ENABLE, security.STRATEGY, security.KEYSTORE, security.ENCLAVE_OVERRIDE):
        e.pop(var, None)
    if store is not None:
        e.update({security.ENABLE: "true", security.STRATEGY: "Enforce", security.KEYSTORE: str(store)})
        if enclave is not None:
            e[security.ENCLAVE_OVERRIDE] = enclave
    return e


def peer(python: str, args: list[str], environ: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([python, *PEERS, *args], env=environ, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def peer_report(proc: subprocess.Popen, timeout: float) -> tuple[dict, str]:
    rc, out, err = finish(proc, timeout)
    assert rc == 0 and out.strip(), f"peer failed ({rc}): {err}"
    return json.loads(out.strip().splitlines()[-1]), err


class Run:
    """A sim-robot and the node on one domain (secured with ``store``, or
    not), as tests/test_ros.py starts them: the robot first, the node with
    0.12 s of delay injected, logging for RUN s."""

    def __init__(self, tmp: Path, domain: int, store: Path | None):
        self.log = tmp / f"run{domain}.mcap"
        self.domain, self.store = domain, store
        robot_args = ["sim-robot", "--initial-pose", START, "--duration", str(RUN + 5)]
        node_args = ["node", "--scenario", str(SCENARIO), "--rate", "50", "--inject-delay", "0.12", "--duration", str(RUN)]
        node_args += ["--log", str(self.log)]
        if store is not None:
            robot_args += ["--security-enclave", "/delaytrack/sim_robot"]
            node_args += ["--security-enclave", "/delaytrack/node"]
        self._node_args = node_args
        self.robot = subprocess.Popen(
            [*EXE, *robot_args], env=secured(domain, store), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.node: subprocess.Popen | None = None
        self.neighbour: dict | None = None

    def start_node(self) -> None:
        self.node = subprocess.Popen(
            [*EXE, *self._node_args], env=secured(self.domain, self.store), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )

    def finish(self) -> tuple[str, str]:
        """(node's stdout, robot's stdout) once both have ended."""
        assert self.node is not None
        rc, out, err = finish(self.node, RUN + 40)
        self.robot.send_signal(signal.SIGINT)
        rrc, rout, rerr = finish(self.robot, 15)
        assert rc == 0, f"node: {err}"
        assert rrc == 0, f"sim-robot: {rerr}"
        self.stdout, self.robot_stdout = out, rout
        return out, rout

    def rms(self) -> float:
        return rms_last(read_log(self.log), load_scenario(SCENARIO), WINDOW)


def run_alone(tmp: Path, name: str, store_for: Callable[[Path, int], Path | None], beside: Callable[[int], Any] = lambda d: None) -> Run:
    """One run of the loop, with no other at once, on a domain of its own
    (``name``'s), with the keystore ``store_for(dir, domain)`` makes (None:
    unsecured), and ``beside(domain)`` (a flood, say) started before its node,
    its report kept as ``run.neighbour``."""
    domain = domain_for(name)
    run = Run(tmp, domain, store_for(tmp / f"ks_{name}", domain))
    neighbour = beside(domain)
    time.sleep(1.0)
    run.start_node()
    run.finish()
    run.neighbour = None if neighbour is None else peer_report(neighbour, 30)[0]
    return run


def mean_rms(runs: list[Run]) -> float:
    return sum(r.rms() for r in runs) / len(runs)


def summary(stdout: str) -> dict[str, int]:
    """The counts of the node's summary that say what it took in."""
    found = {}
    for key, pattern in (
        ("poses", r"delaytrack node: (\d+) poses"),
        ("paths_accepted", r"reference paths: (\d+) accepted"),
        ("paths_refused", r"reference paths: \d+ accepted, (\d+) refused"),
        ("foreign_writers", r"(\d+) foreign writers"),
        ("cmd_publishers", r"other command publishers (\d+)"),
    ):
        m = re.search(pattern, stdout)
        assert m, f"no {key} in the node's summary: {stdout}"
        found[key] = int(m.group(1))
    return found


def robot_commands(stdout: str) -> int:
    m = re.search(r"delaytrack sim-robot: (\d+) commands", stdout)
    assert m, stdout
    return int(m.group(1))


def test_cyclone_010_and_11_exchange_poses_on_the_wire():
    # Unsecured: the secure stack's 0.10.2 and make install's 11, both ways,
    # 40 poses each, 20 ms apart (best effort on loopback).
    e = secured(domain_for("wire"), None)
    old = peer(sys.executable, ["exchange", "5", "40"], e)
    new = peer(PY11, ["exchange", "5", "40"], e)
    old_report, _ = peer_report(old, 30)
    new_report, _ = peer_report(new, 30)
    assert old_report["written"] == new_report["written"] == 40
    assert old_report["received"] >= 38 and new_report["received"] >= 38, (old_report, new_report)


def test_two_secure_participants_exchange_and_the_pypi_wheel_is_refused(tmp_path):
    domain = domain_for("secure-pair")
    store = lab(tmp_path / "ks", domain)
    keystore.create_enclave(store, "/peer_a", domain=domain)
    keystore.create_enclave(store, "/peer_b", domain=domain)
    a = peer(sys.executable, ["exchange", "5", "40"], secured(domain, store, "/peer_a"))
    b = peer(sys.executable, ["exchange", "5", "40"], secured(domain, store, "/peer_b"))
    plain = peer(PY11, ["exchange", "5", "40"], secured(domain, None))
    ra, _ = peer_report(a, 30)
    rb, _ = peer_report(b, 30)
    rp, _ = peer_report(plain, 30)
    # Measured 40 of 40 each way between the secure pair; 0 to and from the wheel.
    assert ra["received"] >= 38 and rb["received"] >= 38, (ra, rb)
    assert ra["received"] <= 40 and rb["received"] <= 40, (ra, rb)  # nothing of the unsecured writer's 40
    assert rp["written"] == 40 and rp["received"] == 0, rp


def test_an_authenticated_robot_is_tracked_as_an_unsecured_one(tmp_path):
    # In turn, plain, secured, secured, plain: a drift of the host over the
    # four cancels in the means.
    plain, secure = [run_alone(tmp_path, "plain-track-0", lambda d, domain: None)], []
    secure += [run_alone(tmp_path, f"secure-track-{k}", lab) for k in range(2)]
    plain.append(run_alone(tmp_path, "plain-track-1", lambda d, domain: None))
    rms_plain, rms_secure = mean_rms(plain), mean_rms(secure)
    print(f"mean RMS over the last {WINDOW:g} s: secured {rms_secure * 1e3:.3f} mm, unsecured {rms_plain * 1e3:.3f} mm")
    assert rms_secure < 0.01 and rms_plain < 0.01, (rms_plain, rms_secure)
    assert abs(rms_secure - rms_plain) < SAME_RMS, f"RMS secured {rms_secure * 1e3:.3f} mm, unsecured {rms_plain * 1e3:.3f} mm"
    for run in secure:
        s = summary(run.stdout)
        assert s["poses"] > 0.8 * 100 * RUN, s  # the robot publishes at 100 Hz


def test_an_unauthenticated_flood_of_poses_paths_and_cmd_vel_changes_nothing(tmp_path):
    # The neighbour: the PyPI wheel, no security, on the node's topics at 1 kHz each, from before the node starts.
    def flood(domain: int) -> subprocess.Popen:
        return peer(PY11, ["flood", str(RUN + 3), "1000"], secured(domain, None))

    # In turn, clean, flooded, flooded, clean (as above).
    clean, flooded = [run_alone(tmp_path, "clean-0", lab)], []
    flooded += [run_alone(tmp_path, f"flood-{k}", lab, beside=flood) for k in range(2)]
    clean.append(run_alone(tmp_path, "clean-1", lab))
    for run, quiet in zip(flooded, clean, strict=True):
        report = run.neighbour
        assert report is not None and report["opened"] and not report.get("refused"), report
        assert min(report["written"].values()) > 0.8 * 1000 * (RUN + 3), report  # it did flood
        assert report["received"] == {"cmd_vel": 0, "predicted_pose": 0}, report  # and heard nothing of the node
        s = summary(run.stdout)
        assert s["foreign_writers"] == 0 and s["paths_accepted"] == 0 and s["paths_refused"] == 0 and s["cmd_publishers"] == 0, s
        # The robot obeyed the node alone (the flood's 15,000 turns never reached it).
        assert robot_commands(run.robot_stdout) <= robot_commands(quiet.robot_stdout) + 100
    rms_clean, rms_flood = mean_rms(clean), mean_rms(flooded)
    print(f"mean RMS over the last {WINDOW:g} s: flooded {rms_flood * 1e3:.3f} mm, clean {rms_clean * 1e3:.3f} mm")
    assert abs(rms_flood - rms_clean) < SAME_RMS, f"RMS flooded {rms_flood * 1e3:.3f} mm, clean {rms_clean * 1e3:.3f} mm"


def intruder_run(tmp_path: Path, store: Path, domain: int, intruder_env: dict[str, str]) -> tuple[dict, str, dict, float]:
    """A secured robot and node on ``domain`` with an intruder flooding at
    200 Hz from the start: (its report, its stderr, the node's counts, the RMS)."""
    run = Run(tmp_path, domain, store)
    intruder = peer(sys.executable, ["flood", str(RUN + 3), "200"], intruder_env)
    time.sleep(1.0)
    run.start_node()
    out, _ = run.finish()
    report, err = peer_report(intruder, 30)
    return report, err, summary(out), run.rms()


def test_a_participant_with_a_certificate_of_another_ca_is_refused(tmp_path):
    domain = domain_for("other-ca")
    store = lab(tmp_path / "lab", domain)
    # A keystore of its own: valid, signed by its own CA, granting everything.
    other = keystore.create_keystore(tmp_path / "other", domain=domain)
    keystore.create_enclave(other, "/delaytrack/node", domain=domain)  # even the node's name
    report, _, s, rms = intruder_run(tmp_path, store, domain, secured(domain, other, "/delaytrack/node"))
    assert report["opened"] and not report.get("refused"), report  # its own stack accepted it
    assert min(report["written"].values()) > 0.8 * 200 * (RUN + 3), report
    assert report["received"] == {"cmd_vel": 0, "predicted_pose": 0}, report
    assert s["foreign_writers"] == 0 and s["paths_accepted"] == 0 and s["paths_refused"] == 0 and s["cmd_publishers"] == 0, s
    assert rms < 0.01


def test_a_participant_whose_permissions_do_not_grant_the_pose_topic_is_not_heard(tmp_path):
    domain = domain_for("no-pose-grant")
    store = lab(tmp_path / "lab", domain)
    # Authenticated by the lab's CA, but granted the robot's odometry only.
    keystore.create_enclave(store, "/odometry", keystore.custom_grants(["/odom"], ["/cmd_vel"]), domain=domain)
    report, _, s, rms = intruder_run(tmp_path, store, domain, secured(domain, store, "/odometry"))
    assert report["opened"], report
    # Its own access control refuses the topics it has no grant for (Cyclone
    # checks a topic against the permissions when it is made) and the writer
    # it may not have on the one it may read.
    refused = report.get("refused", {})
    assert set(refused) == {"pose topic", "path topic", "predicted pose topic", "cmd_vel writer"}, refused
    assert all("NOT_ALLOWED_BY_SECURITY" in why for why in refused.values()), refused
    assert report["written"] == {"pose": 0, "path": 0, "cmd_vel": 0}
    assert s["foreign_writers"] == 0 and s["paths_accepted"] == 0 and s["cmd_publishers"] == 0, s
    assert rms < 0.01


def test_a_participant_with_an_expired_certificate_is_refused(tmp_path):
    domain = domain_for("expired")
    store = lab(tmp_path / "lab", domain)
    start = datetime.datetime.now(datetime.UTC) - datetime.timedelta(days=30)
    keystore.create_enclave(store, "/expired", domain=domain, not_before=start, days=10)
    e = secured(domain, store, "/expired")
    # delaytrack's own check names the certificate before Cyclone sees it ...
    checked, _ = peer_report(peer(sys.executable, ["flood", "1", "200"], e), 30)
    assert not checked["opened"] and "cert.pem expired on" in checked["error"], checked
    # ... and Cyclone's authentication refuses it too when handed it as it is.
    report, err, s, rms = intruder_run(tmp_path, store, domain, {**e, "SECURITY_PEER_UNCHECKED": "1"})
    assert not report["opened"] and "certificate has expired" in err, (report, err)
    assert s["foreign_writers"] == 0 and s["paths_accepted"] == 0 and s["cmd_publishers"] == 0, s
    assert rms < 0.01


@pytest.mark.parametrize("strategy", ["Enforce", "Permissive"])
def test_the_secure_node_refuses_or_warns_without_its_enclave(tmp_path, strategy):
    domain = domain_for(f"no-enclave-{strategy}")
    store = lab(tmp_path / "lab", domain)
    e = {**secured(domain, store), security.STRATEGY: strategy}
    r = subprocess.run(
        [*EXE, "node", "--scenario", str(SCENARIO), "--duration", "1", "--security-enclave", "/robot2"],
        env=e,
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = [line for line in r.stderr.splitlines() if "security" in line]
    assert len(lines) == 1 and "enclaves/robot2 does not exist" in lines[0], r.stderr
    assert r.returncode == (2 if strategy == "Enforce" else 0), r.stderr


def participant_key(enclave: str) -> bytes:
    """The first 6 bytes of the GUID prefix a secured participant of
    ``enclave`` takes (DDS Security 1.1, 9.3.3, as Cyclone and Fast DDS
    derive it): the top bit set, then the first 47 bits of the SHA-256 of
    its certificate's subject name (``CN=<enclave>``, DER)."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    digest = hashlib.sha256(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, enclave)]).public_bytes()).digest()
    return (1 << 47 | int.from_bytes(digest[:6], "big") >> 1).to_bytes(6, "big")


def fastdds_run(tmp: Path, domain: int, store: Path, robot_enclave: str, run: float) -> fastdds.Loop:
    """The Fast DDS robot (tests/fastdds_robot) in ``robot_enclave``
    (the sim-robot's grants) and the secured node in ``/delaytrack/node``,
    in a network namespace of their own (tests/test_fastdds_robot.py)."""
    keystore.create_enclave(store, robot_enclave, keystore.robot_grants(), domain=domain)
    robot_dir = store / keystore.ENCLAVES / robot_enclave.lstrip("/")
    return fastdds.run_in_namespace(
        tmp,
        domain,
        fastdds.CYCLONE_MULTICAST,
        ["--security-enclave", str(robot_dir)],
        multicast=True,
        node_args=("--security-enclave", "/delaytrack/node"),
        env=secured(domain, store),
        run=run,
    )


def test_a_fast_dds_robot_with_dds_security_is_tracked(tmp_path):
    # Fast DDS 2.9's builtin plugins (PKI-DH, Access-Permissions,
    # AES-GCM-GMAC) with the keystore's files, as rmw_fastrtps sets them,
    # against the node on Cyclone 0.10.2: authenticated, tracked as without security.
    domain = domain_for("fastdds-secure")
    store = lab(tmp_path / "ks", domain)
    assert participant_key("/delaytrack/node") < participant_key("/delaytrack/sim_robot")  # the node begins the handshake
    loop = fastdds_run(tmp_path, domain, store, "/delaytrack/sim_robot", fastdds.RUN)
    fastdds.check_tracked(loop)


def test_a_fast_dds_robot_that_begins_the_handshake_is_not_authenticated(tmp_path):
    # The participant of the lower GUID begins the authentication handshake.
    # Begun by Fast DDS 2.9 (its key agreement DH+MODP-2048-256), Cyclone
    # 0.10.2 cannot read the request's dh1 and the two never match. Measured
    # over 11 pairs of enclaves: the 8 where the robot's key was the lower
    # never matched, the 3 where the node's was authenticated and tracked.
    domain = domain_for("fastdds-secure-reversed")
    store = lab(tmp_path / "ks", domain)
    assert participant_key("/robot") < participant_key("/delaytrack/node")
    loop = fastdds_run(tmp_path, domain, store, "/robot", 5.0)
    assert "delaytrack node: 0 poses" in loop.node_stdout, str(loop)
    assert "fastdds robot: 0 commands received" in loop.robot_stdout, str(loop)
    assert "Begin handshake reply failed: Failed to convert octet sequence to ASN1 integer" in loop.node_stderr, str(loop)


def test_a_secured_column_tracks_with_the_grants_the_keystore_makes_for_it(tmp_path):
    # /r0 on the lemniscate, /r1 following it 3.5 s behind (tests/test_platoon_node.py's
    # column, two robots): each node in an enclave granted its namespaced topics
    # and, for /r1, /r0's pose and commands; the fleet in one granted both robots'.
    from delaytrack.ros import platoon_truth as pt
    from delaytrack.ros.column_run import ColumnRobot, run_column
    from test_platoon_node import scenario

    domain = domain_for("secure-column")
    store = lab(tmp_path / "ks", domain)
    robots = [("r0", 0.12, f"0.7,0,{START.split(',')[2]}"), ("r1", 0.2, f"0.7,-0.25,{START.split(',')[2]}")]
    fleet = [f"{name},{h},{pose}" for name, h, pose in robots]
    keystore.create_enclave(store, "/fleet", keystore.robot_grants(robots=fleet), domain=domain)
    keystore.create_enclave(store, "/r0/node", keystore.node_grants(namespace="/r0"), domain=domain)
    keystore.create_enclave(store, "/r1/node", keystore.node_grants(namespace="/r1", follow="/r0"), domain=domain)
    tau, duration = 3.5, 24.0
    column = [ColumnRobot(name, h, pose, None if name == "r0" else "r0") for name, h, pose in robots]
    run = run_column(
        tmp_path,
        column,
        lambda h: scenario(tmp_path, h),
        duration,
        tau,
        secured(domain, store),
        sim_args=["--security-enclave", "/fleet"],
        node_args=lambda name: ["--security-enclave", f"/{name}/node"],
    )
    assert "following /r0" in run.summaries["r1"], run.summaries["r1"]
    true = pt.read_truth(run.truth)
    last = (run.leader_ended - 10.0, run.leader_ended)
    tracking = pt.tracking_against_exact(true["/r1"], true["/r0"], tau, 0.0, *last)
    print(f"secured follower /r1 against its exact reference over the last 10 s: {tracking}")
    assert tracking.count > 900 and tracking.rms < 0.005, str(tracking)


def test_a_follower_whose_enclave_does_not_grant_the_followed_robots_topics_is_refused_with_exit_2(tmp_path):
    domain = domain_for("secure-follow-ungranted")
    store = lab(tmp_path / "ks", domain)
    keystore.create_enclave(store, "/r1/node", keystore.node_grants(namespace="/r1"), domain=domain)  # no --follow grants
    args = ["node", "--scenario", str(SCENARIO), "--namespace", "r1", "--follow", "r0", "--time-gap", "3", "--duration", "1"]
    args += ["--security-enclave", "/r1/node"]
    run = subprocess.run([*EXE, *args], env=secured(domain, store), capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    line = [x for x in run.stderr.splitlines() if x.startswith("delaytrack: error:")]
    assert len(line) == 1 and "enclave's permissions do not grant it" in line[0] and "--follow" in line[0], run.stderr
