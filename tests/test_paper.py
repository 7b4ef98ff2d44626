"""`delaytrack paper`: every figure and the table, from real runs."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import pytest

from delaytrack import paper, simulate

FIGURES = [
    "fig5_prediction_errors",
    "fig6_tracking_errors",
    "fig7_injection_errors",
    "fig8_commands",
    "fig12_xy",
    "fig13_xy_long_delay",
]


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("paper")
    p = subprocess.run([sys.executable, "-m", "delaytrack.cli", "paper", "--out", str(d)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return d


@pytest.fixture(scope="module")
def rows(out):
    with (out / "results.csv").open() as f:
        return list(csv.DictReader(f))


def row(rows, delay, method, condition):
    (r,) = [r for r in rows if float(r["delay"]) == delay and r["method"] == method and r["condition"] == condition]
    return r


@pytest.mark.parametrize("name", FIGURES)
def test_every_figure_is_a_png(out, name):
    data = (out / f"{name}.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_the_table_has_every_method_and_condition(out, rows):
    assert len(rows) == 2 * 5 * 3
    md = (out / "results.md").read_text()
    for method in ("none", "open-loop", "alvarez-aguirre [25]", "chain n = 1", "chain n = 3"):
        assert md.count(f"| {method} |") == 6
    # Every method's gains are stated with their condition.
    assert "1/(λ e)" in md and "1/(k e)" in md


def test_long_delay_chain_tracks_and_no_predictor_does_not(rows):
    # Measured: 0.49 mm RMS over the last lap for n = 3 at h = 1.7 s; the
    # bound leaves 2x room. Without a predictor the loop wanders off by metres.
    chain = float(row(rows, 1.7, "chain n = 3", "exact")["rms_last_lap"])
    none = float(row(rows, 1.7, "none", "exact")["rms_last_lap"])
    assert chain < 1e-3
    assert none > 1.0


def test_exact_open_loop_predicts_exactly_and_noise_reaches_its_commands(rows):
    exact = float(row(rows, 0.12, "open-loop", "exact")["prediction_miss"])
    assert exact < 1e-9
    # The observers filter the pose noise; the open-loop predictor passes it on.
    rough_open = float(row(rows, 0.12, "open-loop", "mocap noise")["omega_roughness"])
    rough_chain = float(row(rows, 0.12, "chain n = 3", "mocap noise")["omega_roughness"])
    assert rough_open > 10 * rough_chain


def test_table_numbers_come_from_the_runs(rows):
    # Recompute one row from a fresh run and compare with what was written.
    h = 0.12
    method = next(m for m in paper.methods_for(h) if m.label == "chain n = 1")
    s = paper.CONDITIONS["delay +10 %"](paper.base_scenario(h).with_(**method.changes))
    m = paper.metrics(simulate(s))
    r = row(rows, h, "chain n = 1", "delay +10 %")
    for key in paper.METRICS:
        written = float(r[key])
        assert (math.isnan(written) and math.isnan(m[key])) or written == m[key], key


def test_table_metrics_agree_with_the_core_summary():
    # The table's RMS, settle time and peaks (numpy, over the recorded run)
    # are the batch summary's (Rust, as the run goes): two routes, one
    # definition. Delay mismatch and noise, so nothing lines up by luck.
    import numpy as np

    from delaytrack import _core

    h = 0.12
    method = next(m for m in paper.methods_for(h) if m.label == "chain n = 3")
    s = paper.CONDITIONS["delay +10 %"](paper.base_scenario(h).with_(**method.changes)).with_(duration=60.0)
    m = paper.metrics(simulate(s))
    summary = _core.run_batch(s.to_core(), {"simulation.step": np.array([s.step])})
    assert summary["rms_position_error"][0] == pytest.approx(m["rms_last_lap"], rel=1e-12)
    assert summary["settling_time"][0] == pytest.approx(m["settle_time"], abs=1e-12)
    assert summary["peak_linear_speed"][0] == m["peak_v"]
    assert summary["peak_angular_speed"][0] == m["peak_omega"]


def test_corollary1_gains_are_admissible():
    for hbar in (0.12, 1.7, 1.7 / 3, 0.04):
        g = paper.corollary1_gain(hbar)
        assert hbar < 1 / (g * math.e)
        assert g > 0.95 / (math.e * hbar)  # and not needlessly small
