"""The node's live delay estimate (delaytrack.ros.live_delay): the window,
the fit on it, the warning and adaptation rules, without DDS; then the node
against sim-robot whose network delay changes mid-run, with --adapt-delay.

The windows come from the sampled Turtlebot3 scenario (control period
0.02 s) with the plant's delay ``delay.actual`` set apart from the design h,
so the truth is the number the simulator applied.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import delaytrack
from dds_domains import domain_for
from delaytrack.ros.live_delay import (
    DelayMonitor,
    DelayWindow,
    EstimatorThread,
    LiveEstimate,
    NoEstimate,
    estimate_window,
    max_delay_for,
    rounded,
)

ROOT = Path(__file__).resolve().parent.parent
PERIOD = 0.02


def _window(actual: float, duration: float = 25.0, window: float = 10.0, still: bool = False, straight: bool = False) -> DelayWindow:
    """A window fed as the node feeds it: every command (published at its
    tick, 0.5 ms after the computation), every pose at its capture time."""
    base = delaytrack.load_scenario(ROOT / "scenarios" / "turtlebot3.toml")
    r = delaytrack.simulate(base.with_(actual_delay=actual, duration=duration))
    w = DelayWindow(window, max_delay_for(0.16))
    for k, t in enumerate(r.t):
        v, om = r.command[k]
        x, y, th = r.pose[k]
        if still:
            v, om, x, y, th = 0.0, 0.0, 0.7, 0.0, 0.0
        if straight:
            om, th, y = 0.0, 0.0, 0.0
        w.add_command(float(t), float(v), float(om), 0.0005)
        w.add_pose(float(t), float(x), float(y), float(th))
        w.add_latency(float(t), 0.004)
    return w


@pytest.fixture(scope="module")
def window_014() -> DelayWindow:
    return _window(0.14)


def test_the_window_keeps_its_span_of_poses_and_the_commands_that_explain_them(window_014: DelayWindow) -> None:
    w = window_014
    now = w.poses[-1][0]
    snap = w.snapshot(now)
    assert now - snap.poses[0][0] <= 10.0 + 1e-9 and now - snap.poses[0][0] > 9.9
    # Commands from max_delay before the first pose: a pose there depends on them.
    assert snap.commands[0][0] <= snap.poses[0][0] - w.max_delay + PERIOD
    assert snap.commands[0][0] > snap.poses[0][0] - w.max_delay - 2 * PERIOD
    assert w.full(now) and not _window(0.14, duration=8.0).full(8.0)
    # A repeated time (two writes in one instant) is dropped, not kept out of order.
    before = len(w.commands)
    w.add_command(w.commands[-1][0], 1.0, 1.0)
    assert len(w.commands) == before


def test_the_fit_finds_the_simulated_delay_and_adds_the_rest_of_the_loop(window_014: DelayWindow) -> None:
    snap = window_014.snapshot(window_014.poses[-1][0])
    full = estimate_window(snap, max_delay_for(0.16), 5.0)
    assert isinstance(full, LiveEstimate)
    assert abs(full.delay - 0.14) < 1e-4  # noiseless: the simulator's own model
    assert full.injected == pytest.approx(0.0005) and full.pose_latency == pytest.approx(0.004)
    assert full.total == pytest.approx(full.injected + full.delay + full.pose_latency)
    # The local search around the last estimate finds the same, faster ...
    local = estimate_window(snap, max_delay_for(0.16), 5.0, previous=0.12)
    assert isinstance(local, LiveEstimate) and abs(local.delay - full.delay) < 1e-6
    # ... and one far from the truth falls back to the full search.
    far = estimate_window(snap, max_delay_for(0.16), 5.0, previous=0.5)
    assert isinstance(far, LiveEstimate) and abs(far.delay - 0.14) < 1e-4


def test_a_window_without_motion_or_turns_gives_no_estimate_with_the_reason() -> None:
    still = _window(0.14, duration=12.0, still=True)
    r = estimate_window(still.snapshot(12.0), 0.64, 5.0)
    assert isinstance(r, NoEstimate) and "barely moves" in r.reason
    straight = _window(0.14, duration=12.0, straight=True)
    r = estimate_window(straight.snapshot(12.0), 0.64, 5.0)
    assert isinstance(r, NoEstimate) and "never turns" in r.reason


def test_the_worker_thread_fits_off_the_caller_and_refuses_a_second_window_while_busy(window_014: DelayWindow) -> None:
    asked: list[float] = []
    worker = EstimatorThread(max_delay_for(0.16), 5.0, chain=asked.append)
    try:
        snap = window_014.snapshot(window_014.poses[-1][0])
        assert worker.submit(snap, PERIOD)
        results: list[object] = []
        deadline = time.monotonic() + 30
        while not results and time.monotonic() < deadline:
            worker.submit(snap, PERIOD)  # refused while the first is fitted; queued once after
            results = worker.poll()
            time.sleep(0.01)
        assert isinstance(results[0], LiveEstimate) and abs(results[0].delay - 0.14) < 1e-4
        assert asked and asked[0] == pytest.approx(rounded(results[0].total, PERIOD))  # 0.1445 → 0.14
    finally:
        worker.close()


def _estimate(t: float, total: float) -> LiveEstimate:
    return LiveEstimate(t, total - 0.125, 1e-4, 0.005, 0.12, total, 500, 0.02)


def test_the_monitor_warns_once_after_five_seconds_and_again_only_after_agreeing() -> None:
    m = DelayMonitor(0.16, PERIOD)
    actions = []
    totals = [0.155] * 10 + [0.26] * 10 + [0.16] * 3 + [0.26] * 6
    for k, total in enumerate(totals):
        actions += [(k, a.kind) for a in m.feed(_estimate(float(k), total))]
    # First mismatch at k = 10: the warning at 15 (5 s), the agreement at 20,
    # the next mismatch (from 23) warned at 28; never an adaptation (off).
    assert actions == [(15, "warn"), (20, "agree"), (28, "warn")]
    assert m.warnings == 2
    # Within 10 % is no mismatch: 0.175 is 9 % above 0.16.
    assert not DelayMonitor(0.16, PERIOD).mismatch(0.175) and DelayMonitor(0.16, PERIOD).mismatch(0.177)


def test_windows_without_an_estimate_are_counted_and_silent_and_neither_break_nor_make_the_steadiness() -> None:
    m = DelayMonitor(0.16, PERIOD, adapt=True)
    actions = []
    for k in range(8):
        result = NoEstimate(float(k), "the robot never turns: 0.1 rad", 0.01) if k % 4 == 3 else _estimate(float(k), 0.26)
        for a in m.feed(result):
            actions.append((k, a.kind))
            if a.kind == "adapt":
                m.rebuilt(a.h)
    # Mismatch from k = 0; k = 3 gave no estimate and broke nothing: warned
    # and steady (0, 1, 2, 4, 5) at k = 5; agreeing with the new h at 6.
    assert actions == [(5, "warn"), (5, "adapt"), (6, "agree")]
    assert m.failures == 2 and m.estimates == 6
    # Two estimates 6 s apart with only empty windows between: not steady.
    sparse = DelayMonitor(0.16, PERIOD, adapt=True)
    fed = [sparse.feed(_estimate(0.0, 0.26))] + [sparse.feed(NoEstimate(float(k), "barely moves", 0.0)) for k in range(1, 6)]
    fed.append(sparse.feed(_estimate(6.0, 0.26)))
    assert not any(a.kind == "adapt" for actions_k in fed for a in actions_k)
    assert sparse.steady_total() is None


def test_the_monitor_adapts_once_the_estimate_is_steady_for_five_seconds() -> None:
    m = DelayMonitor(0.16, PERIOD, adapt=True)
    actions: list[tuple[int, str, float]] = []
    # The change arrives in a window's worth of intermediate estimates, then settles.
    totals = [0.155] * 5 + [0.17, 0.19, 0.205, 0.23, 0.245] + [0.252, 0.254, 0.251, 0.253, 0.252, 0.252, 0.253]
    for k, total in enumerate(totals):
        for a in m.feed(_estimate(float(k), total)):
            actions.append((k, a.kind, a.h))
            if a.kind == "adapt":
                m.rebuilt(a.h)
    kinds = [(k, kind) for k, kind, _ in actions]
    # Mismatch (> 10 %) from k = 6 (0.19): warned at 11; steady within ±Ts
    # from k = 8 (0.23 .. 0.254), 5 s later at k = 13; h rounded to 0.26.
    assert kinds == [(11, "warn"), (13, "adapt"), (14, "agree")]
    assert actions[1][2] == pytest.approx(0.26)
    assert m.h == pytest.approx(0.26)


def test_an_estimate_that_wanders_or_rounds_to_h_is_never_adapted_to() -> None:
    wander = DelayMonitor(0.16, PERIOD, adapt=True)
    assert not any(a.kind == "adapt" for k in range(30) for a in wander.feed(_estimate(float(k), 0.26 + 0.05 * (-1) ** k)))
    # 0.168 is 5 % off and rounds to h itself.
    close = DelayMonitor(0.16, PERIOD, adapt=True)
    assert not any(a.kind == "adapt" for k in range(30) for a in close.feed(_estimate(float(k), 0.168)))
    # 0.1705 rounds to 0.18 but is off by 0.0105 s: neither more than 10 %
    # of h (0.016 s) nor more than one period: no adaptation either.
    assert not any(a.kind == "adapt" for k in range(30) for a in DelayMonitor(0.16, PERIOD, adapt=True).feed(_estimate(float(k), 0.1705)))
    # At a long h, 10 % is many periods: 1.8 s against 1.7 s is 0.1 s off
    # (5.9 %), more than one period: adapted to.
    long = DelayMonitor(1.7, PERIOD, adapt=True)
    adapts = [a for k in range(6) for a in long.feed(_estimate(float(k), 1.8))]
    assert [a.kind for a in adapts] == ["adapt"] and adapts[0].h == pytest.approx(1.8)


# --------------------------------------------------------------------------
# The node over loopback DDS
# --------------------------------------------------------------------------

LOOPBACK = ROOT / "dds" / "loopback.xml"
EXE = [sys.executable, "-m", "delaytrack.cli"]


def _rms(t: np.ndarray, e: np.ndarray, lo: float, hi: float) -> float:
    m = (t >= lo) & (t < hi)
    return float(np.sqrt(np.mean(e[m] ** 2)))


def test_the_node_adapts_to_a_network_delay_that_changes_mid_run(tmp_path: Path) -> None:
    """Design h for 0.12 s injected + 0.03 s of network (0.16 s, 2 stages);
    at 15 s the network delay becomes 0.13 s: the node warns, rebuilds for
    0.26 s and the tracking error comes back down."""
    from delaytrack.logs.logdata import load_run
    from delaytrack.ros.live_delay import delay_estimates

    text = (ROOT / "scenarios" / "turtlebot3.toml").read_text()
    text = re.sub(r"(?m)^input = 0\.12", "input = 0.16", text)
    text = re.sub(r"(?m)^stages = 3", "stages = 2", text)
    scenario = tmp_path / "h016.toml"
    scenario.write_text(text)
    log = tmp_path / "adapt.mcap"
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{LOOPBACK}", ROS_DOMAIN_ID=str(domain_for("live-delay-adapt")))
    robot = subprocess.Popen(
        [*EXE, "sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--network-delay", "0.03"]
        + ["--network-delay-change", "15,0.13", "--duration", "56"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        node = subprocess.run(
            [*EXE, "node", "--scenario", str(scenario), "--inject-delay", "0.12", "--adapt-delay", "--delay-window", "6"]
            + ["--duration", "52", "--log", str(log)],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        robot.terminate()
        robot.wait(10)
    print(node.stdout, node.stderr)
    assert node.returncode == 0, node.stderr
    assert "delay mismatch" in node.stderr and "delay adapted: h 0.160 s, n 2 -> h 0.260 s, n 13" in node.stderr
    run = load_run(log)
    assert run.origin is not None
    events = [(t - run.origin, m) for t, m in run.events]
    warned = next(t for t, m in events if m.startswith("delay mismatch"))
    adapted = next(t for t, m in events if m.startswith("delay adapted"))
    # The robot's clock started before the node's: the change is at ~14 s of the node's.
    assert 15.0 < warned < adapted < float(run.error_t[-1] - run.origin) - 8.0
    # The estimates, read back: the change adds the network's 0.10 s to the
    # total (0.155 s before it, with ~5 ms of pose latency on an idle machine).
    est = delay_estimates(log)
    t_est = est[:, 0] - run.origin
    before, after = est[t_est < 13.0, 3], est[t_est > adapted, 3]
    assert len(before) >= 3 and np.all(np.abs(before - 0.155) < 0.012), before
    assert len(after) >= 5 and abs(np.median(after) - np.median(before) - 0.10) < 0.005, (before, after)
    assert np.all(np.abs(after - np.median(after)) < 0.01), after
    t = run.error_t - run.origin
    e = np.hypot(run.error[:, 0], run.error[:, 1])
    end = float(t[-1])
    after_change = _rms(t, e, 14.0, 19.0)
    # The best 5 s after the rebuild: a loaded machine's stalls (ticks
    # missed, commands late) disturb the loop at any time, and the
    # controller takes seconds to take such a disturbance out.
    recovered = min(_rms(t, e, a, a + 5.0) for a in np.arange(adapted, end - 5.0, 0.5))
    last = _rms(t, e, end - 5.0, end)
    print(
        f"RMS 5 s after the change {after_change * 1e3:.2f} mm, best 5 s after the rebuild {recovered * 1e3:.2f} mm, "
        f"last 5 s {last * 1e3:.2f} mm; warned at {warned:.1f} s, adapted at {adapted:.1f} s"
    )
    assert recovered < 0.003 and recovered < 0.5 * after_change, (after_change, recovered)
    assert last < 0.02, last  # no divergence
