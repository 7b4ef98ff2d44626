"""Work bounded as a product: a scenario whose chain would compute more than
MAX_STAGE_STEPS stage-steps (predictor.stages × simulation.duration /
simulation.step) or store more than MAX_STAGE_HISTORY (predictor.stages ×
delay.input / simulation.step), or a recorded run of more than
MAX_RECORDED_VALUES numbers (rows × columns), is refused by name at once;
the constants are in crates/delaytrack-core/src/scenario.rs. Python values
nested deeper than 16 are a ScenarioError, not a RecursionError."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import delaytrack
from delaytrack.platoon import load_platoon

ROOT = Path(__file__).resolve().parent.parent
MAX_STAGE_STEPS = 1e9
MAX_STAGE_HISTORY = 1e6
EXE = [sys.executable, "-m", "delaytrack.cli"]


def refused(**fields) -> delaytrack.ScenarioError:
    start = time.perf_counter()
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.paper_scenario().with_(**fields)
    assert time.perf_counter() - start < 0.5
    assert "\n" not in str(info.value)
    return info.value


def test_a_million_stages_at_a_tenth_of_a_microsecond_is_refused_naming_both_keys():
    e = refused(stages=1_000_000, step=1e-7)
    assert e.key == "predictor.stages"
    assert "simulation.step" in e.problem and "1e9" in e.problem, e


def test_the_stored_past_is_bounded_too():
    # 1000 stages of 12 steps: 1e6 stage-steps of work over 0.01 s, within
    # the run's budget, but 1.2e7 of stored past.
    e = refused(stages=1000, step=1e-5, duration=0.01)
    assert e.key == "predictor.stages" and "to store" in e.problem and "1e6" in e.problem, e
    # Just inside: 80 stages of 150 steps keep 9.6e5.
    delaytrack.paper_scenario().with_(stages=80, step=1e-5, duration=0.01)


def test_a_run_too_long_to_record_is_refused_at_once_and_still_valid():
    # 2e7 rows of 27 numbers: 5.4e8, above MAX_RECORDED_VALUES = 4e8; a
    # sweep can still summarise it, so the scenario itself is valid.
    s = delaytrack.paper_scenario().with_(duration=20000.0)
    start = time.perf_counter()
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.simulate(s)
    assert time.perf_counter() - start < 0.5
    assert info.value.key == "simulation.duration" and "rows to record" in info.value.problem


def test_every_shipped_scenario_is_well_inside_the_budgets():
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        if path.name.startswith(("sweep", "node")):
            continue  # a sweep spec, the node's options (node --config): not scenarios
        # A platoon file: each of its robots' scenarios.
        robots = load_platoon(path).scenarios if path.name.startswith("platoon") else [delaytrack.load_scenario(path)]
        for s in robots:
            assert s.stages * s.duration / s.step < MAX_STAGE_STEPS / 1000, (path, s.name)
            assert s.stages * s.delay / s.step < MAX_STAGE_HISTORY / 1000, (path, s.name)


def test_the_command_line_refuses_it_in_one_line(tmp_path, paper_path):
    bad = tmp_path / "big.toml"
    bad.write_text(paper_path.read_text().replace("stages = 3", "stages = 1000000").replace("step = 0.001 ", "step = 1e-7 "))
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{ROOT}/dds/loopback.xml")
    start = time.perf_counter()
    p = subprocess.run([*EXE, "simulate", str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 2, p.stderr[-2000:]
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "predictor.stages" in lines[0] and "simulation.step" in lines[0], p.stderr[-2000:]
    assert time.perf_counter() - start < 20


def nested(depth: int, leaf: object = 0.7) -> object:
    value = leaf
    for _ in range(depth):
        value = [value]
    return value


@pytest.mark.parametrize("depth", [17, 2_000, 100_000])
def test_lists_nested_too_deep_are_a_scenario_error(depth):
    doc = delaytrack.paper_scenario().document()
    doc["reference"]["A"] = nested(depth)
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.Scenario(doc)
    assert info.value.key == "reference.A" and "16 levels" in info.value.problem


def test_dicts_nested_too_deep_and_a_list_holding_itself_are_a_scenario_error():
    doc = delaytrack.paper_scenario().document()
    deep: dict = {}
    inner = deep
    for _ in range(5_000):
        inner["x"] = {}
        inner = inner["x"]
    doc["plant"] = deep
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.Scenario(doc)
    assert "16 levels" in info.value.problem
    loop: list = []
    loop.append(loop)
    doc = delaytrack.paper_scenario().document()
    doc["robot"]["initial_pose"] = loop
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.Scenario(doc)
    assert info.value.key == "robot.initial_pose"


def test_sixteen_levels_still_read_and_are_refused_by_type_only():
    # Within the limit, the schema speaks: a list where a number goes.
    doc = delaytrack.paper_scenario().document()
    doc["reference"]["A"] = nested(13)
    with pytest.raises(delaytrack.ScenarioError) as info:
        delaytrack.Scenario(doc)
    assert info.value.key == "reference.A" and "16 levels" not in info.value.problem
