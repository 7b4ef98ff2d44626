"""Topic names and QoS as ROS 2 sets them."""

from __future__ import annotations

import functools
import os
import re

from cyclonedds.core import Policy, Qos
from cyclonedds.util import duration

from delaytrack.ros.names import ros_topic_name


def dds_topic_name(ros_topic: str) -> str:
    """ROS 2 topic ``/a/b`` → DDS topic ``rt/a/b`` (a leading ``/`` is
    implied); :class:`delaytrack.ros.names.TopicNameError` for a name ROS 2
    would refuse."""
    return "rt" + ros_topic_name(ros_topic)


def limit_sample_size(max_bytes: int) -> None:
    """Makes Cyclone DDS drop, in this process, every sample whose
    serialised size exceeds ``max_bytes`` as it arrives, before any reader
    holds it (``Internal/MaxSampleSize``, added to ``CYCLONEDDS_URI`` as an
    XML fragment after the user's configuration). It applies to the
    participants created after the call, and only to the first of a domain
    in a process."""
    fragment = f"<CycloneDDS><Domain><Internal><MaxSampleSize>{int(max_bytes)}B</MaxSampleSize></Internal></Domain></CycloneDDS>"
    current = os.environ.get("CYCLONEDDS_URI", "")
    if fragment not in current:
        os.environ["CYCLONEDDS_URI"] = f"{current},{fragment}" if current else fragment


#: Cyclone DDS's RTPS vendor id (the OMG's list: 1.16); every other vendor
#: id 1.N Cyclone can list (1 < N <= 32) is a foreign vendor's: OpenDDS 1.3,
#: Fast DDS 1.15, Dust DDS 1.20, … (RTI's, 1.1, is outside what it lists).
CYCLONE_VENDOR = "1.16"
FOREIGN_VENDORS = ",".join(f"1.{n}" for n in range(2, 33) if f"1.{n}" != CYCLONE_VENDOR)
_IGNORE_ELEMENT = "IgnoreTypeInformation"


def _configured_elsewhere(uri: str, element: str) -> bool:
    """Whether the configuration ``uri`` (``CYCLONEDDS_URI``: inline XML and
    files, comma-separated, as Cyclone reads it) names ``element``
    (case-insensitively; XML comments left out). An unreadable file names
    nothing here: Cyclone refuses it itself when the participant starts."""
    texts = [uri]
    for token in uri.split(","):
        token = token.strip()
        if not token or token.startswith("<"):
            continue
        path = token[len("file://") :] if token.startswith("file://") else token
        try:
            with open(path, encoding="utf-8", errors="replace") as f:
                texts.append(f.read(1 << 20))
        except OSError:
            continue
    pattern = re.compile(r"<\s*" + re.escape(element) + r"\b", re.IGNORECASE)
    return any(pattern.search(re.sub(r"<!--.*?-->", "", t, flags=re.DOTALL)) for t in texts)


@functools.cache
def _library_knows(element: str) -> bool:
    """Whether the loaded Cyclone C library has the configuration element
    ``element`` (its name is in the library's table of elements; Cyclone
    refuses a configuration with an element it does not know, so 0.10's
    participant would not start with one of 11's)."""
    try:
        from cyclonedds.__library__ import library_path

        with open(library_path, "rb") as f:
            return element.encode() in f.read()
    except (ImportError, OSError):
        return False


def ignore_foreign_type_information() -> bool:
    """Makes Cyclone DDS, in this process, match other vendors' readers and
    writers on their type names alone, as ROS 2's own Cyclone layer does:
    the XTypes type information in their discovery data is ignored
    (``Compatibility/IgnoreTypeInformation`` for every vendor id but
    Cyclone's, :data:`FOREIGN_VENDORS`, added to ``CYCLONEDDS_URI`` as an
    XML fragment after the user's configuration, like
    :func:`limit_sample_size`). Without it a writer whose type information
    differs from the node's and whose vendor answers no type lookup stays
    unmatched (Dust DDS 0.16: no pose ever arrives).

    Nothing is added when the user's configuration names the element
    itself (their setting stands, an empty one included) or when the
    loaded C library does not know it (Cyclone 0.10, the secure stack's).
    Returns whether it was added. Applies to participants created after
    the call, and only to the first of a domain in a process
    (docs/deploying.md, "Other DDS vendors")."""
    current = os.environ.get("CYCLONEDDS_URI", "")
    if _configured_elsewhere(current, _IGNORE_ELEMENT) or not _library_knows(_IGNORE_ELEMENT):
        return False
    fragment = (
        f"<CycloneDDS><Domain><Compatibility><{_IGNORE_ELEMENT}>{FOREIGN_VENDORS}</{_IGNORE_ELEMENT}></Compatibility></Domain></CycloneDDS>"
    )
    os.environ["CYCLONEDDS_URI"] = f"{current},{fragment}" if current else fragment
    return True


def domain_id() -> int:
    """``ROS_DOMAIN_ID`` (default 0), as ROS 2 reads it."""
    raw = os.environ.get("ROS_DOMAIN_ID", "0").strip() or "0"
    value = int(raw)
    if not 0 <= value <= 232:
        raise ValueError(f"ROS_DOMAIN_ID={raw} is outside 0..232")
    return value


#: The node's live reference in (nav_msgs/Path) and, for viewers, the
#: reference it will follow and the pose it predicts (see delaytrack.ros.node).
PATH_TOPIC = "/delaytrack/reference"
REFERENCE_PATH_TOPIC = "/delaytrack/reference_path"
PREDICTED_POSE_TOPIC = "/delaytrack/predicted_pose"

#: Sensor data (vrpn_mocap, the robot's odometry readers): best effort, keep last 5.
SENSOR_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
#: Commands (cmd_vel, as turtlebot3_node subscribes): reliable, keep last 10.
COMMAND_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.History.KeepLast(10),
    Policy.Durability.Volatile,
)
#: Paths (/delaytrack/reference in, /delaytrack/reference_path out): reliable,
#: keep last 1, transient local, so a path published before its reader starts
#: still reaches it (the QoS ROS 2 gives latched topics such as /map).
PATH_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.History.KeepLast(1),
    Policy.Durability.TransientLocal,
)
#: A second reader of /delaytrack/reference: reliable, keep last 1, volatile.
#: A transient-local reader matches only transient-local writers; this one
#: matches the ROS 2 default (volatile) as well, e.g. a planner's /plan.
PATH_VOLATILE_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.History.KeepLast(1),
    Policy.Durability.Volatile,
)
#: The node's state for viewers (/delaytrack/predicted_pose): reliable, keep
#: last 10, volatile; matches the reliable and the best-effort readers (RViz,
#: Foxglove) alike.
STATE_QOS = COMMAND_QOS
#: Samples the node takes from its pose reader per tick, at most: the
#: reader's history depth. A flood from another writer displaces the
#: source's samples only above ``POSE_BATCH`` samples per control period
#: (12.8 kHz at 50 Hz).
POSE_BATCH = 256
#: The node's pose reader: best effort, keep last :data:`POSE_BATCH`,
#: volatile (it matches the writers :data:`SENSOR_QOS` describes).
POSE_READER_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(POSE_BATCH), Policy.Durability.Volatile)
#: The node's watch on its own command topic (who else publishes there):
#: best effort, keep last 1, so its own writer never waits on it.
MONITOR_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1), Policy.Durability.Volatile)
