"""The ROS 2 messages delaytrack exchanges, under their DDS type names.

Field order and types follow the ROS 2 ``.msg`` definitions exactly (CDR is
positional); every nested type carries its own DDS type name.

Decoding bytes from outside (a DDS sample, a log's payload): :func:`decode`
gives the message or raises :class:`DecodeError`; cyclonedds's own
``Type.deserialize`` raises one of :data:`DECODE_ERRORS` on bytes that are
not the type (``tests/test_cdr_fuzz.py`` checks both on random and mutated
bytes for every type here).
"""

import math
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    """builtin_interfaces/Time: seconds and nanoseconds since the epoch."""

    sec: int32 = 0
    nanosec: uint32 = 0

    @classmethod
    def from_seconds(cls, t: float) -> "Time":
        sec = math.floor(t)
        return cls(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))

    def to_seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    # cyclonedds's IDL array annotation (element type, length) is not a Python type.
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)  # type: ignore[type-arg, valid-type, assignment]


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    # cyclonedds's IDL array annotation (element type, length) is not a Python type.
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)  # type: ignore[type-arg, valid-type, assignment]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


if TYPE_CHECKING:
    PoseStampedSequence = list[PoseStamped]
else:
    # cyclonedds's IDL sequence annotation: to the type checker, a list.
    PoseStampedSequence = sequence[PoseStamped]


@dataclass
class Path(IdlStruct, typename="nav_msgs::msg::dds_::Path_"):
    """nav_msgs/Path: poses in ``header.frame_id``, each stamped with its time."""

    header: Header = field(default_factory=Header)
    poses: PoseStampedSequence = field(default_factory=list)


def quaternion_from_yaw(yaw: float) -> Quaternion:
    """The rotation by ``yaw`` (rad) about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def yaw_from_quaternion(q: Quaternion) -> float:
    """Yaw (rad, in (−π, π]) of a quaternion; roll and pitch are ignored."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def twist(v: float, omega: float) -> Twist:
    """A planar command: linear x = v (m/s), angular z = ω (rad/s)."""
    return Twist(linear=Vector3(x=v), angular=Vector3(z=omega))


DECODE_ERRORS: tuple[type[Exception], ...] = (struct.error, ValueError, IndexError, OverflowError, MemoryError, RecursionError)
"""What cyclonedds's ``Type.deserialize`` raises on bytes that are not the
type: ``struct.error`` (too short for a field, or a length running past the
end), ``UnicodeDecodeError`` (a ``ValueError``: a string that is not
UTF-8); the rest for lengths and counts out of any range."""


class DecodeError(ValueError):
    """Bytes that are not a CDR encoding of the type asked for."""


_M = TypeVar("_M", bound=IdlStruct)


def decode(cls: type[_M], data: bytes | bytearray | memoryview) -> _M:
    """``cls`` from its CDR bytes (encapsulation header first, as DDS and
    rosbag2 carry them); raises :class:`DecodeError` naming the type."""
    try:
        return cls.deserialize(bytes(data))
    except DECODE_ERRORS as e:
        raise DecodeError(f"{cls.__name__}: {len(data)} bytes do not decode ({type(e).__name__}: {str(e)[:80]})") from None


@dataclass
class Vector3Stamped(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3Stamped_"):
    """geometry_msgs/Vector3Stamped: a vector in ``header.frame_id`` at ``header.stamp``."""

    header: Header = field(default_factory=Header)
    vector: Vector3 = field(default_factory=Vector3)


@dataclass
class Log(IdlStruct, typename="rcl_interfaces::msg::dds_::Log_"):
    """rcl_interfaces/Log, the ``/rosout`` message: one line of a node's log.

    ``level`` is one of the class constants ``DEBUG`` … ``FATAL``.
    """

    # Not annotated: constants of the .msg, not fields of the CDR struct.
    DEBUG = 10
    INFO = 20
    WARN = 30
    ERROR = 40
    FATAL = 50

    stamp: Time = field(default_factory=Time)
    level: uint8 = 20
    name: str = ""
    msg: str = ""
    file: str = ""
    function: str = ""
    line: uint32 = 0
