"""Sweeps: rows and their order, seeded sampling, the Dask path against the
local one, resuming an interrupted sweep, and bad specs (delaytrack.sweep)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from delaytrack import ScenarioError, _core
from delaytrack.sweep import load_spec, parse_spec, read_runs, run_sweep

pa = pytest.importorskip("pyarrow")

# Short runs (5 s at 10 ms: h/n = 0.06, 0.04, 0.03 s are whole numbers of steps).
FAST = {"simulation.step": [0.01], "simulation.duration": [5.0]}


def grid_doc(**params):
    return {"scenario": "paper", "mode": "grid", "chunk": 4, "parameters": {**params, **FAST}}


GRID = grid_doc(**{"controller.gains": [[1.0, 5.0, 2.0], [2.0, 5.0, 2.0], [1.0, 10.0, 4.0]], "predictor.stages": [2, 3, 4]})


def columns(table) -> dict[str, np.ndarray]:
    return {name: np.asarray(table.column(name).to_pylist()) for name in table.column_names}


def assert_same_rows(a, b) -> None:
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    ca, cb = columns(a), columns(b)
    for name in ca:
        np.testing.assert_array_equal(ca[name], cb[name], err_msg=name)  # NaN equals NaN here


def test_grid_rows_follow_the_spec_and_match_the_core(tmp_path):
    spec = parse_spec(GRID)
    assert len(spec.runs) == 9 and len(spec.chunks()) == 3
    table = read_runs(run_sweep(spec, tmp_path / "runs.parquet"))
    c = columns(table)
    assert list(c["run"]) == list(range(9))
    # The last key varies fastest (itertools.product order).
    assert list(c["predictor.stages"]) == [2, 3, 4] * 3
    assert list(c["controller.gains_2"]) == [5.0] * 6 + [10.0] * 3
    for m in ("converged", "rms_position_error", "settling_time", "peak_linear_speed", "peak_angular_speed"):
        assert m in c
    # Row 4 (k = (2, 5, 2), n = 3) is the core's own run of it: in the sweep
    # it runs packed with the other n = 3 rows, one run per SIMD lane, and
    # alone it runs by itself, so the two agree to rounding (the batch
    # runner's 1e-12, docs/performance.md).
    base = spec.base
    direct = _core.run_batch(
        base,
        {
            "controller.gains": np.array([[2.0, 5.0, 2.0]]),
            "predictor.stages": np.array([3], dtype=np.int64),
            "simulation.step": np.array([0.01]),
            "simulation.duration": np.array([5.0]),
        },
    )
    assert abs(c["rms_position_error"][4] - direct["rms_position_error"][0]) <= 1e-12
    assert abs(c["peak_angular_speed"][4] - direct["peak_angular_speed"][0]) <= 1e-12
    assert c["rms_position_error"][4] != c["rms_position_error"][3]
    assert not (tmp_path / "runs.parquet.parts").exists()


def test_random_sample_is_seeded(tmp_path):
    doc = {
        "mode": "random",
        "samples": 6,
        "seed": 7,
        "chunk": 4,
        "parameters": {
            "delay.input": {"low": 0.06, "high": 0.12},
            "noise.seed": {"low": 0, "high": 999},
            "noise.position": [0.001],
            "controller.gains": {"low": [0.5, 2.0, 1.0], "high": [2.0, 8.0, 3.0]},
            "predictor.stages": [1],
            "simulation.step": [0.002],
            "simulation.duration": [2.0],
        },
    }
    # h is drawn, so step must divide it: draw it from a grid of choices instead.
    doc["parameters"]["delay.input"] = {"choices": [0.06, 0.08, 0.1, 0.12]}
    a, b = parse_spec(doc), parse_spec(doc)
    assert a.runs == b.runs and a.digest == b.digest
    other = parse_spec({**doc, "seed": 8})
    assert other.runs != a.runs
    seeds = [r["noise.seed"] for r in a.runs]
    assert all(isinstance(s, int) and 0 <= s <= 999 for s in seeds)
    assert all(0.5 <= r["controller.gains"][0] <= 2.0 for r in a.runs)
    t1 = read_runs(run_sweep(a, tmp_path / "a.parquet"))
    t2 = read_runs(run_sweep(b, tmp_path / "b.parquet"))
    assert_same_rows(t1, t2)
    # Noisy runs with distinct seeds differ.
    assert len(set(columns(t1)["rms_position_error"])) == 6


def test_noise_overrides_in_one_batch_equal_runs_with_the_noise_set():
    # noise.seed / position / heading are per-run columns of one batch; each
    # row equals a run of the scenario with that noise written into it (the
    # batch packs its eight runs into one SIMD group; a run alone does not).
    from delaytrack.scenario import Noise, paper_scenario

    base = paper_scenario().with_(step=0.01, duration=5.0)
    seeds = np.array([3, 17, 3, 900, 0, 2**63 - 1, 5, 6], dtype=np.int64)
    position = np.array([1e-3, 1e-3, 2e-3, 1e-3, 0.0, 1e-3, 5e-2, 1e-3])
    heading = np.array([0.0, 5e-3, 5e-3, 5e-3, 0.0, 5e-3, 5e-3, 2.0])
    batch = _core.run_batch(base, {"noise.seed": seeds, "noise.position": position, "noise.heading": heading})
    for i in range(len(seeds)):
        one = base.with_(noise=Noise(position=float(position[i]), heading=float(heading[i]), seed=int(seeds[i])))
        alone = _core.run_batch(one, {})
        for m in ("rms_position_error", "peak_angular_speed", "final_prediction_error", "end_time", "converged"):
            assert batch[m][i] == alone[m][0], (i, m)
    assert batch["rms_position_error"][0] != batch["rms_position_error"][1]  # the seed matters
    with pytest.raises(ScenarioError, match="noise.seed"):
        _core.run_batch(base, {"noise.seed": np.array([-1], dtype=np.int64)})


def test_dask_cluster_gives_the_local_rows(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = read_runs(run_sweep(parse_spec(GRID), tmp_path / "local.parquet"))
    # Loopback only: TCP bound to 127.0.0.1, workers in this process, no dashboard.
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, host="127.0.0.1", protocol="tcp://", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        remote = read_runs(run_sweep(parse_spec(GRID), tmp_path / "dask.parquet", scheduler=address))
    assert_same_rows(local, remote)


def test_interrupted_sweep_keeps_its_rows_and_resumes(tmp_path):
    out = tmp_path / "runs.parquet"
    calls = []

    def stop_after_first_chunk(done, total):
        calls.append(done)
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(parse_spec(GRID), out, progress=stop_after_first_chunk)
    assert not out.exists()
    kept = read_runs(out)  # from the parts
    assert kept.num_rows == 4 and columns(kept)["run"].tolist() == [0, 1, 2, 3]

    seen = []
    run_sweep(parse_spec(GRID), out, progress=lambda d, t: seen.append(d))
    assert seen == [4, 8, 9]  # the first chunk was not run again
    full = read_runs(run_sweep(parse_spec(GRID), tmp_path / "fresh.parquet"))
    assert_same_rows(read_runs(out), full)


def test_parts_of_another_sweep_are_refused(tmp_path):
    out = tmp_path / "runs.parquet"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(parse_spec(GRID), out, progress=lambda d, t: (_ for _ in ()).throw(KeyboardInterrupt) if d else None)
    other = grid_doc(**{"predictor.stages": [2, 3]})
    with pytest.raises(ScenarioError, match="different sweep"):
        run_sweep(parse_spec(other), out)


@pytest.mark.parametrize(
    "doc, key",
    [
        (grid_doc(**{"predictor.stagez": [2]}), "parameters.predictor.stagez"),
        (grid_doc(**{"predictor.stages": 3}), "parameters.predictor.stages"),
        (grid_doc(**{"predictor.stages": [0]}), "parameters.predictor.stages"),
        (grid_doc(**{"predictor.stages": [2.5]}), "parameters.predictor.stages"),
        (grid_doc(**{"controller.gains": [[1.0, 5.0]]}), "parameters.controller.gains"),
        (grid_doc(**{"delay.input": [0.125]}), "parameters.simulation.step"),  # 0.01 does not divide 0.125/3
        ({**GRID, "mode": "sideways"}, "mode"),
        ({**GRID, "samples": 3}, "samples"),
        ({**GRID, "colour": "red"}, "colour"),
        ({"mode": "random", "parameters": {"delay.input": {"low": 0.1}}}, "samples"),
        ({"mode": "random", "samples": 2, "parameters": {"delay.input": {"low": 0.1}}}, "parameters.delay.input.high"),
        ({**GRID, "summary": {"tolerance": -1.0}}, "summary.tolerance"),
        ({"parameters": {}}, "parameters"),
    ],
)
def test_bad_specs_name_the_key(doc, key):
    with pytest.raises(ScenarioError) as e:
        parse_spec(doc)
    assert str(e.value).startswith(key + ":"), str(e.value)


def test_cli_sweep_and_its_one_line_errors(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'scenario = "paper"\nchunk = 2\n[parameters]\n"predictor.stages" = [2, 3]\n'
        '"simulation.step" = [0.01]\n"simulation.duration" = [3.0]\n'
    )
    exe = [sys.executable, "-m", "delaytrack.cli", "sweep"]
    p = subprocess.run([*exe, str(spec), "--out", str(tmp_path / "r.parquet")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    # The progress bar draws nothing on a pipe (tests/test_progress.py: on a terminal).
    assert "2 runs" in p.stdout and p.stderr == ""
    assert read_runs(tmp_path / "r.parquet").num_rows == 2
    spec.write_text('[parameters]\n"predictor.stages" = [0]\n')
    p = subprocess.run([*exe, str(spec), "--out", str(tmp_path / "s.parquet")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "parameters.predictor.stages" in lines[0], p.stderr


def test_example_spec_loads():
    from pathlib import Path

    spec = load_spec(Path(__file__).resolve().parent.parent / "scenarios" / "sweep_gains.toml")
    assert len(spec.runs) == 18 and spec.keys[0] == "controller.gains"


def _documented_specs() -> dict[str, str]:
    # The random-mode examples as documented: the module docstring's SPEC
    # block and the design tool page's random spec (docs/design-tool.md).
    import textwrap
    from pathlib import Path

    import delaytrack.sweep

    doc = delaytrack.sweep.__doc__
    block = doc.split("SPEC format (TOML)::\n")[1].split("\nA parameter is")[0]
    page = (Path(__file__).resolve().parent.parent / "docs" / "design-tool.md").read_text(encoding="utf-8")
    blocks = [b.split("```")[0] for b in page.split("```toml\n")[1:]]
    random_blocks = [b for b in blocks if 'mode = "random"' in b and "[parameters]" in b]
    assert len(random_blocks) == 1
    return {"docstring": textwrap.dedent(block), "docs": random_blocks[0]}


@pytest.mark.parametrize("where", ["docstring", "docs"])
def test_documented_random_spec_runs(tmp_path, where):
    import tomllib
    from pathlib import Path

    doc = tomllib.loads(_documented_specs()[where])
    assert doc["mode"] == "random" and doc["scenario"] == "paper.toml"
    # Every one of its runs is validated here, as the command would.
    spec = parse_spec(doc, root=Path(__file__).resolve().parent.parent / "scenarios")
    assert len(spec.runs) == doc["samples"]
    assert {r["delay.input"] for r in spec.runs} == {0.06, 0.12, 0.18}
    assert {r["predictor.stages"] for r in spec.runs} == {2, 3, 4}
    assert all(2.0 <= g <= 8.0 for r in spec.runs for g in r["predictor.gains"])
    # The whole sample (200 runs of 60 s, about a second): every run converges.
    t = columns(read_runs(run_sweep(spec, tmp_path / "r.parquet")))
    assert len(t["run"]) == doc["samples"] and t["converged"].all()
    # The example it replaces: a uniform delay never divides into the step.
    doc["parameters"]["delay.input"] = {"low": 0.05, "high": 0.2}
    with pytest.raises(ScenarioError, match="^simulation.step: .*does not divide h/n"):
        parse_spec(doc, root=Path(__file__).resolve().parent.parent / "scenarios")
