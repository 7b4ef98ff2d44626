"""The node in the ROS 2 graph: ``ros_discovery_info`` as rmw_dds_common
publishes it, so that ``ros2 node list`` shows ``/delaytrack`` and
``ros2 node info`` its topics.

A ROS 2 participant writes one ``rmw_dds_common/msg/ParticipantEntitiesInfo``
on the topic ``ros_discovery_info`` (reliable, transient local, keep last
1): its own gid (its DDS GUID), and per node the node's namespace and name
and the gids of the node's readers and writers. ROS tools join that with
the DDS discovery data to name the nodes behind the endpoints.

Two layouts exist: a gid is ``char[16] data`` from Iron on (Jazzy: the
default here) and ``char[24] data`` in Humble, the GUID padded with zeros.
Cyclone DDS matches readers to writers by type, so a node written in the
other distribution's layout stays invisible: ``--ros-distro humble`` picks
Humble's (which also leaves out the endpoints' type hashes, which Humble
does not have). The participant's user data says ``enclave=<name>;`` and,
from Iron on, each endpoint's ``typehash=RIHS01_…;``
(:mod:`delaytrack.ros.type_hash`).
"""

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from cyclonedds.idl import IdlStruct, types

from delaytrack.ros.type_hash import rihs01

#: The DDS topic (no ``rt/`` prefix: it is not a ROS topic).
TOPIC = "ros_discovery_info"
#: Distributions and the length of their gid.
GID_LENGTH = {"jazzy": 16, "humble": 24}
DISTROS = tuple(GID_LENGTH)


# The IDL types, one set per layout, at module level: cyclonedds resolves a
# member's type by its name in the module (so no postponed annotations here).


@dataclass
class JazzyGid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: types.array[types.uint8, 16] = field(default_factory=lambda: [0] * 16)  # type: ignore[type-arg, valid-type, assignment]


@dataclass
class JazzyNodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: types.bounded_str[256] = "/"  # type: ignore[type-arg, valid-type, assignment]
    node_name: types.bounded_str[256] = ""  # type: ignore[type-arg, valid-type, assignment]
    reader_gid_seq: types.sequence[JazzyGid] = field(default_factory=list)  # type: ignore[type-arg, assignment]
    writer_gid_seq: types.sequence[JazzyGid] = field(default_factory=list)  # type: ignore[type-arg, assignment]


@dataclass
class JazzyParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: JazzyGid = field(default_factory=JazzyGid)
    node_entities_info_seq: types.sequence[JazzyNodeEntitiesInfo] = field(default_factory=list)  # type: ignore[type-arg, assignment]


@dataclass
class HumbleGid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: types.array[types.uint8, 24] = field(default_factory=lambda: [0] * 24)  # type: ignore[type-arg, valid-type, assignment]


@dataclass
class HumbleNodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: types.bounded_str[256] = "/"  # type: ignore[type-arg, valid-type, assignment]
    node_name: types.bounded_str[256] = ""  # type: ignore[type-arg, valid-type, assignment]
    reader_gid_seq: types.sequence[HumbleGid] = field(default_factory=list)  # type: ignore[type-arg, assignment]
    writer_gid_seq: types.sequence[HumbleGid] = field(default_factory=list)  # type: ignore[type-arg, assignment]


@dataclass
class HumbleParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: HumbleGid = field(default_factory=HumbleGid)
    node_entities_info_seq: types.sequence[HumbleNodeEntitiesInfo] = field(default_factory=list)  # type: ignore[type-arg, assignment]


_TYPES: dict[str, tuple[type, type, type]] = {
    "jazzy": (JazzyGid, JazzyNodeEntitiesInfo, JazzyParticipantEntitiesInfo),
    "humble": (HumbleGid, HumbleNodeEntitiesInfo, HumbleParticipantEntitiesInfo),
}


def graph_types(distro: str) -> tuple[type, type, type]:
    """(Gid, NodeEntitiesInfo, ParticipantEntitiesInfo) of ``distro``, under
    ROS 2's DDS type names (the two layouts share their names)."""
    return _TYPES[distro]


def gid(entity: Any, distro: str) -> Any:
    """The gid of a DDS entity (its GUID's 16 bytes, zero-padded in Humble)."""
    gid_type = graph_types(distro)[0]
    raw = entity.guid.bytes
    return gid_type(data=list(raw) + [0] * (GID_LENGTH[distro] - len(raw)))


def type_hash_qos(ros_type: str, distro: str) -> Any:
    """The user data a ROS 2 endpoint of ``ros_type`` (``pkg/msg/Type``)
    carries: ``typehash=RIHS01_…;`` from Iron on, none in Humble."""
    from cyclonedds.core import Policy, Qos

    if distro == "humble":
        return Qos()
    return Qos(Policy.Userdata(f"typehash={rihs01(ros_type)};".encode()))


QOS_TEXT = "reliable, transient local, keep last 1"


def discovery_qos() -> Any:
    """ros_discovery_info's QoS (:data:`QOS_TEXT`)."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.History.KeepLast(1),
        Policy.Durability.TransientLocal,
    )


class GraphPublisher:
    """Writes the participant's ``ros_discovery_info`` for one node."""

    def __init__(self, participant: Any, distro: str = "jazzy"):
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        if distro not in GID_LENGTH:
            raise ValueError(f"--ros-distro must be one of {', '.join(DISTROS)}, not {distro!r}")
        self.distro = distro
        self._participant = participant
        info_type = graph_types(distro)[2]
        self._writer: Any = DataWriter(
            participant,
            Topic(participant, TOPIC, info_type),
            qos=discovery_qos() + type_hash_qos("rmw_dds_common/msg/ParticipantEntitiesInfo", distro),
        )

    def publish(self, namespace: str, name: str, readers: Iterable[Any], writers: Iterable[Any]) -> Any:
        """The node ``namespace``/``name`` with those DDS readers and writers; returns the sample written."""
        _, node_type, info_type = graph_types(self.distro)
        node = node_type(
            node_namespace=namespace,
            node_name=name,
            reader_gid_seq=[gid(r, self.distro) for r in readers],
            writer_gid_seq=[gid(w, self.distro) for w in writers],
        )
        info = info_type(gid=gid(self._participant, self.distro), node_entities_info_seq=[node])
        self._writer.write(info)
        return info
