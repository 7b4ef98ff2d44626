"""ROS 2 type hashes (REP-2016, ``RIHS01_…``) of the messages the node
exchanges, computed from their ``.msg`` definitions.

From Iron on, every ROS 2 endpoint carries ``typehash=RIHS01_<sha256>;`` in
its DDS user data, and ROS tools (``ros2 topic info -v``) show it. The hash
is SHA-256 of a JSON type description: the type's fields (name, a type id
from REP-2016's table, array or sequence capacity, string capacity, nested
type name) and, sorted by name, the descriptions of every type it refers
to. Constants and default values do not count; a type without fields has
one ``uint8 structure_needs_at_least_one_member``.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from delaytrack.logs.msgdefs import OWN_TEXT, normalize

#: REP-2016's type ids of the primitive types (a nested type is 1).
TYPE_IDS = {
    "int8": 2,
    "uint8": 3,
    "int16": 4,
    "uint16": 5,
    "int32": 6,
    "uint32": 7,
    "int64": 8,
    "uint64": 9,
    "float32": 10,
    "float64": 11,
    "float128": 12,
    "char": 13,
    "bool": 15,
    "byte": 16,
    "string": 17,
    "bounded_string": 21,
}
#: Added to a type id: a fixed array, a bounded sequence, an unbounded sequence.
ARRAY, BOUNDED_SEQUENCE, SEQUENCE = 48, 96, 144

#: Definitions besides the logged ones: ROS 2's graph message (rmw_dds_common, Iron on)
#: and std_msgs/Float64 (a node's input delay for its followers, delaytrack.ros.follow).
EXTRA_TEXT = {
    "std_msgs/msg/Float64": "float64 data\n",
    "rmw_dds_common/msg/Gid": "char[16] data\n",
    "rmw_dds_common/msg/NodeEntitiesInfo": (
        "string<=256 node_namespace\nstring<=256 node_name\nrmw_dds_common/Gid[] reader_gid_seq\nrmw_dds_common/Gid[] writer_gid_seq\n"
    ),
    "rmw_dds_common/msg/ParticipantEntitiesInfo": "rmw_dds_common/Gid gid\nrmw_dds_common/NodeEntitiesInfo[] node_entities_info_seq\n",
}


def _text(type_name: str) -> str:
    name = normalize(type_name)
    return EXTRA_TEXT[name] if name in EXTRA_TEXT else OWN_TEXT[name]


def _fields(type_name: str) -> list[tuple[str, str]]:
    """(field name, field type) of a definition, constants left out."""
    out = []
    for raw in _text(type_name).splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        field_type, rest = line.split(None, 1)
        name = rest.split()[0]
        if "=" in name:
            continue  # a constant
        out.append((name, field_type))
    return out


def _field(name: str, field_type: str, nested: list[str]) -> dict[str, Any]:
    increment = capacity = string_capacity = 0
    base = field_type
    if "[" in field_type:
        base, bracket = field_type[:-1].split("[", 1)
        if bracket == "":
            increment = SEQUENCE
        elif bracket.startswith("<="):
            increment, capacity = BOUNDED_SEQUENCE, int(bracket[2:])
        else:
            increment, capacity = ARRAY, int(bracket)
    nested_name = ""
    if base.startswith("string<="):
        type_id, string_capacity = TYPE_IDS["bounded_string"], int(base[len("string<=") :])
    elif base in TYPE_IDS:
        type_id = TYPE_IDS[base]
    else:
        nested_name = normalize(base)
        nested.append(nested_name)
        type_id = 1
    return {
        "name": name,
        "type": {"type_id": increment + type_id, "capacity": capacity, "string_capacity": string_capacity, "nested_type_name": nested_name},
    }


def _description(type_name: str, nested: list[str]) -> dict[str, Any]:
    fields = [_field(n, t, nested) for n, t in _fields(type_name)] or [_field("structure_needs_at_least_one_member", "uint8", nested)]
    return {"type_name": normalize(type_name), "fields": fields}


def rihs01(type_name: str) -> str:
    """``RIHS01_<hex>``: the REP-2016 hash of ``type_name`` (``pkg/msg/Type``).

    Raises ``KeyError`` for a type whose definition delaytrack does not hold.
    """
    top = normalize(type_name)
    pending, described = [top], {}
    while pending:
        name = pending.pop()
        if name in described:
            continue
        nested: list[str] = []
        described[name] = _description(name, nested)
        pending.extend(nested)
    document = {
        "type_description": described[top],
        "referenced_type_descriptions": [d for n, d in sorted(described.items()) if n != top],
    }
    return "RIHS01_" + hashlib.sha256(json.dumps(document).encode()).hexdigest()
