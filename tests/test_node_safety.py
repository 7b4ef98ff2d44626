"""The node against faulty and hostile input: forged and stepped stamps,
implausible poses, samples that do not decode, ticks that raise, a second
writer on the pose topic, a second publisher on the command topic, and
``sim-robot`` fed extreme commands.

The pose screening (:class:`PoseGate`) is tested alone; the node's own
handling in-process (a real node on a domain of its own, its pose reader
replaced by a scripted one); the flood and the second publisher over
loopback DDS with the node and ``sim-robot`` as processes (tests/test_ros.py's
helpers).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from delaytrack.logs.logdata import flight_rows, load_run
from delaytrack.ros import msgs
from delaytrack.ros.node import FAILING_FOR, ControllerNode, NodeConfig, Ring
from delaytrack.ros.pose_gate import LOCK_WINDOW, RESYNC_SAMPLES, PoseGate
from delaytrack.ros.sim_robot import command_for
from delaytrack.ros.topics import COMMAND_QOS, PREDICTED_POSE_TOPIC, SENSOR_QOS, STATE_QOS, dds_topic_name
from delaytrack.scenario import load_scenario
from test_ros import EXE, SCENARIO, domain_for, env, finish, reference_pose, start


def read_log(path):
    """The node's log (a rosbag2 MCAP) in the old flight log's channels
    (delaytrack.logs.logdata.flight_rows: t on the node's reference clock)."""
    return flight_rows(load_run(path))


Q = msgs.quaternion_from_yaw(0.3)
UNIT = (Q.x, Q.y, Q.z, Q.w)
SOURCE, OTHER = 0xA1, 0xB2


# -- the gate alone -------------------------------------------------------


def test_a_stamp_far_ahead_is_refused_and_never_becomes_the_last_one():
    gate = PoseGate(source=SOURCE)
    wall = 1.7e9
    assert gate.screen(wall - 0.01, 0.0, 0.0, UNIT, wall, SOURCE) is not None
    # sec = 2^31 - 1: decades ahead. Refused, and the poses after it still pass.
    assert gate.screen(2**31 - 1, 0.0, 0.0, UNIT, wall + 0.01, SOURCE) is None
    assert gate.kind == PoseGate.AHEAD
    # Just over the skew allowed (0.5 s) is refused; just under is taken, as age 0.
    assert gate.screen(wall + 0.02 + 0.51, 0.0, 0.0, UNIT, wall + 0.02, SOURCE) is None
    for k in range(1, 20):
        assert gate.screen(wall + 0.01 * k - 0.005, 0.001 * k, 0.0, UNIT, wall + 0.01 * k, SOURCE) is not None
    ahead = gate.screen(wall + 0.2 + 0.4, 0.02, 0.0, UNIT, wall + 0.2, SOURCE)
    assert ahead is not None and ahead.age == 0.0
    assert gate.refused[PoseGate.AHEAD] == 2


def test_a_source_clock_stepped_back_is_followed_again_after_ten_consistent_samples():
    gate = PoseGate(source=SOURCE)
    wall = 1.7e9
    for k in range(10):
        assert gate.screen(wall + 0.01 * k - 0.003, 0.0, 0.0, UNIT, wall + 0.01 * k, SOURCE) is not None
    # The mocap PC's clock steps back one hour.
    step = 3600.0
    verdicts = []
    for k in range(10, 10 + RESYNC_SAMPLES + 5):
        w = wall + 0.01 * k
        verdicts.append(gate.screen(w - step - 0.003, 0.0, 0.0, UNIT, w, SOURCE))
    assert all(v is None for v in verdicts[: RESYNC_SAMPLES - 1])
    assert gate.refused[PoseGate.OLDER] == RESYNC_SAMPLES - 1
    assert all(v is not None for v in verdicts[RESYNC_SAMPLES - 1 :])
    assert gate.resyncs == 1
    assert any("stepped back 3600" in e and "resynchronised" in e for e in gate.events)
    # Its stamps now read as the node's clock: fresh poses, not an hour old.
    assert verdicts[-1] is not None and verdicts[-1].age < 0.01
    assert abs(verdicts[-1].stamp - (wall + 0.01 * (10 + RESYNC_SAMPLES + 4))) < 0.01


def test_stamps_that_come_to_lag_past_the_horizon_are_followed_again_after_ten_consistent_samples():
    # A fresh source (3 ms old) whose stamps then fall behind 5 ms more at
    # every sample (10 ms apart: still in order). Past the chain's horizon
    # (0.12 s) the tracker could use none of them.
    gate = PoseGate(source=SOURCE, max_age=0.12)
    wall = 1.7e9
    verdicts = []
    for k in range(60):
        lag = 0.003 + 0.005 * max(0, k - 10)
        verdicts.append(gate.screen(wall + 0.01 * k - lag, 0.0, 0.0, UNIT, wall + 0.01 * k, SOURCE))
    first_stale = next(k for k in range(60) if 0.003 + 0.005 * max(0, k - 10) > 0.12)
    assert all(v is not None for v in verdicts[:first_stale])
    assert all(v is None for v in verdicts[first_stale : first_stale + RESYNC_SAMPLES - 1])
    assert gate.refused[PoseGate.STALE] >= RESYNC_SAMPLES - 1 and gate.resyncs >= 1  # it keeps falling behind: again later
    assert any("lag the node's clock by" in e and "resynchronised" in e for e in gate.events)
    # Corrected to the smallest lag seen from the source: young enough again.
    back = verdicts[first_stale + RESYNC_SAMPLES - 1]
    assert back is not None and back.age < 0.12
    # A source that was never fresh is left to the tracker (its too_old).
    never = PoseGate(source=SOURCE, max_age=0.12)
    assert all(never.screen(wall + 0.01 * k - 0.3, 0.0, 0.0, UNIT, wall + 0.01 * k, SOURCE) is not None for k in range(5))
    assert never.resyncs == 0


def test_old_stamps_out_of_order_never_resynchronise():
    # Replayed or reordered samples (stamps before the last, not in a run
    # that keeps pace with the node's clock) stay refused.
    gate = PoseGate(source=SOURCE)
    wall = 1.7e9
    assert gate.screen(wall, 0.0, 0.0, UNIT, wall, SOURCE) is not None
    rng = np.random.default_rng(3)
    for k in range(200):
        w = wall + 0.01 * (k + 1)
        assert gate.screen(wall - float(rng.uniform(1, 100)), 0.0, 0.0, UNIT, w, SOURCE) is None
    assert gate.resyncs == 0


@pytest.mark.parametrize(
    ("x", "y", "q", "kind"),
    [
        (1e308, 0.0, UNIT, PoseGate.WORKSPACE),
        (math.nan, 0.0, UNIT, PoseGate.NON_FINITE),
        (0.0, math.inf, UNIT, PoseGate.NON_FINITE),
        (0.0, 0.0, (0.0, 0.0, 0.0, 0.0), PoseGate.QUATERNION),
        (0.0, 0.0, (0.0, 0.0, 0.0, 1.02), PoseGate.QUATERNION),
        (70.8, 70.8, UNIT, PoseGate.WORKSPACE),  # 100.1 m from the origin
        (1000.0, 0.0, UNIT, PoseGate.WORKSPACE),
        (0.2, 0.0, UNIT, PoseGate.SPEED),  # 0.2 m in 10 ms: 20 m/s
    ],
)
def test_implausible_poses_are_refused_and_counted(x, y, q, kind):
    gate = PoseGate(source=SOURCE)
    wall = 1.7e9
    assert gate.screen(wall, 0.0, 0.0, UNIT, wall, SOURCE) is not None
    assert gate.screen(wall + 0.01, x, y, q, wall + 0.01, SOURCE) is None
    assert gate.kind == kind and gate.refused[kind] == 1
    # Nothing of it stays: the next plausible pose is taken.
    assert gate.screen(wall + 0.02, 0.01, 0.0, UNIT, wall + 0.02, SOURCE) is not None


def test_plausible_poses_pass():
    gate = PoseGate(source=SOURCE)
    wall = 1.7e9
    nearly = (0.0, 0.0, math.sin(0.1), 1.005 * math.cos(0.1))  # |q| off by < 1 %
    assert gate.screen(wall, 70.0, -70.0, nearly, wall, SOURCE) is not None  # 98.99 m out
    assert gate.screen(wall + 0.01, 70.04, -70.0, UNIT, wall + 0.01, SOURCE) is not None  # 4 m/s
    # After a long gap a pose far off is plausible again (1 m in 1 s).
    assert gate.screen(wall + 1.01, 70.0, -69.0, UNIT, wall + 1.01, SOURCE) is not None
    # Two samples 0.3 ms apart, 4 mm on (a publisher catching up): noise, not 13 m/s.
    assert gate.screen(wall + 1.0103, 70.0, -68.996, UNIT, wall + 1.0103, SOURCE) is not None
    assert not gate.refused


def test_the_gate_locks_onto_the_first_writer_and_names_each_other_once():
    gate = PoseGate(source=SOURCE)
    wall = 1.7e9
    assert gate.screen(wall, 0.0, 0.0, UNIT, wall, SOURCE) is not None
    for k in range(50):
        assert gate.screen(wall + 0.001 * k, 0.0, 0.0, UNIT, wall + 0.001 * k, OTHER + k % 2) is None
    assert gate.refused[PoseGate.FOREIGN] == 50
    assert gate.foreign_writers == 2
    assert sum("foreign writer" in e for e in gate.events) == 2
    open_gate = PoseGate(any_source=True)
    assert open_gate.screen(wall, 0.0, 0.0, UNIT, wall, SOURCE) is not None
    assert open_gate.screen(wall + 0.01, 0.0, 0.0, UNIT, wall + 0.01, OTHER) is not None


def test_the_source_is_the_first_writer_alone_for_the_lock_window():
    gate = PoseGate()
    wall = 1.7e9
    for k in range(49):
        w = wall + 0.01 * k
        assert gate.screen(w, 0.0, 0.0, UNIT, w, SOURCE) is None and gate.kind == PoseGate.CHOOSING
    w = wall + LOCK_WINDOW
    assert gate.screen(w, 0.0, 0.0, UNIT, w, SOURCE) is not None and gate.source == SOURCE
    assert gate.events == [f"pose source: writer {SOURCE:#018x}, alone for {LOCK_WINDOW:g} s"]


def test_two_writers_at_the_start_are_both_refused_until_one_is_alone():
    # A flood already running when the node starts: neither writer is
    # trusted (the first sample would be the flood's nine times in ten).
    gate = PoseGate()
    wall = 1.7e9
    for k in range(2000):
        w = wall + 0.001 * k
        assert gate.screen(w, 0.0, 0.0, UNIT, w, SOURCE if k % 10 == 0 else OTHER) is None
    assert gate.kind == PoseGate.SEVERAL and gate.source is None
    assert sum("waiting until one writer is left" in e for e in gate.events) == 1
    # OTHER goes quiet; once SOURCE has been alone for LOCK_WINDOW it is the source.
    w = wall + 2.0
    for k in range(round(2 * LOCK_WINDOW / 0.01) + 1):
        gate.screen(w + 0.01 * k, 0.0, 0.0, UNIT, w + 0.01 * k, SOURCE)
    assert gate.source == SOURCE
    assert gate.screen(w + 2, 0.0, 0.0, UNIT, w + 2, OTHER) is None and gate.kind == PoseGate.FOREIGN


def test_rings_hold_a_fixed_number_of_values():
    ring = Ring(4)
    for k in range(1000):
        ring.append(float(k))
    assert len(ring) == 4 and ring.count == 1000
    assert ring.sorted() == [996.0, 997.0, 998.0, 999.0]


def test_sim_robot_clamps_any_finite_command_and_zeroes_the_rest():
    assert command_for(1e307, -1e307) == (0.26, -1.82)
    assert command_for(-1e307, 1e307) == (-0.26, 1.82)
    assert command_for(5e-324, -5e-324) == (0.0, 0.0)
    assert command_for(math.nextafter(0.0, 1.0), 2.2250738585072014e-308) == (0.0, 0.0)
    assert command_for(0.1234, 0.5) == (0.12, 0.5)
    for bad in (math.nan, math.inf, -math.inf):
        assert command_for(bad, 0.0) is None
        assert command_for(0.1, bad) is None


# -- the node in-process, its pose reader scripted ------------------------

ROBOT = (0.7, 0.0, math.pi / 2)  # the lemniscate's start (scenarios/turtlebot3.toml)


def sample(stamp: float, x: float = ROBOT[0], y: float = ROBOT[1], yaw: float = ROBOT[2], source: int = SOURCE) -> tuple[bytes, Any]:
    header = msgs.Header(stamp=msgs.Time.from_seconds(stamp), frame_id="world")
    pose = msgs.PoseStamped(header=header, pose=msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(yaw)))
    return pose.serialize(), SimpleNamespace(publication_handle=source, valid_data=True)


class Delegate:
    """A tracker whose members can be replaced one by one."""

    def __init__(self, tracker: Any):
        self._tracker = tracker

    def __getattr__(self, name: str) -> Any:
        return getattr(self._tracker, name)


@pytest.fixture
def make_node(tmp_path, monkeypatch):
    """A node on a domain of its own; ``script(tick, wall)`` gives each tick's samples."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_for(f"inproc{tmp_path.name}")))
    # A node adds its sample-size limit to CYCLONEDDS_URI: undone after the test.
    monkeypatch.setenv("CYCLONEDDS_URI", os.environ["CYCLONEDDS_URI"])
    made: list[ControllerNode] = []

    def make(script: Callable[[int, float], list[tuple[bytes, Any]]], **kw: Any) -> ControllerNode:
        config = NodeConfig(scenario=load_scenario(SCENARIO), rate=50.0, log=tmp_path / f"n{len(made)}.mcap", **kw)
        node = ControllerNode(config)
        calls = iter(range(10**9))
        node._take_poses = lambda: script(next(calls), time.time())
        node.gate.source = SOURCE  # the lock's wait is tested on the gate alone
        made.append(node)
        return node

    return make


def live(tick: int, wall: float) -> list[tuple[bytes, Any]]:
    return [sample(wall - 0.002)]


def test_a_held_pose_is_one_accepted_sample_and_its_stamp_reaches_the_tracker(make_node):
    # One pose, then nothing for 10+ ticks: one sample accepted, the rest
    # repeats (the tracker's rule), not 10 accepted samples.
    first: list[float] = []

    def once(tick: int, wall: float) -> list[tuple[bytes, Any]]:
        if tick == 0:
            first.append(wall)
            return [sample(wall - 0.002)]
        return []

    node = make_node(once, duration=0.4, pose_timeout=1.0)
    node.run()
    st = node.stats.tracker
    assert st["accepted"] == 1, st
    assert st["repeated"] >= 10, st
    assert st["blind_ticks"] >= 10, st


def test_the_logged_error_is_against_the_reference_when_the_pose_was_measured(make_node):
    # Poses at 20 Hz, every one exactly on the lemniscate at its stamp, into
    # ticks at 50 Hz. Taken at the tick's time, the error of a held pose
    # grew by v·(tick − capture) until the next: a sawtooth of up to 50 ms
    # of travel (±2 cm on a real log). Taken at the capture, it is zero but
    # for the clocks' offset (the stamp's wall clock against the receipt's
    # monotonic one).
    scenario = load_scenario(SCENARIO)
    start: list[float] = []

    def at_20_hz(tick: int, wall: float) -> list[tuple[bytes, Any]]:
        if not start:
            start.append(wall)
        if tick % 5 not in (0, 3):
            return []
        x, y, th = reference_pose(scenario, wall - start[0])
        return [sample(wall, x, y, th)]

    node = make_node(at_20_hz, duration=2.0, pose_timeout=0.5)
    node.run()
    errors = read_log(node.config.log)["/tracking_error"]
    assert len(errors) > 60
    worst = max(math.hypot(e["e1"], e["e2"]) for e in errors)
    # Measured 1.3e-7 m here; 1.7e-3 m at the tick's time.
    assert worst < 1e-4, worst


def test_a_pose_older_than_the_delay_is_the_trackers_too_old(make_node):
    # Stamped 0.3 s before receipt (h = 0.12 s): its stamp reaches the
    # tracker, which refuses it; the node publishes zero and says why.
    node = make_node(lambda tick, wall: [sample(wall - 0.3)], duration=0.3)
    node.run()
    assert node.stats.tracker["too_old"] >= 5 and node.stats.tracker["accepted"] == 0
    data = read_log(node.config.log)
    assert all(c["v"] == 0.0 and c["omega"] == 0.0 for c in data["/cmd_vel"])
    assert not any(c["reason"] == "track" for c in data["/cmd_vel"])
    assert any("too_old" in c["reason"] for c in data["/cmd_vel"])


def test_a_forged_stamp_does_not_lock_the_robot_out(make_node):
    def forged(tick: int, wall: float) -> list[tuple[bytes, Any]]:
        if tick == 5:
            return [sample(2**31 - 1)]
        return [sample(wall - 0.002)]

    node = make_node(forged, duration=0.6)
    node.run()
    assert node.gate.refused[PoseGate.AHEAD] == 1
    assert node.stats.tracker["accepted"] >= 20
    data = read_log(node.config.log)
    assert sum(c["reason"] == "track" for c in data["/cmd_vel"]) >= 20
    assert data["/cmd_vel"][-2]["reason"] == "track"  # tracking at the end, before the shutdown's zero


def test_a_pose_of_1e308_is_refused_and_the_log_never_says_track_with_zero(make_node):
    def bad(tick: int, wall: float) -> list[tuple[bytes, Any]]:
        return [sample(wall - 0.002, x=1e308)] if tick in (5, 6) else [sample(wall - 0.002)]

    node = make_node(bad, duration=0.6)
    node.run()
    assert node.gate.refused[PoseGate.WORKSPACE] == 2
    data = read_log(node.config.log)
    stops = [c for c in data["/cmd_vel"] if "outside the workspace" in c["reason"]]
    assert stops and all(c["v"] == 0.0 for c in stops)
    assert any("resume after: pose refused: outside the workspace" in e["message"] for e in data["/event"])
    assert data["/cmd_vel"][-2]["reason"] == "track"
    assert all(math.isfinite(c["v"]) and math.isfinite(c["omega"]) for c in data["/cmd_vel"])


def test_a_non_finite_tracker_state_resets_it_from_the_next_pose(make_node):
    node = make_node(live, duration=0.8)
    tracker = Delegate(node.tracker)
    poisoned = {"ticks": 0}

    def states() -> list[float]:
        poisoned["ticks"] += 1
        real = list(node.tracker._tracker.stage_states)
        return [math.nan, *real[1:]] if poisoned["ticks"] == 10 else real

    type(tracker).stage_states = property(lambda self: states())  # type: ignore[attr-defined]
    node.tracker = tracker  # type: ignore[assignment]
    node.run()
    data = read_log(node.config.log)
    events = [e["message"] for e in data["/event"]]
    assert any("tracker state not finite" in m for m in events)
    assert any(m.startswith("resume after: tracker state not finite") for m in events)
    # Zero was published with the reason, never as "track".
    assert any(c["reason"].startswith("tracker state not finite") and c["v"] == 0.0 for c in data["/cmd_vel"])
    assert not any(c["reason"] == "track" and c["v"] == 0.0 and c["omega"] == 0.0 for c in data["/cmd_vel"])
    assert data["/cmd_vel"][-2]["reason"] == "track"


def test_a_sample_that_does_not_decode_is_counted_and_dropped(make_node):
    def garbled(tick: int, wall: float) -> list[tuple[bytes, Any]]:
        good = sample(wall - 0.002)
        return [(b"\x00\x01\x00\x00" + b"\xff" * 12, good[1]), good]

    node = make_node(garbled, duration=0.4)
    node.run()
    assert node.stats.undecodable >= 15
    assert node.stats.tracker["accepted"] >= 15


def test_one_failing_tick_does_not_end_the_node_and_every_tick_failing_does(make_node, monkeypatch, capsys):
    node = make_node(live, duration=0.6)
    tracker = Delegate(node.tracker)
    calls = {"n": 0}

    def update(*args: Any) -> tuple[float, float]:
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("one bad tick")
        return node.tracker._tracker.update(*args)

    tracker.update = update  # type: ignore[attr-defined]
    node.tracker = tracker  # type: ignore[assignment]
    node.run()
    assert node.stats.tick_failures == 1 and node.failure is None
    assert read_log(node.config.log)["/cmd_vel"][-2]["reason"] == "track"

    # Every tick failing: zero published and exit status 1 after FAILING_FOR.
    import delaytrack.ros.node as node_module

    real = node_module.make_tracker

    def broken(*args: Any) -> Any:
        t = Delegate(real(*args))

        def fail(*a: Any) -> tuple[float, float]:
            raise RuntimeError("always")

        t.update = fail  # type: ignore[attr-defined]
        return t

    monkeypatch.setattr(node_module, "make_tracker", broken)
    monkeypatch.setattr(node_module, "_take_raw", lambda reader, n: [sample(time.time() - 0.002)])
    config = NodeConfig(scenario=load_scenario(SCENARIO), rate=50.0, duration=10.0, log=node.config.log.with_name("fail.mcap"))
    began = time.monotonic()
    assert node_module.main(config) == 1
    assert time.monotonic() - began < FAILING_FOR + 2.0
    assert "every tick failed for 1 s" in capsys.readouterr().err
    cmds = read_log(config.log)["/cmd_vel"]
    assert cmds and all(c["v"] == 0.0 and c["omega"] == 0.0 for c in cmds)


def test_missed_ticks_are_counted_and_logged(make_node):
    node = make_node(live, duration=0.6)
    tracker = Delegate(node.tracker)
    calls = {"n": 0}

    def update(*args: Any) -> tuple[float, float]:
        calls["n"] += 1
        if calls["n"] == 5:
            time.sleep(0.1)  # five periods at 50 Hz
        return node.tracker._tracker.update(*args)

    tracker.update = update  # type: ignore[attr-defined]
    node.tracker = tracker  # type: ignore[assignment]
    node.run()
    assert node.stats.missed_ticks >= 4 and node.stats.overruns >= 1
    events = [e["message"] for e in read_log(node.config.log)["/event"]]
    assert any(m.startswith("missed ") for m in events)
    assert any(m.startswith("ticks: ") and f"missed {node.stats.missed_ticks}" in m for m in events)


def test_rate_and_injected_delay_are_bounded():
    for args, what in ((["--rate", "1001"], "--rate must be at most 1000 Hz"), (["--inject-delay", "11"], "--inject-delay must be")):
        p = subprocess.run([*EXE, "node", "--scenario", str(SCENARIO), *args], capture_output=True, text=True, timeout=60, env=env(0))
        assert p.returncode == 2, p.stderr
        assert what in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_a_log_the_node_cannot_write_is_refused_before_it_starts(tmp_path):
    for log, what in ((tmp_path / "missing" / "x.mcap", "no such directory"), (tmp_path, "is a directory")):
        argv = [*EXE, "node", "--scenario", str(SCENARIO), "--log", str(log)]
        p = subprocess.run(argv, capture_output=True, text=True, timeout=60, env=env(0))
        assert p.returncode == 2, p.stderr
        assert what in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


# -- over DDS -------------------------------------------------------------

START = "0.7,0.0,1.5707963267948966"


class Flood:
    """A second writer on the pose topic, writing the robot's pose (read
    from its /odom) moved 3 cm, stamped now, at 1 kHz from the node's first
    predicted pose on (the node tracks: it has its source): plausible poses,
    so only the source lock refuses them; and a second /cmd_vel writer."""

    def __init__(self, domain: int, offset: float = 0.03):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        dp = DomainParticipant(domain)
        self._dp = dp
        self.writer = DataWriter(dp, Topic(dp, dds_topic_name("/vrpn_mocap/turtlebot3/pose"), msgs.PoseStamped), qos=SENSOR_QOS)
        self.odom = DataReader(dp, Topic(dp, dds_topic_name("/odom"), msgs.Odometry), qos=SENSOR_QOS)
        self.predicted = DataReader(dp, Topic(dp, dds_topic_name(PREDICTED_POSE_TOPIC), msgs.PoseStamped), qos=STATE_QOS)
        self.tracking = False
        self.offset = offset
        self.truth: list[tuple[float, float, float]] = []  # stamp, x, y of the robot
        self.written = 0
        self.cmd_writer: Any = None
        self.stop = threading.Event()

    def open_cmd_writer(self) -> None:
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        self.cmd_writer = DataWriter(self._dp, Topic(self._dp, dds_topic_name("/cmd_vel"), msgs.Twist), qos=COMMAND_QOS)

    def run(self, flood: bool) -> None:
        pose = None
        next_write = time.monotonic()
        while not self.stop.is_set():
            for o in self.odom.take(N=100):
                if isinstance(o, msgs.Odometry):
                    p = o.pose.pose
                    pose = p
                    self.truth.append((o.header.stamp.to_seconds(), p.position.x, p.position.y))
            self.tracking = self.tracking or bool(self.predicted.take(N=10))
            if flood and self.tracking and pose is not None:
                header = msgs.Header(stamp=msgs.Time.from_seconds(time.time()), frame_id="world")
                moved = msgs.Pose(position=msgs.Point(x=pose.position.x + self.offset, y=pose.position.y), orientation=pose.orientation)
                self.writer.write(msgs.PoseStamped(header=header, pose=moved))
                self.written += 1
            next_write += 0.001
            time.sleep(max(0.0, next_write - time.monotonic()))


def tracking_run(tmp_path, name: str, flood: bool, seconds: float = 8.0) -> tuple[float, str, Flood]:
    """RMS distance (m) of the robot (its /odom) from the reference over
    the run's last 5 s, the node's stderr and the flood."""
    domain = domain_for(f"flood-{name}")
    log = tmp_path / f"{name}.mcap"
    bus = Flood(domain)
    thread = threading.Thread(target=bus.run, args=(flood,), daemon=True)
    thread.start()
    robot = start(["sim-robot", "--initial-pose", START, "--duration", str(seconds + 30)], domain)
    try:
        time.sleep(1.0)
        node = start(["node", "--scenario", str(SCENARIO), "--inject-delay", "0.12", "--duration", str(seconds), "--log", str(log)], domain)
        if flood:
            deadline = time.monotonic() + 60
            while not bus.tracking and node.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            bus.open_cmd_writer()
        rc, out, err = finish(node, seconds + 60)
    finally:
        bus.stop.set()
        thread.join(5)
        robot.send_signal(signal.SIGINT)
        finish(robot, 10)
    assert rc == 0, err
    data = read_log(log)
    # The node's clock against the poses' stamps (the receipt's lag is ms).
    lag = float(np.median([p["t"] - p["stamp"] for p in data["/pose"] if p["valid"]]))
    scenario = load_scenario(SCENARIO)
    end = max(p["stamp"] for p in data["/pose"] if p["valid"])
    errs = [math.hypot(x - r[0], y - r[1]) for s, x, y in bus.truth if end - 5.0 <= s <= end for r in [reference_pose(scenario, s + lag)]]
    assert len(errs) > 50
    return float(np.sqrt(np.mean(np.square(errs)))), out + err, bus


def test_a_foreign_pose_flood_leaves_the_tracking_error_as_a_clean_runs(tmp_path):
    clean, _, _ = tracking_run(tmp_path, "clean", flood=False)
    flooded, text, bus = tracking_run(tmp_path, "flooded", flood=True)
    print(f"RMS over the last 5 s: clean {clean * 1e3:.2f} mm, flooded {flooded * 1e3:.2f} mm; {bus.written} foreign poses")
    assert bus.written > 3000  # about 1 kHz over the run, from its first second on
    assert abs(flooded - clean) < 0.002, (clean, flooded)
    assert "foreign writer" in text
    # The second /cmd_vel writer, named as soon as it matched.
    assert "another publisher on /cmd_vel" in text


def test_sim_robot_survives_extreme_commands(tmp_path):
    domain = domain_for("extreme")
    robot = start(["sim-robot", "--initial-pose", START, "--duration", "4"], domain)
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, dds_topic_name("/cmd_vel"), msgs.Twist), qos=COMMAND_QOS)
    poses = DataReader(dp, Topic(dp, dds_topic_name("/vrpn_mocap/turtlebot3/pose"), msgs.PoseStamped), qos=SENSOR_QOS)
    deadline = time.monotonic() + 30
    while not writer.get_matched_subscriptions() and time.monotonic() < deadline:
        time.sleep(0.05)
    # Our writer has found the robot's reader; the robot finds our writer on
    # its own discovery round, which on a loaded machine comes later, and a
    # command written before it is lost (volatile). Its first poses show it
    # running; half a second more covers its discovery.
    seen = []
    while not seen and time.monotonic() < deadline:
        seen += [p for p in poses.take(N=100) if isinstance(p, msgs.PoseStamped)]
        time.sleep(0.05)
    time.sleep(0.5)
    for v, w in ((1e307, -1e307), (-1e307, 1e307), (5e-324, -5e-324), (math.nan, 0.0), (0.0, math.inf), (1e307, 1e307)):
        writer.write(msgs.twist(v, w))
        time.sleep(0.1)
    while time.monotonic() < deadline and robot.poll() is None:
        seen += [p for p in poses.take(N=100) if isinstance(p, msgs.PoseStamped)]
        time.sleep(0.05)
    rc, out, err = finish(robot, 30)
    assert rc == 0, err
    assert "2 not finite (zero)" in out, out
    xs = [(p.pose.position.x, p.pose.position.y) for p in seen]
    assert xs and all(math.isfinite(x) and math.isfinite(y) for x, y in xs)
    # At most 0.26 m/s for the ~0.4 s of commands before the last one (1e307): it moves, but never jumps.
    assert max(math.hypot(x - 0.7, y) for x, y in xs) < 0.26 * 4.0
