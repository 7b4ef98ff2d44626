"""ROS 2 topic names, checked as ROS 2 checks them (no DDS needed: the
command line checks its topic options with this before any participant
exists)."""

from __future__ import annotations

import re


class TopicNameError(ValueError):
    """A topic name that ROS 2 would refuse (the message says which rule)."""


#: The characters of a ROS 2 topic name once substitutions are expanded.
_TOPIC_CHARS = re.compile(r"[A-Za-z0-9_/]*")


def ros_topic_name(text: str) -> str:
    """``text`` as a fully qualified ROS 2 topic name (``a/b`` → ``/a/b``:
    the node has no namespace of its own), checked by the rules ROS 2's
    ``rcl_validate_topic_name`` applies after expansion: not empty; only
    letters, digits, ``_`` and ``/``; no ``//``; not ending in ``/``; no
    part starting with a digit. ``~`` and ``{…}`` substitutions are refused,
    since they name a node's namespace this node does not have.

    Raises
    ------
    TopicNameError
        Naming the rule broken.
    """

    def refuse(why: str) -> TopicNameError:
        return TopicNameError(f"invalid ROS topic name {text!r}: {why}")

    if not text:
        raise refuse("it is empty")
    if "~" in text or "{" in text or "}" in text:
        raise refuse("substitutions (~, {...}) are not supported; give the full name")
    if not _TOPIC_CHARS.fullmatch(text):
        bad = sorted({c for c in text if not (c.isascii() and (c.isalnum() or c in "_/"))})
        raise refuse(f"it may hold only letters, digits, '_' and '/', not {''.join(bad)!r}")
    name = text if text.startswith("/") else "/" + text
    if name == "/":
        raise refuse("it names no topic")
    if name.endswith("/"):
        raise refuse("it must not end with '/'")
    if "//" in name:
        raise refuse("it must not hold '//'")
    if any(part[0].isdigit() for part in name[1:].split("/")):
        raise refuse("no part of it may start with a digit")
    return name
