"""Platoon sweeps on the sweep's batch runner (delaytrack.platoon_sweep,
docs/platoon.md "Sweeps"): the rows against platoon-map's cells, a single
follower's key against the robots it cannot reach, the Dask path and
resuming against the local run, and the refusals, each naming the key."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from delaytrack import ScenarioError
from delaytrack.platoon import Platoon
from delaytrack.platoon_map import string_map
from delaytrack.platoon_sweep import metric_columns, run_document
from delaytrack.sweep import parse_spec, read_runs, run_sweep

pa = pytest.importorskip("pyarrow")

ROOT = Path(__file__).resolve().parent.parent
COLUMN = ROOT / "scenarios" / "platoon-column.toml"
#: Short runs: 16 s of the column (the RMS window is its last 8 s).
SHORT = {"simulation.duration": [16.0]}


def spec_doc(chunk: int = 4, **params) -> dict:
    return {"scenario": str(COLUMN), "chunk": chunk, "parameters": {**params, **SHORT}}


def column(table, name: str) -> np.ndarray:
    return np.asarray(table.column(name).to_pylist(), dtype=float)


def test_run_document_sets_the_files_key_every_followers_and_one_followers():
    doc = tomllib.loads(COLUMN.read_text())
    run = {"delay.input": 0.18, "followers.time_gap": 2.0, "follower[2].controller.gains": (2.0, 5.0, 2.0)}
    out = run_document(doc, run)
    assert out["delay"]["input"] == 0.18 and doc["delay"]["input"] == 0.12  # the file's document is not changed
    assert [f["time_gap"] for f in out["follower"]] == [2.0] * 4
    assert [f.get("controller", {}).get("gains") for f in out["follower"]] == [None, [2.0, 5.0, 2.0], None, None]
    # A follower's own keys beside the one set are kept.
    assert out["follower"][1]["delay"] == doc["follower"][1]["delay"]


def test_a_sweep_of_gaps_and_delays_gives_platoon_maps_cells(tmp_path):
    taus, hs = [1.0, 3.0], [0.1, 0.2]
    spec = parse_spec(spec_doc(**{"followers.time_gap": taus, "followers.delay.input": hs}))
    assert spec.summary == {}  # each run's window: platoon-map's min(10 s, half the run) = 8 s
    rows = read_runs(run_sweep(spec, tmp_path / "runs.parquet"))
    assert rows.column_names[:4] == ["run", "followers.time_gap", "followers.delay.input", "simulation.duration"]
    assert rows.column_names[4:] == [c for c, _ in metric_columns(("leader", "r1", "r2", "r3", "r4"))]
    doc = tomllib.loads(COLUMN.read_text())
    doc["simulation"]["duration"] = 16.0
    cells = string_map(Platoon(doc), taus, hs)
    # The grid's last key varies fastest: rows are (τ0,h0), (τ0,h1), (τ1,h0), (τ1,h1).
    for name in ("string_ratio", "rms_error", "min_spacing"):
        np.testing.assert_array_equal(column(rows, name), getattr(cells, name).ravel(), err_msg=name)
    assert rows.column("failure").to_pylist() == [""] * 4
    # Each follower's own string ratio, the worst of which is the row's.
    own = np.array([column(rows, f"r{i}.string_ratio") for i in range(1, 5)])
    np.testing.assert_array_equal(own.max(axis=0), column(rows, "string_ratio"))


def test_one_followers_gains_leave_the_robots_ahead_of_it_unchanged(tmp_path):
    # r2 follows r1, which follows the leader: r2's gains cannot reach either.
    gains = [[1.0, 5.0, 2.0], [3.0, 5.0, 2.0]]
    rows = read_runs(run_sweep(parse_spec(spec_doc(**{"follower[2].controller.gains": gains})), tmp_path / "runs.parquet"))
    for name in ("leader.rms_error", "r1.rms_error", "r1.string_ratio", "r1.min_spacing"):
        a, b = column(rows, name)
        assert a == b, name
    a, b = column(rows, "r2.rms_error")
    assert a != b


def test_a_platoon_sweep_on_dask_and_resumed_gives_the_local_rows(tmp_path):
    distributed = pytest.importorskip("distributed")
    doc = spec_doc(chunk=2, **{"followers.time_gap": [1.0, 3.0], "followers.offset": [0.0, 0.1]})
    local = read_runs(run_sweep(parse_spec(doc), tmp_path / "local.parquet"))
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, host="127.0.0.1", protocol="tcp://", dashboard_address=None
    ) as cluster:
        remote = read_runs(run_sweep(parse_spec(doc), tmp_path / "dask.parquet", scheduler=cluster.scheduler_address))
    assert remote.equals(local)

    out = tmp_path / "resumed.parquet"

    def stop(done, total):
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(parse_spec(doc), out, progress=stop)
    seen: list[int] = []
    resumed = read_runs(run_sweep(parse_spec(doc), out, progress=lambda d, t: seen.append(d)))
    assert seen == [2, 4]  # the first chunk was kept, not run again
    assert resumed.equals(local)


@pytest.mark.parametrize(
    ("scenario", "params", "summary", "key"),
    [
        ("paper", {"followers.time_gap": [1.0]}, {}, "parameters.followers.time_gap"),  # no followers
        (COLUMN, {"follower[5].offset": [0.1]}, {}, "parameters.follower[5].offset"),  # the column has four
        (COLUMN, {"followers.simulation.step": [0.01]}, {}, "parameters.followers.simulation.step"),  # the platoon's, not a follower's
        (COLUMN, {"followers.spacing": [0.1]}, {}, "parameters.followers.spacing"),
        (COLUMN, {"followers.time_gap": [0.05]}, {}, "follower[1].time_gap"),  # below r1's delay: the core's key
        (COLUMN, {"followers.offset": [0.1]}, {"tolerance": 1e-6}, "summary.tolerance"),
    ],
)
def test_bad_platoon_specs_name_the_key(scenario, params, summary, key):
    doc = {"scenario": str(scenario), "parameters": params, "summary": summary}
    with pytest.raises(ScenarioError) as e:
        parse_spec(doc)
    assert e.value.key == key, str(e.value)


def test_cli_platoon_sweep_says_what_it_wrote(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenario = "{COLUMN}"\n[parameters]\n"followers.time_gap" = [3.0]\n"simulation.duration" = [16.0]\n')
    run = subprocess.run([sys.executable, "-m", "delaytrack.cli", "sweep", str(spec), "--out", str(tmp_path / "o.parquet"), "--quiet"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "1 platoon runs" in run.stdout and "0 failed" in run.stdout, run.stdout
