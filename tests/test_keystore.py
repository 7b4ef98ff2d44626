"""The SROS2 keystore (delaytrack.keystore) and the SROS2 environment
(delaytrack.ros.security), with no secure Cyclone DDS needed: the layout
and file modes, the signatures checked against the CA with openssl, the
permissions against the node's and the sim-robot's actual readers and
writers, and the command line's refusals before any participant exists.

Every participant here runs with CYCLONEDDS_URI pointing at the project's
loopback-only configuration (dds/loopback.xml), on a domain of its own.
"""

from __future__ import annotations

import datetime
import os
import stat
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from dds_domains import domain_for

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = ROOT / "dds" / "loopback.xml"
os.environ["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"

from delaytrack import cli, keystore  # noqa: E402
from delaytrack.keystore import KeystoreError  # noqa: E402
from delaytrack.ros import security  # noqa: E402
from delaytrack.ros.security import SecurityError  # noqa: E402

SCENARIO = ROOT / "scenarios" / "turtlebot3.toml"
SECURITY_VARS = (security.ENABLE, security.STRATEGY, security.KEYSTORE, security.ENCLAVE_OVERRIDE)


@pytest.fixture(autouse=True)
def _no_security_env(monkeypatch):
    for var in SECURITY_VARS:
        monkeypatch.delenv(var, raising=False)
    security.set_enclave(None)
    yield
    security.set_enclave(None)


@pytest.fixture
def store(tmp_path):
    root = keystore.create_keystore(tmp_path / "ks", domain=7)
    keystore.create_enclave(root, "/delaytrack/node", keystore.node_grants(), domain=7)
    keystore.create_enclave(root, "/delaytrack/sim_robot", keystore.robot_grants(), domain=7)
    return root


def openssl_verifies(signed: Path, ca: Path) -> bool:
    """``openssl smime -verify`` of an S/MIME document against a CA (the
    check Cyclone's access control makes on governance and permissions)."""
    r = subprocess.run(
        ["openssl", "smime", "-verify", "-in", str(signed), "-CAfile", str(ca), "-out", os.devnull],
        capture_output=True,
        text=True,
        timeout=30,
    )
    return r.returncode == 0


def test_keystore_has_sros2s_layout_and_links(store):
    assert keystore.is_keystore(store)
    for link, target in (
        ("public/identity_ca.cert.pem", "ca.cert.pem"),
        ("public/permissions_ca.cert.pem", "ca.cert.pem"),
        ("private/identity_ca.key.pem", "ca.key.pem"),
        ("private/permissions_ca.key.pem", "ca.key.pem"),
        ("enclaves/delaytrack/node/identity_ca.cert.pem", "../../../public/identity_ca.cert.pem"),
        ("enclaves/delaytrack/node/permissions_ca.cert.pem", "../../../public/permissions_ca.cert.pem"),
        ("enclaves/delaytrack/node/governance.p7s", "../../governance.p7s"),
    ):
        assert os.readlink(store / link) == target, link
    for name in keystore.ENCLAVE_FILES + ("permissions.xml",):
        assert (store / "enclaves/delaytrack/sim_robot" / name).is_file(), name
    assert keystore.enclaves(store) == ["/delaytrack/node", "/delaytrack/sim_robot"]


def test_keys_are_written_0600_and_the_private_folder_0700(store):
    for key in ("private/ca.key.pem", "enclaves/delaytrack/node/key.pem", "enclaves/delaytrack/sim_robot/key.pem"):
        assert stat.S_IMODE((store / key).stat().st_mode) == 0o600, key
    assert stat.S_IMODE((store / "private").stat().st_mode) == 0o700
    # Certificates stay readable (the node may run as another user than the one who made them).
    assert stat.S_IMODE((store / "enclaves/delaytrack/node/cert.pem").stat().st_mode) & 0o044


def test_certificates_chain_to_the_ca_with_sros2s_names_and_curve(store):
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec

    ca = x509.load_pem_x509_certificate((store / "public/ca.cert.pem").read_bytes())
    cert = x509.load_pem_x509_certificate((store / "enclaves/delaytrack/node/cert.pem").read_bytes())
    cert.verify_directly_issued_by(ca)  # raises if the signature or issuer is wrong
    assert cert.subject.rfc4514_string() == "CN=/delaytrack/node"
    assert ca.subject.rfc4514_string() == "CN=sros2CA"
    assert isinstance(cert.public_key(), ec.EllipticCurvePublicKey) and cert.public_key().curve.name == "secp256r1"
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    # Valid from a day before it was made, for ten years (sros2).
    span = cert.not_valid_after_utc - cert.not_valid_before_utc
    assert span == datetime.timedelta(days=keystore.VALID_DAYS + 1)


def test_signed_documents_verify_with_the_ca_and_a_changed_one_does_not(store, tmp_path):
    ca = store / "public/permissions_ca.cert.pem"
    assert openssl_verifies(store / "enclaves/governance.p7s", ca)
    assert openssl_verifies(store / "enclaves/delaytrack/node/permissions.p7s", ca)
    # The signed text is the document as written (detached S/MIME carries it in clear).
    assert b"<topic>rt/cmd_vel</topic>" in (store / "enclaves/delaytrack/node/permissions.p7s").read_bytes()
    tampered = tmp_path / "tampered.p7s"
    tampered.write_bytes((store / "enclaves/delaytrack/node/permissions.p7s").read_bytes().replace(b"rt/cmd_vel", b"rt/cmd_vex"))
    assert not openssl_verifies(tampered, ca)
    other = keystore.create_keystore(tmp_path / "other", domain=7)
    assert not openssl_verifies(store / "enclaves/governance.p7s", other / "public/ca.cert.pem")


def test_governance_refuses_unauthenticated_participants_on_its_domain(store):
    gov = ET.parse(store / "enclaves/governance.xml").getroot()
    rule = gov.find("domain_access_rules/domain_rule")
    assert rule is not None
    assert rule.findtext("domains/id") == "7"
    assert rule.findtext("allow_unauthenticated_participants") == "false"
    assert rule.findtext("enable_join_access_control") == "true"
    assert rule.findtext("topic_access_rules/topic_rule/enable_write_access_control") == "true"


def grant_topics(path: Path) -> tuple[set[str], set[str]]:
    grant = ET.parse(path).getroot().find("permissions/grant")
    assert grant is not None
    rules = grant.findall("allow_rule")
    pub = {t.text for r in rules for t in r.findall("publish/topics/topic")}
    sub = {t.text for r in rules for t in r.findall("subscribe/topics/topic")}
    return {t for t in pub if t}, {t for t in sub if t}


def test_permissions_are_in_sros2s_format(store):
    path = store / "enclaves/delaytrack/sim_robot/permissions.xml"
    grant = ET.parse(path).getroot().find("permissions/grant")
    assert grant is not None
    assert grant.get("name") == "/delaytrack/sim_robot"
    assert grant.findtext("subject_name") == "CN=/delaytrack/sim_robot"
    assert grant.findtext("default") == "DENY"
    assert grant.findtext("allow_rule/domains/id") == "7"
    pub, sub = grant_topics(path)
    assert pub == {"rt/vrpn_mocap/turtlebot3/pose", "rt/odom", "ros_discovery_info"}
    assert sub == {"rt/cmd_vel", "ros_discovery_info"}
    # The validity is the certificate's, as sros2's create_permission_file writes it.
    from cryptography import x509

    cert = x509.load_pem_x509_certificate((path.parent / "cert.pem").read_bytes())
    assert grant.findtext("validity/not_after") == cert.not_valid_after_utc.replace(tzinfo=None).isoformat()


def test_the_default_enclave_is_sros2s_default_policy(tmp_path):
    root = keystore.create_keystore(tmp_path / "ks", domain=0)
    keystore.create_enclave(root, "/anyone", domain=0)
    pub, sub = grant_topics(root / "enclaves/anyone/permissions.xml")
    assert {"rt/*", "rq/*Request", "rr/*Reply", "rt/*/_action/feedback"} <= pub
    assert {"rt/*", "rq/*Request", "rr/*Reply", "rq/*/_action/send_goalRequest"} <= sub


def test_the_roles_topics_are_those_of_the_node_and_sim_robot_configs():
    from delaytrack.ros import live_delay
    from delaytrack.ros.node import NodeConfig
    from delaytrack.ros.sim_robot import RobotConfig
    from delaytrack.scenario import load_scenario

    node = NodeConfig(scenario=load_scenario(SCENARIO))
    robot = RobotConfig()
    assert keystore.DEFAULT_POSE_TOPIC == node.pose_topic == robot.pose_topic
    assert keystore.DEFAULT_CMD_TOPIC == node.cmd_topic == robot.cmd_topic
    assert keystore.DEFAULT_ODOM_TOPIC == robot.odom_topic
    assert keystore.DELAY_ESTIMATE_TOPIC == live_delay.DELAY_ESTIMATE_TOPIC
    pub, sub = keystore.dds_topics(keystore.node_grants("/robot1/pose", "robot1/cmd_vel", delay_estimate=False))
    assert "rt/robot1/pose" in sub and "rt/robot1/cmd_vel" in pub and "rt/delaytrack/delay_estimate" not in pub


def endpoints_of(participant, watcher, wait: float = 8.0) -> tuple[set[str], set[str]]:
    """The topics of ``participant``'s writers and readers, as another
    participant discovers them (DCPSPublication, DCPSSubscription); its
    readers of the built-in topics (``DCPS*``, local to the process, which
    no permissions govern) left out."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription

    pubs = BuiltinDataReader(watcher, BuiltinTopicDcpsPublication)
    subs = BuiltinDataReader(watcher, BuiltinTopicDcpsSubscription)
    written: set[str] = set()
    read: set[str] = set()
    deadline = time.monotonic() + wait
    key = participant.guid
    while time.monotonic() < deadline:
        written |= {s.topic_name for s in pubs.take(N=100) if s.participant_key == key}
        read |= {s.topic_name for s in subs.take(N=100) if s.participant_key == key}
        if len(written) >= 4 and len(read) >= 3:
            time.sleep(0.3)  # the rest of a burst
            written |= {s.topic_name for s in pubs.take(N=100) if s.participant_key == key}
            read |= {s.topic_name for s in subs.take(N=100) if s.participant_key == key}
            break
        time.sleep(0.05)
    return written, {t for t in read if not t.startswith("DCPS")}


def assert_granted_exactly(written: set[str], read: set[str], grants: keystore.Grants) -> None:
    """Every topic the participant opens is granted (its ROS topics by the
    role, ``ros_discovery_info`` by the rule every permissions file holds),
    and every ROS topic the role grants is one it opens."""
    pub, sub = keystore.dds_topics(grants)
    assert written <= set(pub) | {"ros_discovery_info"} and read <= set(sub) | {"ros_discovery_info"}, (written, read)
    assert {t for t in written if t.startswith("rt/")} == set(pub) and {t for t in read if t.startswith("rt/")} == set(sub), (written, read)


def test_the_roles_grant_exactly_the_topics_the_node_and_sim_robot_open(monkeypatch):
    from cyclonedds.domain import DomainParticipant

    from delaytrack.ros.node import ControllerNode, NodeConfig
    from delaytrack.ros.sim_robot import RobotConfig, SimRobot
    from delaytrack.scenario import load_scenario

    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_for("roles")))
    # The node adds its sample-size limit to CYCLONEDDS_URI: undone after the test.
    monkeypatch.setenv("CYCLONEDDS_URI", os.environ["CYCLONEDDS_URI"])
    watcher = DomainParticipant(domain_for("roles"))
    node = ControllerNode(NodeConfig(scenario=load_scenario(SCENARIO), rate=50.0))
    written, read = endpoints_of(node._dp, watcher)
    assert_granted_exactly(written, read, keystore.node_grants())
    robot = SimRobot(RobotConfig())
    written, read = endpoints_of(robot._dp, watcher)
    assert_granted_exactly(written, read, keystore.robot_grants())


def test_a_namespaced_follower_and_a_fleet_are_granted_exactly_the_topics_they_open(monkeypatch):
    from cyclonedds.domain import DomainParticipant

    from delaytrack.ros.node import ControllerNode, NodeConfig
    from delaytrack.ros.sim_fleet import SimFleet, parse_robot, robot_configs
    from delaytrack.ros.sim_robot import RobotConfig
    from delaytrack.scenario import load_scenario

    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_for("platoon-roles")))
    monkeypatch.setenv("CYCLONEDDS_URI", os.environ["CYCLONEDDS_URI"])
    watcher = DomainParticipant(domain_for("platoon-roles"))
    config = NodeConfig(scenario=load_scenario(SCENARIO), rate=50.0, namespace="/r1", follow="/r0", time_gap=3.0)
    node = ControllerNode(config)
    grants = keystore.node_grants(namespace="/r1", follow="/r0")
    written, read = endpoints_of(node._dp, watcher)
    assert_granted_exactly(written, read, grants)
    assert "rt/r1/cmd_vel" in keystore.dds_topics(grants)[0] and "rt/r0/delaytrack/command" in keystore.dds_topics(grants)[1]
    robots = [parse_robot(r) for r in ("r0,0,0.7,0,1.57", "r1,0.1,0.7,-0.25,1.57")]
    fleet = SimFleet(robot_configs(RobotConfig(), robots, ("vrpn_mocap/turtlebot3/pose", "odom", "cmd_vel")), ["r0", "r1"])
    written, read = endpoints_of(fleet._dp, watcher)
    assert_granted_exactly(written, read, keystore.robot_grants(robots=["/r0", "r1,0.1,0.7,-0.25,1.57"]))


def test_a_follower_or_fleet_that_cannot_be_named_is_a_keystore_error():
    with pytest.raises(keystore.KeystoreError, match="give --follow-pose-topic"):
        keystore.node_grants("/pose", follow="/r0")
    with pytest.raises(keystore.KeystoreError, match="must be relative"):
        keystore.robot_grants("/pose", robots=["r0"])
    with pytest.raises(keystore.KeystoreError, match="--follow"):
        keystore.node_grants(follow="/1r")
    subscribed = keystore.dds_topics(keystore.node_grants("/pose", follow="/r0", follow_pose_topic="/r0/pose"))[1]
    assert {"rt/pose", "rt/r0/pose", "rt/r0/delaytrack/command", "rt/r0/delaytrack/input_delay"} <= set(subscribed)


def test_bad_names_and_places_are_keystore_errors(tmp_path):
    for bad in ("node", "/a//b", "/1a", "/a/", "/a-b"):
        with pytest.raises(KeystoreError, match="enclave name"):
            keystore.check_enclave_name(bad)
    with pytest.raises(KeystoreError, match="not a keystore"):
        keystore.create_enclave(tmp_path, "/x")
    root = keystore.create_keystore(tmp_path / "ks", domain=0)
    with pytest.raises(KeystoreError, match="a keystore already"):
        keystore.create_keystore(root)
    with pytest.raises(KeystoreError, match="0..232"):
        keystore.create_keystore(tmp_path / "ks2", domain=233)
    blocked = tmp_path / "file"
    blocked.write_text("")
    with pytest.raises(KeystoreError, match="cannot write"):
        keystore.create_keystore(blocked / "ks")


def test_keystore_command_makes_a_keystore_and_refuses_bad_input_with_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "12")
    ks = tmp_path / "lab"
    assert cli.main(["keystore", "create", str(ks)]) == 0
    assert cli.main(["keystore", "enclave", str(ks), "/delaytrack/node", "--role", "node", "--pose-topic", "/mocap/pose"]) == 0
    assert cli.main(["keystore", "list", str(ks)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "/delaytrack/node"
    assert ET.parse(ks / "enclaves/governance.xml").getroot().findtext("domain_access_rules/domain_rule/domains/id") == "12"
    assert "rt/mocap/pose" in grant_topics(ks / "enclaves/delaytrack/node/permissions.xml")[1]
    for argv, says in (
        (["keystore", "enclave", str(ks), "nope"], "must start with '/'"),
        (["keystore", "enclave", str(tmp_path / "none"), "/a"], "is not a keystore"),
        (["keystore", "enclave", str(ks), "/a", "--publish", "/bad topic"], "invalid ROS topic name"),
        (["keystore", "create", str(tmp_path / "x"), "--domain", "abc"], "whole number"),
        (["keystore"], "needs a verb"),
    ):
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert says in err and len(err.strip().splitlines()) == 1, err


# -- the SROS2 environment ----------------------------------------------------


def test_security_is_on_only_for_true_and_enforced_only_for_Enforce(store):
    env = {security.KEYSTORE: str(store), security.ENCLAVE_OVERRIDE: "/delaytrack/node"}
    assert security.settings(env) is None
    for value in ("1", "True", "yes", ""):
        assert security.settings({**env, security.ENABLE: value}) is None, value
    found = security.settings({**env, security.ENABLE: "true"})
    assert found is not None and not found.enforce
    assert security.settings({**env, security.ENABLE: "true", security.STRATEGY: "Enforce"}).enforce  # type: ignore[union-attr]
    assert not security.enforced({security.STRATEGY: "enforce"})


def test_the_enclave_comes_from_the_option_else_the_override_else_root(store):
    base = {security.ENABLE: "true", security.KEYSTORE: str(store)}
    assert security.enclave_name(base) == "/"
    assert security.enclave_name({**base, security.ENCLAVE_OVERRIDE: "/delaytrack/node"}) == "/delaytrack/node"
    node = {**base, security.ENCLAVE_OVERRIDE: "/delaytrack/node"}
    assert security.enclave_name(node, "/delaytrack/sim_robot") == "/delaytrack/sim_robot"
    security.set_enclave("/delaytrack/sim_robot")  # --security-enclave wins over the variable
    assert security.enclave_name(node) == "/delaytrack/sim_robot"
    security.set_enclave(None)
    found = security.settings({**base, security.ENCLAVE_OVERRIDE: "/delaytrack/node"}, "/delaytrack/sim_robot")
    assert found is not None and found.directory == store / "enclaves/delaytrack/sim_robot"


def test_the_properties_are_rmw_cyclonedds_ones_with_file_uris(store):
    found = security.settings({security.ENABLE: "true", security.KEYSTORE: str(store), security.ENCLAVE_OVERRIDE: "/delaytrack/node"})
    assert found is not None
    props = dict(found.properties())
    where = (store / "enclaves/delaytrack/node").absolute().as_posix()
    assert props["dds.sec.auth.identity_ca"] == f"file:{where}/identity_ca.cert.pem"
    assert props["dds.sec.auth.identity_certificate"] == f"file:{where}/cert.pem"
    assert props["dds.sec.auth.private_key"] == f"file:{where}/key.pem"
    assert props["dds.sec.access.permissions_ca"] == f"file:{where}/permissions_ca.cert.pem"
    assert props["dds.sec.access.governance"] == f"file:{where}/governance.p7s"
    assert props["dds.sec.access.permissions"] == f"file:{where}/permissions.p7s"
    assert props["dds.sec.auth.library.path"] == "dds_security_auth"
    assert props["dds.sec.access.library.init"] == "init_access_control"
    assert props["dds.sec.crypto.library.finalize"] == "finalize_crypto"
    assert "org.eclipse.cyclonedds.sec.auth.crl" not in props
    (store / "enclaves/delaytrack/node/crl.pem").write_text("")
    found = security.settings({security.ENABLE: "true", security.KEYSTORE: str(store), security.ENCLAVE_OVERRIDE: "/delaytrack/node"})
    assert found is not None and dict(found.properties())["org.eclipse.cyclonedds.sec.auth.crl"] == f"file:{where}/crl.pem"
    plugins = dict(found.properties(Path("/opt/dds/lib")))
    assert plugins["dds.sec.auth.library.path"] == "/opt/dds/lib/libdds_security_auth.so"


@pytest.mark.parametrize("missing", keystore.ENCLAVE_FILES)
def test_enforce_names_the_missing_file(store, missing):
    (store / "enclaves/delaytrack/node" / missing).unlink()
    env = {
        security.ENABLE: "true",
        security.STRATEGY: "Enforce",
        security.KEYSTORE: str(store),
        security.ENCLAVE_OVERRIDE: "/delaytrack/node",
    }
    with pytest.raises(SecurityError, match=f"{store}/enclaves/delaytrack/node/{missing} is missing"):
        security.settings(env)


def test_enforce_names_a_missing_keystore_variable_and_enclave(store):
    with pytest.raises(SecurityError, match="ROS_SECURITY_KEYSTORE is not set"):
        security.settings({security.ENABLE: "true", security.STRATEGY: "Enforce"})
    env = {security.ENABLE: "true", security.STRATEGY: "Enforce", security.KEYSTORE: str(store)}
    with pytest.raises(SecurityError, match="enclave /robot2: directory .*enclaves/robot2 does not exist"):
        security.settings({**env, security.ENCLAVE_OVERRIDE: "/robot2"})
    with pytest.raises(SecurityError, match="must start with '/'"):
        security.settings({**env, security.ENCLAVE_OVERRIDE: "robot2"})


def test_permissive_warns_once_and_runs_unsecured(store, capsys, monkeypatch):
    monkeypatch.setattr(security, "_warned", set())
    env = {security.ENABLE: "true", security.STRATEGY: "Permissive", security.KEYSTORE: str(store), security.ENCLAVE_OVERRIDE: "/robot2"}
    assert security.settings(env) is None
    assert security.settings(env) is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robot2" in err[0] and "running without security" in err[0]


class Refuse:
    """A DomainParticipant that records an attempt to open it."""

    calls: list[object] = []

    def __init__(self, *args, **kwargs):
        Refuse.calls.append(args)
        raise AssertionError("a participant was opened")


@pytest.mark.parametrize("command", ["node", "sim-robot"])
def test_enforce_with_a_missing_file_exits_2_naming_it_before_any_participant(store, capsys, monkeypatch, command):
    import cyclonedds.domain

    (store / "enclaves/delaytrack/node/permissions.p7s").unlink()
    monkeypatch.setattr(cyclonedds.domain, "DomainParticipant", Refuse)
    Refuse.calls = []
    monkeypatch.setenv(security.ENABLE, "true")
    monkeypatch.setenv(security.STRATEGY, "Enforce")
    monkeypatch.setenv(security.KEYSTORE, str(store))
    argv = ["node", "--scenario", str(SCENARIO), "--duration", "1"] if command == "node" else ["sim-robot", "--duration", "1"]
    assert cli.main([*argv, "--security-enclave", "/delaytrack/node"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("delaytrack: error: security: ") and err[0].count("permissions.p7s is missing") == 1
    assert Refuse.calls == []


def test_enforce_on_a_cyclone_without_plugins_exits_2_before_any_participant(store, capsys, monkeypatch):
    import cyclonedds.domain

    monkeypatch.setattr(security, "has_plugins", lambda: False)
    monkeypatch.setattr(cyclonedds.domain, "DomainParticipant", Refuse)
    Refuse.calls = []
    monkeypatch.setenv(security.ENABLE, "true")
    monkeypatch.setenv(security.STRATEGY, "Enforce")
    monkeypatch.setenv(security.KEYSTORE, str(store))
    assert cli.main(["sim-robot", "--duration", "1", "--security-enclave", "/delaytrack/sim_robot"]) == 2
    err = capsys.readouterr().err
    assert "no security plugins" in err and "make install-secure" in err
    assert Refuse.calls == []


def test_the_pypi_wheel_is_known_to_have_no_plugins():
    # make install's Cyclone DDS (the PyPI wheel) ships no dds_security_* library.
    from cyclonedds.__library__ import library_path

    if "cyclonedds.libs" in str(library_path):
        assert not security.has_plugins()
    else:  # the secure stack's binding (make install-secure)
        assert security.has_plugins()


def test_permissive_sim_robot_without_a_keystore_warns_and_runs_unsecured(tmp_path):
    env = dict(os.environ)
    env.update(
        {
            "CYCLONEDDS_URI": f"file://{LOOPBACK}",
            "ROS_DOMAIN_ID": str(domain_for("permissive")),
            security.ENABLE: "true",
            security.STRATEGY: "Permissive",
            security.KEYSTORE: str(tmp_path / "none"),
        }
    )
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "delaytrack.cli", "sim-robot", "--duration", "0.5"], env=env, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stderr.splitlines() if "security" in line]
    assert len(warnings) == 1 and "running without security" in warnings[0] and str(tmp_path / "none") in warnings[0]


def test_set_enclave_refuses_a_bad_name():
    with pytest.raises(SecurityError, match="--security-enclave"):
        security.set_enclave("robot")


def test_enforce_with_an_expired_certificate_exits_2_naming_it(store, capsys, monkeypatch):
    import cyclonedds.domain

    # Valid for 10 days from 30 days ago: expired 20 days ago (and its permissions with it).
    start = datetime.datetime.now(datetime.UTC) - datetime.timedelta(days=30)
    keystore.create_enclave(store, "/old", keystore.robot_grants(), domain=7, not_before=start, days=10)
    monkeypatch.setattr(cyclonedds.domain, "DomainParticipant", Refuse)
    Refuse.calls = []
    monkeypatch.setenv(security.ENABLE, "true")
    monkeypatch.setenv(security.STRATEGY, "Enforce")
    monkeypatch.setenv(security.KEYSTORE, str(store))
    assert cli.main(["sim-robot", "--duration", "1", "--security-enclave", "/old"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    expiry = (start + datetime.timedelta(days=10)).strftime("%Y-%m-%d")
    assert len(err) == 1 and f"enclaves/old/cert.pem expired on {expiry}" in err[0], err
    assert Refuse.calls == []
