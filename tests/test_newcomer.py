"""What a new user met first: one computation of a reference's peaks (a
circle's "constant"), the warning of a waypoints path that strays from its
polyline, one rule for the simulated runs' length (``design`` and
``stability-map``), numbers in messages as people write them, and the design
module free of the figures."""

from __future__ import annotations

import ast
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import delaytrack as dt
from delaytrack import cli
from delaytrack.design import reference_peaks, run_duration
from delaytrack.scenario import OVERSHOOT_TOLERANCE, waypoint_overshoot
from delaytrack.simulate import FeasibilityWarning

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120)


def warned(scenario: dt.Scenario) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dt.simulate(scenario)
    return [str(w.message) for w in caught if issubclass(w.category, FeasibilityWarning)]


def node_check(scenario: dt.Scenario, linear: float, angular: float, capsys: pytest.CaptureFixture[str]) -> str:
    cli._check_reference_limits(scenario, linear, angular)
    return capsys.readouterr().err


# --- peaks: one computation -------------------------------------------------


def test_a_circles_speed_is_constant_in_every_message(capsys):
    # vd = R·rate = 0.8 · 0.5 = 0.4 m/s throughout, 89 % of 0.45 m/s: warned.
    circle = dt.load_scenario(ROOT / "scenarios" / "circle.toml").with_(
        reference=dt.Circle(radius=0.8, rate=0.5), max_linear_speed=0.45, duration=5.0
    )
    said = "vd = 0.4000 m/s (constant)"
    (line,) = warned(circle)
    assert said in line and "89 %" in line and "at t" not in line, line
    report = dt.design(0.12, (4, 4, 4), scenario=circle).describe()
    assert said in report and "|ωd| = 0.5000 rad/s (constant)" in report, report
    err = node_check(circle, 0.45, 1.82, capsys)
    assert said in err and "at t" not in err, err


def test_a_lemniscates_peak_time_is_the_same_from_simulate_design_and_the_node(capsys):
    # The paper's lemniscate: vd peaks at t = 10 s (a quarter of the 40 s
    # lap, where ẋd = −A p sin(pt) and ẏd = 2Bp cos(2pt) give
    # vd = p·A = 0.7π/20 = 0.1100 m/s ... plus ẏd: √(A² + 4B²)·p at
    # cos(2pt) = −1, sin(pt) = 1: √(0.49 + 0.64)·π/20 = 0.16698 m/s).
    paper = dt.paper_scenario().with_(max_linear_speed=0.2, max_angular_speed=0.6, duration=60.0)
    peaks = paper.reference_peaks()
    assert abs(peaks["peak_v"] - np.sqrt(0.49 + 0.64) * np.pi / 20) < 1e-9 and peaks["peak_v_at"] == pytest.approx(10.0, abs=1e-9)
    assert not peaks["peak_v_constant"] and not peaks["peak_omega_constant"]
    v_text, w_text = peaks["peak_v_text"], peaks["peak_omega_text"]
    assert v_text == "peak vd = 0.1670 m/s at t = 10.000 s", v_text
    assert w_text.startswith("peak |ωd| = 0.5550 rad/s at t = "), w_text
    lines = warned(paper)
    assert any(v_text in line for line in lines) and any(w_text in line for line in lines), lines
    report = dt.design(0.12, (4, 4, 4), scenario=paper)
    assert report.reference is not None and report.reference["peak_v_at"] == peaks["peak_v_at"]
    assert report.reference["peak_omega_at"] == peaks["peak_omega_at"]
    assert v_text in report.describe() and w_text in report.describe()
    err = node_check(paper, 0.2, 0.6, capsys)
    assert v_text in err and w_text in err, err
    assert reference_peaks(paper)["peak_v_text"] == v_text


# --- waypoints that stray from their polyline -------------------------------

# A course within x <= 1.5 m, y >= 0 m: the spline through its corners swings
# out past x = 1.5 m (docs/design-tool.md).
COURSE = [(0.0, 0.0), (1.5, 0.0), (1.5, 1.0), (0.0, 1.0)]


def course_scenario() -> dt.Scenario:
    base = dt.load_scenario(ROOT / "scenarios" / "waypoints.toml")
    return base.with_(reference=dt.Waypoints(points=COURSE, speed=0.15), initial_pose=(0.0, 0.0, 0.0), duration=40.0)


def brute_force_distance(scenario: dt.Scenario, points: list[tuple[float, float]]) -> float:
    # Independently of the module: the polyline sampled every 1 mm (0.5 mm
    # at most from its nearest point), the path every 10 ms over the run,
    # nearest sample by broadcasting.
    corners = np.asarray(points)
    dense = np.vstack([np.linspace(a, b, int(np.hypot(*(b - a)) / 1e-3) + 2) for a, b in zip(corners[:-1], corners[1:], strict=True)])
    p = scenario.reference_at(np.arange(0.0, scenario.duration + scenario.delay, 0.01))
    xy = np.column_stack([p.x, p.y])
    best = np.full(len(xy), np.inf)
    for chunk in np.array_split(dense, max(1, len(dense) // 500)):
        best = np.minimum(best, np.sqrt(((xy[:, None, :] - chunk[None, :, :]) ** 2).sum(axis=2)).min(axis=1))
    return float(best.max())


def test_a_course_that_strays_from_its_points_is_warned_of_with_where(capsys):
    s = course_scenario()
    over = waypoint_overshoot(s)
    assert over is not None
    # The same distance as a brute-force search (to its 1 mm and the 10 ms sampling).
    assert abs(over.distance - brute_force_distance(s, COURSE)) < 1e-3, over
    assert over.distance > OVERSHOOT_TOLERANCE and over.x > 1.5, over
    # Where it is: that point of the path at that time.
    p = s.reference_at([over.t])
    assert (p.x[0], p.y[0]) == pytest.approx((over.x, over.y), abs=1e-9)
    (line,) = [w for w in warned(s) if "strays" in w]
    assert f"strays up to {over.distance:.3f} m" in line and f"t = {over.t:.2f} s" in line and f"{over.x:.3f}" in line, line
    report = dt.design(0.12, (4, 4, 4), scenario=s).describe()
    assert f"strays up to {over.distance:.3f} m" in report and "more than the 0.02 m tolerance" in report, report
    assert f"strays up to {over.distance:.3f} m" in node_check(s, 0.26, 1.82, capsys)


def test_a_straight_course_is_not_warned_of(capsys):
    s = course_scenario().with_(reference=dt.Waypoints(points=[(0.0, 0.0), (1.0, 0.0)], speed=0.15))
    over = waypoint_overshoot(s)
    assert over is not None and over.distance < 1e-9, over
    assert not [w for w in warned(s) if "strays" in w]
    assert "strays" not in node_check(s, 0.26, 1.82, capsys)
    assert waypoint_overshoot(dt.paper_scenario()) is None


def test_the_lab_course_is_measured_closed():
    # scenarios/waypoints.toml goes around (closed = true): the polyline
    # includes the side from the last point back to the first.
    s = dt.load_scenario(ROOT / "scenarios" / "waypoints.toml")
    over = waypoint_overshoot(s)
    points = [*s.reference.points, s.reference.points[0]]
    assert over is not None and abs(over.distance - brute_force_distance(s, points)) < 1e-3


# --- one rule for the simulated runs' length ----------------------------------


def test_the_map_and_the_design_tool_run_for_the_same_time():
    assert run_duration(4.0) == 20.0 and run_duration(1.0) == 60.0
    assert np.array_equal(run_duration(np.array([1.0, 2.0, 4.0])), [60.0, 30.0, 20.0])
    # λ = 1 over h = 0.4 s: 20 s is too short for n = 4 and 8 to converge,
    # so the boundary had no value at the grid's first λ; max(20, 60/λ) = 60 s.
    m = dt.stability_map([1.0, 4.0], delay=0.4, stages=[1, 2, 4, 8])
    assert np.array_equal(m.durations, [60.0, 20.0]) and m.converged[0].all()
    assert np.isfinite(m.empirical_boundary()).all()
    short = dt.stability_map([1.0], delay=0.4, stages=[4, 8], duration=20.0)
    assert not short.converged.any() and np.array_equal(short.durations, [20.0])
    d = dt.design(0.4, (1, 1, 1), simulate=True)
    assert d.simulation is not None and d.simulation["duration"] == run_duration(1.0)


def test_the_stability_map_command_takes_the_rule(tmp_path):
    p = run("stability-map", "--out", str(tmp_path), "--lambda", "1,4,2", "--delay", "0.4", "--max-stages", "2", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "4 runs of 20–60 s" in p.stdout, p.stdout
    assert "max(20, 60/λ)" in run("stability-map", "--help").stdout


# --- numbers as people write them -------------------------------------------


def test_a_refusal_writes_its_numbers_to_four_digits(tmp_path):
    # h = 0.2 s over n = 3 stages: h/n = 0.0666… s, which a 1 ms step does not
    # divide; the core wrote it as 6.666666666666667e-2.
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    assert "input = 0.12 " in text and "step = 0.001 " in text and "stages = 3" in text
    path = tmp_path / "thirds.toml"
    path.write_text(text.replace("input = 0.12 ", "input = 0.2 ", 1))
    with pytest.raises(dt.ScenarioError) as info:
        dt.paper_scenario().with_(delay=0.2)
    assert str(info.value) == "simulation.step: 0.001 s does not divide h/n = 0.06667 s into a whole number of steps"
    p = run("simulate", str(path), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "h/n = 0.06667 s" in p.stderr, p.stderr


# --- the design module draws nothing ------------------------------------------


def test_design_never_imports_the_figures():
    tree = ast.parse((ROOT / "python" / "delaytrack" / "design.py").read_text())
    names = {a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names}
    names |= {f"{node.module}.{a.name}" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) for a in node.names}
    assert not any("plots" in n or "matplotlib" in n for n in names), names


# --- identify says why its stages exceed n_min ------------------------------


def test_identify_says_why_it_suggests_more_stages_than_n_min(tmp_path):
    # tests/test_identify.py's run: 0.22 s of delay on the 20 ms grid, 11
    # periods. With the paper's λ = 4, Corollary 1 allows h̄ < 0.0920 s, so
    # n_min = 3 (0.22/2 = 0.11 s is over it, 0.22/3 = 0.0733 s under); 11 is
    # prime, so the least n >= 3 dividing 11 periods is 11.
    from test_identify import _identify, _run, _write_bag

    bag = _write_bag(tmp_path / "run.mcap", _run(0.22))
    status, out, err = _identify(str(bag))
    assert status == 0, err
    assert (
        "predictor.stages = 11 (more than the design tool's n_min = 3 because h̄ = h/n must be a whole number of "
        "control periods: the least n >= 3 that divides the delay's 11 periods is 11)"
    ) in out, out
