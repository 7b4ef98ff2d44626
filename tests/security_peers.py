"""The other participants of the secure tests, each run as a process:
``python tests/security_peers.py MODE SECONDS [RATE]``, on the domain of
``ROS_DOMAIN_ID``, loopback only (``CYCLONEDDS_URI``), secured or not by the
SROS2 environment (delaytrack.ros.security.participant_qos), with whichever
Cyclone DDS binding runs it.

``flood``
    Writes poses, paths and ``/cmd_vel`` at RATE Hz each (default 1000) for
    SECONDS, on the node's topics and QoS, while counting what it hears of
    the node (``/cmd_vel``, the predicted pose).
``exchange``
    Writes RATE poses (default 40), 20 ms apart, stamped with its own
    frame id, and counts the poses of other writers it receives in SECONDS.

Either prints one JSON line: whether its participant opened and its
writers were created (or the refusal), what it wrote and what it received.
The counts are bounded: every loop ends at SECONDS.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LOOPBACK = os.path.join(ROOT, "dds", "loopback.xml")
if os.environ.get("CYCLONEDDS_URI") != f"file://{LOOPBACK}":
    raise SystemExit(f"CYCLONEDDS_URI must be file://{LOOPBACK} (loopback only)")


def _open(report: dict) -> tuple:
    from cyclonedds.domain import DomainParticipant

    from delaytrack.ros import security
    from delaytrack.ros.security import participant_qos
    from delaytrack.ros.topics import domain_id

    if os.environ.get("SECURITY_PEER_UNCHECKED") == "1":
        # Hand Cyclone the certificate as it is (an expired one too): its own
        # authentication is what is tested then, not delaytrack's check.
        security._expired = lambda cert: ""

    try:
        dp = DomainParticipant(domain_id(), qos=participant_qos())
    except Exception as e:  # noqa: BLE001 - the refusal is the result
        report["opened"] = False
        report["error"] = f"{type(e).__name__}: {e}"
        return None, report
    report["opened"] = True
    return dp, report


def _endpoint(report: dict, what: str, make):
    try:
        return make()
    except Exception as e:  # noqa: BLE001 - a refused endpoint is a result
        report.setdefault("refused", {})[what] = f"{type(e).__name__}: {e}"
        return None


def flood(seconds: float, rate: float) -> dict:
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    from delaytrack.keystore import DEFAULT_CMD_TOPIC, DEFAULT_POSE_TOPIC
    from delaytrack.ros import msgs
    from delaytrack.ros.topics import COMMAND_QOS, PATH_QOS, PATH_TOPIC, PREDICTED_POSE_TOPIC, SENSOR_QOS, STATE_QOS, dds_topic_name

    dp, report = _open({"mode": "flood"})
    if dp is None:
        return report
    pose_t = _endpoint(report, "pose topic", lambda: Topic(dp, dds_topic_name(DEFAULT_POSE_TOPIC), msgs.PoseStamped))
    cmd_t = _endpoint(report, "cmd_vel topic", lambda: Topic(dp, dds_topic_name(DEFAULT_CMD_TOPIC), msgs.Twist))
    path_t = _endpoint(report, "path topic", lambda: Topic(dp, dds_topic_name(PATH_TOPIC), msgs.Path))
    pred_t = _endpoint(report, "predicted pose topic", lambda: Topic(dp, dds_topic_name(PREDICTED_POSE_TOPIC), msgs.PoseStamped))

    def writer(what: str, topic, qos):
        return None if topic is None else _endpoint(report, what, lambda: DataWriter(dp, topic, qos=qos))

    def reader(what: str, topic, qos):
        return None if topic is None else _endpoint(report, what, lambda: DataReader(dp, topic, qos=qos))

    writers = {
        "pose": writer("pose writer", pose_t, SENSOR_QOS),
        "path": writer("path writer", path_t, PATH_QOS),
        "cmd_vel": writer("cmd_vel writer", cmd_t, COMMAND_QOS),
    }
    readers = {
        "cmd_vel": reader("cmd_vel reader", cmd_t, COMMAND_QOS),
        "predicted_pose": reader("predicted pose reader", pred_t, STATE_QOS),
    }
    written = dict.fromkeys(writers, 0)
    received = dict.fromkeys(readers, 0)
    # A pose far off the node's path, a path elsewhere, a full-speed turn:
    # each would move the robot if the node took it.
    path = msgs.Path(
        header=msgs.Header(frame_id="map"), poses=[msgs.PoseStamped(pose=msgs.Pose(position=msgs.Point(x=float(i)))) for i in range(3)]
    )
    turn = msgs.Twist(linear=msgs.Vector3(x=0.26), angular=msgs.Vector3(z=1.82))
    # Written in bursts of 10 ms (RATE/100 samples of each), so the flooder
    # wakes 100 times a second, not RATE: the same rate for less of the CPU
    # the node and the robot share with it.
    burst = max(1, round(rate / 100))
    t0 = time.monotonic()
    k = 0
    while time.monotonic() < t0 + seconds:
        for _ in range(burst):
            stamp = msgs.Time.from_seconds(time.time())
            pose = msgs.PoseStamped(
                header=msgs.Header(stamp=stamp, frame_id="map"),
                pose=msgs.Pose(position=msgs.Point(x=2.0 + 0.1 * math.sin(k / 50), y=-1.0), orientation=msgs.quaternion_from_yaw(0.3)),
            )
            for name, message in (("pose", pose), ("path", path), ("cmd_vel", turn)):
                w = writers[name]
                if w is not None:
                    w.write(message)
                    written[name] += 1
            k += 1
        for name, r in readers.items():
            if r is not None:
                received[name] += sum(1 for s in r.take(N=256) if type(s).__name__ != "InvalidSample" and s != turn)
        delay = t0 + k / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    report.update(written=written, received=received, seconds=time.monotonic() - t0)
    return report


def exchange(seconds: float, count: int) -> dict:
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    from delaytrack.keystore import DEFAULT_POSE_TOPIC
    from delaytrack.ros import msgs
    from delaytrack.ros.topics import SENSOR_QOS, dds_topic_name

    dp, report = _open({"mode": "exchange"})
    if dp is None:
        return report
    me = f"peer{os.getpid()}"
    topic = Topic(dp, dds_topic_name(DEFAULT_POSE_TOPIC), msgs.PoseStamped)
    writer = _endpoint(report, "pose writer", lambda: DataWriter(dp, topic, qos=SENSOR_QOS))
    reader = _endpoint(report, "pose reader", lambda: DataReader(dp, topic, qos=SENSOR_QOS))
    written = received = 0
    t0 = time.monotonic()
    start_writing = t0 + 1.5  # discovery first
    next_write = start_writing
    while time.monotonic() < t0 + seconds:
        if writer is not None and written < count and time.monotonic() >= next_write:
            writer.write(msgs.PoseStamped(header=msgs.Header(stamp=msgs.Time.from_seconds(written), frame_id=me)))
            written += 1
            next_write += 0.02
        if reader is not None:
            received += sum(1 for s in reader.take(N=64) if type(s).__name__ != "InvalidSample" and s.header.frame_id != me)
        time.sleep(0.005)
    report.update(written=written, received=received)
    return report


if __name__ == "__main__":
    mode, seconds = sys.argv[1], float(sys.argv[2])
    if mode == "flood":
        result = flood(seconds, float(sys.argv[3]) if len(sys.argv) > 3 else 1000.0)
    elif mode == "exchange":
        result = exchange(seconds, int(sys.argv[3]) if len(sys.argv) > 3 else 40)
    else:
        raise SystemExit(f"unknown mode {mode!r}")
    print(json.dumps(result), flush=True)
