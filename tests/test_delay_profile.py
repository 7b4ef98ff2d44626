"""A plant delay that steps or drifts (`delay.change_at`, `delay.change_to`,
`delay.drift`) in the sampled loop, checked against a replay of the run's own
commands through an independent integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest

import delaytrack as dt

TS = 0.02  # s, the control period
SUB = 10  # plant sub-steps a period


@pytest.fixture(scope="module")
def sampled() -> dt.Scenario:
    """The paper's scenario as a 50 Hz sampled loop on the ideal plant, 30 s."""
    return dt.load_scenario("scenarios/paper.toml").with_(
        mode="sampled", control_period=TS, step=TS / SUB, duration=30.0, stages=3, delay=0.12
    )


def _delay_at(t: float, initial: float, at: float | None, to: float | None, drift: float) -> float:
    base = to if at is not None and to is not None and t >= at else initial
    return max(0.0, base + drift * t)


def _replayed(r: dt.SimulationResult, initial: float, at: float | None, to: float | None, drift: float) -> np.ndarray:
    """The plant's poses at each tick, integrated here from the commands the
    run's tracker sent: in each sub-step the zero-order hold's value at
    s − d(s), moved along the exact arc of the unicycle (1)."""
    x, y, th = (float(v) for v in r.pose[0])
    cmd = r.command
    out = [(x, y, th)]
    dt_sub = TS / SUB
    for k in range(len(r.t) - 1):
        for j in range(SUB):
            s = k * TS + j * dt_sub
            sent = math.floor((s - _delay_at(s, initial, at, to, drift)) / TS + 1e-9)
            v, w = cmd[sent] if sent >= 0 else (0.0, 0.0)
            if abs(w) > 1e-12:
                x += v / w * (math.sin(th + w * dt_sub) - math.sin(th))
                y -= v / w * (math.cos(th + w * dt_sub) - math.cos(th))
            else:
                x += v * dt_sub * math.cos(th)
                y += v * dt_sub * math.sin(th)
            th += w * dt_sub
        out.append((x, y, th))
    return np.array(out)


@pytest.mark.parametrize(
    ("at", "to", "drift"),
    [
        (12.0, 0.18, 0.0),  # a step up of three periods
        (12.01, 0.05, 0.0),  # a step down, between ticks, to a delay of no whole periods
        (None, None, 2e-3),  # a drift: 0.12 s to 0.18 s over the run
        (15.0, 0.2, -1e-3),  # both
    ],
)
def test_the_plant_applies_the_command_sent_at_t_minus_d_of_t(
    sampled: dt.Scenario, at: float | None, to: float | None, drift: float
) -> None:
    s = sampled.with_(delay_change_at=at, delay_change_to=to, delay_drift=drift)
    r = dt.simulate(s)
    replay = _replayed(r, 0.12, at, to, drift)
    # RK4 at 2 ms against the exact arcs: the difference is the integrator's.
    assert np.abs(r.pose - replay).max() < 1e-9
    # And the run is not the constant-delay one.
    assert np.abs(r.pose - dt.simulate(sampled).pose).max() > 1e-4


def test_a_change_to_the_same_delay_is_the_constant_run(sampled: dt.Scenario) -> None:
    a = dt.simulate(sampled)
    b = dt.simulate(sampled.with_(delay_change_at=7.0, delay_change_to=0.12))
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.command, b.command)


def test_rows_before_the_change_are_the_constant_runs(sampled: dt.Scenario) -> None:
    a = dt.simulate(sampled)
    b = dt.simulate(sampled.with_(delay_change_at=10.0, delay_change_to=0.2))
    before = a.t <= 10.0 + 1e-9
    assert np.array_equal(a.pose[before], b.pose[before])
    assert not np.array_equal(a.pose[~before], b.pose[~before])


def test_a_delay_step_the_design_does_not_know_costs_tracking(sampled: dt.Scenario) -> None:
    # h = 0.12 s designed; the plant's delay goes to 0.2 s at 10 s. Over the
    # last 20 s of 100 (k = (1, 5, 2) settles in tens of seconds) the
    # measured RMS is 0.39 mm known and 5.8 mm stepped.
    long = sampled.with_(duration=100.0)
    rms = {}
    for label, s in [("known", long), ("stepped", long.with_(delay_change_at=10.0, delay_change_to=0.2))]:
        r = dt.simulate(s)
        e = r.position_error()[r.t > 80.0]
        rms[label] = float(np.sqrt(np.mean(e**2)))
    assert rms["known"] < 1e-3 < 3e-3 < rms["stepped"]


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"delay_change_at": 3.0}, "delay.change_to"),
        ({"delay_change_to": 0.2}, "delay.change_at"),
        ({"delay_change_at": -1.0, "delay_change_to": 0.2}, "delay.change_at"),
        ({"delay_change_at": 1.0, "delay_change_to": -0.2}, "delay.change_to"),
        ({"delay_drift": math.inf}, "delay.drift"),
        ({"delay_drift": 1e9}, "delay.drift"),  # reaches 3e10 s: past the run's budget
    ],
)
def test_bad_profiles_are_refused_by_name(sampled: dt.Scenario, changes: dict[str, float], key: str) -> None:
    with pytest.raises(dt.ScenarioError, match=rf"^{key}:"):
        sampled.with_(**changes)


@pytest.mark.parametrize("changes", [{"delay_change_at": 3.0, "delay_change_to": 0.2}, {"delay_drift": 1e-3}])
def test_the_continuous_loop_refuses_a_varying_delay(changes: dict[str, float]) -> None:
    with pytest.raises(dt.ScenarioError, match='supported only with simulation.mode = "sampled"'):
        dt.load_scenario("scenarios/paper.toml").with_(**changes)


def test_the_mujoco_plant_refuses_a_varying_delay(sampled: dt.Scenario) -> None:
    from delaytrack import mujoco_plant

    with pytest.raises(dt.ScenarioError, match=r"^delay\.drift: the MuJoCo plant applies a constant delay"):
        mujoco_plant.track(sampled.with_(delay_drift=1e-3), duration=0.1)


def test_a_drifting_delay_is_identified_window_by_window() -> None:
    # The Turtlebot3 scenario (50 Hz, its firmware's truncation and clamps)
    # with the plant's delay drifting 0.5 ms/s from 0.12 s. Each 10 s
    # window's estimate is within 1 ms of the delay at the window's middle
    # (measured: +0.45 to +0.60 ms; the drift moves the delay ±2.5 ms about
    # it within the window).
    from delaytrack.identify import identify_delay

    drift = 0.5e-3
    r = dt.simulate(dt.load_scenario("scenarios/turtlebot3.toml").with_(duration=90.0, delay_drift=drift))
    for lo in (10.0, 40.0, 70.0):
        poses = (r.t >= lo) & (r.t < lo + 10.0)
        commands = (r.t >= lo - 1.0) & (r.t < lo + 10.0)
        est = identify_delay(
            r.t[commands], r.command[commands, 0], r.command[commands, 1], r.t[poses], r.pose[poses, 0], r.pose[poses, 1], r.pose[poses, 2]
        )
        assert abs(est.delay - (0.12 + drift * (lo + 5.0))) < 1e-3, lo
