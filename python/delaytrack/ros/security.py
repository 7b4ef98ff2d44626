"""DDS Security for the project's participants, set up as SROS2 sets it up.

The environment ROS 2 reads (rcl's ``security.c``), with its meanings:

``ROS_SECURITY_ENABLE``
    ``true`` (exactly) turns security on; anything else leaves it off.
``ROS_SECURITY_STRATEGY``
    ``Enforce`` (exactly): without a usable keystore nothing starts.
    Anything else is Permissive: the participant runs unsecured, with a
    warning.
``ROS_SECURITY_KEYSTORE``
    The keystore's root (``ros2 security create_keystore`` or
    ``delaytrack keystore create``).
``ROS_SECURITY_ENCLAVE_OVERRIDE``
    The enclave to use; ``delaytrack node --security-enclave`` is the
    command line's name for it and wins over the variable. Without either,
    the enclave is ``/`` (rcl's default: ``KEYSTORE/enclaves`` itself).

The enclave's directory, ``KEYSTORE/enclaves/<enclave>``, must hold the six
files rmw_dds_common's ``get_security_files`` looks up (``identity_ca.cert.pem``,
``cert.pem``, ``key.pem``, ``permissions_ca.cert.pem``, ``governance.p7s``,
``permissions.p7s``; ``crl.pem`` optional). They go into the participant's
QoS as the ``dds.sec.*`` properties with ``file:`` URIs, the mapping
rmw_cyclonedds_cpp's ``configure_qos_for_security`` makes, together with
the three plugin libraries and their entry points. The loopback Cyclone
configuration (``CYCLONEDDS_URI``) stays the base: security is a property
of the participant, not a second network set-up.

Only a Cyclone DDS built with security has the plugins
(``libdds_security_auth``, ``_ac``, ``_crypto``): the PyPI wheel has none;
``make install-secure`` installs Debian's Cyclone DDS 0.10.2, which has them,
and the binding built against it (docs/safety.md).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ENABLE = "ROS_SECURITY_ENABLE"
STRATEGY = "ROS_SECURITY_STRATEGY"
KEYSTORE = "ROS_SECURITY_KEYSTORE"
ENCLAVE_OVERRIDE = "ROS_SECURITY_ENCLAVE_OVERRIDE"

#: rmw_dds_common's security files: (attribute, file name), in its order.
REQUIRED_FILES = (
    ("IDENTITY_CA", "identity_ca.cert.pem"),
    ("CERTIFICATE", "cert.pem"),
    ("PRIVATE_KEY", "key.pem"),
    ("PERMISSIONS_CA", "permissions_ca.cert.pem"),
    ("GOVERNANCE", "governance.p7s"),
    ("PERMISSIONS", "permissions.p7s"),
)
#: The Cyclone property each file's URI goes in (rmw_cyclonedds_cpp).
FILE_PROPERTIES = {
    "IDENTITY_CA": "dds.sec.auth.identity_ca",
    "CERTIFICATE": "dds.sec.auth.identity_certificate",
    "PRIVATE_KEY": "dds.sec.auth.private_key",
    "PERMISSIONS_CA": "dds.sec.access.permissions_ca",
    "GOVERNANCE": "dds.sec.access.governance",
    "PERMISSIONS": "dds.sec.access.permissions",
    "CRL": "org.eclipse.cyclonedds.sec.auth.crl",
}
#: The plugins: (property prefix, library, init, finalize), as rmw_cyclonedds_cpp.
PLUGINS = (
    ("dds.sec.auth", "dds_security_auth", "init_authentication", "finalize_authentication"),
    ("dds.sec.crypto", "dds_security_crypto", "init_crypto", "finalize_crypto"),
    ("dds.sec.access", "dds_security_ac", "init_access_control", "finalize_access_control"),
)
#: Where Debian's libddsc0debian puts the plugins, beside its libddsc
#: (its libddsc's RUNPATH does not reach there, so they are named by path).
_DEBIAN_PLUGIN_DIR = "libddsc0debian"


_warned: set[str] = set()


def _warn(problem: str) -> None:
    """Permissive's one line on stderr, once per process for each problem
    (the command line checks before the participant is opened, and then
    the participant's QoS is made)."""
    if problem not in _warned:
        _warned.add(problem)
        print(f"delaytrack: warning: security: {problem}; running without security ({STRATEGY} is not Enforce)", file=sys.stderr)


class SecurityError(ValueError):
    """Security is enforced and cannot be set up: the message names the
    missing file or variable (the command line prints it on one line and
    exits 2, before any participant exists)."""


@dataclass(frozen=True)
class SecuritySettings:
    """What a secured participant is given: the enclave and its files."""

    enclave: str
    directory: Path
    #: attribute (``IDENTITY_CA``, ..., ``CRL``) → ``file:`` URI.
    files: Mapping[str, str]
    enforce: bool

    def properties(self, plugin_dir: Path | None = None) -> list[tuple[str, str]]:
        """The participant's ``dds.sec.*`` QoS properties, in
        rmw_cyclonedds_cpp's order. ``plugin_dir``: the plugins' directory
        when Cyclone cannot find them by name (their path is given instead)."""
        props = [(FILE_PROPERTIES[attr], self.files[attr]) for attr, _ in REQUIRED_FILES]
        for prefix, library, init, finalize in PLUGINS:
            path = library if plugin_dir is None else str(plugin_dir / f"lib{library}.so")
            props += [(f"{prefix}.library.path", path), (f"{prefix}.library.init", init), (f"{prefix}.library.finalize", finalize)]
        if "CRL" in self.files:
            props.append((FILE_PROPERTIES["CRL"], self.files["CRL"]))
        return props


def enabled(environ: Mapping[str, str] | None = None) -> bool:
    """rcl's ``rcl_security_enabled``: ``ROS_SECURITY_ENABLE`` is ``true``."""
    return (os.environ if environ is None else environ).get(ENABLE, "") == "true"


def enforced(environ: Mapping[str, str] | None = None) -> bool:
    """rcl's ``rcl_get_enforcement_policy``: ``ROS_SECURITY_STRATEGY`` is ``Enforce``."""
    return (os.environ if environ is None else environ).get(STRATEGY, "") == "Enforce"


def enclave_name(environ: Mapping[str, str] | None = None, override: str | None = None) -> str:
    """The enclave: ``override``, else the command line's
    ``--security-enclave`` (:func:`set_enclave`), else
    ``ROS_SECURITY_ENCLAVE_OVERRIDE``, else ``/``."""
    env = os.environ if environ is None else environ
    return override or _enclave_option or env.get(ENCLAVE_OVERRIDE, "") or "/"


def _find(environ: Mapping[str, str], override: str | None) -> tuple[SecuritySettings | None, str]:
    """The settings, or ``None`` and why (the first missing thing named)."""
    from delaytrack.keystore import KeystoreError, enclave_dir

    keystore = environ.get(KEYSTORE, "")
    if not keystore:
        return None, f"{ENABLE}=true but {KEYSTORE} is not set"
    name = enclave_name(environ, override)
    try:
        directory = enclave_dir(Path(keystore), name)
    except KeystoreError as e:
        return None, str(e)
    if not directory.is_dir():
        return None, f"enclave {name}: directory {directory} does not exist"
    files: dict[str, str] = {}
    for attr, filename in REQUIRED_FILES:
        path = directory / filename
        if not path.is_file():
            return None, f"enclave {name}: {path} is missing"
        if not os.access(path, os.R_OK):
            return None, f"enclave {name}: {path} cannot be read"
        files[attr] = "file:" + path.absolute().as_posix()
    expired = _expired(directory / "cert.pem")
    if expired:
        return None, f"enclave {name}: {directory / 'cert.pem'} {expired}"
    crl = directory / "crl.pem"
    if crl.is_file():
        files["CRL"] = "file:" + crl.absolute().as_posix()
    return SecuritySettings(name, directory, files, enforced(environ)), ""


def _expired(cert: Path) -> str:
    """Why the certificate is not valid now ("expired on ...", "is not valid
    before ...", "is not a PEM certificate"), or ``""``. Cyclone's
    authentication refuses such a certificate when the participant is
    created; found here, the command line can name it before that."""
    import datetime

    try:
        from cryptography import x509
    except ImportError:  # the check is Cyclone's alone then
        return ""
    try:
        c = x509.load_pem_x509_certificate(cert.read_bytes())
    except (OSError, ValueError):
        return "is not a PEM certificate"
    now = datetime.datetime.now(datetime.UTC)
    if now > c.not_valid_after_utc:
        return f"expired on {c.not_valid_after_utc:%Y-%m-%d %H:%M:%S} UTC"
    if now < c.not_valid_before_utc:
        return f"is not valid before {c.not_valid_before_utc:%Y-%m-%d %H:%M:%S} UTC"
    return ""


def settings(environ: Mapping[str, str] | None = None, override: str | None = None) -> SecuritySettings | None:
    """The security settings the environment asks for, or ``None`` to run
    unsecured (rcl's ``rcl_get_security_options_from_environment``).

    Raises
    ------
    SecurityError
        Security is on and enforced, and the keystore, the enclave or one of
        its files is missing or unreadable; the message names it. Permissive,
        the same problem gives one warning on stderr and ``None``.
    """
    env = os.environ if environ is None else environ
    if not enabled(env):
        return None
    found, problem = _find(env, override)
    if found is not None:
        return found
    if enforced(env):
        raise SecurityError(f"security: {problem} ({STRATEGY}=Enforce)")
    _warn(problem)
    return None


def plugin_dir() -> Path | None:
    """The directory of the loaded Cyclone DDS's security plugins when they
    are not where its library loader looks by name (Debian's
    ``libddsc0debian/``), else ``None``."""
    lib = _cyclone_library()
    if lib is None:
        return None
    real = lib.resolve().parent
    if (real / "libdds_security_auth.so").is_file():
        return None
    debian = real / _DEBIAN_PLUGIN_DIR
    if (debian / "libdds_security_auth.so").is_file():
        return debian
    return None


def has_plugins() -> bool:
    """Whether the Cyclone DDS the binding loads ships the security plugins
    (the PyPI wheel does not)."""
    lib = _cyclone_library()
    if lib is None:
        return False
    real = lib.resolve().parent
    if any((d / "libdds_security_auth.so").is_file() for d in (real, real / _DEBIAN_PLUGIN_DIR)):
        return True
    return any((Path(d) / "libdds_security_auth.so").is_file() for d in os.environ.get("LD_LIBRARY_PATH", "").split(":") if d)


def _cyclone_library() -> Path | None:
    try:
        from cyclonedds.__library__ import library_path
    except ImportError:
        return None
    return Path(library_path)


def check(environ: Mapping[str, str] | None = None, override: str | None = None) -> SecuritySettings | None:
    """:func:`settings`, and with them, a Cyclone DDS that can use them:
    enforced security on a Cyclone without the plugins is a
    :class:`SecurityError`; permissive, a warning and ``None``. The command
    line calls this before it opens any participant."""
    env = os.environ if environ is None else environ
    found = settings(env, override)
    if found is None or has_plugins():
        return found
    problem = "this Cyclone DDS has no security plugins (the PyPI wheel has none; make install-secure, docs/safety.md)"
    if found.enforce:
        raise SecurityError(f"security: {problem} ({STRATEGY}=Enforce)")
    _warn(problem)
    return None


def participant_qos(environ: Mapping[str, str] | None = None, override: str | None = None) -> Any:
    """The QoS of one of the project's DomainParticipants: empty unsecured;
    secured, the enclave's ``dds.sec.*`` properties and, as
    rmw_cyclonedds_cpp, the user data ``enclave=<name>;``. The enclave
    is :func:`enclave_name`'s. On the 0.10 binding of the secure stack, it first
    adds the two calls the node makes that 0.10 lacks
    (:mod:`delaytrack.ros.cyclone_compat`).

    Raises
    ------
    SecurityError
        As :func:`check`.
    """
    from cyclonedds.core import Policy, Qos

    from delaytrack.ros import cyclone_compat

    cyclone_compat.install()
    found = check(environ, override)
    if found is None:
        # As rmw_cyclonedds: every ROS 2 participant names its enclave, "/" unsecured.
        return Qos(Policy.Userdata(b"enclave=/;"))
    where = plugin_dir()
    policies: list[Any] = [Policy.Property(key, value) for key, value in found.properties(where)]
    policies.append(Policy.Userdata(f"enclave={found.enclave};".encode()))
    return Qos(*policies)


_enclave_option: str | None = None


def set_enclave(name: str | None) -> None:
    """Records the command line's ``--security-enclave`` for every
    participant the process opens (it wins over ``ROS_SECURITY_ENCLAVE_OVERRIDE``)."""
    global _enclave_option
    if name is not None:
        from delaytrack.keystore import KeystoreError, check_enclave_name

        try:
            check_enclave_name(name)
        except KeystoreError as e:
            raise SecurityError(f"--security-enclave: {e}") from None
    _enclave_option = name
