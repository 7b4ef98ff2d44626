"""Sampled platoons (docs/platoon.md, "Sampled platoons"): every robot's
discrete tracker at the control period, each follower on what it receives
(delaytrack.platoon_sampled), and the follower's reference built as the
node's is (delaytrack.followed_motion)."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import delaytrack
from delaytrack import ScenarioError, _core
from delaytrack.followed_motion import UPDATE, FollowedMotion, FollowReference, ReferenceRefused, arc, not_known
from delaytrack.platoon import Platoon, simulate_platoon
from delaytrack.platoon_sampled import RESUME_TICKS
from delaytrack.simulate import FeasibilityWarning

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]
COLUMN = ROOT / "scenarios" / "platoon-column.toml"


def column(duration: float = 30.0, followers: int = 2) -> dict:
    """The docs' column, its first ``followers`` followers, sampled at 100 Hz
    with the Waffle Pi's speed limits (h̄ of every robot a whole number of
    10 ms ticks)."""
    doc = tomllib.loads(COLUMN.read_text())
    doc["follower"] = doc["follower"][:followers]
    doc["simulation"].update(mode="sampled", control_period=0.01, duration=duration)
    doc["robot"].update(max_linear_speed=0.26, max_angular_speed=1.82)
    return doc


def run(doc: dict):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FeasibilityWarning)
        return simulate_platoon(Platoon(doc))


@pytest.fixture(scope="module")
def clean_column():
    return run(column())


def test_the_resume_rule_is_the_nodes():
    from delaytrack.ros.node import RESUME_TICKS as NODE_RESUME_TICKS

    assert RESUME_TICKS == NODE_RESUME_TICKS


def test_a_sampled_platoons_leader_is_its_own_sampled_run(clean_column):
    # The core's sampled loop (RK4 sub-steps) against this one's exact arcs,
    # for the same tracker: equal to rounding (measured 5e-13 m).
    single = delaytrack.simulate(clean_column.platoon.scenarios[0])
    lead = clean_column.runs["leader"]
    assert lead.pose.shape == single.pose.shape == (3001, 3)
    for field in ("pose", "command", "reference", "tracking_error", "prediction", "stage_states", "body"):
        assert np.max(np.abs(getattr(lead, field) - getattr(single, field))) < 1e-9, field


def test_each_follower_builds_its_reference_within_a_micrometre_of_the_exact_and_tracks_it(clean_column):
    r = clean_column
    after = r.t >= 10.0
    for m in r.metrics():
        deployed, exact = r.deployed[m.name], r.runs[m.name].reference
        gap = np.hypot(deployed[after, 0] - exact[after, 0], deployed[after, 1] - exact[after, 1])
        # From the poses and the commands, exact for the ideal plant but for
        # the spline between its 20 ms points.
        assert gap.max() < 1e-6, (m.name, gap.max())
        assert m.rms_error < 5e-3, m  # measured 1.28 and 0.43 mm
        assert m.min_spacing > 0.05, m  # measured 0.077 and 0.075 m
        assert r.stops[m.name] == 1  # the start only: nothing of the robot ahead is known before it
        # Stopped (zero) at the start, until the first reference and the resume rule.
        assert np.all(r.runs[m.name].command[: RESUME_TICKS + 1] == 0.0)


def test_pose_latency_and_losses_leave_the_reference_exact_and_the_run_repeatable():
    doc = column(20.0)
    doc["delay"]["jitter"] = 0.01
    doc["plant"] = {"drop_rate": 0.1, "drop_seed": 4}
    a, b = run(doc), run(doc)
    for name in ("r1", "r2"):
        assert np.array_equal(a.runs[name].data, b.runs[name].data)  # seeded
        after = a.t >= 10.0
        deployed, exact = a.deployed[name], a.runs[name].reference
        assert np.max(np.hypot(deployed[after, 0] - exact[after, 0], deployed[after, 1] - exact[after, 1])) < 1e-6
    other = copy.deepcopy(doc)
    other["plant"]["drop_seed"] = 5
    assert not np.array_equal(run(other).runs["r1"].data, a.runs["r1"].data)


def test_motion_capture_noise_leaves_the_followers_within_a_few_millimetres():
    # 1 mm and 5 mrad of noise, 10 ms of latency, 10 % of poses lost, on
    # every robot. Each follower's poses of the robot ahead are filtered on
    # its inputs and its start is judged over 0.1 s: measured 2.91 and 1.64 mm
    # RMS over the last 10 s (1.28 and 0.43 mm clean); without the filter and
    # with a start judged on two poses, 1.19 m and 0.27 m (references refused
    # for their turn rates, a wait of τ at the start).
    doc = column()
    doc["noise"] = {"position": 0.001, "heading": 0.005, "seed": 3}
    doc["delay"]["jitter"] = 0.01
    doc["plant"] = {"drop_rate": 0.1, "drop_seed": 4}
    r = run(doc)
    after = r.t >= 10.0
    for m in r.metrics():
        assert m.rms_error < 5e-3, m
        assert r.stops[m.name] == 1, r.stops
        deployed, exact = r.deployed[m.name], r.runs[m.name].reference
        assert np.max(np.hypot(deployed[after, 0] - exact[after, 0], deployed[after, 1] - exact[after, 1])) < 1e-3


def test_a_follower_stops_while_the_robot_ahead_is_not_seen_and_tracks_when_it_is():
    # The leader's poses mostly lost (95 %): its follower's newest pose of it
    # is often older than the node's 0.2 s, and it stops each time.
    doc = column(20.0, followers=1)
    doc["plant"] = {"drop_rate": 0.95, "drop_seed": 1}
    doc["follower"][0]["plant"] = {"drop_rate": 0.0}
    r = run(doc)
    assert r.stops["r1"] > 5
    c = r.runs["r1"].command
    stopped = np.mean((c[:, 0] == 0.0) & (c[:, 1] == 0.0))
    assert 0.1 < stopped < 0.9, stopped  # measured 0.43


def test_the_continuous_loop_refuses_a_sampled_platoon_by_the_key():
    with pytest.raises(ScenarioError) as e:
        _core.simulate_platoon(Platoon(column(5.0))._core, None)
    assert e.value.key == "simulation.mode"


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (lambda d: d["plant"].update(lag=0.05), "plant.lag"),
        (lambda d: d["follower"][0].update(delay={"drift": 0.001}), 'follower "r1": delay.drift'),
    ],
)
def test_what_the_sampled_platoon_does_not_model_is_refused_by_the_key(change, key):
    doc = column(5.0)
    doc.setdefault("plant", {})
    change(doc)
    with pytest.raises(ScenarioError) as e:
        run(doc)
    assert e.value.key == key


def test_simulate_runs_a_sampled_platoon_file_and_writes_a_row_per_tick(tmp_path):
    f = tmp_path / "column.toml"
    text = COLUMN.read_text().replace("duration = 60.0", 'duration = 6.0\nmode = "sampled"\ncontrol_period = 0.01')
    f.write_text(text)
    p = subprocess.run([*EXE, "simulate", str(f), "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    header = (tmp_path / "o" / "trajectory.csv").read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(tmp_path / "o" / "trajectory.csv", delimiter=",", skiprows=1)
    assert data.shape == (601, len(header)) and "r4.x" in header
    assert sum("follows" in line for line in p.stdout.splitlines()) == 4, p.stdout


def test_the_followed_motion_dead_reckons_the_inputs_and_filters_noisy_poses_to_a_tenth():
    # A unicycle on exact arcs under its commands, each acting 0.12 s after
    # it is sent; its poses with 1 mm of noise. The filtered poses stay
    # within 0.2 mm RMS of the truth after 10 s (measured 0.14 mm).
    motion = FollowedMotion(time_gap=3.0, offset=0.0)
    motion.delay = 0.12
    rng = np.random.default_rng(1)
    pose, sent, errors = (0.7, 0.0, math.pi / 2), [], []
    for k in range(3000):
        t = k * 0.01
        motion.add_pose(t, pose[0] + 0.001 * rng.normal(), pose[1] + 0.001 * rng.normal(), pose[2])
        errors.append(math.hypot(motion.poses[-1][1] - pose[0], motion.poses[-1][2] - pose[1]))
        u = (0.1, 0.3 * math.sin(0.2 * t))
        motion.add_command(t, *u)
        sent.append(u)
        v, w = sent[k - 12] if k >= 12 else (0.0, 0.0)
        pose = arc(*pose, v, w, 0.01)
    assert math.sqrt(np.mean(np.square(errors[1000:]))) < 2e-4
    # Beyond the newest pose, its motion from the commands: to the newest's
    # time + h, exact (the truth is the pose that the commands still on
    # their way will carry it to).
    points, known, dead = motion.path(29.99)
    assert known == pytest.approx(29.99 + 0.12) and dead == pytest.approx(0.12)
    truth = pose
    for k in range(3000, 3011):
        v, w = sent[k - 12]
        truth = arc(*truth, v, w, 0.01)
    at_known = min(points, key=lambda p: abs(p[0] - 30.11))
    assert math.hypot(at_known[1] - truth[0], at_known[2] - truth[1]) < 1e-3


def test_not_known_names_what_is_missing():
    assert not_known(None, 1.0, 0.2, 3.0) == "no reference built yet"


@pytest.mark.parametrize(
    ("delay", "sent"),
    [
        (0.12, [0.0]),  # no command acting yet by the newest pose (0.05 s): known to the pose
        (0.02, [0.0, 0.04]),  # the newest acts 0.01 s past the newest pose, under a sample step: the pose
        (0.12, [-0.2, 0.0, 0.04]),  # acting, and reaching 0.11 s past it: the newest command's action
        (None, [0.0]),  # its delay not heard yet: the pose
    ],
)
def test_the_motion_known_is_what_the_path_knows(delay, sent):
    # build_due compares what is known now with what a reference knew: a
    # known() past the path's would have it build at every poll for nothing.
    motion = FollowedMotion(time_gap=3.0, offset=0.0)
    motion.delay = delay
    for k in range(6):
        motion.add_pose(0.01 * k, 0.7 + 0.001 * k, 0.0, 0.0)
    for s in sent:
        motion.add_command(s, 0.1, 0.0)
    assert motion.known() == motion.path(0.05)[1]


def test_a_build_is_due_early_only_while_the_reference_runs_short_and_more_is_known():
    # The reference built last knew f's motion to 1.0 s; the law needs t + h - τ.
    held = FollowReference(None, 1.0, -math.inf, 10, 0.1)
    t, h, gap = 0.95, 0.2, 0.2  # needs 0.95 now, 0.95 + UPDATE by the next scheduled build
    assert t + UPDATE + h - gap > held.known

    def motion(known: float | None, time_gap: float = gap) -> FollowedMotion:
        # f's motion known to its newest pose (no commands), the last build `held`.
        m = FollowedMotion(time_gap=time_gap, offset=0.0)
        if known is not None:
            m.add_pose(known - 0.01, 0.7, 0.0, 0.0)
            m.add_pose(known, 0.7, 0.0, 0.0)
            m.last_built = held
        return m

    assert motion(1.02).build_due(t, 0.0, h)  # short, and a newer pose reaches further
    assert not motion(1.0).build_due(t, 0.0, h)  # short, but nothing newer: a build would give the same
    assert not motion(1.5, 3.0).build_due(t, 0.0, h)  # a long gap: the schedule's builds reach
    refused = motion(1.5)
    refused.last_built = None
    assert not refused.build_due(t, 0.0, h)  # none built, or the last refused: the schedule's
    # On a reference clock with its origin at 100 s of the caller's: the same.
    shifted = motion(None)
    shifted.add_pose(101.01, 0.7, 0.0, 0.0)
    shifted.add_pose(101.02, 0.7, 0.0, 0.0)
    shifted.last_built = held
    assert shifted.build_due(100.0 + t, 100.0, h)


def test_a_failed_build_forgets_the_reference_built_before():
    motion = FollowedMotion(time_gap=0.2, offset=0.0)
    for k in range(20):
        motion.add_pose(0.01 * k, 0.7 + 0.01 * k, 0.0, 0.0)
    scenario = delaytrack.load_scenario(ROOT / "scenarios" / "turtlebot3.toml")
    built = motion.build(0.19, 0.0, 0.12, scenario, 2.0, 2.0)
    assert motion.last_built is built
    with pytest.raises(ReferenceRefused):
        motion.build(0.19, 0.0, 0.12, scenario, 0.01, 2.0)  # f at 1 m/s, over a limit of 0.01 m/s
    assert motion.last_built is None


def test_a_follower_whose_gap_is_its_own_delay_tracks_behind_a_robot_of_a_short_delay():
    # τ = h_i = 0.2 s behind a leader of h_f = 0.05 s: a reference built
    # every UPDATE = 0.1 s knows f's motion only h_f past f's newest
    # command, and ran out for half of every UPDATE (300 stops, 0.45 m RMS
    # over the last 10 s of 30 s, before build_due); built again at each
    # newer command while it runs short, it never runs out.
    doc = column(30.0, 1)
    doc["delay"]["input"] = 0.05
    doc["predictor"].update(stages=1, initial="measured")
    doc["follower"][0]["time_gap"] = 0.2
    r = run(doc)
    rms = {m.name: m.rms_error for m in r.metrics(10.0)}
    assert r.stops == {"r1": 1}, r.stops  # the start's, before its first reference
    assert rms["r1"] < 0.012, rms  # 7.4 mm here: its start gap of 0.25 m tracked out, as at τ = 3 s (8.0 mm)


def test_a_sampled_wedge_backs_through_its_cusps_as_the_exact_one_does():
    # The wedge's ±0.3 m parallels fold back on the lemniscate (its radius
    # reaches 0.133 m): there the exact reference backs (vd < 0, θd = θ_f).
    # The followers' references, built from the headings they receive, back
    # too: their headings within 0.05 rad of the exact ones (measured 0.015,
    # for back where left starts off: the spline about the kink; built from
    # the points alone, they turned by π at each cusp).
    doc = tomllib.loads((ROOT / "scenarios" / "platoon-wedge.toml").read_text())
    doc["simulation"].update(duration=25.0, mode="sampled", control_period=0.01)
    r = run(doc)
    after = r.t >= 5.0
    for name in ("left", "right", "back"):
        deployed, exact = r.deployed[name], r.runs[name].reference
        turn = np.abs(np.angle(np.exp(1j * (deployed[after, 2] - exact[after, 2]))))
        assert turn.max() < 0.05, (name, turn.max())
    # Somewhere in the run each parallel folds: the exact reference backs there.
    e = r.runs["left"].reference
    moving = np.hypot(np.diff(e[:, 0]), np.diff(e[:, 1])) / 0.01
    heading = np.arctan2(np.diff(e[:, 1]), np.diff(e[:, 0]))
    backing = (moving > 0.02) & (np.cos(heading - e[1:, 2]) < 0)
    assert backing.any()


def test_a_sweep_and_a_map_of_a_sampled_platoon_run_it_tick_by_tick(tmp_path):
    from delaytrack.platoon_map import string_map
    from delaytrack.platoon_sweep import run_platoon_chunk

    doc = column(8.0, followers=1)
    chunk = run_platoon_chunk(doc, [{"followers.time_gap": 1.0}, {"followers.time_gap": 2.0}], None)
    assert list(chunk["failure"]) == ["", ""]
    # Each row is the sampled platoon's own summary: its metrics, recomputed.
    for k, tau in enumerate((1.0, 2.0)):
        d = copy.deepcopy(doc)
        d["follower"][0]["time_gap"] = tau
        m = run(d).metrics(4.0)[0]
        assert chunk["r1.rms_error"][k] == pytest.approx(m.rms_error, rel=1e-12)
        assert chunk["string_ratio"][k] == pytest.approx(m.string_ratio, rel=1e-12)
        assert chunk["min_spacing"][k] == pytest.approx(m.min_spacing, rel=1e-12)
    grid = string_map(Platoon(doc), [1.0, 2.0], [0.1, 0.2])
    assert np.all(np.isfinite(grid.string_ratio)), grid.notes
    # The cell of τ = 2 s and h = 0.2 s is the sweep's second run (r1's own delay is 0.2 s).
    assert grid.string_ratio[1, 1] == pytest.approx(chunk["string_ratio"][1], rel=1e-12)


@pytest.mark.parametrize(("theta", "problem"), [([0.0, 0.0, 0.0], "one length"), ([0.0, math.nan, 0.0, 0.0], "finite")])
def test_sample_headings_that_do_not_fit_are_refused_by_the_key(theta, problem):
    from delaytrack.scenario import Samples

    doc = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text())
    doc["simulation"]["duration"] = 2.0
    with pytest.raises(ScenarioError) as e:
        delaytrack.Scenario(doc, reference=Samples(t=[0, 1, 2, 3], x=[0, 0.1, 0.2, 0.3], y=[0, 0, 0, 0], theta=theta))
    assert e.value.key == "reference.theta" and problem in str(e.value)


def test_a_path_given_backward_with_its_headings_is_driven_backward():
    # A robot facing +x that backs 0.3 m along x over 6 s: samples with its
    # heading. Driven sampled, it backs (v < 0) and ends within a few mm.
    from delaytrack.scenario import Samples

    doc = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text())
    doc["simulation"].update(duration=8.0, mode="sampled", control_period=0.01)
    doc["predictor"]["initial"] = "measured"
    t = np.linspace(0.0, 10.0, 501)
    x = -0.05 * np.clip(t - 1.0, 0.0, 6.0)
    s = delaytrack.Scenario(doc, initial_pose=(0.0, 0.0, 0.0), reference=Samples(t=t, x=x, y=0 * t, theta=0 * t))
    r = delaytrack.simulate(s)
    assert np.all(np.abs(r.reference[:, 2]) < 1e-9)  # facing +x throughout
    assert r.command[(r.t > 2.0) & (r.t < 6.0), 0].max() < 0.0  # backing
    assert abs(r.pose[-1, 0] - (-0.3)) < 5e-3 and abs(r.pose[-1, 2]) < 0.05, r.pose[-1]


def _moving(motion: FollowedMotion, v_sent: float, v_applied: float, until: float, commands_until: float, delay: float = 0.12):
    """f moving along x at ``v_applied`` while its commands say ``v_sent``
    (sent every 10 ms up to ``commands_until``), a pose every 10 ms: the
    estimates' errors against the truth."""
    motion.delay = delay
    errors = []
    for k in range(round(until / 0.01)):
        t = k * 0.01
        truth = v_applied * max(0.0, t - delay)
        motion.add_pose(t, truth, 0.0, 0.0)
        errors.append(abs(motion.poses[-1][1] - truth))
        if t <= commands_until:
            motion.add_command(t, v_sent, 0.0)
    return np.asarray(errors)


def test_the_pose_filter_follows_a_robot_that_does_less_than_its_commands_say():
    # A 10 % clamp the commands do not know of: the filter's drift takes it
    # up (measured 0.28 mm at most after 10 s; 49.5 mm without the drift term).
    errors = _moving(FollowedMotion(3.0, 0.0), 0.5, 0.45, 20.0, 20.0)
    assert errors[1000:].max() < 1e-3, errors[1000:].max()


def test_the_pose_filter_holds_no_input_past_the_newest_command():
    # f's commands stop at 1.1 s while its poses go on: past the newest
    # command's action its poses are taken as they are, not carried on.
    errors = _moving(FollowedMotion(3.0, 0.0), 0.5, 0.5, 3.0, 1.1)
    assert errors[150:].max() < 1e-9, errors[150:].max()


def test_a_start_seen_on_too_few_poses_counts_as_moving():
    motion = FollowedMotion(3.0, 0.0)
    for t in (0.0, 0.2, 0.4):
        motion.add_pose(t, 0.5 * t, 0.0, 0.0)
    assert not motion.at_rest_first
    assert [p[1] for p in motion.poses] == [0.0, 0.1, 0.2]  # nothing averaged


def test_a_sampled_platoon_longer_than_the_commands_kept_runs(monkeypatch):
    # A follower keeps its newest MAX_COMMANDS of the robot ahead; past them
    # it goes on taking the new ones (it took one for ever before).
    import delaytrack.followed_motion as fm

    monkeypatch.setattr(fm, "MAX_COMMANDS", 50)
    r = run(column(3.0, followers=1))
    assert r.runs["r1"].pose.shape == (301, 3)


def test_a_plant_delay_off_the_control_grid_is_refused_by_the_key():
    doc = column(5.0, followers=1)
    doc["follower"][0]["delay"] = {"actual": 0.205}
    with pytest.raises(ScenarioError) as e:
        run(doc)
    assert e.value.key == 'follower "r1": delay.actual'


def test_a_sampled_sweeps_window_past_its_runs_end_is_the_whole_run():
    from delaytrack.platoon_sweep import summarize_sampled

    rows = summarize_sampled(column(4.0, followers=1), 100.0)
    assert isinstance(rows, list) and math.isfinite(rows[1]["rms_error"]), rows


def test_a_sampled_platoon_of_64_robots_runs():
    # The bound every platoon meets (the continuous one in test_platoon.py).
    from test_platoon import BASE, follower

    tables = "".join(follower(f"r{i}", "leader" if i == 0 else f"r{i - 1}", "0.5") for i in range(63))
    text = BASE.replace("step = 0.001", "step = 0.01").replace("[simulation]", '[simulation]\nmode = "sampled"\ncontrol_period = 0.02')
    r = run(tomllib.loads(text + tables))
    assert len(r.runs) == 64 and all(run.pose.shape == (101, 3) for run in r.runs.values())
