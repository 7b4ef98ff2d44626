"""ROS 2 message definitions (``.msg`` text) of the types delaytrack logs.

A rosbag2 MCAP file carries, for each message type, a schema of encoding
``ros2msg`` named ``pkg/msg/Type`` whose data is the type's own ``.msg``
text followed by the text of every type it uses, each after a line of 80
``=`` and a line ``MSG: pkg/Type``. Readers (``ros2 bag``, Foxglove,
``rosbags``) build the CDR decoder from that text alone, so it must agree
field for field with the CDR that :mod:`delaytrack.ros.msgs` writes.

The texts are those of ROS 2 Jazzy without comments; the dependencies
follow in depth-first order of first use, which is the order the
``rosbags`` library generates (``tests/test_bag.py`` compares the two).
ROS 2 Humble's ``rcl_interfaces/msg/Log`` declares its level constants as
``byte`` instead of ``uint8``; the fields, and so the CDR, are the same.
"""

from __future__ import annotations

SEPARATOR = "=" * 80
"""The line between a definition and each of its dependencies."""

OWN_TEXT: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    "geometry_msgs/msg/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/msg/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/msg/TwistStamped": "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
    "geometry_msgs/msg/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    "geometry_msgs/msg/Vector3Stamped": "std_msgs/Header header\ngeometry_msgs/Vector3 vector\n",
    "nav_msgs/msg/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
    ),
    "nav_msgs/msg/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    "rcl_interfaces/msg/Log": (
        "uint8 DEBUG=10\n"
        "uint8 INFO=20\n"
        "uint8 WARN=30\n"
        "uint8 ERROR=40\n"
        "uint8 FATAL=50\n"
        "builtin_interfaces/Time stamp\n"
        "uint8 level\n"
        "string name\n"
        "string msg\n"
        "string file\n"
        "string function\n"
        "uint32 line\n"
    ),
}
"""Each type's own ``.msg`` text (fields and constants, no dependencies)."""

TYPE_HASHES: dict[str, str] = {
    "builtin_interfaces/msg/Time": "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    "std_msgs/msg/Header": "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    "geometry_msgs/msg/Point": "RIHS01_6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881",
    "geometry_msgs/msg/Quaternion": "RIHS01_8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684",
    "geometry_msgs/msg/Vector3": "RIHS01_cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d",
    "geometry_msgs/msg/Pose": "RIHS01_d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa",
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "geometry_msgs/msg/PoseWithCovariance": "RIHS01_9a7c0fd234b7f45c6098745ecccd773ca1085670e64107135397aee31c02e1bb",
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped": "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "geometry_msgs/msg/TwistWithCovariance": "RIHS01_49f574f033f095d8b6cd1beaca5ca7925e296e84af1716d16c89d38b059c8c18",
    "geometry_msgs/msg/Vector3Stamped": "RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "nav_msgs/msg/Path": "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "rcl_interfaces/msg/Log": "RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac",
}
"""The ROS 2 type description hash (REP 2011, ``RIHS01_`` + SHA-256) of each
type as ROS 2 Jazzy computes it; rosbag2 stores it in the channel metadata
``topic_type_hash``. Pinned from ``rosbags``' ``Typestore.hash_rihs01``
for ``Stores.ROS2_JAZZY`` (``tests/test_bag.py`` recomputes them)."""


def normalize(type_name: str) -> str:
    """``pkg/msg/Type`` for ``pkg/Type`` or ``pkg/msg/Type``."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return type_name


def _short(type_name: str) -> str:
    """``pkg/Type``: the spelling of a dependency after ``MSG:``."""
    pkg, _, name = normalize(type_name).split("/")
    return f"{pkg}/{name}"


def dependencies(type_name: str) -> list[str]:
    """Every type ``type_name`` uses, directly or not, in depth-first order
    of first use (``pkg/msg/Type`` each)."""
    order: list[str] = []

    def visit(name: str) -> None:
        for line in OWN_TEXT[name].splitlines():
            field_type = line.split()[0]
            if "=" in line or "/" not in field_type:
                continue  # a constant, or a field of a primitive type
            dep = normalize(field_type.split("[")[0])
            if dep not in order:
                order.append(dep)
                visit(dep)

    visit(normalize(type_name))
    return order


def definition(type_name: str) -> str:
    """The full ``ros2msg`` schema text of ``type_name``: its own text, then
    each dependency after the separator and ``MSG: pkg/Type``.

    Raises ``KeyError`` for a type delaytrack does not know.
    """
    name = normalize(type_name)
    parts = [OWN_TEXT[name]]
    parts += [f"{SEPARATOR}\nMSG: {_short(dep)}\n{OWN_TEXT[dep]}" for dep in dependencies(name)]
    return "".join(parts)


DEFINITIONS: dict[str, str] = {name: definition(name) for name in OWN_TEXT}
"""The full schema text of every type, by ``pkg/msg/Type``."""
