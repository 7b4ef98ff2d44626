"""The node under attack from its DDS domain, with sim-robot, over loopback
(docs/safety.md, "Faults the node survives"): paths too big, too far, too
fast or from a second writer; a pose stream that freezes; stamps shifted
back to ratchet the delay adapter; and a stderr that nobody reads.

Every participant runs with CYCLONEDDS_URI = dds/loopback.xml, on a domain
of its own per test and process (test_ros.domain_for).
"""

from __future__ import annotations

import fcntl
import math
import os
import re
import struct
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from delaytrack.logs.logdata import load_run
from delaytrack.ros import msgs
from delaytrack.ros.topics import PATH_QOS, PATH_TOPIC, SENSOR_QOS, dds_topic_name
from delaytrack.scenario import load_scenario
from test_ros import EXE, LOOPBACK, SCENARIO, domain_for, env, finish, read_log, reference_pose, start

ROBOT_START = "0.7,0.0,1.5707963267948966"
NODE = ["node", "--scenario", str(SCENARIO), "--rate", "50", "--inject-delay", "0.12"]
HEAD = b"\x00\x01\x00\x00"  # CDR, little endian


def _pose_cdr(offset: int, x: float, y: float, stamp: float, f: bytes) -> bytes:
    """One geometry_msgs/PoseStamped inside a sample, starting ``offset``
    bytes after the 4-byte CDR header (doubles align to 8 from there)."""
    sec = math.floor(stamp)
    one = bytearray(struct.pack("<iI", sec, round((stamp - sec) * 1e9) % 1_000_000_000))
    one += struct.pack("<I", len(f)) + f
    one += b"\0" * ((-(offset + len(one))) % 8)
    return bytes(one + struct.pack("<7d", x, y, 0.0, 0.0, 0.0, 0.0, 1.0))


def path_cdr(points: Any, stamps: list[float] | None = None, frame: str = "world") -> bytes:
    """nav_msgs/Path serialised as DDS carries it (ROS 2's CDR), built
    directly: a path of 10⁶ equal poses takes a moment, not minutes."""
    f = frame.encode() + b"\0"
    body = bytearray(struct.pack("<iI", 0, 0) + struct.pack("<I", len(f)) + f)
    body += b"\0" * ((-len(body)) % 4)
    body += struct.pack("<I", len(points))
    same = stamps is None and len(points) > 2 and all(tuple(p) == tuple(points[0]) for p in points[:3])
    if same:
        first = _pose_cdr(len(body), float(points[0][0]), float(points[0][1]), 0.0, f)
        second = _pose_cdr(len(body) + len(first), float(points[0][0]), float(points[0][1]), 0.0, f)
        assert len(second) % 8 == 0  # every later pose has the same padding
        body += first + second * (len(points) - 1)
    else:
        for k, (x, y) in enumerate(points):
            body += _pose_cdr(len(body), float(x), float(y), 0.0 if stamps is None else stamps[k], f)
    return HEAD + bytes(body) + b"\0" * ((-len(body)) % 4)


class Participant:
    """A participant of this process on the test's domain: writes raw paths
    on /delaytrack/reference (its own writer: one DDS writer, one source)."""

    def __init__(self, domain: int):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        # The loopback configuration alone: an attacker sets no sample-size limit.
        os.environ["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"
        self.dp = DomainParticipant(domain)
        self.writer = DataWriter(self.dp, Topic(self.dp, dds_topic_name(PATH_TOPIC), msgs.Path), qos=PATH_QOS)

    def write_raw(self, data: bytes) -> None:
        from cyclonedds._clayer import ddspy_write

        assert ddspy_write(self.writer._ref, data) >= 0


class Relay:
    """Takes sim-robot's poses from ``/sim/pose`` and publishes them on the
    node's pose topic, as they are, frozen (the last pose again with fresh
    stamps) or with stamps shifted back by ``shift(t)`` s."""

    def __init__(self, domain: int):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.dp = DomainParticipant(domain)
        self._reader = DataReader(self.dp, Topic(self.dp, dds_topic_name("/sim/pose"), msgs.PoseStamped), qos=SENSOR_QOS)
        self._writer = DataWriter(self.dp, Topic(self.dp, dds_topic_name("/vrpn_mocap/turtlebot3/pose"), msgs.PoseStamped), qos=SENSOR_QOS)
        self.frozen = False
        self.shift: Callable[[float], float] = lambda t: 0.0
        self.sent = 0
        self.began = time.monotonic()
        self._held: msgs.PoseStamped | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.002):
            for p in self._reader.take(N=50):
                if not isinstance(p, msgs.PoseStamped):
                    continue
                if self.frozen:
                    held = self._held or p
                    p = msgs.PoseStamped(header=msgs.Header(stamp=p.header.stamp, frame_id=held.header.frame_id), pose=held.pose)
                else:
                    self._held = p
                shifted = p.header.stamp.to_seconds() - self.shift(time.monotonic() - self.began)
                p = msgs.PoseStamped(header=msgs.Header(stamp=msgs.Time.from_seconds(shifted), frame_id=p.header.frame_id), pose=p.pose)
                self._writer.write(p)
                self.sent += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


def summary_value(out: str, pattern: str) -> float:
    m = re.search(pattern, out)
    assert m, (pattern, out)
    return float(m.group(1))


def tracking_rms(log: dict[str, Any], since: float) -> float:
    """RMS distance (m) of the robot's accepted poses from the lemniscate from ``since`` s on."""
    scenario = load_scenario(SCENARIO)
    err = [
        math.hypot(p["x"] - reference_pose(scenario, p["t"])[0], p["y"] - reference_pose(scenario, p["t"])[1])
        for p in log["/pose"]
        if p["valid"] and p["t"] >= since
    ]
    assert len(err) > 500
    return float(np.sqrt(np.mean(np.square(err))))


def run_lemniscate(tmp_path: Path, name: str, attack: Callable[[int, subprocess.Popen[str]], None] | None) -> tuple[str, str, dict]:
    """31 s of the lemniscate with sim-robot; ``attack(domain, node)`` runs
    beside it from 2 s on. Returns the node's stdout, stderr and log."""
    domain = domain_for(name)
    log = tmp_path / f"{name}.mcap"
    robot = start(["sim-robot", "--initial-pose", ROBOT_START, "--duration", "45"], domain)
    try:
        time.sleep(1.0)
        node = start([*NODE, "--duration", "31", "--log", str(log)], domain)
        if attack is not None:
            time.sleep(2.0)
            attack(domain, node)
        rc, out, err = finish(node, 90)
    finally:
        robot.terminate()
        finish(robot, 10)
    assert rc == 0, err
    return out, err, read_log(log)


@pytest.fixture(scope="module")
def clean_run(clean_lemniscate_run) -> tuple[str, str, dict]:
    """run_lemniscate without an attack: the session's clean run
    (conftest.clean_lemniscate_run, the same node and sim-robot options)."""
    r = clean_lemniscate_run
    assert r.rc == 0, r.err
    return r.out, r.err, r.log


def far_and_fast_and_big(domain: int, node: subprocess.Popen[str]) -> None:
    """From 3 s to about 17 s after the node's start: a 10⁶-pose path
    (80 MB), a 10⁵-pose one (8 MB), a 20,000-pose one (1.6 MB), a path 10 km
    away, one 50 m away, one at 10⁷ m/s, and 3 s of paths with a 64 KiB
    frame_id at 200 Hz; each from a participant of its own, 1.2 s apart
    (the node takes at most one path a second)."""
    now = time.time()
    attacks = [
        path_cdr(np.ones((1_000_000, 2))),
        path_cdr(np.ones((100_000, 2))),
        path_cdr(np.ones((20_000, 2))),
        path_cdr([(10_000.0, 0.0), (10_000.0, 1.0)]),
        path_cdr([(50.0, 0.0), (50.0, 1.0)]),
        path_cdr([(0.7, 0.0), (10.7, 0.0)], [now + 30.0, now + 30.000001]),  # 10 m in 1 µs
    ]
    who = [Participant(domain) for _ in range(len(attacks) + 1)]
    time.sleep(1.0)  # discovery
    for p, data in zip(who, attacks, strict=False):
        p.write_raw(data)
        time.sleep(1.2)
        assert node.poll() is None
    wide = path_cdr([(0.7, 0.0), (0.7, 0.3)], frame="w" * 65536)
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        who[-1].write_raw(wide)
        time.sleep(0.005)


@pytest.fixture(scope="module")
def attacked_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str, dict]:
    return run_lemniscate(tmp_path_factory.mktemp("attacked"), "hostile-paths", far_and_fast_and_big)


def test_big_far_and_fast_paths_are_refused_and_the_robot_keeps_its_path(clean_run, attacked_run) -> None:
    out, err, log = attacked_run
    # The 10⁶- and 10⁵-pose paths never reach the reader (DDS drops samples
    # over --max-path-bytes); the rest are refused, each by name.
    assert "reference paths: 0 accepted" in out, out
    assert "20000 poses, more than the 10000 allowed" in err
    assert "outside the workspace" in err
    assert "more than --max-path-jump 1 m" in err
    assert "exceeds the robot's limit of 0.26 m/s" in err
    assert "characters)" in err  # the 64 KiB frame_id, cut to 80 characters
    # 600 paths with a 64 KiB frame_id: a few short lines, not megabytes.
    assert len(err) < 20_000, len(err)
    # The robot kept the lemniscate: the tracking error over the attack and
    # after it is the clean run's, within 1 mm RMS (and a quarter of it: on
    # a shared 2-core machine two clean runs differ by up to 1 mm, and the
    # attack's 90 MB of samples load the CPU the node runs on).
    clean, attacked = tracking_rms(clean_run[2], 8.0), tracking_rms(log, 8.0)
    assert abs(attacked - clean) < 1e-3 + 0.25 * clean, (clean, attacked)
    # The control tick never waited for a path (a 10⁵-pose path once held
    # it 7.1 s, a 10⁶-pose one 72.6 s): its tail is the clean run's. On a
    # shared 2-core machine both runs' worst ticks reach tens of ms (the
    # host: a clean run alone shows them), so the bound is on the tail
    # against the clean run and on the worst tick against the old stalls.
    p99 = summary_value(out, r"p99 ([0-9.]+) ms, max")
    clean_p99 = summary_value(clean_run[0], r"p99 ([0-9.]+) ms, max")
    worst = summary_value(out, r"max ([0-9.]+) ms;")
    print(
        f"\nhostile paths: RMS from 8 s {attacked * 1e3:.3f} mm (clean {clean * 1e3:.3f} mm); tick p99 {p99} ms "
        f"(clean {clean_p99} ms), max {worst} ms (clean {summary_value(clean_run[0], r'max ([0-9.]+) ms;')} ms); stderr {len(err)} B"
    )
    assert p99 < 2.0 * clean_p99 + 2.0 and worst < 1000.0, (out, clean_run[0])


def test_a_second_path_writer_is_refused_unread_and_a_flood_is_taken_once_a_second(tmp_path: Path) -> None:
    domain = domain_for("path-source")
    log = tmp_path / "source.mcap"
    robot = start(["sim-robot", "--initial-pose", ROBOT_START, "--duration", "40"], domain)
    try:
        time.sleep(1.0)
        node = start([*NODE, "--duration", "12", "--log", str(log)], domain)
        planner, stranger = Participant(domain), Participant(domain)
        time.sleep(3.0)
        # The planner's path: 0.3 m up from the robot's start, timed by the node.
        near = [(0.7, 0.0), (0.7, 0.15), (0.7, 0.3)]
        planner.write_raw(path_cdr(near))
        time.sleep(1.5)
        stranger.write_raw(path_cdr([(0.9, 0.0), (0.9, 0.3)]))  # another writer: refused unread
        time.sleep(1.5)
        # The planner floods two alternating paths at 1 kHz for 2 s.
        a, b = path_cdr([(0.7, 0.0), (0.7, 0.3)]), path_cdr([(0.7, 0.0), (0.7, 0.35)])
        end = time.monotonic() + 2.0
        k = 0
        while time.monotonic() < end:
            planner.write_raw(a if k % 2 else b)
            k += 1
            time.sleep(0.001)
        rc, out, err = finish(node, 60)
    finally:
        robot.terminate()
        finish(robot, 10)
    assert rc == 0, err
    assert "path refused: foreign writer" in err
    accepted = int(summary_value(out, r"reference paths: (\d+) accepted"))
    # The first path, then at most one a second of the flood's 2 s.
    assert 1 <= accepted <= 4, out
    assert int(summary_value(out, r"(\d+) of foreign writers refused unread")) >= 1
    data = read_log(log)
    # After the stranger's path the reference never left x = 0.7.
    ref_x = [e["x_ref"] for e in data["/tracking_error"] if e["t"] > 6.0]
    assert ref_x and max(abs(x - 0.7) for x in ref_x) < 1e-6


def run_relayed(
    tmp_path: Path, name: str, extra: list[str], drive: Callable[[Relay, subprocess.Popen[str]], None], duration: float
) -> tuple:
    """sim-robot publishing on /sim/pose, the node reading the relay's
    republished poses; ``drive(relay, node)`` sets the relay's faults."""
    domain = domain_for(name)
    log = tmp_path / f"{name}.mcap"
    robot = start(["sim-robot", "--initial-pose", ROBOT_START, "--pose-topic", "/sim/pose", "--duration", str(duration + 15)], domain)
    relay = Relay(domain)
    try:
        time.sleep(1.0)
        node = start([*NODE, "--duration", str(duration), "--log", str(log), *extra], domain)
        drive(relay, node)
        rc, out, err = finish(node, duration + 60)
    finally:
        relay.close()
        robot.terminate()
        finish(robot, 10)
    assert rc == 0, err
    origin = load_run(log).origin  # the wall clock at the node's t = 0
    assert origin is not None
    return out, err, read_log(log), relay, origin


def test_a_frozen_pose_stream_stops_the_robot_within_a_second_and_it_tracks_again(tmp_path: Path) -> None:
    marks: dict[str, float] = {}

    def drive(relay: Relay, node: subprocess.Popen[str]) -> None:
        time.sleep(8.0)
        marks["frozen"] = time.time()
        relay.frozen = True
        time.sleep(3.0)
        marks["thawed"] = time.time()
        relay.frozen = False

    out, err, log, _, origin = run_relayed(tmp_path, "frozen", [], drive, 24.0)
    marks = {k: v - origin for k, v in marks.items()}  # on the node's clock
    events = [(e["t"], e["message"]) for e in log["/event"]]
    stops = [t for t, m in events if m.startswith("stop: poses do not move")]
    assert stops, events
    # Within 1 s of the freeze (the commands' motion over 0.6 s, from h ago).
    assert 0.0 < stops[0] - marks["frozen"] < 1.0, (stops[0] - marks["frozen"], events)
    resumes = [t for t, m in events if m.startswith("resume after: poses do not move")]
    assert resumes and 0.0 < resumes[0] - marks["thawed"] < 10.0, events
    stopped, resumed = stops[0] - marks["frozen"], resumes[0] - marks["thawed"]
    print(f"\nfrozen stream: stopped {stopped:.2f} s after the freeze, resumed {resumed:.2f} s after the thaw")
    # The first fresh pose's jump is the robot's blind motion, not a speed to refuse.
    assert not any("implied speed" in m for t, m in events if t > marks["frozen"]), events
    # Tracking again: commands from the tracker until the end.
    cmds = log["/cmd_vel"]
    assert sum(c["reason"] == "track" and c["t"] > resumes[0] for c in cmds) > 100


def test_stamps_shifted_back_never_stop_the_robot_for_more_than_two_seconds(tmp_path: Path) -> None:
    def drive(relay: Relay, node: subprocess.Popen[str]) -> None:
        time.sleep(4.0)
        began = time.monotonic() - relay.began
        relay.shift = lambda t: max(0.0, 0.03 * (t - began))  # 30 ms later every second

    out, err, log, relay, _ = run_relayed(tmp_path, "ratchet", ["--adapt-delay", "--delay-window", "4"], drive, 26.0)
    cmds = log["/cmd_vel"]
    first = next(k for k, c in enumerate(cmds) if c["reason"] == "track")
    longest, since = 0.0, None
    for c in cmds[first:-1]:
        if c["reason"] != "track":
            since = c["t"] if since is None else since
            longest = max(longest, c["t"] - since)
        else:
            since = None
    print(
        f"\nstamps shifted back: longest stop {longest:.2f} s; "
        + "; ".join(line for line in out.splitlines() if "resyncs" in line or "rebuilds" in line)
    )
    assert longest < 2.0, (longest, out)
    # Never adapted beyond twice the scenario's delay (0.12 s).
    for m in (e["message"] for e in log["/event"]):
        if m.startswith("delay adapted"):
            assert float(re.search(r"-> h ([0-9.]+) s", m).group(1)) <= 0.24 + 1e-9, m
    assert relay.sent > 2000
    # At most one stop a second logged.
    stops = [e["t"] for e in log["/event"] if e["message"].startswith("stop: ")]
    assert all(b - a >= 0.99 for a, b in zip(stops, stops[1:], strict=False)), stops


def test_a_stderr_that_nobody_reads_never_holds_a_tick(tmp_path: Path) -> None:
    domain = domain_for("stderr")
    robot = start(["sim-robot", "--initial-pose", ROBOT_START, "--duration", "30"], domain)
    read_end, write_end = os.pipe()
    try:
        fcntl.fcntl(write_end, fcntl.F_SETPIPE_SZ, 4096)
        os.set_blocking(write_end, False)
        try:
            while True:
                os.write(write_end, b"x" * 4096)  # full before the node starts
        except BlockingIOError:
            pass
        os.set_blocking(write_end, True)
        time.sleep(1.0)
        began = time.monotonic()
        node = subprocess.Popen([*EXE, *NODE, "--duration", "8"], env=env(domain), stdout=subprocess.PIPE, stderr=write_end, text=True)
        os.close(write_end)
        write_end = -1
        # Something to warn about, again and again: paths of another frame.
        p = Participant(domain)
        end = time.monotonic() + 7.0
        while time.monotonic() < end and node.poll() is None:
            p.write_raw(path_cdr([(0.7, 0.0), (0.7, 0.3)], frame="elsewhere"))
            time.sleep(0.05)
        out, _ = node.communicate(timeout=60)
        took = time.monotonic() - began
    finally:
        if write_end >= 0:
            os.close(write_end)
        os.close(read_end)
        robot.terminate()
        finish(robot, 10)
    assert node.returncode == 0, out
    assert took < 8.0 + 10.0, took  # it ended on time (it once waited 74.8 s on such a pipe)
    ticks, missed = summary_value(out, r"ticks: (\d+)"), summary_value(out, r"missed (\d+)")
    print(f"\nstderr nobody reads: {took:.1f} s for an 8 s run; {int(ticks)} ticks, {int(missed)} missed")
    assert ticks > 300 and missed < 0.05 * ticks, out
