"""What the DDS graph holds: the topics others publish, with their types, as
ROS 2 names them, so that a node waiting for poses can say which pose-like
topics it does see ("did you mean /odom?").

It reads Cyclone DDS's built-in publication topic (every writer the
participant has discovered). Bounded: at most :data:`MAX_TOPICS` topics are
kept, and a poll takes at most :data:`TAKE` samples.
"""

from __future__ import annotations

from typing import Any

#: The DDS type names of poses a node could track from, and their ROS 2 names.
POSE_TYPES = {
    "geometry_msgs::msg::dds_::PoseStamped_": "geometry_msgs/msg/PoseStamped",
    "nav_msgs::msg::dds_::Odometry_": "nav_msgs/msg/Odometry",
    "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_": "geometry_msgs/msg/PoseWithCovarianceStamped",
}
#: The node's own topics begin so: never a suggestion.
OWN_PREFIX = "/delaytrack/"
#: The most topics remembered, and samples taken per poll.
MAX_TOPICS, TAKE = 256, 256


def ros_name(dds_topic: str) -> str | None:
    """``rt/odom`` → ``/odom`` (ROS 2's topic prefix); None for a topic ROS 2 does not name."""
    return "/" + dds_topic[3:] if dds_topic.startswith("rt/") else None


def ros_type(dds_type: str) -> str:
    """``nav_msgs::msg::dds_::Odometry_`` → ``nav_msgs/msg/Odometry``."""
    if dds_type in POSE_TYPES:
        return POSE_TYPES[dds_type]
    parts = [p for p in dds_type.split("::") if p != "dds_"]
    return "/".join(parts).rstrip("_") if parts else dds_type


class Graph:
    """The publications seen on ``participant``'s domain (its own included)."""

    def __init__(self, participant: Any):
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication

        self._reader = BuiltinDataReader(participant, BuiltinTopicDcpsPublication)
        #: ROS topic name → ROS type name.
        self.topics: dict[str, str] = {}

    def poll(self) -> None:
        """Takes what was discovered since the last poll."""
        for sample in self._reader.take(N=TAKE):
            name = ros_name(str(getattr(sample, "topic_name", "")))
            if name is not None and (name in self.topics or len(self.topics) < MAX_TOPICS):
                self.topics[name] = ros_type(str(getattr(sample, "type_name", "")))

    def pose_like(self) -> list[tuple[str, str]]:
        """The topics carrying a pose type, (topic, type), sorted; the
        node's own (``/delaytrack/…``) left out."""
        return sorted((t, k) for t, k in self.topics.items() if k in POSE_TYPES.values() and not t.startswith(OWN_PREFIX))


def did_you_mean(topic: str, wanted_type: str, seen: list[tuple[str, str]]) -> str:
    """A hint for a node that waits on ``topic`` (of ``wanted_type``) and
    sees the pose-like topics ``seen``."""
    others = [(t, k) for t, k in seen if t != topic]
    if not others:
        return "no pose-like topic is published on this domain (ROS_DOMAIN_ID, the DDS configuration, the robot's side?)"
    listed = ", ".join(f"{t} ({k})" for t, k in others[:8])
    same = [t for t, k in others if k == wanted_type]
    best = same[0] if same else others[0][0]
    kind = "" if same else " with --pose-type " + ("odom" if dict(others)[best].endswith("Odometry") else "pose")
    return f"pose-like topics here: {listed}; did you mean --pose-topic {best}{kind}?"
