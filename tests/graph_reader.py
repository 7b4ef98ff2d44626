"""An independent reader of ros_discovery_info, run as its own process by
tests/test_ros_graph.py: ``graph_reader.py DISTRO SECONDS`` reads for that
long in DISTRO's layout (ROS_DOMAIN_ID and CYCLONEDDS_URI from the
environment) and prints one JSON line: the nodes seen, each with its
participant's gid and its reader and writer gids (hex), and the GUIDs and user data of
the writers on rt/cmd_vel that DDS discovery found."""

from __future__ import annotations

import json
import os
import sys
import time

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
from cyclonedds.core import Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from delaytrack.ros.discovery import TOPIC, discovery_qos, graph_types

distro, seconds = sys.argv[1], float(sys.argv[2])
dp = DomainParticipant(int(os.environ["ROS_DOMAIN_ID"]))
reader = DataReader(dp, Topic(dp, TOPIC, graph_types(distro)[2]), qos=discovery_qos())
publications = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
nodes, cmd_writers, cmd_user_data = [], set(), set()
end = time.monotonic() + seconds
while time.monotonic() < end:
    for info in reader.take(N=16):
        for node in info.node_entities_info_seq:
            nodes.append(
                {
                    "participant": bytes(info.gid.data).hex(),
                    "namespace": node.node_namespace,
                    "name": node.node_name,
                    "readers": [bytes(g.data).hex() for g in node.reader_gid_seq],
                    "writers": [bytes(g.data).hex() for g in node.writer_gid_seq],
                }
            )
    for pub in publications.take(N=64):
        if pub.topic_name == "rt/cmd_vel":
            cmd_writers.add(pub.key.bytes.hex())
            data = pub.qos[Policy.Userdata] if pub.qos is not None else None
            cmd_user_data.add(data.data.decode() if data is not None else "")
    time.sleep(0.05)
print(json.dumps({"nodes": nodes, "cmd_writers": sorted(cmd_writers), "cmd_user_data": sorted(cmd_user_data)}))
