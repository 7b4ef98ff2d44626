"""Platoons in the Python package and on the command line (docs/platoon.md):
simulate's rows and CSV per robot, the metrics, the plots, the design
report, and every refusal (exit status 2, one line naming the key)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from delaytrack import ScenarioError
from delaytrack.platoon import MAX_ROBOTS, Platoon, load_platoon, simulate_platoon
from delaytrack.platoon_design import design_platoon
from delaytrack.simulate import FeasibilityWarning

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]
WEDGE = ROOT / "scenarios" / "platoon-wedge.toml"


def wedge_document(duration: float = 20.0) -> dict:
    doc = tomllib.loads(WEDGE.read_text())
    doc["simulation"]["duration"] = duration
    return doc


@pytest.fixture(scope="module")
def wedge_run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FeasibilityWarning)
        return simulate_platoon(Platoon(wedge_document()))


def test_the_wedge_file_is_the_docs_wedge():
    p = load_platoon(WEDGE)
    assert p.names == ("leader", "left", "right", "back")
    assert [(link.follows, link.time_gap, link.offset) for link in p.links if link] == [
        ("leader", 3.0, 0.3),
        ("leader", 3.0, -0.3),
        ("left", 3.0, 0.0),
    ]
    assert [s.delay for s in p.scenarios] == [0.12, 0.2, 0.1, 0.16]
    # Stages: the leader's own 3; each follower the least that meets
    # Corollary 1 (h̄max = 1/(4e) = 0.092 s at λ = 4) and splits its delay
    # into whole steps: 0.2 s → 3 does not divide 200 steps, so 4.
    assert [s.stages for s in p.scenarios] == [3, 4, 2, 2]
    assert p.shift_from_leader("back") == (6.0, 0.3)


def test_every_robot_has_its_rows_and_a_follower_its_reference_tau_later_offset(wedge_run):
    r = wedge_run
    assert set(r.runs) == {"leader", "left", "right", "back"}
    n = len(r.t)
    assert all(len(run.t) == n for run in r.runs.values())
    # left's reference at t is the leader's true pose at t − 3 s, 0.3 m to
    # its left (the exact semantics), on the grid: the same numbers.
    k = round(3.0 / r.runs["leader"].scenario.step)
    lead, ref = r.runs["leader"].pose[:-k], r.runs["left"].reference[k:]
    s, c = np.sin(lead[:, 2]), np.cos(lead[:, 2])
    assert np.allclose(ref[:, 0], lead[:, 0] - 0.3 * s, atol=1e-12)
    assert np.allclose(ref[:, 1], lead[:, 1] + 0.3 * c, atol=1e-12)
    # Before the leader's start it stood at its initial pose.
    x0, y0, th0 = r.platoon.scenarios[0].initial_pose
    assert np.allclose(r.runs["left"].reference[:k, :2], [x0 - 0.3 * math.sin(th0), y0 + 0.3 * math.cos(th0)], atol=1e-12)


def test_the_metrics_are_their_definitions(wedge_run):
    r = wedge_run
    m = {x.name: x for x in r.metrics(window=5.0)}
    assert set(m) == {"left", "right", "back"} and m["back"].follows == "left"
    t = r.t
    e = r.runs["right"].position_error()
    assert m["right"].rms_error == pytest.approx(np.sqrt(np.mean(e[t >= t[-1] - 5.0] ** 2)), rel=1e-12)
    e_f = r.runs["leader"].position_error()
    assert m["right"].string_ratio == pytest.approx(np.linalg.norm(e) / np.linalg.norm(e_f), rel=1e-9)
    d = np.hypot(*(r.runs["back"].pose[:, :2] - r.runs["left"].pose[:, :2]).T)
    assert m["back"].min_spacing == pytest.approx(d[t >= 6.0].min(), rel=1e-12)
    # Each follower tracks its own reference (the errors the leader makes,
    # retraced, are its reference's: it is not compared with the leader's
    # path), to millimetres from 15 s on, while the folds of its reference
    # (its offset past the path's radius) pass: measured 6.5, 11.4 and
    # 2.7 mm there (0.19, 0.33 and 0.09 mm over the last 10 s of 60 s).
    assert all(x.rms_error < 2e-2 for x in m.values()), m
    with pytest.raises(ValueError, match="window"):
        r.metrics(window=0.0)


def test_simulate_writes_a_column_group_per_robot_the_metrics_and_three_plots(tmp_path):
    doc = (WEDGE.read_text()).replace("duration = 60.0", "duration = 12.0")
    f = tmp_path / "wedge.toml"
    f.write_text(doc)
    p = subprocess.run([*EXE, "simulate", str(f), "--out", str(tmp_path / "o"), "--plot"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    header = (tmp_path / "o" / "trajectory.csv").read_text().split("\n", 1)[0].split(",")
    assert header[0] == "t" and "leader.x" in header and "back.theta_ref" in header and "left.w4_3" in header
    data = np.loadtxt(tmp_path / "o" / "trajectory.csv", delimiter=",", skiprows=1)
    assert data.shape == (12001, len(header))
    for png in ("xy.png", "spacing.png", "errors.png"):
        assert (tmp_path / "o" / png).stat().st_size > 10_000
    lines = [line for line in p.stdout.splitlines() if "follows" in line]
    assert len(lines) == 3 and all("RMS error" in line and "string ratio" in line for line in lines), p.stdout
    # The offset of 0.3 m exceeds the lemniscate's tightest radius (0.133 m):
    # a warning per follower whose turn towards its side comes within the
    # 12 s, naming when (left's at 7.4 s, and back's 3 s later; right's
    # first such turn is past the run's end).
    assert p.stderr.count("folds back") == 2 and '"left"' in p.stderr and '"back"' in p.stderr, p.stderr


def test_design_reports_every_robot_the_gap_and_the_curvature():
    p = subprocess.run([*EXE, "design", "--scenario", str(WEDGE), "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    robots = {r["name"]: r for r in d["robots"]}
    assert robots["left"]["min_time_gap"] == 0.2 and robots["left"]["design"]["n_min"] == 3
    assert robots["back"]["total_offset"] == 0.3 and robots["back"]["folds"] is True
    assert robots["leader"]["follows"] is None
    # The lemniscate's smallest radius of curvature, 0.133 m (sampling its
    # jet, 10⁵ points over a lap, by hand).
    assert robots["right"]["min_radius"] == pytest.approx(0.1333, abs=2e-3)
    text = subprocess.run([*EXE, "design", "--scenario", str(WEDGE)], capture_output=True, text=True, timeout=120)
    assert text.returncode == 0 and "FOLDS BACK" in text.stdout and "n_min = 3" in text.stdout
    plan = design_platoon(load_platoon(WEDGE))
    assert [r.stages for r in plan.robots] == [3, 4, 2, 2]


def test_design_of_a_platoon_refuses_its_own_delay_and_gains():
    p = subprocess.run([*EXE, "design", "--scenario", str(WEDGE), "--delay", "0.1"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--delay" in p.stderr, p.stderr
    p = subprocess.run([*EXE, "design"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--delay and --gains" in p.stderr, p.stderr


def follower(name: str, follows: str, gap: str = "3.0", extra: str = "") -> str:
    return f'\n[[follower]]\nname = "{name}"\nfollows = "{follows}"\ntime_gap = {gap}\n{extra}'


BASE = (ROOT / "scenarios" / "paper.toml").read_text().replace("duration = 60.0", "duration = 2.0")


@pytest.mark.parametrize(
    ("tables", "key"),
    [
        (follower("a", "b") + follower("b", "a"), "follower[1].follows"),
        (follower("a", "a"), "follower[1].follows"),
        (follower("a", "nobody"), "follower[1].follows"),
        (follower("a", "leader") + follower("a", "leader"), "follower[2].name"),
        (follower("a", "leader", "0.05"), "follower[1].time_gap"),
        (follower("a", "leader", "-3.0"), "follower[1].time_gap"),
        (follower("a", "leader", "nan"), "follower[1].time_gap"),
        (follower("a", "leader", "inf"), "follower[1].time_gap"),
        (follower("a", "leader", extra="offset = nan\n"), "follower[1].offset"),
        (follower("a", "leader", extra="offset = -inf\n"), "follower[1].offset"),
        (follower("a", "leader", extra="delay.input = 0.0\n"), "follower[1].delay.input"),
        (follower("a", "leader", extra='reference.kind = "circle"\n'), "follower[1].reference"),
        ("".join(follower(f"r{i}", "leader") for i in range(MAX_ROBOTS)), "follower"),
    ],
)
def test_a_bad_platoon_is_refused_in_one_line_naming_the_key(tmp_path, tables, key):
    f = tmp_path / "p.toml"
    f.write_text(BASE + tables)
    p = subprocess.run([*EXE, "simulate", str(f), "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and f"{key}:" in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()  # nothing half-run
    with pytest.raises(ScenarioError) as e:
        Platoon(tomllib.loads(BASE + tables))
    assert e.value.key == key


def test_a_platoon_of_64_robots_runs():
    tables = "".join(follower(f"r{i}", "leader" if i == 0 else f"r{i - 1}", "0.5") for i in range(63))
    doc = tomllib.loads(BASE.replace("step = 0.001", "step = 0.01") + tables)
    r = simulate_platoon(Platoon(doc), record=["t", "pose"])
    assert len(r.runs) == 64 and all(run.pose.shape == (201, 3) for run in r.runs.values())


def test_platoon_map_writes_the_grid_with_refused_cells_named(tmp_path):
    f = tmp_path / "column.toml"
    f.write_text((ROOT / "scenarios" / "platoon-column.toml").read_text().replace("duration = 60.0", "duration = 8.0"))
    p = subprocess.run(
        [*EXE, "platoon-map", str(f), "--out", str(tmp_path / "o"), "--time-gaps", "0.1,2", "--delays", "0.05,0.2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    rows = (tmp_path / "o" / "string_map.csv").read_text().splitlines()
    assert rows[0] == "time_gap,delay,string_ratio,rms_error,min_spacing,note" and len(rows) == 5
    cells = {(float(r.split(",")[0]), float(r.split(",")[1])): r.split(",") for r in rows[1:]}
    # τ = 0.1 s < h = 0.2 s: refused, named; the others ran, each a number.
    assert cells[(0.1, 0.2)][2] == "nan" and "refused" in cells[(0.1, 0.2)][5]
    assert all(math.isfinite(float(c[2])) and c[5] == "" for k, c in cells.items() if k != (0.1, 0.2))
    assert (tmp_path / "o" / "string_map.png").stat().st_size > 10_000
    assert "3 of 4 cells ran" in p.stdout
    # The same numbers as the platoon run alone (the core's summary against
    # the Python metrics of its recorded rows).
    doc = tomllib.loads(f.read_text())
    for table in doc["follower"]:
        table["time_gap"], table["delay"] = 2.0, {"input": 0.05}
    m = simulate_platoon(Platoon(doc)).metrics(window=4.0)
    assert float(cells[(2.0, 0.05)][2]) == pytest.approx(max(x.string_ratio for x in m), rel=1e-9)


def test_platoon_map_refuses_a_file_without_followers_and_a_bad_list(tmp_path):
    p = subprocess.run(
        [*EXE, "platoon-map", str(ROOT / "scenarios" / "paper.toml"), "--out", str(tmp_path), "--time-gaps", "1", "--delays", "0.1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "[[follower]]" in p.stderr and p.stderr.count("\n") == 1, p.stderr
    p = subprocess.run(
        [*EXE, "platoon-map", str(WEDGE), "--out", str(tmp_path), "--time-gaps", "1,x", "--delays", "0.1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "--time-gaps" in p.stderr, p.stderr
