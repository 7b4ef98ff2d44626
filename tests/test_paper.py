"""`delaytrack paper`: every figure and the table, from real runs."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from delaytrack import paper, simulate
from delaytrack.simulate import SimulationError

FIGURES = [
    "fig5_prediction_errors",
    "fig6_tracking_errors",
    "fig7_injection_errors",
    "fig8_commands",
    "fig12_xy",
    "fig13_xy_long_delay",
    "fig13_equal_gains",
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
    # Two delays x five methods x three conditions, the four methods with a
    # predictor identified and designed again at each delay, and at
    # h = 1.7 s [25], n = 1 and n = 3 at each equal gain.
    assert len(rows) == 2 * 5 * 3 + 2 * 4 + 3 * len(paper.EQUAL_GAINS)
    md = (out / "results.md").read_text()
    assert md.count("| none |") == 6
    assert md.count("| open-loop |") == 6 + 2
    for method in paper.FIG13_LABELS:
        assert md.count(f"| {method} |") == 6 + 2 + len(paper.EQUAL_GAINS)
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


@pytest.mark.parametrize("h", [0.12, paper.LONG_DELAY])
@pytest.mark.parametrize("method", ["open-loop", *paper.FIG13_LABELS])
def test_a_mismatched_delay_identified_and_designed_for_tracks_again(rows, h, method):
    # The plant's delay is 1.1 h. Identified from the mismatched run it is
    # within 5 ms (issue's accuracy goal; measured: within 0.1 ms); the
    # design for it brings the last lap's RMS down (measured: 0.81 ->
    # 0.10 mm for n = 3 at 0.12 s, 33.5 -> 0.51 mm at 1.7 s) to within 2x
    # of what the method reaches at h = 1.1 h known from the start, bounded
    # here by its exact row at h.
    identified = row(rows, h, method, paper.IDENTIFIED)
    found = float(identified["note"].split(" ± ")[0])
    assert abs(found - paper.MISMATCH * h) < 5e-3
    mismatched = float(row(rows, h, method, "delay +10 %")["rms_last_lap"])
    adapted = float(identified["rms_last_lap"])
    assert adapted < mismatched / 5
    assert adapted < 2 * max(float(row(rows, h, method, "exact")["rms_last_lap"]), 1e-4)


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
    summary = _core.run_batch(s, {"simulation.step": np.array([s.step])})
    assert summary["rms_position_error"][0] == pytest.approx(m["rms_last_lap"], rel=1e-12)
    assert summary["settling_time"][0] == pytest.approx(m["settle_time"], abs=1e-12)
    assert summary["peak_linear_speed"][0] == m["peak_v"]
    assert summary["peak_angular_speed"][0] == m["peak_omega"]


def test_corollary1_gains_are_admissible():
    for hbar in (0.12, 1.7, 1.7 / 3, 0.04):
        g = paper.corollary1_gain(hbar)
        assert hbar < 1 / (g * math.e)
        assert g > 0.95 / (math.e * hbar)  # and not needlessly small


# --- Fig. 13 at equal gains -------------------------------------------------------


def equal_gain_runs(lam):
    """[25], n = 1 and n = 3 at h = 1.7 s with gain ``lam``, as the paper
    command runs them: {label: (method, run, note)}."""
    base = paper.base_scenario(paper.LONG_DELAY)
    return {m.label: (m, *paper.run_until_divergence(base.with_(**m.changes))) for m in paper.equal_gain_methods(paper.LONG_DELAY, lam)}


def last_40_s_rms(r):
    e = r.position_error()
    return float(np.sqrt(np.mean(e[r.t >= r.t[-1] - 40.0 - 1e-9] ** 2)))


def test_at_equal_gains_three_stages_track_and_one_stage_does_not():
    # Measured (`delaytrack paper`, step 1/600 s, RMS over 80-120 s):
    # n = 3 0.378 mm, n = 1 185 m, [25] 15.1 m at λ = 1. n = 3's number is
    # the same to 3 digits at steps up to 1/60 s; 1 mm leaves it 2.6x room,
    # and 5 mm (the slow single stage at λ = 0.8 is 10.9 mm) is far below a
    # run that wanders off by metres. Each run takes ~0.1 s at this step,
    # so the test runs the command's own step.
    runs = equal_gain_runs(paper.EQUAL_GAIN)
    _, n3, note3 = runs["chain n = 3"]
    assert note3 == "" and last_40_s_rms(n3) < 1e-3
    for label in ("chain n = 1", "alvarez-aguirre [25]"):
        _, r, note = runs[label]
        assert note or last_40_s_rms(r) > 5e-3, label


def test_the_table_has_the_equal_gain_rows(rows):
    cond = paper.equal_gain_condition(paper.EQUAL_GAIN)
    assert cond == "equal gains λ = 1"
    assert float(row(rows, 1.7, "chain n = 3", cond)["rms_last_lap"]) < 1e-3
    for label in ("chain n = 1", "alvarez-aguirre [25]"):
        r = row(rows, 1.7, label, cond)
        assert r["note"].startswith("diverged") or float(r["rms_last_lap"]) > 5e-3, label
    # The gains column says where each stage's delay stands.
    assert "h̄ = 0.5667 > 1/(λ e) = 0.368 s, < π/(2λ) = 1.57 s" in row(rows, 1.7, "chain n = 3", cond)["gains"]
    assert "h̄ = 1.7 > 1/(λ e) = 0.368 s, > π/(2λ) = 1.57 s" in row(rows, 1.7, "chain n = 1", cond)["gains"]


def test_the_equal_gain_sits_between_one_and_three_stages_margins():
    # What the Fig. 13 text states: Corollary 1 (31) for equal gains is
    # 1/(λ e) (the core's corollary1_hbar_max), and h/3 is above it too, so
    # the corollary covers neither n = 1 nor n = 3; the exact margin π/(2λ)
    # of ė = -λ e(t - h̄) is below h and above h/3.
    lam, h = paper.EQUAL_GAIN, paper.LONG_DELAY
    b = paper.stage_bounds(h, lam)
    assert b.corollary1 == pytest.approx(1 / (lam * math.e), rel=1e-15)
    assert h / 3 > b.corollary1
    assert b.scalar == pytest.approx(math.pi / (2 * lam), rel=1e-15)
    assert h / 3 < b.scalar < h
    assert h / 3 < b.frozen_omega


def test_at_lambda_0_8_one_stage_is_slow_not_unstable():
    # The reason for λ = 1 given in the text: at λ = 0.8 (λ h = 1.36 < π/2)
    # n = 1's error falls lap by lap (measured 1.0 m, 280 mm, 10.9 mm) but is
    # still above 5 mm in the third lap.
    _, r, note = equal_gain_runs(0.8)["chain n = 1"]
    laps = paper.lap_rms(r)
    assert note == "" and len(laps) == 3
    assert laps[0] > laps[1] > laps[2] > 5e-3


def test_the_results_explain_fig13(out):
    md = (out / "results.md").read_text()
    text = md[md.index("## Fig. 13") :]
    assert "fig13_xy_long_delay.png" in text and "fig13_equal_gains.png" in text
    assert "1/(λ e) = 0.3679 s" in text and "π/(2λ) = 1.571 s" in text
    # The RMS numbers in the text are the table's.
    rms = float(row(list(csv.DictReader((out / "results.csv").open())), 1.7, "chain n = 3", "equal gains λ = 1")["rms_last_lap"])
    assert f"{rms * 1e3:.3g} mm (n = 3)" in text


def test_a_diverging_run_is_drawn_up_to_its_divergence(tmp_path):
    # [25] at k = 2 over h = 1.7 s becomes non-finite at t = 37.5 s
    # (measured); the run is kept up to a second before, and the figure draws
    # it, as it does a run with nothing left.
    base = paper.base_scenario(paper.LONG_DELAY)
    m = paper.equal_gain_methods(paper.LONG_DELAY, 2.0)[0]
    assert m.label == "alvarez-aguirre [25]"
    s = base.with_(**m.changes)
    with pytest.raises(SimulationError) as e:
        simulate(s)
    r, note = paper.run_until_divergence(s)
    assert note == f"diverged at t = {e.value.time:.4g} s"
    assert e.value.time - 1.0 - s.step - 1e-9 < r.t[-1] <= e.value.time - 1.0
    assert np.isfinite(r.pose).all()
    runs = equal_gain_runs(1.0)
    runs[m.label] = (m, r, note)
    runs["chain n = 1"] = (runs["chain n = 1"][0], None, "diverged at t = 0.5 s")
    fig = paper.fig13_equal_gains(runs, runs, 2.0)
    assert paper.plots.save(fig, tmp_path / "f.png").stat().st_size > 20_000
