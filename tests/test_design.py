"""The design tool: bounds against hand values, the batch runner, the map, the commands."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import threading

import numpy as np
import pytest

import delaytrack
from delaytrack import _core, cli
from delaytrack.design import empirical_hbar_max

EXE = [sys.executable, "-m", "delaytrack.cli"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120)


# --- bounds against hand values ----------------------------------------------


def test_paper_gains_give_the_papers_0092():
    # The paper (§V): λ = 4 gives h̄max = 0.092 s; 1/(4e) = 0.0919698602928606.
    r = delaytrack.design(0.12, (4.0, 4.0, 4.0))
    assert r.hbar_max_corollary1 == pytest.approx(1 / (4 * math.e), rel=1e-15)
    assert round(r.hbar_max_corollary1, 4) == 0.0920
    # Theorem 1 by numerical search: at most Corollary 1, and within 1 % of it.
    assert 0.99 * r.hbar_max_corollary1 < r.hbar_max_theorem1 <= r.hbar_max_corollary1
    assert round(r.hbar_max_theorem1, 4) == 0.0920
    # Where the analysis puts the optimum: α = λe, ε = η/2, β → η/(2α), p̄ = β.
    t1 = r.theorem1
    assert t1["alpha"] == pytest.approx(4 * math.e, rel=0.01)
    assert t1["epsilon"] == pytest.approx(0.5 * t1["eta"], rel=1e-6)
    assert 2 * t1["alpha"] * t1["beta"] > t1["eta"] and t1["p_bar"] == pytest.approx(t1["beta"])
    assert r.hbar_max_scalar == pytest.approx(math.pi / 8, rel=1e-15)
    # 0.12 / 0.092 = 1.30 → n = 2 (the paper uses 3, inside the condition).
    assert r.n_min == 2 and r.n_min_scalar == 1


def test_n_min_three_for_lambda_06_and_h_17():
    # h̄max = 1/(0.6 e) = 0.6131 s; 1.7/2 = 0.85 ≥ 0.6131 > 1.7/3 = 0.567 → n = 3.
    r = delaytrack.design(1.7, (0.6, 0.6, 0.6))
    assert r.hbar_max_corollary1 == pytest.approx(0.613132, abs=1e-6)
    assert r.n_min == 3 and r.n_min_theorem1 == 3


def test_heading_gain_can_set_the_bound():
    # λj3 = 40: π/(2·40) = 0.03927 < 1/(4e), both in Corollary 1 and Theorem 1.
    r = delaytrack.design(0.1, (4.0, 1.0, 40.0))
    assert r.hbar_max_corollary1 == pytest.approx(math.pi / 80, rel=1e-15)
    assert r.hbar_max_theorem1 == pytest.approx(math.pi / 80, rel=1e-15)
    assert r.n_min == 3  # 0.1/2 = 0.05 ≥ 0.0393 > 0.1/3
    assert r.lambda_j == 4.0


@pytest.mark.parametrize(
    "delay,gains,key",
    [(-1.0, (4, 4, 4), "delay"), (0.0, (4, 4, 4), "delay"), ("x", (4, 4, 4), "delay"), (0.1, (4, 0, 4), "gains"), (0.1, (4, 4), "gains")],
)
def test_bad_design_arguments_are_scenario_errors(delay, gains, key):
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.design(delay, gains)
    assert str(info.value).startswith(key) and isinstance(info.value, ValueError)


def test_design_takes_a_scenario_path_and_refuses_other_things(paper_path):
    assert delaytrack.design(0.12, (4, 4, 4), scenario=str(paper_path)) == delaytrack.design(0.12, (4, 4, 4))
    with pytest.raises(delaytrack.ScenarioError, match=r"^scenario: must be a Scenario"):
        delaytrack.design(0.12, (4, 4, 4), scenario=3)
    with pytest.raises(delaytrack.ScenarioError, match="nowhere.toml: no such file"):
        delaytrack.design(0.12, (4, 4, 4), scenario="nowhere.toml")


def test_simulated_bound_sits_between_corollary1_and_the_scalar_margin():
    r = delaytrack.design(0.12, (4.0, 4.0, 4.0), simulate=True)
    assert r.hbar_max_corollary1 < r.hbar_max_empirical < r.hbar_max_scalar
    assert r.n_min_empirical == 1
    assert r.simulation["converged_at_n_min"] and r.simulation["final_prediction_error_at_n_min"] < 1e-6


def test_empirical_bound_grows_with_the_horizon_towards_the_margin():
    # Near the margin the error decays ever more slowly, so a longer run
    # admits a larger h̄; it stays below π/(2λ) = 0.3927 s.
    short = empirical_hbar_max((4.0, 4.0, 4.0), duration=20.0)["hbar_max"]
    long = empirical_hbar_max((4.0, 4.0, 4.0), duration=60.0)["hbar_max"]
    assert short < long < math.pi / 8


@pytest.mark.parametrize("option", [["--duration", "0.001"], ["--tolerance", "1e-300"]])
def test_design_stops_when_no_hbar_converges(option):
    # Nothing converges: the bisection used to halve h̄ towards 0 forever
    # (each halving doubling a run's cost). In a process, so a hang fails.
    argv = ["design", "--delay", "0.12", "--gains", "4,4,4", "--simulate", *option]
    p = subprocess.run([*EXE, *argv, "--json"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["hbar_max_empirical"] is None and d["n_min_empirical"] is None
    # 40 grid points, then at most ceil(log2(1/1e-3)) + 1 = 11 halvings.
    assert 40 < d["simulation"]["runs"] <= 51
    p = subprocess.run([*EXE, *argv], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "no h̄ converged" in p.stdout and "try a longer --duration" in p.stdout, p.stderr


@pytest.mark.parametrize("kw,key", [({"resolution": 0.0}, "resolution"), ({"resolution": 1.0}, "resolution"), ({"points": 0}, "points")])
def test_empirical_bound_refuses_a_search_that_cannot_end(kw, key):
    with pytest.raises(delaytrack.ScenarioError, match=f"^{key}"):
        empirical_hbar_max((4.0, 4.0, 4.0), duration=1.0, **kw)


# --- the batch runner ----------------------------------------------------------


def _batch(hbars, lam=4.0, duration=5.0, **kw):
    hbars = np.asarray(hbars, dtype=float)
    n = len(hbars)
    return _core.run_batch(
        delaytrack.paper_scenario(),
        {
            "delay.input": hbars,
            "predictor.stages": np.ones(n, dtype=np.int64),
            "predictor.gains": np.full((n, 3), lam),
            "simulation.step": np.full(n, 0.005),
            "simulation.duration": np.full(n, duration),
        },
        **kw,
    )


def test_batch_is_deterministic_and_in_order():
    hbars = [0.02, 0.5, 0.1, 0.45, 0.05]
    a, b = _batch(hbars), _batch(hbars)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])  # NaN equals NaN here
    single = [_batch([h]) for h in hbars]
    for i, s in enumerate(single):
        for k in a:
            np.testing.assert_array_equal(a[k][i : i + 1], s[k])


def test_numpy_columns_are_the_runs_of_their_lists():
    # float64 and int64 arrays, (N,) and (N, 3), are read from the array;
    # any other array goes through tolist(), and plain lists through the
    # same conversion: every form gives the same runs, and the same errors.
    base = delaytrack.paper_scenario().with_(duration=1.0, step=0.01)
    arrays = {
        "delay.input": np.array([0.12, 0.06, 0.18]),
        "predictor.stages": np.array([3, 2, 3], dtype=np.int64),
        "predictor.gains": np.array([[4, 4, 4], [2, 3, 5], [6, 4, 3]], dtype=np.int64),
        "controller.gains": np.array([[1.0, 5.0, 2.0], [1.2, 4.0, 2.5], [0.8, 6.0, 1.5]]),
    }
    lists = {k: v.tolist() for k, v in arrays.items()}
    # The delay stays float64: as a float32 it divides into no whole steps.
    others = {k: v if k == "delay.input" else v.astype(np.float32 if v.dtype == np.float64 else np.int32) for k, v in arrays.items()}
    # Views that skip every other row, and a column-major triple.
    strided = {k: np.repeat(v, 2, axis=0)[::2] for k, v in arrays.items()}
    strided["controller.gains"] = np.asfortranarray(arrays["controller.gains"])
    a, b = _core.run_batch(base, arrays), _core.run_batch(base, lists)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert len(set(a["rms_position_error"])) == 3
    # float32 and int32 hold other numbers than float64 (0.12 is not a
    # float32): compared with their own lists.
    c, d = _core.run_batch(base, others), _core.run_batch(base, {k: v.tolist() for k, v in others.items()})
    for k in c:
        np.testing.assert_array_equal(c[k], d[k])
    s = _core.run_batch(base, strided)
    assert not any(v.flags.c_contiguous for v in strided.values())
    for k in a:
        np.testing.assert_array_equal(a[k], s[k])
    with pytest.raises(delaytrack.ScenarioError) as info:
        _core.run_batch(base, {"predictor.stages": np.array([3, 0], dtype=np.int64)})
    assert info.value.key == "predictor.stages" and "run 1" in str(info.value)
    with pytest.raises(delaytrack.ScenarioError) as info:
        _core.run_batch(base, {"predictor.stages": np.array([3.0, 2.5])})
    assert info.value.key == "predictor.stages"


def test_blow_up_is_reported_not_raised():
    out = _batch([0.3], lam=12.0, duration=10.0)  # λ h̄ = 3.6 > π/2
    assert not out["converged"][0]
    assert 0 < out["diverged_at"][0] < 10.0 and out["end_time"][0] == out["diverged_at"][0]
    assert math.isnan(out["settling_time"][0])


def test_batch_refuses_a_bad_scenario_naming_the_key():
    with pytest.raises(delaytrack.ScenarioError) as info:
        _core.run_batch(
            delaytrack.paper_scenario(),
            {
                "delay.input": np.array([0.1, 0.1]),
                "predictor.stages": np.array([1, 1], dtype=np.int64),
                "simulation.step": np.array([0.005, 0.003]),
            },
        )
    assert info.value.key == "simulation.step" and "run 1" in str(info.value)
    # The runs are built in parallel; the error is still the first bad run's.
    steps = np.full(600, 0.005)
    steps[[401, 17, 233]] = -1.0
    with pytest.raises(delaytrack.ScenarioError) as info:
        _core.run_batch(delaytrack.paper_scenario(), {"simulation.step": steps})
    assert info.value.key == "simulation.step" and "(run 17)" in str(info.value)
    with pytest.raises(delaytrack.ScenarioError):
        _core.run_batch(delaytrack.paper_scenario(), {"name": np.array([1.0])})


def test_batch_releases_the_gil():
    done = threading.Event()
    worker = threading.Thread(target=lambda: (_batch(np.full(200, 0.05), duration=10.0), done.set()))
    ticks = 0
    worker.start()
    while worker.is_alive():
        ticks += 1
    worker.join()
    assert done.is_set()
    # With the GIL held for the whole batch this loop could not have run.
    assert ticks > 1000, ticks


# --- the map -------------------------------------------------------------------


def test_hbar_map_classifies_both_sides_of_the_margins():
    lam, hbars = [3.0, 6.0, 12.0], [0.01, 0.05, 0.1, 0.2, 0.3, 0.45]
    m = delaytrack.stability_map(lam, hbars, duration=10.0)
    assert m.axis == "hbar" and m.converged.shape == (3, 6) and m.converged.dtype == bool
    # Below Corollary 1 every run converged; beyond π/(2λ) none did.
    lh = np.outer(lam, hbars)
    assert m.converged[lh < 1 / math.e].all()
    assert not m.converged[lh > math.pi / 2].any()
    assert np.isfinite(m.diverged_at[2, 3:]).all()  # λ = 12, h̄ ≥ 0.2: λh̄ ≥ 2.4, blown up
    np.testing.assert_allclose(m.bounds["corollary1"], 1 / (np.array(lam) * math.e), rtol=1e-15)
    np.testing.assert_allclose(m.bounds["theorem1"], m.bounds["corollary1"], rtol=1e-3)
    assert (m.bounds["theorem1"] <= m.bounds["corollary1"]).all()
    np.testing.assert_allclose(m.bounds["scalar"], math.pi / (2 * np.array(lam)), rtol=1e-15)
    np.testing.assert_array_equal(m.empirical_boundary(), [0.2, 0.1, 0.1])


def test_stages_map_finds_the_least_n():
    # h = 0.4 s, λ = 8: n = 1, 2, 3 fail within 10 s; from n = 4 (h̄ = 0.1) on, converged.
    m = delaytrack.stability_map([8.0], delay=0.4, stages=[1, 2, 3, 4, 6], duration=10.0)
    assert m.axis == "stages"
    np.testing.assert_allclose(m.hbar[0], 0.4 / np.array([1, 2, 3, 4, 6]))
    np.testing.assert_array_equal(m.converged[0], [False, False, False, True, True])
    assert m.empirical_boundary()[0] == 4
    # Corollary 1 would ask for n > 0.4 · 8e = 8.7.
    assert m.bound_columns()["corollary1"][0] == pytest.approx(0.4 * 8 * math.e)


def test_map_progress_and_csv(tmp_path):
    calls = []
    m = delaytrack.stability_map([4.0, 8.0], [0.01, 0.1, 0.45], duration=5.0, progress=lambda d, t: calls.append((d, t)), chunks=3)
    assert calls[0] == (0, 6) and calls[-1] == (6, 6) and len(calls) == 4
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    path = m.to_csv(tmp_path / "map.csv")
    with path.open() as f:
        header = next(csv.reader(f))
    assert header[:5] == ["lambda", "hbar", "stages", "delay", "converged"]
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    assert data.shape == (6, 12)
    np.testing.assert_array_equal(data[:, 0], [4, 4, 4, 8, 8, 8])
    np.testing.assert_array_equal(data[:, 4], m.converged.ravel().astype(float))
    np.testing.assert_array_equal(data[:, 5], m.final_prediction_error.ravel())  # full precision
    b = np.genfromtxt(m.bounds_to_csv(tmp_path / "b.csv"), delimiter=",", names=True)
    np.testing.assert_array_equal(b["hbar_max_corollary1"], m.bounds["corollary1"])


def test_map_refuses_bad_grids():
    with pytest.raises(delaytrack.ScenarioError, match=r"^lambdas: must be numbers"):
        delaytrack.stability_map(["a"])
    with pytest.raises(delaytrack.ScenarioError, match=r"^hbars: must be numbers"):
        delaytrack.stability_map([4.0], [[0.01, 0.02], [0.03]])
    with pytest.raises(delaytrack.ScenarioError, match=r"^stages:"):
        delaytrack.stability_map([4.0], delay=0.1, stages=[[1, 2], [3]])
    with pytest.raises(delaytrack.ScenarioError, match=r"^chunks:"):
        delaytrack.stability_map([4.0], [0.01], chunks=0)
    with pytest.raises(delaytrack.ScenarioError, match="whole number of steps"):
        delaytrack.stability_map([4.0], [0.0123])
    with pytest.raises(delaytrack.ScenarioError, match="lambdas"):
        delaytrack.stability_map([0.0, 4.0], [0.01])
    with pytest.raises(delaytrack.ScenarioError, match="hbars"):
        delaytrack.stability_map([4.0], [0.01], delay=0.1)


# --- the commands --------------------------------------------------------------


def test_design_json_has_the_contract_keys():
    p = run("design", "--delay", "1.7", "--gains", "0.6,0.6,0.6", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for k in ("n_min", "hbar_max_corollary1", "hbar_max_theorem1", "hbar_max_scalar"):
        assert k in d
    assert d["n_min"] == 3 and "hbar_max_empirical" not in d
    assert d["hbar_max_scalar"] == pytest.approx(math.pi / 1.2)


def test_design_simulate_adds_the_empirical_bound(capsys):
    assert cli.main(["design", "--delay", "0.12", "--gains", "4,4,4", "--json", "--simulate"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["hbar_max_corollary1"] < d["hbar_max_empirical"] < d["hbar_max_scalar"]


def test_design_in_words(capsys):
    assert cli.main(["design", "--delay", "0.12", "--gains", "4,4,4"]) == 0
    out = capsys.readouterr().out
    assert "n_min = 2" in out and "0.0920 s" in out and "Theorem 1" in out and "0.3927 s" in out


@pytest.mark.parametrize(
    "args,words",
    [
        (["design", "--delay", "-1", "--gains", "4,4,4"], "--delay"),
        (["design", "--delay", "0", "--gains", "4,4,4"], "--delay"),
        (["design", "--delay", "abc", "--gains", "4,4,4"], "--delay"),
        (["design", "--delay", "nan", "--gains", "4,4,4"], "--delay"),
        (["design", "--delay", "0.1", "--gains", "4,4"], "--gains"),
        (["design", "--delay", "0.1", "--gains", "4,0,4"], "--gains"),
        (["design", "--delay", "0.1", "--gains", "a,b,c"], "--gains"),
        (["design", "--delay", "0.1", "--gains=-4,4,4"], "--gains"),
        (["design", "--delay", "0.1"], "--gains"),
        (["stability-map", "--out", "X", "--lambda", "0,4,3"], "--lambda"),
        (["stability-map", "--out", "X", "--hbar", "0.01,0.02,x"], "--hbar"),
        (["stability-map", "--out", "X", "--hbar", "0.0123,0.02,2"], "whole number of steps"),
        (["stability-map", "--out", "X", "--duration", "-5"], "--duration"),
        (["stability-map", "--out", "X", "--delay", "0.4", "--hbar", "0.01,0.02,2"], "--hbar"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, words):
    # In-process (cli.main returns the exit status); the process itself is
    # checked below.
    args = [str(tmp_path / "o") if a == "X" else a for a in args]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], err


def test_bad_argument_process_exits_2():
    p = run("design", "--delay", "-1", "--gains", "4,4,4")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines() == ["delaytrack: error: argument --delay: must be a finite number > 0, not '-1'"]


def test_stability_map_command_writes_figure_and_csv(tmp_path):
    p = run("stability-map", "--out", str(tmp_path), "--lambda", "4,8,3", "--hbar", "0.01,0.45,3", "--duration", "5")
    assert p.returncode == 0, p.stderr
    png = (tmp_path / "stability_map.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    rows = (tmp_path / "stability_map.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 9
    assert len((tmp_path / "stability_bounds.csv").read_text().strip().splitlines()) == 1 + 3
    assert p.stderr == ""  # the progress bar draws nothing on a pipe (tests/test_progress.py: on a terminal)
    assert "9 runs of 5 s" in p.stdout


def test_stability_map_command_stages_mode(tmp_path, capsys):
    argv = [
        "stability-map",
        "--out",
        str(tmp_path),
        "--lambda",
        "8,8,1",
        "--delay",
        "0.4",
        "--max-stages",
        "4",
        "--duration",
        "10",
        "--quiet",
    ]
    assert cli.main(argv) == 0
    assert capsys.readouterr().err == ""
    data = np.genfromtxt(tmp_path / "stability_map.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(data["stages"], [1, 2, 3, 4])
    np.testing.assert_array_equal(data["converged"], [0, 0, 0, 1])


def test_a_map_packs_its_runs_and_each_cell_is_its_own_run():
    # Eight λ a delay: the runs of one h̄ share a structure and run packed,
    # side by side in SIMD lanes; each cell is still the run of its (λ, h̄),
    # as the single run's summary gives it (the packed loop and a single
    # run round differently: 1e-12).
    lam, hbars = [1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0], [0.05, 0.15, 0.3]
    m = delaytrack.stability_map(lam, hbars, duration=8.0)
    assert m.converged.any() and not m.converged.all()
    base = delaytrack.paper_scenario()
    for i, g in enumerate(lam):
        for j, hb in enumerate(hbars):
            alone = delaytrack.summarize(
                base.with_(stages=1, predictor_gains=[[g, g, g]], delay=hb, step=0.005, duration=8.0), tolerance=m.tolerance
            )
            assert m.converged[i, j] == alone.converged, (g, hb)
            if alone.diverged_at is None:
                assert np.isnan(m.diverged_at[i, j]), (g, hb)
                assert m.final_prediction_error[i, j] == pytest.approx(alone.final_prediction_error, rel=1e-9, abs=1e-12)
            else:
                assert abs(m.diverged_at[i, j] - alone.diverged_at) <= 2 * 0.005, (g, hb)
