"""The discrete tracker through Python, the sampled mode, the [plant]
section, and the MuJoCo plant (mujoco is installed by the Makefile)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import delaytrack

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def paper():
    return delaytrack.paper_scenario()


def test_tracker_refuses_a_period_that_does_not_divide_hbar(paper):
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.Tracker(paper, 0.015)
    assert info.value.key == "simulation.control_period"
    assert "0.02" in str(info.value)


def test_tracker_matches_the_sampled_simulation(paper):
    # The Python loop (tracker + exact held-command unicycle) reproduces the
    # core's sampled run: the same tracker object drives both.
    s = paper.with_(mode="sampled", control_period=0.01, duration=2.0)
    r = delaytrack.simulate(s)
    tr = delaytrack.Tracker(s, 0.01)
    for k in range(50):
        u = tr.update(r.t[k], tuple(r.pose[k]), r.t[k])
        assert u == pytest.approx(tuple(r.command[k]), abs=1e-12)
    assert len(tr.stage_states) == 9


@pytest.mark.parametrize("error", ["paper", "robot-frame"])
def test_tracker_reference_and_tracking_error_by_hand(paper, error):
    # The lemniscate (35) (docs/numerics.md) and es (34) written out with Python's math,
    # independently of the core, at a few times and world poses.
    s = paper.with_(error=error)
    tr = delaytrack.Tracker(s, 0.01)
    A, B, p = s.reference.A, s.reference.B, s.reference.p
    for t, (x, y, th) in [(0.0, (0.7, -0.5, math.pi / 2)), (7.3, (0.1, 0.2, -2.5)), (33.0, (-0.6, 0.1, 4.0))]:
        dx, dy = -A * p * math.sin(p * t), 2 * B * p * math.cos(2 * p * t)
        xd, yd, thd = A * math.cos(p * t), B * math.sin(2 * p * t), math.atan2(dy, dx)
        assert tr.reference(t) == pytest.approx((xd, yd, thd), abs=1e-14)
        xr, yr = math.cos(th) * x + math.sin(th) * y, -math.sin(th) * x + math.cos(th) * y
        rot = thd if error == "paper" else th
        e1 = math.cos(rot) * xd + math.sin(rot) * yd - xr
        e2 = -math.sin(rot) * xd + math.cos(rot) * yd - yr
        e3 = math.atan2(math.sin(thd - th), math.cos(thd - th))
        assert tr.tracking_error(t, (x, y, th)) == pytest.approx((e1, e2, e3), abs=1e-13)


def test_tracker_sends_what_a_truncating_robot_reads_as_the_nearest_grid_value():
    # scenarios/turtlebot3.toml has plant.command_resolution = 0.01: every
    # command the tracker sends reads back, through the robot's int32(100 u),
    # as the grid value nearest the law's command.
    from delaytrack.ros.sim_robot import truncate_command

    s = delaytrack.load_scenario(ROOT / "scenarios" / "turtlebot3.toml")
    assert s.plant.command_resolution == 0.01
    exact = delaytrack.Tracker(s.with_(plant=dataclasses.replace(s.plant, command_resolution=None)), 0.01)
    grid = delaytrack.Tracker(s, 0.01)
    pose = tuple(s.initial_pose)
    for k in range(100):
        t = 0.01 * k
        u, g = exact.update(t, pose), grid.update(t, pose)
        read = truncate_command(*g)
        assert all(abs(r * 100 - round(r * 100)) < 1e-9 for r in read)
        assert max(abs(g[0] - read[0]), abs(g[1] - read[1])) < 1e-7
        if k == 0:  # same state so far: the nearest grid value of the same command
            assert read == pytest.approx((round(u[0] * 100) / 100, round(u[1] * 100) / 100), abs=1e-12)
        else:  # the chains then see different commands, but stay close
            assert max(abs(u[0] - read[0]), abs(u[1] - read[1])) < 0.02
        pose = (pose[0] + 0.001, pose[1], pose[2] + 0.002)


def test_bad_input_is_counted_and_never_a_nan(paper):
    tr = delaytrack.Tracker(paper, 0.01)
    assert tr.update(0.0) == (0.0, 0.0)  # before the first pose
    tr.update(0.01, (0.7, -0.5, 1.5))
    for t, bad in [(0.02, (math.nan, 0.0, 0.0)), (0.03, (math.inf, 0.0, 0.0))]:
        assert all(math.isfinite(x) for x in tr.update(t, bad))
    held = tr.update(0.05, (0.7, -0.5, 1.5), 0.005)  # stamp went backwards
    assert tr.update(0.04, (0.7, -0.5, 1.5)) == held  # tick time went backwards: held
    tr.update(0.06, (0.7, -0.5, 1.5), -1.0)
    st = tr.stats
    assert st["nonfinite"] == 2 and st["out_of_order"] == 2 and st["refused_ticks"] == 1 and st["waiting_ticks"] == 1
    tr.reset()
    assert tr.stats["ticks"] == 0


def test_sampled_result_rows_are_ticks(paper):
    r = delaytrack.simulate(paper.with_(mode="sampled", control_period=0.01, duration=5.0))
    assert r.t.shape == (501,) and r.steps_per_stage == 4
    assert np.isfinite(r.table()).all()


@pytest.mark.parametrize(
    "section, key, value, needle",
    [
        ("plant", "lag", -0.1, "plant.lag"),
        ("plant", "lag", float("nan"), "plant.lag"),
        ("plant", "drive", "tank", "plant.drive"),
        ("plant", "wheels", 2, "plant.wheels"),
        ("plant", "max_linear_speed", "fast", "plant.max_linear_speed"),
        ("plant", "drop_rate", 1.0, "plant.drop_rate"),
        ("delay", "jitter", -0.01, "delay.jitter"),
        ("simulation", "mode", "discrete", "simulation.mode"),
        ("simulation", "control_period", float("inf"), "simulation.control_period"),
        ("simulation", "timestamps", "oldest", "simulation.timestamps"),
    ],
)
def test_bad_plant_and_mode_keys_are_named(section, key, value, needle):
    doc = {
        "robot": {"initial_pose": [0.7, -0.5, 1.5707963267948966]},
        "delay": {"input": 0.12},
        "reference": {"kind": "lemniscate", "A": 0.7, "B": 0.4, "p": math.pi / 20},
        "predictor": {"kind": "subpredictor", "stages": 3, "gains": [4.0, 4.0, 4.0]},
        "controller": {"gains": [1.0, 5.0, 2.0]},
        "simulation": {"duration": 10.0, "step": 0.001},
    }
    doc.setdefault(section, {})[key] = value
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.parse_scenario(doc)
    assert str(info.value).startswith(needle)


def test_jitter_only_in_sampled_mode(paper):
    with pytest.raises(delaytrack.ScenarioError) as info:
        paper.with_(jitter=0.01)
    assert info.value.key == "delay.jitter"
    paper.with_(jitter=0.01, mode="sampled", control_period=0.01)


def test_waffle_pi_plant_saturates_and_truncates(paper):
    s = paper.with_(mode="sampled", control_period=0.01, duration=5.0, plant=delaytrack.WAFFLE_PI)
    r = delaytrack.simulate(s)
    # The robot turns by the received ω per tick, h = 12 ticks after the command.
    w = r.command[:-13, 1]
    received = np.clip(np.trunc(w * 100.0) / 100.0, -1.82, 1.82)
    assert np.abs(np.diff(r.pose[12:, 2]) - received * 0.01).max() < 1e-12
    assert np.abs(w).max() > 1.82


# --- MuJoCo --------------------------------------------------------------------


def test_mujoco_robot_is_waffle_pi_sized_and_drives_straight():
    from delaytrack.mujoco_plant import MujocoRobot

    bot = MujocoRobot((0.0, 0.0, 0.0))
    assert bot.mass == pytest.approx(1.8)
    bot.command(0.2, 0.0)
    bot.step(1.0)
    x1 = bot.pose()[0]
    bot.step(2.0)
    x, y, th = bot.pose()
    # Steady speed within 1 % of the command (measured 0.2 m/s to 0.1 %),
    # no drift sideways or in heading (symmetric robot).
    assert (x - x1) / 2.0 == pytest.approx(0.2, rel=0.01)
    assert abs(y) < 1e-4 and abs(th) < 1e-4


def test_mujoco_robot_turns_at_the_commanded_rate():
    from delaytrack.mujoco_plant import MujocoRobot

    bot = MujocoRobot((0.0, 0.0, 0.0))
    bot.command(0.1, 0.5)
    bot.step(1.0)
    th0 = bot.pose()[2]
    bot.step(3.0)
    rate = (bot.pose()[2] - th0) / 3.0
    # Measured 0.4926 rad/s (1.5 % low): the velocity servos (kv = 0.5
    # N·m·s/rad) need a speed error to push the wheels against rolling
    # friction and the scrubbing of the turn, more on the outer wheel.
    # 3 % allows twice that.
    assert rate == pytest.approx(0.5, rel=0.03)


def test_tracker_follows_the_lemniscate_on_mujoco(paper):
    from delaytrack.mujoco_plant import track

    run = track(paper, control_period=0.01)
    assert np.isfinite(run.command).all()
    # Measured 21.8 mm tail RMS (40-60 s) against 17.8 mm for the kinematic
    # plant with the same firmware limits (README); pinned at 30 mm.
    assert run.tail_rms(40.0) < 0.03
    assert run.position_error()[0] >= 0.5  # it started 0.5 m off
