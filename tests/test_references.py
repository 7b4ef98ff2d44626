"""Any reference (docs/scenario.md, ``reference.kind``): the reference
objects and ``at(t)``, swapping a scenario's reference, a file's path
relative to its scenario, the robot's limits, sweeps over reference keys,
and every refusal on the command line (exit status 2, one line naming the key)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import delaytrack as dt
from delaytrack import _core
from delaytrack.simulate import FeasibilityWarning

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_a_circle_at_t_is_the_formula():
    # By hand: the point at t is (cx + R cos(rate·t + φ), cy + R sin(rate·t + φ)),
    # vd = R·|rate|, ωd = rate, θd the direction of motion (φ + rate·t + π/2).
    c = dt.Circle(center=(1.0, -1.0), radius=2.0, rate=0.5, phase=0.3)
    t = np.linspace(0.0, 20.0, 201)
    p = c.at(t)
    a = 0.5 * t + 0.3
    assert np.allclose(p.x, 1.0 + 2.0 * np.cos(a), atol=1e-12) and np.allclose(p.y, -1.0 + 2.0 * np.sin(a), atol=1e-12)
    assert np.allclose(p.v, 1.0) and np.allclose(p.omega, 0.5)
    assert np.allclose(np.angle(np.exp(1j * (p.theta - a - np.pi / 2))), 0.0, atol=1e-12)


def test_samples_of_a_circle_are_the_circle_and_waypoints_pass_their_points():
    c = dt.Circle(center=(0.0, 0.0), radius=0.5, rate=0.2)
    t = np.arange(0.0, 40.0 + 1e-9, 0.01)
    exact = c.at(t)
    samples = dt.Samples(t=t, x=exact.x, y=exact.y)
    assert samples.kind == "samples" and len(samples.t) == len(t)
    fine = np.arange(0.0, 40.0, 0.0037)
    a, b = samples.at(fine), c.at(fine)
    for name in ("x", "y", "v", "omega"):
        assert np.max(np.abs(getattr(a, name) - getattr(b, name))) < 1e-6, name
    points = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.5))
    w = dt.Waypoints(points=points, speed=0.2)
    p = w.at(np.arange(0.0, 60.0, 0.002))
    for x, y in points:
        assert np.min(np.hypot(p.x - x, p.y - y)) < 1e-3
    assert p.v.max() <= 0.2 and p.v[0] == 0.0 and p.v[-1] < 1e-12  # from rest, to rest


def test_a_scenario_takes_any_reference_and_tracks_it():
    base = dt.load_scenario(ROOT / "scenarios" / "circle.toml").with_(duration=30.0)
    w = dt.Waypoints(points=((0.3, -0.2), (1.0, 0.0), (1.2, 1.0)), speed=0.1, accel=0.3)
    # The robot at the first point, heading along the first leg.
    s = base.with_(reference=w, initial_pose=(0.3, -0.2, float(np.arctan2(0.2, 0.7))))
    assert s.reference == w and isinstance(s.reference, dt.Waypoints)
    r = dt.simulate(s)
    miss = np.hypot(*(r.pose[-1, :2] - r.reference[-1, :2]))
    assert miss < 0.01, miss
    # The reference the run followed is the scenario's reference_at.
    assert np.allclose(s.reference_at(r.t[::500]).x, r.reference[::500, 0], atol=1e-12)
    # A plain table is taken too, and a bad one is refused naming its key.
    assert base.with_(reference={"kind": "circle", "center": [0, 0], "radius": 1.0, "rate": 0.1}).reference.radius == 1.0
    with pytest.raises(dt.ScenarioError, match=r"^reference\.speed: "):
        base.with_(reference={"kind": "waypoints", "points": [[0, 0], [1, 0]], "speed": -1})


def test_a_files_path_is_relative_to_its_scenario(tmp_path):
    shutil.copy(ROOT / "scenarios" / "from_file.toml", tmp_path / "mine.toml")
    shutil.copy(ROOT / "scenarios" / "s_curve.csv", tmp_path / "s_curve.csv")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    p = run("simulate", str(tmp_path / "mine.toml"), "--out", str(elsewhere / "out"), cwd=elsewhere)
    assert p.returncode == 0, p.stderr
    s = dt.load_scenario(tmp_path / "mine.toml")
    assert isinstance(s.reference, dt.File) and Path(s.reference.path) == tmp_path / "s_curve.csv"


def limited_circle(radius: float) -> dt.Scenario:
    # vd = R·|rate| = 0.5 R against the Waffle Pi's 0.26 m/s.
    base = dt.load_scenario(ROOT / "scenarios" / "circle.toml").with_(max_linear_speed=0.26, duration=5.0)
    return base.with_(reference=dt.Circle(radius=radius, rate=0.5))


def test_a_reference_over_a_limit_is_refused_and_one_near_it_warns(tmp_path):
    # A circle's vd is constant: the message says so, with no time of its own.
    with pytest.raises(dt.ScenarioError, match=r"^reference: its vd = 0\.3000 m/s \(constant\) exceeds robot\.max_linear_speed = 0\.26"):
        dt.simulate(limited_circle(0.6))
    with pytest.warns(FeasibilityWarning, match=r"92 % of robot\.max_linear_speed"):
        dt.simulate(limited_circle(0.48))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dt.simulate(limited_circle(0.2))
    # The design tool reports it without refusing.
    report = dt.design(0.12, (4, 4, 4), scenario=limited_circle(0.6))
    assert report.reference is not None and abs(report.reference["peak_v"] - 0.3) < 1e-9
    assert "OVER the limit" in report.describe()


def write_scenario(tmp_path: Path, reference: str, extra: str = "") -> Path:
    text = (ROOT / "scenarios" / "circle.toml").read_text()
    head, rest = text.split("[reference]", 1)
    tail = rest[rest.index("[predictor]") :]
    path = tmp_path / "s.toml"
    path.write_text(head.replace("[robot]", "[robot]\n" + extra, 1) + "[reference]\n" + reference + "\n\n" + tail)
    return path


CSV_ROWS = "t,x,y\n" + "".join(f"{k * 0.5},{k * 0.02},0\n" for k in range(200))

BAD = [
    ('kind = "waypoints"\npoints = [[0, 0], [1, 0], [1, 0]]\nspeed = 0.1', "", "reference.points", "same point"),
    ('kind = "waypoints"\npoints = [[0, 0]]\nspeed = 0.1', "", "reference.points", "at least 2"),
    ('kind = "waypoints"\npoints = [[0, 0], [1, 0]]', "", "reference.speed", "is missing"),
    ('kind = "waypoints"\npoints = [[0, 0], [1, 0]]\nspeed = 0.1\nclosed = "yes"', "", "reference.closed", "true or false"),
    ('kind = "file"\npath = "missing.csv"', "", "reference.path", "cannot read"),
    ('kind = "file"\npath = "short.csv"', "", "reference.path", "at least 6"),
    ('kind = "file"\npath = "back.csv"', "", "reference.path", "row 5: t = 1 s does not increase"),
    ('kind = "file"\npath = "ref.csv"', "", "simulation.duration", "ends at 99.5 s"),
    ('kind = "samples"\nt = [0, 2, 1]\nx = [0, 1, 2]\ny = [0, 0, 0]', "", "reference.t", "sample 3"),
    (
        'kind = "circle"\ncenter = [0, 0]\nradius = 0.6\nrate = 0.5',
        "max_linear_speed = 0.26\n",
        "reference",
        "exceeds robot.max_linear_speed",
    ),
]


@pytest.mark.parametrize(("reference", "extra", "key", "words"), BAD, ids=[b[2] + ":" + b[3] for b in BAD])
def test_bad_references_exit_2_with_one_line_naming_the_key(tmp_path, reference, extra, key, words):
    (tmp_path / "short.csv").write_text("0,0,0\n1,0.1,0\n2,0.2,0\n")
    (tmp_path / "back.csv").write_text("t,x,y\n0,0,0\n2,0.1,0\n3,0.2,0\n1,0.3,0\n5,0.4,0\n6,0.5,0\n")
    (tmp_path / "ref.csv").write_text(CSV_ROWS)
    path = write_scenario(tmp_path, reference, extra)
    long = path.read_text().replace("duration = 60.0", "duration = 120.0")
    path.write_text(long)
    p = run("simulate", str(path), "--out", str(tmp_path / "out"))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{key}: " in lines[0] and words in lines[0], p.stderr


def test_a_warning_is_one_line_and_the_run_goes_on(tmp_path):
    path = write_scenario(tmp_path, 'kind = "circle"\ncenter = [0, 0]\nradius = 0.48\nrate = 0.5', "max_linear_speed = 0.26\n")
    path.write_text(path.read_text().replace("duration = 60.0", "duration = 5.0"))
    p = run("simulate", str(path), "--out", str(tmp_path / "out"))
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip().splitlines() == [p.stderr.strip()] and "warning: reference: " in p.stderr and "92 %" in p.stderr


def test_reference_keys_are_swept_run_by_run():
    # Each row is the scenario with that value, as a single run summarises it.
    base = dt.load_scenario(ROOT / "scenarios" / "circle.toml").with_(duration=20.0)
    radii = np.array([0.4, 0.5, 0.8])
    rows = _core.run_batch(base, {"reference.radius": radii})
    singles = [_core.run_batch(base.with_(reference=dt.Circle(radius=r, rate=0.2)), {"delay.input": [0.12]}) for r in radii]
    assert np.allclose(rows["rms_position_error"], [s["rms_position_error"][0] for s in singles], rtol=1e-12, atol=0)
    assert len(set(rows["rms_position_error"].tolist())) == 3
    w = dt.load_scenario(ROOT / "scenarios" / "waypoints.toml").with_(duration=20.0)
    fast = _core.run_batch(w, {"reference.speed": np.array([0.05, 0.15])})
    assert fast["peak_linear_speed"][0] < fast["peak_linear_speed"][1]


def test_the_node_refuses_a_reference_it_cannot_drive(tmp_path):
    # Before any DDS participant exists: the circle's vd = 0.6 · 0.5 = 0.3 m/s
    # over the Waffle Pi's 0.26 m/s (the node's limit without robot limits).
    path = write_scenario(tmp_path, 'kind = "circle"\ncenter = [0, 0]\nradius = 0.6\nrate = 0.5')
    p = run("node", "--scenario", str(path), "--duration", "1")
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "reference: its vd = 0.3000 m/s (constant)" in lines[0] and "limit of 0.26 m/s" in lines[0], p.stderr
