"""The node's namespace and the names of its topics, as ROS 2 makes them
(``rmw_validate_namespace``, ``rcl_expand_topic_name``; no DDS needed: the
command line checks its options with this before any participant exists).

A node named ``delaytrack`` in namespace ``/NS``:

- an absolute topic name (``/cmd_vel``) is used as it is;
- a relative one (``cmd_vel``) is put under the namespace: ``/NS/cmd_vel``;
- a private one (``~/reference``, ``~`` alone) under the node's own name:
  ``/NS/delaytrack/reference``. The node's own topics are private names, so
  in the root namespace they are ``/delaytrack/...`` as before;
- the substitutions ``{node}``, ``{ns}`` and ``{namespace}`` are expanded.

The result is then checked by the rules of a full topic name
(:func:`delaytrack.ros.names.ros_topic_name`).
"""

from __future__ import annotations

import re

from delaytrack.ros.names import TopicNameError, ros_topic_name

#: The node's name in the ROS 2 graph.
NODE_NAME = "delaytrack"
#: The longest namespace ROS 2 takes (``RMW_NAMESPACE_MAX_LENGTH``: 255 less
#: 8 characters reserved for DDS prefixes, less 2 for the shortest topic).
MAX_NAMESPACE_LENGTH = 245
#: The longest full topic name (``RMW_TOPIC_MAX_NAME_LENGTH``).
MAX_TOPIC_LENGTH = 247

_NAME_CHARS = re.compile(r"[A-Za-z0-9_/]*")
_RELATIVE_CHARS = re.compile(r"[A-Za-z0-9_/~{}]*")
_SUBSTITUTION = re.compile(r"\{([^{}]*)\}")


class NamespaceError(ValueError):
    """A namespace that ROS 2 would refuse (the message says which rule)."""


def check_namespace(text: str, option: str = "--namespace") -> str:
    """``text`` as a fully qualified ROS 2 namespace: ``/`` for the root,
    else ``/a/b`` (a relative ``a/b`` is made absolute, as rclcpp does).
    The rules of ``rmw_validate_namespace``: only letters, digits, ``_``
    and ``/``; no ``//``; no trailing ``/`` (but the root); no part starting
    with a digit; at most :data:`MAX_NAMESPACE_LENGTH` characters.

    Raises
    ------
    NamespaceError
        Naming ``option`` and the rule broken.
    """

    def refuse(why: str) -> NamespaceError:
        return NamespaceError(f"{option} {text!r}: not a ROS namespace: {why}")

    if not text:
        raise refuse("it is empty (the root namespace is '/')")
    if not _NAME_CHARS.fullmatch(text):
        bad = sorted({c for c in text if not (c.isascii() and (c.isalnum() or c in "_/"))})
        raise refuse(f"it may hold only letters, digits, '_' and '/', not {''.join(bad)!r}")
    name = text if text.startswith("/") else "/" + text
    if name == "/":
        return name
    if "//" in name:
        raise refuse("it must not hold '//'")
    if name.endswith("/"):
        raise refuse("it must not end with '/'")
    if any(part[0].isdigit() for part in name[1:].split("/")):
        raise refuse("no part of it may start with a digit")
    if len(name) > MAX_NAMESPACE_LENGTH:
        raise refuse(f"{len(name)} characters, more than the {MAX_NAMESPACE_LENGTH} allowed")
    return name


def expand_topic(text: str, namespace: str = "/", node: str = NODE_NAME) -> str:
    """The full name of topic ``text`` for node ``node`` in ``namespace``
    (fully qualified, :func:`check_namespace`), by the rules of the module's
    docs; then checked as a full topic name.

    Raises
    ------
    TopicNameError
        Naming the rule broken: a ``~`` not at the start or not followed by
        ``/``, an unknown or unclosed substitution, or a full name ROS 2
        refuses (:func:`delaytrack.ros.names.ros_topic_name`).
    """

    def refuse(why: str) -> TopicNameError:
        return TopicNameError(f"invalid ROS topic name {text!r}: {why}")

    if not text:
        raise refuse("it is empty")
    if not _RELATIVE_CHARS.fullmatch(text):
        bad = sorted({c for c in text if not (c.isascii() and (c.isalnum() or c in "_/~{}"))})
        raise refuse(f"it may hold only letters, digits, '_' and '/', not {''.join(bad)!r}")
    if "~" in text[1:] or (text.startswith("~") and text not in ("~",) and not text.startswith("~/")):
        raise refuse("'~' (the node's private namespace) may only start it, alone or as '~/'")
    private = f"{namespace.rstrip('/')}/{node}"

    def substitute(match: re.Match[str]) -> str:
        key = match.group(1)
        if key == "node":
            return node
        if key in ("ns", "namespace"):
            return namespace.rstrip("/")  # "{ns}/x": "/NS/x", "/x" in the root
        raise refuse(f"unknown substitution {{{key}}} (ROS 2 knows {{node}}, {{ns}} and {{namespace}})")

    name = _SUBSTITUTION.sub(substitute, text)
    if "{" in name or "}" in name:
        raise refuse("a '{' or '}' outside a substitution {node}, {ns}, {namespace}")
    if name.startswith("~"):
        name = private + name[1:]
    elif not name.startswith("/"):
        name = f"{namespace.rstrip('/')}/{name}"
    try:
        full = ros_topic_name(name)
    except TopicNameError as e:
        raise refuse(str(e).split(": ", 1)[-1] + ("" if name == text else f" (it expands to {name!r})")) from None
    if len(full) > MAX_TOPIC_LENGTH:
        raise refuse(f"it expands to {len(full)} characters, more than the {MAX_TOPIC_LENGTH} allowed")
    return full


def check_topic(text: str) -> str:
    """``text`` as given, if it is a topic name ROS 2 expands (relative,
    absolute or private) in some namespace: the command line's check, before
    the namespace is known. Raises :class:`TopicNameError` otherwise."""
    expand_topic(text)
    return text


def in_namespace(namespace: str, name: str) -> str:
    """``name`` (a relative name) under ``namespace``: the topic another
    robot's node in ``namespace`` publishes as ``name``."""
    return expand_topic(name, namespace)
