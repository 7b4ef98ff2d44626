"""The closed loop through Python: arrays, the paper's identities, hand checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

import delaytrack


def test_result_shapes(paper_result):
    r = paper_result
    n_rows = 60_001
    assert r.t.shape == (n_rows,) and r.t[0] == 0.0 and r.t[-1] == pytest.approx(60.0)
    assert r.pose.shape == (n_rows, 3)
    assert r.command.shape == (n_rows, 2)
    assert r.stage_states.shape == (n_rows, 9) and r.stages == 3
    assert r.tracking_error.shape == (n_rows, 3)
    assert np.isfinite(r.table()).all()


def test_prediction_converges_and_robot_tracks(paper_result):
    r = paper_result
    pe = r.prediction_errors()
    after = int(10.0 / r.scenario.step)
    assert np.nanmax(np.abs(pe[:, after:])) < 1e-9
    assert np.abs(pe[:, 0]).max() > 0.1  # and started wrong
    assert r.position_error()[-1] < 5e-3


def test_lemma1_identity(paper_result):
    # (15): w̃j(t) = Σ_{k≤j} e_wk(t + (j−k) h̄), on rows where all terms exist.
    r = paper_result
    pe, ie, m, n = r.prediction_errors(), r.injection_errors(), r.steps_per_stage, r.stages
    rows = len(r.t) - n * m
    for j in range(1, n + 1):
        total = sum(ie[k - 1, (j - k) * m : (j - k) * m + rows] for k in range(1, j + 1))
        assert np.abs(pe[j - 1, :rows] - total).max() < 1e-9


def test_measured_initial_prediction_is_exact():
    s = delaytrack.paper_scenario().with_(initial="measured", duration=20.0)
    r = delaytrack.simulate(s)
    assert np.nanmax(np.abs(r.prediction_errors())) < 1e-9
    # ŵn(t) = ξr(t + h) stated directly.
    k = round(s.delay / s.step)
    assert np.abs(r.stage(3)[:-k] - r.body[k:]).max() < 1e-9


def _hand_command(pred, t_ahead, sc, definition):
    """(37) written out independently, for the lemniscate at time t_ahead."""
    A, B, p = sc.reference.A, sc.reference.B, sc.reference.p
    xd, yd = A * math.cos(p * t_ahead), B * math.sin(2 * p * t_ahead)
    dx, dy = -A * p * math.sin(p * t_ahead), 2 * B * p * math.cos(2 * p * t_ahead)
    ddx, ddy = -A * p * p * math.cos(p * t_ahead), -4 * B * p * p * math.sin(2 * p * t_ahead)
    thd = math.atan2(dy, dx)
    vd = math.hypot(dx, dy)
    wd = (dx * ddy - dy * ddx) / (dx * dx + dy * dy)
    rot = thd if definition == "paper" else pred[2]
    e1 = math.cos(rot) * xd + math.sin(rot) * yd - pred[0]
    e2 = -math.sin(rot) * xd + math.cos(rot) * yd - pred[1]
    e3 = math.atan2(math.sin(thd - pred[2]), math.cos(thd - pred[2]))
    k1, k2, k3 = sc.controller_gains
    return vd * math.cos(e3) + k1 * e1, wd + k2 * vd * (math.sin(e3) / e3) * e2 + k3 * e3


@pytest.mark.parametrize("definition", ["paper", "robot-frame"])
def test_one_command_against_a_hand_computation(definition):
    s = delaytrack.paper_scenario().with_(error=definition, duration=5.0)
    r = delaytrack.simulate(s)
    i = 3210  # t = 3.21 s, mid-transient
    v, w = _hand_command(r.prediction[i], r.t[i] + s.delay, s, definition)
    assert r.command[i, 0] == pytest.approx(v, abs=1e-12)
    assert r.command[i, 1] == pytest.approx(w, abs=1e-12)


def test_tracking_error_column_is_the_paper_definition(paper_result):
    r, i = paper_result, 1234
    xd, yd, thd = r.reference[i]
    xr, yr, th = r.body[i]
    e1 = math.cos(thd) * xd + math.sin(thd) * yd - xr
    e2 = -math.sin(thd) * xd + math.cos(thd) * yd - yr
    assert r.tracking_error[i, :2] == pytest.approx([e1, e2], abs=1e-12)


def test_no_predictor_runs_without_stages():
    r = delaytrack.simulate(delaytrack.paper_scenario().with_(predictor="none", duration=2.0))
    assert r.stage_states.shape == (2001, 0)
    assert "w1_1" not in r.columns()
    # With no predictor the law acts on the measured state.
    assert np.array_equal(r.prediction, r.body)


def test_saturation_limits_the_commands():
    r = delaytrack.simulate(delaytrack.paper_scenario().with_(max_linear_speed=0.26, max_angular_speed=1.82, duration=10.0))
    assert np.abs(r.command[:, 0]).max() <= 0.26 and np.abs(r.command[:, 1]).max() <= 1.82
    assert np.abs(r.command[:, 1]).max() == 1.82  # the limit is reached in the transient


def test_divergence_is_a_typed_error():
    # λ = 45 with h̄ = 0.04: λ h̄ = 1.8 > π/2, the delayed injection loop of
    # (23b) is unstable (the scalar bound), so the run must blow up (at
    # 5.0 s; 5–14 s at steps of 1 to 0.125 ms, the unstable mode growing
    # from truncation and rounding). Just past the bound (λ h̄ = 1.6) the
    # growth is slow and the blow-up time sensitive: 84.1, 85.4 and 87.4 s
    # at steps of 1, 0.5 and 0.25 ms.
    s = delaytrack.paper_scenario().with_(predictor_gains=((45.0, 45.0, 45.0),), duration=60.0)
    with pytest.raises(delaytrack.SimulationError) as info:
        delaytrack.simulate(s)
    assert 0 < info.value.time <= 60.0
    assert isinstance(info.value, RuntimeError)


@pytest.mark.parametrize("value", [3, None, [0.12]])
def test_simulate_refuses_what_is_not_a_scenario(value):
    with pytest.raises(delaytrack.ScenarioError, match=r"^scenario: must be a Scenario or a scenario file's path"):
        delaytrack.simulate(value)


def test_simulate_reads_a_path(paper_path):
    r = delaytrack.simulate(str(paper_path))
    assert r.scenario == delaytrack.paper_scenario() and r.t[-1] == 60.0


@pytest.mark.parametrize("kind", ["none", "open-loop", "alvarez-aguirre"])
def test_kinds_without_a_chain_write_no_stage_columns(kind):
    # The docs' CSV note (docs/numerics.md) names every such kind.
    from pathlib import Path

    r = delaytrack.simulate(delaytrack.paper_scenario().with_(predictor=kind, duration=1.0))
    assert not [c for c in r.columns() if c.startswith("w")] and r.stage_states.shape == (1001, 0)
    page = (Path(__file__).resolve().parent.parent / "docs" / "numerics.md").read_text(encoding="utf-8")
    note = page.split("## The trajectory CSV", 1)[1].split("\n## ", 1)[0]
    assert f'`"{kind}"`' in " ".join(note.split()), note


# --- record=: fields chosen, one buffer; summarize: no rows ------------------------


def _variants():
    base = delaytrack.paper_scenario().with_(duration=3.0, step=0.01)
    return {
        "paper": base,
        "no predictor": base.with_(predictor="none"),
        "sampled": base.with_(mode="sampled", control_period=0.02),
    }


@pytest.mark.parametrize("name", ["paper", "no predictor", "sampled"])
def test_a_field_recorded_alone_is_the_full_runs_to_the_bit(name):
    s = _variants()[name]
    full = delaytrack.simulate(s)
    assert full.recorded == delaytrack.FIELDS
    for record in (["pose"], ["tracking_error", "t"], ("prediction", "stage_states", "reference"), "command"):
        part = delaytrack.simulate(s, record=record)
        names = [record] if isinstance(record, str) else list(record)
        assert part.recorded == tuple(f for f in delaytrack.FIELDS if f in names)
        for f in names:
            assert np.array_equal(part.field(f), full.field(f)), (name, f)
        # Only what was asked for is kept.
        assert part.data.shape == (len(full.t), sum(part.field(f).reshape(len(full.t), -1).shape[1] for f in names))


def test_fields_are_views_of_one_buffer_and_the_csv_table_leads_it(tmp_path):
    r = delaytrack.simulate(_variants()["paper"])
    for f in delaytrack.FIELDS:
        assert np.shares_memory(r.field(f), r.data), f
    table = r.table()
    assert np.shares_memory(table, r.data) and table.shape == (len(r.t), len(r.columns()))
    assert np.array_equal(table, np.column_stack([r.t, r.pose, r.command, r.reference, r.stage_states, r.tracking_error]))
    # A run without the body still writes its CSV; one without the pose cannot.
    part = delaytrack.simulate(r.scenario, record=delaytrack.FIELDS[:6])
    assert part.to_csv(tmp_path / "a.csv").read_text() == r.to_csv(tmp_path / "b.csv").read_text()
    with pytest.raises(delaytrack.NotRecordedError, match=r"^pose was not recorded: this run recorded t, command"):
        delaytrack.simulate(r.scenario, record=["t", "command"]).to_csv(tmp_path / "c.csv")


def test_record_names_fields_only():
    s = _variants()["paper"]
    with pytest.raises(ValueError, match=r"^record: \"x\" is not a field of a run \(the fields: t, pose, command"):
        delaytrack.simulate(s, record=["pose", "x"])
    with pytest.raises(TypeError, match=r"^record: 1 is not a field's name \(the fields: t, pose"):
        delaytrack.simulate(s, record=["pose", 1])
    # Any iterable of names, in any order, repeats ignored.
    assert delaytrack.simulate(s, record=np.array(["pose", "t", "pose"])).recorded == ("t", "pose")
    assert delaytrack.simulate(s, record=(f for f in ["command"])).recorded == ("command",)
    r = delaytrack.simulate(s, record=[])
    assert r.recorded == () and r.data.shape == (0, 0)
    with pytest.raises(delaytrack.NotRecordedError, match=r"^t was not recorded: this run recorded nothing"):
        _ = r.t
    with pytest.raises(ValueError, match=r"^'x' is not a field"):
        r.field("x")


def test_a_run_recording_nothing_still_reports_divergence():
    # The scenario of test_divergence_is_a_typed_error.
    s = delaytrack.paper_scenario().with_(predictor_gains=((45.0, 45.0, 45.0),), duration=60.0)
    with pytest.raises(delaytrack.SimulationError) as info:
        delaytrack.simulate(s, record=[])
    with pytest.raises(delaytrack.SimulationError) as full:
        delaytrack.simulate(s)
    assert info.value.time == full.value.time


def test_summarize_is_a_batch_of_that_one_run():
    from delaytrack import _core

    s = _variants()["paper"].with_(duration=20.0)
    summary = delaytrack.summarize(s, settle_radius=0.05)
    batch = _core.run_batch(s, {"simulation.step": [s.step]}, settle_radius=0.05)
    for key, value in vars(summary).items():
        want = batch[key][0]  # type: ignore[literal-required]
        if value is None:
            assert math.isnan(want), key
        else:
            assert value == want, key
    assert summary.end_time == 20.0 and summary.diverged_at is None
    # The position error the summary reports is the recorded run's.
    r = delaytrack.simulate(s, record=["t", "pose", "reference"])
    tail = r.t >= 20.0 - summary.tail
    assert math.isclose(summary.rms_position_error, float(np.sqrt(np.mean(r.position_error()[tail] ** 2))), rel_tol=1e-9)
    with pytest.raises(delaytrack.ScenarioError, match=r"^simulation.mode: batches run the continuous loop only"):
        delaytrack.summarize(_variants()["sampled"])
