"""Acceleration limits (``robot.max_linear_accel``, ``robot.max_angular_accel``):
the tracker limits how fast the command it sends changes, as Nav2's velocity
smoother does, and feeds its chain the limited command; the continuous loop
refuses the keys (docs/scenario.md)."""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np
import pytest

import delaytrack

ROOT = Path(__file__).resolve().parent.parent
TS = 0.01  # s, control period: h = 0.12 s is 12 ticks, h̄ = 0.04 s four


def limited(a_v: float | None, a_w: float | None) -> delaytrack.Scenario:
    """The paper's case, sampled at TS, with the given limits (m/s², rad/s²)."""
    return delaytrack.paper_scenario().with_(
        mode="sampled", control_period=TS, duration=20.0, initial="measured", max_linear_accel=a_v, max_angular_accel=a_w
    )


def drive(scenario: delaytrack.Scenario, ticks: int) -> tuple[np.ndarray, float]:
    """The tracker against a toy robot (the exact held-command unicycle,
    the command 12 ticks late); returns the commands sent and the worst
    error of the prediction ξ̂(t + h) against the pose reached at t + h."""
    tracker = delaytrack.Tracker(scenario, TS)
    wire = deque([(0.0, 0.0)] * 12)
    x, y, th = scenario.initial_pose
    sent, predicted, poses = [], [], []
    for k in range(ticks):
        t = k * TS
        u = tracker.update(t, (x, y, th), t)
        sent.append(u)
        predicted.append(tracker.predicted_pose)
        poses.append((x, y, th))
        wire.append(u)
        v, w = wire.popleft()
        # Exact over the tick with (v, w) held.
        if abs(w) < 1e-12:
            x, y = x + v * TS * math.cos(th), y + v * TS * math.sin(th)
        else:
            x, y = x + v / w * (math.sin(th + w * TS) - math.sin(th)), y - v / w * (math.cos(th + w * TS) - math.cos(th))
        th += w * TS
    p, q = np.array(predicted[:-12]), np.array(poses[12:])
    dth = np.angle(np.exp(1j * (p[:, 2] - q[:, 2])))
    return np.array(sent), float(max(np.abs(p[:, :2] - q[:, :2]).max(), np.abs(dth).max()))


def steps(sent: np.ndarray) -> np.ndarray:
    """|Δu| per tick and axis, the first command's from rest included."""
    return np.abs(np.diff(np.vstack([[0.0, 0.0], sent]), axis=0))


def test_consecutive_commands_differ_by_at_most_a_ts():
    a_v, a_w = 0.5, 1.0
    sent, _ = drive(limited(a_v, a_w), 1000)
    d = steps(sent)
    assert d[:, 0].max() <= a_v * TS + 1e-12 and d[:, 1].max() <= a_w * TS + 1e-12, d.max(axis=0)
    # The limit is active: many ticks change by exactly a·Ts.
    assert (np.abs(d[:, 0] - a_v * TS) < 1e-12).sum() > 50
    # Without it the first command alone jumps by more.
    free, _ = drive(limited(None, None), 1000)
    assert steps(free)[:, 0].max() > 2 * a_v * TS


def test_the_prediction_stays_exact_while_the_limit_is_active():
    # The chain is fed the limited command, which is what the toy robot
    # gets: an exact model predicts exactly (to rounding, ~1e-13 here).
    sent, worst = drive(limited(0.5, 1.0), 1000)
    assert (np.abs(steps(sent)[:, 0] - 0.005) < 1e-12).sum() > 50
    assert worst < 1e-9, worst


def test_the_continuous_loop_refuses_the_keys_by_name():
    paper = delaytrack.paper_scenario()
    for field, key in [("max_linear_accel", "robot.max_linear_accel"), ("max_angular_accel", "robot.max_angular_accel")]:
        with pytest.raises(delaytrack.ScenarioError) as info:
            paper.with_(**{field: 2.0})
        assert info.value.key == key and "sampled" in info.value.problem
    with pytest.raises(delaytrack.ScenarioError) as info:
        limited(0.0, None)
    assert info.value.key == "robot.max_linear_accel"


def test_the_shipped_scenarios():
    paper = delaytrack.load_scenario(ROOT / "scenarios" / "paper.toml")
    assert paper.max_linear_accel is None and paper.max_angular_accel is None
    tb3 = delaytrack.load_scenario(ROOT / "scenarios" / "turtlebot3.toml")
    # The Turtlebot3 Nav2 velocity smoother's max_accel = [2.5, 0.0, 3.2].
    assert (tb3.max_linear_accel, tb3.max_angular_accel) == (2.5, 3.2)
    assert tb3.mode == "sampled"
    r = delaytrack.simulate(tb3.with_(duration=10.0))
    # The sampled run sends grid commands: a change is a·Ts plus one grid
    # step (0.01) at most.
    d = steps(r.command)
    ts = tb3.control_period
    assert d[:, 0].max() <= 2.5 * ts + 0.01 + 1e-9 and d[:, 1].max() <= 3.2 * ts + 0.01 + 1e-9, d.max(axis=0)
    assert np.hypot(*r.tracking_error[-1, :2]) < 0.02
