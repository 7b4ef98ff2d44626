"""What the DDS graph holds: the topics others publish, with their types, as
ROS 2 names them, so that a node waiting for poses can say which pose-like
topics it does see ("did you mean /odom?"), and sim-robot waiting for
commands which Twist-like ones.

It reads Cyclone DDS's built-in publication topic (every writer the
participant has discovered, and each one's end). Bounded: at most
:data:`MAX_WRITERS` writers on :data:`MAX_TOPICS` topics are kept, and a
poll takes at most :data:`TAKE` samples.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

#: The DDS type names of poses a node could track from, and their ROS 2 names.
POSE_TYPES = {
    "geometry_msgs::msg::dds_::PoseStamped_": "geometry_msgs/msg/PoseStamped",
    "nav_msgs::msg::dds_::Odometry_": "nav_msgs/msg/Odometry",
    "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_": "geometry_msgs/msg/PoseWithCovarianceStamped",
}
#: The DDS type names of velocity commands, and their ROS 2 names.
COMMAND_TYPES = {
    "geometry_msgs::msg::dds_::Twist_": "geometry_msgs/msg/Twist",
    "geometry_msgs::msg::dds_::TwistStamped_": "geometry_msgs/msg/TwistStamped",
}
#: The type sim-robot obeys.
TWIST = COMMAND_TYPES["geometry_msgs::msg::dds_::Twist_"]
#: The node's own topics are under this (``/delaytrack/…``, or
#: ``/NS/delaytrack/…`` with a namespace): never a suggestion.
OWN_PREFIX = "/delaytrack/"
#: The most topics remembered, writers remembered, and samples taken per poll.
MAX_TOPICS, MAX_WRITERS, TAKE = 256, 1024, 256
#: A sample's ``instance_state`` while its writer lives (DDS_IST_ALIVE);
#: disposed (32) or without writers (64) when the writer is gone.
ALIVE = 16


def ros_name(dds_topic: str) -> str | None:
    """``rt/odom`` → ``/odom`` (ROS 2's topic prefix); None for a topic ROS 2 does not name."""
    return "/" + dds_topic[3:] if dds_topic.startswith("rt/") else None


def ros_type(dds_type: str) -> str:
    """``nav_msgs::msg::dds_::Odometry_`` → ``nav_msgs/msg/Odometry``."""
    if dds_type in POSE_TYPES:
        return POSE_TYPES[dds_type]
    parts = [p for p in dds_type.split("::") if p != "dds_"]
    return "/".join(parts).rstrip("_") if parts else dds_type


class Writers:
    """The writers alive, from the built-in publication topic's samples
    (:meth:`update`): a writer counts from its first sample to the one
    that says it is gone (disposed, or no writer left)."""

    def __init__(self) -> None:
        self._topic_of: dict[Any, str] = {}  # writer key → ROS topic name
        self._count: dict[str, int] = {}  # ROS topic name → writers alive on it
        #: ROS topic name → ROS type name, of the topics with a writer alive.
        self.topics: dict[str, str] = {}

    def update(self, samples: Iterable[Any]) -> None:
        """Takes in samples of ``BuiltinTopicDcpsPublication`` (``key``,
        ``topic_name``, ``type_name``, ``sample_info``)."""
        for sample in samples:
            key = getattr(sample, "key", None)
            if key is None:
                continue
            info = getattr(sample, "sample_info", None)
            gone = info is not None and (not getattr(info, "valid_data", True) or getattr(info, "instance_state", ALIVE) != ALIVE)
            if gone:
                self._forget(key)
                continue
            name = ros_name(str(getattr(sample, "topic_name", "")))
            if name is None or key in self._topic_of:
                continue
            if len(self._topic_of) >= MAX_WRITERS or (name not in self.topics and len(self.topics) >= MAX_TOPICS):
                continue
            self._topic_of[key] = name
            self._count[name] = self._count.get(name, 0) + 1
            self.topics[name] = ros_type(str(getattr(sample, "type_name", "")))

    def _forget(self, key: Any) -> None:
        name = self._topic_of.pop(key, None)
        if name is None:
            return
        self._count[name] -= 1
        if self._count[name] == 0:
            del self._count[name], self.topics[name]

    def of_types(self, types: Iterable[str]) -> list[tuple[str, str]]:
        """The topics carrying one of the ROS ``types``, (topic, type),
        sorted; the node's own (``…/delaytrack/…``) left out."""
        wanted = set(types)
        return sorted((t, k) for t, k in self.topics.items() if k in wanted and OWN_PREFIX not in t)


class Graph:
    """The publications seen on ``participant``'s domain (its own included)."""

    def __init__(self, participant: Any):
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication

        self._reader = BuiltinDataReader(participant, BuiltinTopicDcpsPublication)
        self.writers = Writers()

    @property
    def topics(self) -> dict[str, str]:
        """ROS topic name → ROS type name, of the topics with a writer alive."""
        return self.writers.topics

    def poll(self) -> None:
        """Takes what was discovered (and what ended) since the last poll."""
        self.writers.update(self._reader.take(N=TAKE))

    def pose_like(self) -> list[tuple[str, str]]:
        """The topics carrying a pose type, (topic, type), sorted; the
        node's own (``…/delaytrack/…``) left out."""
        return self.writers.of_types(POSE_TYPES.values())

    def command_like(self) -> list[tuple[str, str]]:
        """The topics carrying a velocity command (Twist, TwistStamped),
        (topic, type), sorted; the node's own (``…/delaytrack/command``) left out."""
        return self.writers.of_types(COMMAND_TYPES.values())


def _listed(seen: list[tuple[str, str]]) -> str:
    return ", ".join(f"{t} ({k})" for t, k in seen[:8])


def not_matched(topic: str, found: str, wanted: str, fix: str) -> str:
    """What to say of a writer of ``topic`` (of ROS type ``found``) that the
    graph shows while nothing arrives from it: its type is not ``wanted``
    (then ``fix`` says what to change), or it is and the match failed."""
    if found != wanted:
        return f"a writer of {topic} is seen but not matched: it publishes {found}, not {wanted} ({fix})"
    return f"a writer of {topic} ({found}) is seen but not matched (its type information, QoS or partition differ?)"


def did_you_mean(topic: str, wanted_type: str, seen: list[tuple[str, str]]) -> str:
    """A hint for a node that waits on ``topic`` (of ``wanted_type``) and
    sees the pose-like topics ``seen``; called while no pose arrives, so a
    writer of ``topic`` among them is one seen but not matched."""
    awaited = [k for t, k in seen if t == topic]
    others = [(t, k) for t, k in seen if t != topic]
    if awaited:
        found = awaited[0]
        readable = {"nav_msgs/msg/Odometry": "--pose-type odom?", "geometry_msgs/msg/PoseStamped": "--pose-type pose?"}
        note = not_matched(topic, found, wanted_type, readable.get(found, "the node reads PoseStamped or Odometry"))
        return note + (f"; other pose-like topics here: {_listed(others)}" if others else "")
    if not others:
        return "no pose-like topic is published on this domain (ROS_DOMAIN_ID, the DDS configuration, the robot's side?)"
    listed = _listed(others)
    same = [t for t, k in others if k == wanted_type]
    best = same[0] if same else others[0][0]
    kind = "" if same else " with --pose-type " + ("odom" if dict(others)[best].endswith("Odometry") else "pose")
    return f"pose-like topics here: {listed}; did you mean --pose-topic {best}{kind}?"


def did_you_mean_command(
    topic: str, seen: list[tuple[str, str]], matched: int = 0, option: str = "--cmd-topic ", exclude: Iterable[str] = ()
) -> str:
    """A hint for a robot that waits for geometry_msgs/Twist on ``topic``,
    has ``matched`` writers matched there, and sees the Twist-like topics
    ``seen`` (the ``exclude`` ones left out: a fleet's other robots');
    ``option`` begins the suggestion (``--cmd-topic /robot1/cmd_vel``)."""
    skip = set(exclude)
    seen = [(t, k) for t, k in seen if t not in skip]
    awaited = [k for t, k in seen if t == topic]
    others = [(t, k) for t, k in seen if t != topic]
    if matched:
        note = f"{matched} writer{'s' if matched > 1 else ''} of {topic} matched, sending nothing"
    elif awaited:
        note = not_matched(topic, awaited[0], TWIST, "a node without --stamped?")
    else:
        note = ""
    if note:
        return note + (f"; other Twist-like topics here: {_listed(others)}" if others else "")
    if not others:
        return "no Twist-like topic is published on this domain (ROS_DOMAIN_ID, the DDS configuration, is the node running?)"
    same = [t for t, k in others if k == TWIST]
    best = same[0] if same else others[0][0]
    kind = "" if same else f" (it carries {dict(others)[best]}: a node without --stamped)"
    return f"Twist-like topics here: {_listed(others)}; did you mean {option}{best}{kind}?"
