"""``delaytrack keystore``: an SROS2 keystore made without a ROS install.

The layout, certificates and signed documents are those ``ros2 security
create_keystore`` and ``ros2 security create_enclave`` write (sros2's
``keystore/_keystore.py``, ``_enclave.py`` and ``_utilities.py``), so a
robot already secured with SROS2 and the node can share one keystore::

    DIR/
      public/ca.cert.pem                 the CA's certificate
      public/identity_ca.cert.pem        -> ca.cert.pem
      public/permissions_ca.cert.pem     -> ca.cert.pem
      private/ca.key.pem                 the CA's key (0600)
      private/identity_ca.key.pem        -> ca.key.pem
      private/permissions_ca.key.pem     -> ca.key.pem
      enclaves/governance.xml            the domain's rules
      enclaves/governance.p7s            signed by the permissions CA
      enclaves/<name>/cert.pem           the enclave's identity (CN=<name>)
      enclaves/<name>/key.pem            its key (0600)
      enclaves/<name>/identity_ca.cert.pem, permissions_ca.cert.pem,
        governance.p7s                   -> the keystore's
      enclaves/<name>/permissions.xml    what it may publish and subscribe
      enclaves/<name>/permissions.p7s    signed by the permissions CA

Keys are ECDSA on prime256v1 (DDS Security 1.1, section 9.3.1, as sros2);
the certificates sign with SHA-256 and are valid from a day before they are
made for ten years (sros2's choice). Governance and permissions are S/MIME
(PKCS #7, detached, text) signed with the permissions CA, as sros2 signs
them, through ``cryptography``'s PKCS #7 builder.

Permissions are generated in sros2's DDS format (its ``permissions.xsl``):
ROS topic ``/a/b`` is DDS topic ``rt/a/b``; one grant per enclave, its
subject ``CN=<name>``, its validity that of the enclave's certificate, an
allow rule of the topics published and subscribed, the ``ros_discovery_info``
rule sros2 adds for rmw_cyclonedds_cpp, and ``<default>DENY</default>``.
The topic sets of the node and the sim-robot (:func:`node_grants`,
:func:`robot_grants`) are those of their actual readers and writers
(:mod:`delaytrack.ros.node`, :mod:`delaytrack.ros.sim_robot`); without a
role the grant is sros2's default policy (every topic, service and action).
"""

from __future__ import annotations

import datetime
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

PUBLIC, PRIVATE, ENCLAVES = "public", "private", "enclaves"
#: sros2's CA common name (``_DEFAULT_COMMON_NAME``).
CA_COMMON_NAME = "sros2CA"
#: The files every enclave directory holds, as rmw_dds_common's
#: ``get_security_files`` looks them up.
ENCLAVE_FILES = (
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
)
#: Validity of a certificate made here, in days (sros2: 3650), and how long
#: before its making it starts (sros2: one day).
VALID_DAYS = 3650
BACKDATE = datetime.timedelta(days=1)
#: The highest domain id ROS 2 allows.
MAX_DOMAIN = 232

_ENCLAVE_PART = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class KeystoreError(ValueError):
    """A keystore that cannot be made or used as asked (the message names
    the file or the rule)."""


@dataclass(frozen=True)
class Grants:
    """What an enclave may publish and subscribe: ROS 2 topic names
    (``/cmd_vel``), each a name or a ``*`` pattern; services and actions are
    sros2's default policy's wildcards when ``everything`` is set."""

    publish: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    everything: bool = False
    #: A label for messages: the role's name.
    role: str = field(default="", compare=False)


def node_grants(
    pose_topic: str | None = None,
    cmd_topic: str | None = None,
    *,
    delay_estimate: bool = True,
    namespace: str = "/",
    follow: str | None = None,
    follow_pose_topic: str | None = None,
) -> Grants:
    """The node's topics (:class:`delaytrack.ros.node.ControllerNode`),
    named as it names them in ``namespace`` (:mod:`delaytrack.ros.namespace`):
    it subscribes to the pose topic, the command topic (the watch for a
    second publisher) and :data:`~delaytrack.ros.topics.PATH_TOPIC`; it
    publishes the command topic,
    :data:`~delaytrack.ros.topics.REFERENCE_PATH_TOPIC`,
    :data:`~delaytrack.ros.topics.PREDICTED_POSE_TOPIC`, for its followers
    :data:`~delaytrack.ros.follow.COMMAND_TOPIC` and
    :data:`~delaytrack.ros.follow.INPUT_DELAY_TOPIC`, and, with a delay
    window, :data:`~delaytrack.ros.live_delay.DELAY_ESTIMATE_TOPIC`. A
    follower (``follow``: the followed robot's namespace) also subscribes
    to that robot's pose topic (``follow_pose_topic``, else the node's pose
    topic, relative, in its namespace) and to its node's command and delay
    topics. Defaults: the node's default topics
    (:class:`~delaytrack.ros.node.NodeConfig`).

    Raises
    ------
    KeystoreError
        A namespace or topic name ROS 2 would refuse, or a follower whose
        followed pose topic cannot be named (an absolute ``pose_topic``
        without ``follow_pose_topic``).
    """
    from delaytrack.ros.follow import COMMAND_TOPIC, INPUT_DELAY_TOPIC, own_topic
    from delaytrack.ros.namespace import check_namespace, expand_topic
    from delaytrack.ros.topics import PATH_TOPIC, PREDICTED_POSE_TOPIC, REFERENCE_PATH_TOPIC

    try:
        ns = check_namespace(namespace)
        given = pose_topic or DEFAULT_POSE_TOPIC.lstrip("/")  # the node's own default is relative
        pose = expand_topic(given, ns)
        cmd = expand_topic(cmd_topic or DEFAULT_CMD_TOPIC.lstrip("/"), ns)
        own = [REFERENCE_PATH_TOPIC, PREDICTED_POSE_TOPIC, COMMAND_TOPIC, INPUT_DELAY_TOPIC] + (
            [DELAY_ESTIMATE_TOPIC] if delay_estimate else []
        )
        publish = [cmd, *(own_topic(t, ns) for t in own)]
        subscribe = [pose, cmd, own_topic(PATH_TOPIC, ns)]
        if follow is not None:
            followed = check_namespace(follow, "--follow")
            if follow_pose_topic is None and given.startswith(("/", "~")):
                raise KeystoreError(f"--follow {follow}: the followed robot's pose topic cannot be put in its namespace from the absolute "
                                    f"--pose-topic {given}; give --follow-pose-topic")  # fmt: skip
            subscribe += [expand_topic(follow_pose_topic or given, followed), own_topic(COMMAND_TOPIC, followed)]
            subscribe.append(own_topic(INPUT_DELAY_TOPIC, followed))
    except ValueError as e:  # a NamespaceError or TopicNameError: the message names the rule
        if isinstance(e, KeystoreError):
            raise
        raise KeystoreError(str(e)) from None
    return Grants(tuple(publish), tuple(subscribe), role="node")


def robot_grants(
    pose_topic: str | None = None, odom_topic: str | None = None, cmd_topic: str | None = None, *, robots: Iterable[str] = ()
) -> Grants:
    """The sim-robot's topics (:class:`delaytrack.ros.sim_robot.SimRobot`):
    it publishes the pose and odometry topics and subscribes to the command
    topic. With ``robots`` (the namespaces of a fleet, ``sim-robot --robot``,
    :mod:`delaytrack.ros.sim_fleet`), each robot's, its relative topics in
    its namespace. Defaults: its defaults
    (:class:`~delaytrack.ros.sim_robot.RobotConfig`).

    Raises
    ------
    KeystoreError
        A namespace or topic name ROS 2 would refuse, or an absolute topic
        for a fleet (every robot would share it).
    """
    from delaytrack.ros.names import ros_topic_name
    from delaytrack.ros.namespace import check_namespace
    from delaytrack.ros.sim_fleet import FleetRobot, robot_configs
    from delaytrack.ros.sim_robot import RobotConfig

    options = (pose_topic, odom_topic, cmd_topic)
    defaults = (DEFAULT_POSE_TOPIC, DEFAULT_ODOM_TOPIC, DEFAULT_CMD_TOPIC)
    fleet = list(robots)
    try:
        if not fleet:
            pose, odom, cmd = (ros_topic_name(t or d) for t, d in zip(options, defaults, strict=True))
            return Grants((pose, odom), (cmd,), role="sim-robot")
        # The topics the fleet itself names (its defaults are relative).
        pose, odom, cmd = (t if t is not None else d.lstrip("/") for t, d in zip(options, defaults, strict=True))
        members = [FleetRobot(check_namespace(name.split(",", 1)[0], "--robot"), 0.0, (0.0, 0.0, 0.0)) for name in fleet]
        configs = robot_configs(RobotConfig(), members, (pose, odom, cmd))
    except ValueError as e:  # a NamespaceError, TopicNameError or FleetError: the message names the rule
        raise KeystoreError(str(e)) from None
    return Grants(tuple(t for c in configs for t in (c.pose_topic, c.odom_topic)), tuple(c.cmd_topic for c in configs), role="sim-robot")


#: sros2's default policy (``policy/defaults/policy.xml``): everything allowed.
EVERYTHING = Grants(("/*",), ("/*",), everything=True, role="everything")

# The node's and the sim-robot's default topics (NodeConfig, RobotConfig);
# tests/test_keystore.py checks them against those classes.
DEFAULT_POSE_TOPIC = "/vrpn_mocap/turtlebot3/pose"
DEFAULT_CMD_TOPIC = "/cmd_vel"
DEFAULT_ODOM_TOPIC = "/odom"
DELAY_ESTIMATE_TOPIC = "/delaytrack/delay_estimate"


# -- names and paths ----------------------------------------------------------


def check_enclave_name(name: str) -> str:
    """``name`` checked as sros2 checks an enclave name (rclpy's
    ``validate_namespace``): absolute, parts of letters, digits and ``_`` not
    starting with a digit, no empty part; :class:`KeystoreError` otherwise."""
    if not name.startswith("/"):
        raise KeystoreError(f"enclave name {name!r} must start with '/' (e.g. /delaytrack/node)")
    if name == "/":
        return name
    parts = name[1:].split("/")
    for part in parts:
        if not _ENCLAVE_PART.fullmatch(part):
            raise KeystoreError(
                f"enclave name {name!r}: each part must be letters, digits and '_', not starting with a digit, and not empty"
            )
    return name


def enclave_dir(keystore: Path, name: str) -> Path:
    """The enclave's directory, ``keystore/enclaves/<name>`` (rcl's
    ``exact_match_lookup``: ``/`` is ``enclaves`` itself)."""
    check_enclave_name(name)
    base = Path(keystore) / ENCLAVES
    return base if name == "/" else base.joinpath(*name[1:].split("/"))


def domain_from_env(environ: Mapping[str, str] | None = None) -> int:
    """``ROS_DOMAIN_ID`` as sros2 reads it for a keystore's documents (default 0)."""
    env = os.environ if environ is None else environ
    raw = env.get("ROS_DOMAIN_ID", "0").strip() or "0"
    return check_domain(raw)


def check_domain(raw: str | int) -> int:
    """A domain id 0..232, else :class:`KeystoreError`."""
    try:
        value = int(raw)
    except ValueError:
        raise KeystoreError(f"domain id must be a whole number 0..{MAX_DOMAIN}, not {raw!r}") from None
    if not 0 <= value <= MAX_DOMAIN:
        raise KeystoreError(f"domain id must be 0..{MAX_DOMAIN}, not {value}")
    return value


# -- certificates and signatures ----------------------------------------------


def _utcnow() -> datetime.datetime:
    return datetime.datetime.now(datetime.UTC).replace(microsecond=0)


def _key_and_cert(
    common_name: str,
    *,
    ca: bool,
    issuer: Any = None,
    ca_key: Any = None,
    not_before: datetime.datetime,
    not_after: datetime.datetime,
) -> tuple[Any, Any]:
    """sros2's ``build_key_and_cert``: a prime256v1 key and its certificate
    (self-signed for the CA), BasicConstraints critical on the CA only."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    constraints = x509.BasicConstraints(ca=True, path_length=1) if ca else x509.BasicConstraints(ca=False, path_length=None)
    cert = (
        x509.CertificateBuilder()
        .issuer_name(subject if issuer is None else issuer)
        .subject_name(subject)
        .serial_number(x509.random_serial_number())
        .not_valid_before(not_before)
        .not_valid_after(not_after)
        .public_key(key.public_key())
        .add_extension(constraints, critical=ca)
        .sign(key if ca_key is None else ca_key, hashes.SHA256())
    )
    return key, cert


def _write_private(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` readable by its owner only (0600), the
    mode set when the file is created, so the key is never readable by others."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


def _key_bytes(key: Any) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))


def _cert_bytes(cert: Any) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return bytes(cert.public_bytes(serialization.Encoding.PEM))


def sign_smime(cert: Any, key: Any, content: bytes) -> bytes:
    """``content`` S/MIME-signed by ``cert``/``key``: PKCS #7, SHA-256,
    detached and text, the options sros2's ``_sign_bytes_pkcs7`` uses (the
    same as ``openssl smime -sign -text``)."""
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.serialization import pkcs7

    builder = pkcs7.PKCS7SignatureBuilder().set_data(content).add_signer(cert, key, hashes.SHA256())
    options = [pkcs7.PKCS7Options.Text, pkcs7.PKCS7Options.DetachedSignature]
    return bytes(builder.sign(serialization.Encoding.SMIME, options))


def _load_cert(path: Path) -> Any:
    from cryptography import x509

    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except OSError as e:
        raise KeystoreError(f"cannot read {path}: {e.strerror or e}") from None
    except ValueError as e:
        raise KeystoreError(f"{path} is not a PEM certificate: {e}") from None


def _load_key(path: Path) -> Any:
    from cryptography.hazmat.primitives import serialization

    try:
        return serialization.load_pem_private_key(path.read_bytes(), None)
    except OSError as e:
        raise KeystoreError(f"cannot read {path}: {e.strerror or e}") from None
    except (ValueError, TypeError) as e:
        raise KeystoreError(f"{path} is not an unencrypted PEM private key: {e}") from None


def _symlink(target: str, link: Path) -> None:
    """sros2's ``create_symlink``: a relative link, replaced when it differs."""
    if link.is_symlink() or link.exists():
        if link.is_symlink() and os.readlink(link) == target:
            return
        link.unlink()
    os.symlink(target, link)


# -- documents ----------------------------------------------------------------


def _domains_xml(domain: int, indent: str) -> str:
    """``<domains>`` of one id, as sros2 writes it."""
    return f"{indent}<domains>\n{indent}  <id>{domain}</id>\n{indent}</domains>\n"


def governance_xml(domain: int) -> str:
    """sros2's default governance (``policy/defaults/dds/governance.xml``)
    for ``domain``: unauthenticated
    participants refused, join access control on, discovery and liveliness
    encrypted, RTPS signed, and every topic read- and write-controlled with
    its data and metadata encrypted."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"'
        ' xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">\n'
        "  <domain_access_rules>\n"
        "    <domain_rule>\n"
        f"{_domains_xml(domain, '      ')}"
        "      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>\n"
        "      <enable_join_access_control>true</enable_join_access_control>\n"
        "      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>\n"
        "      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>\n"
        "      <rtps_protection_kind>SIGN</rtps_protection_kind>\n"
        "      <topic_access_rules>\n"
        "        <topic_rule>\n"
        "          <topic_expression>*</topic_expression>\n"
        "          <enable_discovery_protection>true</enable_discovery_protection>\n"
        "          <enable_liveliness_protection>true</enable_liveliness_protection>\n"
        "          <enable_read_access_control>true</enable_read_access_control>\n"
        "          <enable_write_access_control>true</enable_write_access_control>\n"
        "          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>\n"
        "          <data_protection_kind>ENCRYPT</data_protection_kind>\n"
        "        </topic_rule>\n"
        "      </topic_access_rules>\n"
        "    </domain_rule>\n"
        "  </domain_access_rules>\n"
        "</dds>\n"
    )


def dds_topics(grants: Grants) -> tuple[list[str], list[str]]:
    """The DDS topic names a grant's allow rule lists, sorted and without
    repeats as sros2's template leaves them: (published, subscribed).

    A topic ``/a`` is ``rt/a``. With ``everything`` (sros2's default policy),
    services ``/*`` add ``rq/*Request`` and ``rr/*Reply`` both ways, and
    actions ``/*`` their request, reply, feedback and status topics."""
    pub = {"rt" + t for t in grants.publish}
    sub = {"rt" + t for t in grants.subscribe}
    if grants.everything:
        for fqn in ("/*",):
            service = {f"rq{fqn}Request", f"rr{fqn}Reply"}
            pub |= service
            sub |= service
            action = {f"rq{fqn}/_action/{k}Request" for k in ("cancel_goal", "get_result", "send_goal")}
            action |= {f"rr{fqn}/_action/{k}Reply" for k in ("cancel_goal", "get_result", "send_goal")}
            action |= {f"rt{fqn}/_action/feedback", f"rt{fqn}/_action/status"}
            pub |= action
            sub |= action
    return sorted(pub), sorted(sub)


def _iso(moment: datetime.datetime) -> str:
    """A certificate's time as sros2 writes it into permissions (naive UTC ISO 8601)."""
    return moment.astimezone(datetime.UTC).replace(tzinfo=None).isoformat()


def permissions_xml(name: str, grants: Grants, domain: int, not_before: datetime.datetime, not_after: datetime.datetime) -> str:
    """The enclave's permissions in sros2's format (its ``permissions.xsl``)."""
    pub, sub = dds_topics(grants)

    def topics(kind: str, names: list[str]) -> str:
        if not names:
            return ""
        rows = "".join(f"            <topic>{escape(t)}</topic>\n" for t in names)
        return f"        <{kind}>\n          <topics>\n{rows}          </topics>\n        </{kind}>\n"

    discovery = "            <topic>ros_discovery_info</topic>\n"
    return (
        '<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"'
        ' xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">\n'
        "  <permissions>\n"
        f'    <grant name="{escape(name)}">\n'
        f"      <subject_name>CN={escape(name)}</subject_name>\n"
        "      <validity>\n"
        f"        <not_before>{_iso(not_before)}</not_before>\n"
        f"        <not_after>{_iso(not_after)}</not_after>\n"
        "      </validity>\n"
        "      <allow_rule>\n"
        f"{_domains_xml(domain, '        ')}"
        f"{topics('publish', pub)}"
        f"{topics('subscribe', sub)}"
        "      </allow_rule>\n"
        "      <allow_rule>\n"
        f"{_domains_xml(domain, '        ')}"
        f"        <publish>\n          <topics>\n{discovery}          </topics>\n        </publish>\n"
        f"        <subscribe>\n          <topics>\n{discovery}          </topics>\n        </subscribe>\n"
        "      </allow_rule>\n"
        "      <default>DENY</default>\n"
        "    </grant>\n"
        "  </permissions>\n"
        "</dds>\n"
    )


# -- the keystore -------------------------------------------------------------


def is_keystore(root: Path) -> bool:
    """sros2's ``is_valid_keystore``: both CAs' certificates and keys and the
    signed governance are there."""
    root = Path(root)
    return all(
        (root / p).is_file()
        for p in (
            f"{PUBLIC}/permissions_ca.cert.pem",
            f"{PUBLIC}/identity_ca.cert.pem",
            f"{PRIVATE}/permissions_ca.key.pem",
            f"{PRIVATE}/identity_ca.key.pem",
            f"{ENCLAVES}/governance.p7s",
        )
    )


def create_keystore(root: Path, *, domain: int | None = None, now: datetime.datetime | None = None, days: int = VALID_DAYS) -> Path:
    """Makes an SROS2 keystore in ``root`` (sros2's ``create_keystore``):
    one CA serving as identity and permissions CA, the governance for
    ``domain`` (default ``ROS_DOMAIN_ID``, else 0, as sros2) signed by it. Refuses a directory that is already a keystore.
    Returns ``root``.

    Raises
    ------
    KeystoreError
        The directory is a keystore already, or cannot be written.
    """
    root = Path(root)
    dom = domain_from_env() if domain is None else check_domain(domain)
    if is_keystore(root):
        raise KeystoreError(f"{root} is a keystore already")
    start = (now or _utcnow()) - BACKDATE
    try:
        for sub in (PUBLIC, PRIVATE, ENCLAVES):
            (root / sub).mkdir(parents=True, exist_ok=True)
        os.chmod(root / PRIVATE, 0o700)
        key, cert = _key_and_cert(CA_COMMON_NAME, ca=True, not_before=start, not_after=start + BACKDATE + datetime.timedelta(days=days))
        _write_private(root / PRIVATE / "ca.key.pem", _key_bytes(key))
        (root / PUBLIC / "ca.cert.pem").write_bytes(_cert_bytes(cert))
        for which in ("identity_ca", "permissions_ca"):
            _symlink("ca.cert.pem", root / PUBLIC / f"{which}.cert.pem")
            _symlink("ca.key.pem", root / PRIVATE / f"{which}.key.pem")
        governance = governance_xml(dom).encode()
        (root / ENCLAVES / "governance.xml").write_bytes(governance)
        (root / ENCLAVES / "governance.p7s").write_bytes(sign_smime(cert, key, governance))
    except OSError as e:
        raise KeystoreError(f"cannot write the keystore in {root}: {e.strerror or e}") from None
    return root


def create_enclave(
    root: Path,
    name: str,
    grants: Grants = EVERYTHING,
    *,
    domain: int | None = None,
    now: datetime.datetime | None = None,
    days: int = VALID_DAYS,
    not_before: datetime.datetime | None = None,
) -> Path:
    """Makes enclave ``name`` in keystore ``root`` (sros2's ``create_enclave``
    and, for ``grants``, ``create_permission``): its key and certificate
    (CN=``name``, from the identity CA) unless both exist, the links to the
    CAs and governance, and its permissions, signed. The certificate is
    valid from a day before now for ``days`` days (sros2), or from
    ``not_before`` (UTC) for ``days`` days, e.g. to make one that has expired. Returns the
    enclave's directory.

    Raises
    ------
    KeystoreError
        ``root`` is no keystore, the name is not an enclave name, or a file
        cannot be read or written.
    """
    root = Path(root)
    check_enclave_name(name)
    if not is_keystore(root):
        raise KeystoreError(f"{root} is not a keystore (make one with: delaytrack keystore create {root})")
    if days < 1:
        raise KeystoreError(f"a certificate's validity must be at least 1 day, not {days}")
    dom = domain_from_env() if domain is None else check_domain(domain)
    where = enclave_dir(root, name)
    made = now or _utcnow()
    start = not_before if not_before is not None else made - BACKDATE
    end = start + datetime.timedelta(days=days) if not_before is not None else made + datetime.timedelta(days=days)
    try:
        where.mkdir(parents=True, exist_ok=True)
        for public in ("identity_ca.cert.pem", "permissions_ca.cert.pem"):
            _symlink(os.path.relpath(root / PUBLIC / public, where), where / public)
        if where != root / ENCLAVES:
            _symlink(os.path.relpath(root / ENCLAVES / "governance.p7s", where), where / "governance.p7s")
        cert_path, key_path = where / "cert.pem", where / "key.pem"
        if cert_path.is_file() and key_path.is_file() and not_before is None:
            cert = _load_cert(cert_path)
        else:
            ca_cert = _load_cert(root / PUBLIC / "identity_ca.cert.pem")
            ca_key = _load_key(root / PRIVATE / "identity_ca.key.pem")
            key, cert = _key_and_cert(
                name,
                ca=False,
                issuer=ca_cert.subject,
                ca_key=ca_key,
                not_before=start,
                not_after=end,
            )
            _write_private(key_path, _key_bytes(key))
            cert_path.write_bytes(_cert_bytes(cert))
        write_permissions(root, name, grants, domain=dom, cert=cert)
    except OSError as e:
        raise KeystoreError(f"cannot write enclave {name} in {root}: {e.strerror or e}") from None
    return where


def write_permissions(root: Path, name: str, grants: Grants, *, domain: int, cert: Any = None) -> Path:
    """Writes and signs enclave ``name``'s permissions for ``grants`` (its
    validity that of its certificate, as sros2's ``create_permission_file``);
    returns the signed file."""
    root = Path(root)
    where = enclave_dir(root, name)
    cert = cert if cert is not None else _load_cert(where / "cert.pem")
    document = permissions_xml(name, grants, domain, cert.not_valid_before_utc, cert.not_valid_after_utc).encode()
    ca_cert = _load_cert(root / PUBLIC / "permissions_ca.cert.pem")
    ca_key = _load_key(root / PRIVATE / "permissions_ca.key.pem")
    (where / "permissions.xml").write_bytes(document)
    signed = where / "permissions.p7s"
    signed.write_bytes(sign_smime(ca_cert, ca_key, document))
    return signed


def enclaves(root: Path) -> list[str]:
    """sros2's ``get_enclaves``: every enclave of the keystore (a directory
    under ``enclaves/`` holding ``key.pem``), sorted."""
    base = Path(root) / ENCLAVES
    found = {"/" + p.parent.relative_to(base).as_posix() for p in base.glob("**/key.pem")}
    return sorted("/" if n == "/." else n for n in found)


def grants_for(role: str, topics: Mapping[str, str | None] | None = None) -> Grants:
    """The grants of a role: ``node``, ``sim-robot`` or ``everything``
    (sros2's default policy), with the topic names ``topics`` overrides
    (``pose``, ``cmd``, ``odom``; ``delay_estimate``: ``"off"`` leaves the
    node's estimate topic out; a node's ``namespace``, ``follow`` and
    ``follow_pose``; a fleet's ``robots``, its namespaces joined by ``;``)."""
    t = dict(topics or {})
    if role == "node":
        return node_grants(
            t.get("pose"),
            t.get("cmd"),
            delay_estimate=t.get("delay_estimate") != "off",
            namespace=t.get("namespace") or "/",
            follow=t.get("follow"),
            follow_pose_topic=t.get("follow_pose"),
        )
    if role == "sim-robot":
        robots = [r for r in (t.get("robots") or "").split(";") if r]
        return robot_grants(t.get("pose"), t.get("odom"), t.get("cmd"), robots=robots)
    if role == "everything":
        return EVERYTHING
    raise KeystoreError(f"unknown role {role!r} (node, sim-robot, everything)")


def custom_grants(publish: Iterable[str], subscribe: Iterable[str]) -> Grants:
    """Grants of the given ROS topic names (each checked as ROS 2 checks a
    topic name; ``*`` patterns are allowed as DDS Security allows them)."""
    from delaytrack.ros.names import TopicNameError, ros_topic_name

    def check(name: str) -> str:
        if "*" in name or "?" in name:
            return name if name.startswith("/") else "/" + name
        try:
            return ros_topic_name(name)
        except TopicNameError as e:
            raise KeystoreError(str(e)) from None

    return Grants(tuple(check(n) for n in publish), tuple(check(n) for n in subscribe), role="custom")


# -- the command line ---------------------------------------------------------


def add_parser(sub: Any) -> None:
    """``delaytrack keystore create DIR`` and ``enclave DIR NAME`` (with
    ``--role`` and topic options), ``list DIR``."""
    ks = sub.add_parser("keystore", help="make an SROS2 keystore and enclaves for secured DDS (docs/safety.md)")
    verbs = ks.add_subparsers(dest="keystore_command", metavar="VERB", parser_class=type(ks))
    create = verbs.add_parser("create", help="a keystore: one CA, the signed governance (ros2 security create_keystore)")
    create.add_argument("dir", type=Path, metavar="DIR")
    create.add_argument("--domain", default=None, metavar="ID", help="the governance's domain (default: ROS_DOMAIN_ID, else 0, as sros2)")
    enclave = verbs.add_parser("enclave", help="an enclave: key, certificate, signed permissions (ros2 security create_enclave)")
    enclave.add_argument("dir", type=Path, metavar="DIR")
    enclave.add_argument("name", metavar="NAME", help="the enclave, e.g. /delaytrack/node")
    enclave.add_argument(
        "--role",
        choices=("node", "sim-robot", "everything"),
        default="everything",
        help="the topics it may use: the node's, the sim-robot's, or every topic (sros2's default; default)",
    )
    enclave.add_argument("--pose-topic", metavar="TOPIC", help="the pose topic of --role node or sim-robot")
    enclave.add_argument("--cmd-topic", metavar="TOPIC", help="the command topic of --role node or sim-robot")
    enclave.add_argument("--odom-topic", metavar="TOPIC", help="the odometry topic of --role sim-robot")
    enclave.add_argument("--no-delay-estimate", action="store_true", help="--role node without the delay estimate topic")
    enclave.add_argument(
        "--namespace", metavar="NS", help="--role node: the node's --namespace (its relative and private topics go under it)"
    )
    enclave.add_argument("--follow", metavar="NAME", help="--role node: the node's --follow (it reads that robot's pose and commands)")
    enclave.add_argument("--follow-pose-topic", metavar="TOPIC", help="--role node: the node's --follow-pose-topic")
    enclave.add_argument(
        "--robot",
        action="append",
        default=[],
        metavar="NAME",
        help="--role sim-robot: a robot of a fleet, as sim-robot --robot names it (NAME, or its NAME,DELAY,X,Y,THETA; repeatable)",
    )
    enclave.add_argument("--publish", action="append", default=[], metavar="TOPIC", help="publish only these topics (repeatable)")
    enclave.add_argument("--subscribe", action="append", default=[], metavar="TOPIC", help="subscribe only these topics (repeatable)")
    enclave.add_argument("--domain", default=None, metavar="ID", help="the permissions' domain (default: ROS_DOMAIN_ID, else 0, as sros2)")
    enclave.add_argument("--days", type=int, default=VALID_DAYS, help=f"the certificate's validity in days (default {VALID_DAYS})")
    listing = verbs.add_parser("list", help="the keystore's enclaves")
    listing.add_argument("dir", type=Path, metavar="DIR")


def _domain_option(text: str | None) -> int | None:
    return None if text is None else check_domain(text.strip())


def run_command(args: Any) -> int:
    """Runs ``delaytrack keystore``; :class:`KeystoreError` for bad input."""
    from delaytrack.ros.names import TopicNameError

    if args.keystore_command is None:
        raise KeystoreError("keystore needs a verb: create, enclave or list")
    if args.keystore_command == "create":
        root = create_keystore(args.dir, domain=_domain_option(args.domain))
        print(f"keystore {root}: CA {root / PUBLIC / 'ca.cert.pem'}, governance {root / ENCLAVES / 'governance.p7s'}")
        return 0
    if args.keystore_command == "list":
        if not is_keystore(args.dir):
            raise KeystoreError(f"{args.dir} is not a keystore")
        for name in enclaves(args.dir):
            print(name)
        return 0
    try:
        if args.publish or args.subscribe:
            grants = custom_grants(args.publish, args.subscribe)
        else:
            topics = {"pose": args.pose_topic, "cmd": args.cmd_topic, "odom": args.odom_topic}
            topics["delay_estimate"] = "off" if args.no_delay_estimate else None
            topics.update(namespace=args.namespace, follow=args.follow, follow_pose=args.follow_pose_topic, robots=";".join(args.robot))
            grants = grants_for(args.role, topics)
    except TopicNameError as e:
        raise KeystoreError(str(e)) from None
    where = create_enclave(args.dir, args.name, grants, domain=_domain_option(args.domain), days=args.days)
    pub, sub = dds_topics(grants)
    print(f"enclave {args.name}: {where} (publishes {len(pub)} topics, subscribes {len(sub)})")
    return 0
