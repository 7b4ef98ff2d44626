"""Scenario files: what is accepted, and every kind of refusal naming its key."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import delaytrack
from delaytrack import ScenarioError, load_scenario

PAPER_TOML = (Path(__file__).resolve().parent.parent / "scenarios" / "paper.toml").read_text()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def edit(old: str, new: str) -> str:
    assert old in PAPER_TOML, old
    return PAPER_TOML.replace(old, new, 1)


def test_paper_file_matches_the_paper(paper_path):
    s = load_scenario(paper_path)
    assert s.delay == 0.12 and s.stages == 3
    assert s.predictor_gains == ((4.0, 4.0, 4.0),)
    assert s.initial_pose == (0.7, -0.5, math.pi / 2)
    assert (s.reference.A, s.reference.B, s.reference.p) == (0.7, 0.4, math.pi / 20)
    assert s.controller_gains == (1.0, 5.0, 2.0)
    assert s.error == "paper" and s.initial == "zero"
    assert s.duration == 60.0 and s.step == 0.001
    assert s == delaytrack.paper_scenario()


def test_per_stage_gains_are_accepted(tmp_path):
    s = load_scenario(write(tmp_path, edit("gains = [4.0, 4.0, 4.0]", "gains = [[4, 4, 4], [3, 3, 3], [2, 2, 2.5]]")))
    assert s.predictor_gains[2] == (2.0, 2.0, 2.5)


BAD = [
    # (edit old, edit new, key named, words in the message)
    ('name = "paper"', 'name = "paper"\ncolour = "red"', "colour", "unknown key"),
    ("step = 0.001 ", "step = 0.001\nstpe = 1 ", "simulation.stpe", "unknown key"),
    ("input = 0.12", 'input = "0.12"', "delay.input", "must be a number"),
    ("input = 0.12", "input = nan", "delay.input", "finite"),
    ("input = 0.12", "input = inf", "delay.input", "finite"),
    ("input = 0.12", "input = 0.0", "delay.input", "> 0"),
    ("input = 0.12", "input = -0.1", "delay.input", "> 0"),
    ("stages = 3", "stages = 0", "predictor.stages", ">= 1"),
    ("stages = 3", "stages = 2.5", "predictor.stages", "integer"),
    ("step = 0.001", "step = 0.0007", "simulation.step", "does not divide"),
    ("gains = [4.0, 4.0, 4.0]", "gains = [4.0, 0.0, 4.0]", "predictor.gains", "> 0"),
    ("gains = [1.0, 5.0, 2.0]", "gains = [1.0, 5.0, -2.0]", "controller.gains", "> 0"),
    ('kind = "subpredictor"', 'kind = "smith"', "predictor.kind", "unknown value"),
    ('kind = "lemniscate"', 'kind = "spiral"', "reference.kind", "unknown value"),
    ('error = "paper"', 'error = "world"', "controller.error", "unknown value"),
    ('initial = "zero"', 'initial = "random"', "predictor.initial", "unknown value"),
    ("initial_pose = [0.7, -0.5, 1.5707963267948966]", "initial_pose = [0.7, -0.5]", "robot.initial_pose", "3 numbers"),
    ("initial_pose = [0.7, -0.5, 1.5707963267948966]", "initial_pose = [0.7, -0.5, 1, 2]", "robot.initial_pose", "3 numbers"),
    ("duration = 60.0", "duration = true", "simulation.duration", "must be a number"),
    ("[delay]\ninput = 0.12", "", "delay", "missing"),
]


@pytest.mark.parametrize("old,new,key,words", BAD)
def test_bad_values_are_refused_with_their_key(tmp_path, old, new, key, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, edit(old, new)))
    msg = str(info.value)
    assert msg.startswith(key + ":"), msg
    assert words in msg, msg
    assert info.value.key == key
    assert isinstance(info.value, ValueError)


def test_text_that_is_not_toml(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "name = \n[[["))


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "nowhere.toml")


def test_core_refuses_what_python_passes_through():
    # The core validates again: a Scenario built by hand with a bad step.
    s = delaytrack.paper_scenario()
    with pytest.raises(ScenarioError, match=r"^simulation\.step:"):
        s.with_(step=0.0007)
    with pytest.raises(ScenarioError, match=r"^simulation\.duration:"):
        s.with_(duration=60.0005)


NOISE_AND_DELAY = [
    ("[simulation]", "[noise]\nposition = -1.0\n\n[simulation]", "noise.position", ">= 0"),
    ("[simulation]", "[noise]\nheading = nan\n\n[simulation]", "noise.heading", "finite"),
    ("[simulation]", "[noise]\nseed = 1.5\n\n[simulation]", "noise.seed", "integer"),
    ("[simulation]", "[noise]\nsigma = 1\n\n[simulation]", "noise.sigma", "unknown key"),
    ("input = 0.12", "input = 0.12\nactual = -0.1", "delay.actual", ">= 0"),
    ("input = 0.12", "input = 0.12\nactual = 0.1305", "delay.actual", "whole number"),
    ('kind = "subpredictor"', 'kind = "open-loop"', "predictor.stages", "only the sub-predictor chain"),
]


@pytest.mark.parametrize("old,new,key,words", NOISE_AND_DELAY)
def test_noise_and_actual_delay_are_checked(tmp_path, old, new, key, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, edit(old, new)))
    assert str(info.value).startswith(key + ":") and words in str(info.value), str(info.value)


def test_noise_and_actual_delay_are_read(tmp_path):
    text = edit("input = 0.12", "input = 0.12\nactual = 0.132").replace(
        "[simulation]", "[noise]\nposition = 0.001\nheading = 0.005\nseed = 7\n\n[simulation]"
    )
    s = load_scenario(write(tmp_path, text))
    assert s.actual_delay == 0.132 and s.plant_delay == 0.132
    assert s.noise == delaytrack.scenario.Noise(position=0.001, heading=0.005, seed=7)
    # The core sees them: a noisy run differs from the exact one.
    a = delaytrack.simulate(s.with_(duration=2.0))
    b = delaytrack.simulate(s.with_(duration=2.0, noise=None))
    assert not (a.pose == b.pose).all()


def test_plant_received_truncates_then_clamps():
    # By hand: 0.123 / 0.05 = 2.46 truncates to 2 (0.1); -2.46 to -2.
    from delaytrack.scenario import WAFFLE_PI, Plant

    assert Plant(command_resolution=0.05).received(0.123, -0.123) == (0.1, -0.1)
    assert Plant().received(0.123, -7.0) == (0.123, -7.0)
    assert Plant(max_linear_speed=0.2, max_angular_speed=1.0).received(-0.5, 1.5) == (-0.2, 1.0)
    # The Waffle Pi: int32(100 u) / 100, then 0.26 m/s and 1.82 rad/s.
    assert WAFFLE_PI.received(0.2599, 1.8299) == (0.25, 1.82)
    assert WAFFLE_PI.received(0.3, -2.0) == (0.26, -1.82)


# --- Scenario objects: with_ and direct construction follow the file's rules ---


@pytest.mark.parametrize(
    "changes,key,words",
    [
        ({"reference": "x"}, "reference", "must be a Lemniscate"),
        ({"stages": True}, "predictor.stages", "integer"),
        ({"stages": 2.0}, "predictor.stages", "integer"),
        ({"predictor_gains": (4, 4)}, "predictor.gains", "3 numbers"),
        ({"predictor_gains": ((4, 4, 4), (4, 4, 4))}, "predictor.gains", "one per stage (3)"),
        ({"predictor": "none", "stages": 3}, "predictor.stages", "only the sub-predictor chain"),
        ({"initial_pose": "origin"}, "robot.initial_pose", "must be a list"),
        ({"noise": 0.001}, "noise", "must be a Noise"),
        ({"plant": None}, "plant", "must be a Plant"),
        ({"delay": None}, "delay.input", "is missing"),
        ({"delay": "0.12"}, "delay.input", "must be a number"),
        ({"mode": "fast"}, "simulation.mode", "unknown value"),
        ({"stagez": 3}, "stagez", "unknown field"),
    ],
)
def test_with_refuses_what_a_file_refuses(changes, key, words):
    with pytest.raises(ScenarioError) as info:
        delaytrack.paper_scenario().with_(**changes)
    assert str(info.value).startswith(key + ":") and words in str(info.value), str(info.value)
    assert info.value.key == key


def test_with_takes_a_bare_gain_triple_and_gives_tuples():
    s = delaytrack.paper_scenario().with_(predictor_gains=(5, 5, 5), initial_pose=[0.0, 0.0, 0.0])
    assert s.predictor_gains == ((5.0, 5.0, 5.0),) and s.initial_pose == (0.0, 0.0, 0.0)
    assert isinstance(s.predictor_gains[0][0], float)


def test_with_no_predictor_agrees_with_the_file(tmp_path):
    # A file that names a kind without stages gets stages = 1; so does
    # with_ when only the kind changes (the chain's 3 does not carry over).
    s = delaytrack.paper_scenario().with_(predictor="none")
    f = load_scenario(write(tmp_path, edit('kind = "subpredictor"\nstages = 3\n', 'kind = "none"\n')))
    assert s.stages == f.stages == 1 and s.predictor == f.predictor == "none"


def test_a_scenario_built_directly_is_validated():
    from delaytrack.scenario import Lemniscate, Scenario

    good = dict(
        name="hand",
        initial_pose=(0.7, -0.5, 1.0),
        delay=0.12,
        reference=Lemniscate(),
        predictor="subpredictor",
        stages=3,
        predictor_gains=[4, 4, 4],
        initial="zero",
        controller_gains=[1, 5, 2],
        error="paper",
        duration=2.0,
        step=0.001,
    )
    s = Scenario(**good)
    assert s.predictor_gains == ((4.0, 4.0, 4.0),) and s.controller_gains == (1.0, 5.0, 2.0)
    with pytest.raises(ScenarioError, match=r"^simulation\.step:"):
        Scenario(**{**good, "step": 0.0007})
    with pytest.raises(ScenarioError, match=r"^predictor\.stages:"):
        Scenario(**{**good, "predictor": "none"})
    with pytest.raises(ScenarioError, match=r"^controller\.gains:"):
        Scenario(**{**good, "controller_gains": (1, 5, -2)})


def test_docs_key_table_is_the_schema():
    # docs/scenario.md is generated from the core's schema; regenerate with
    # `make scenario-keys` when a key changes.
    from delaytrack.scenario import key_page

    page = (Path(__file__).resolve().parent.parent / "docs" / "scenario.md").read_text(encoding="utf-8")
    assert page == key_page(), "docs/scenario.md is stale: make scenario-keys"


def test_every_key_of_the_schema_is_read_from_a_file(tmp_path):
    # Each key the schema lists is accepted in a file (a value of its kind),
    # and a key it does not list is refused, naming the keys it knows.
    from delaytrack.scenario import KEYS

    for key, spec in KEYS.items():
        if key == "name" or not spec["required"] or spec["only"] is not None:
            continue
        section, name = key.split(".")
        assert f"[{section}]" in PAPER_TOML and f"\n{name} = " in PAPER_TOML, key
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, edit("[plant]" if "[plant]" in PAPER_TOML else "[simulation]", "[simulation]\nspeed = 1\n")))
    assert "unknown key" in info.value.problem and "duration" in info.value.problem


def test_section_objects_hold_exactly_their_sections_keys():
    # Lemniscate, Noise and Plant stand for [reference], [noise] and [plant]:
    # their fields are those sections' keys in the schema, no more, no fewer.
    import dataclasses

    from delaytrack.scenario import KEYS, Circle, Lemniscate, Noise, Plant

    def keys_of(section: str, kind: str | None = None) -> set[str]:
        # The section's keys that belong to this kind (or to every kind).
        return {
            k.split(".", 1)[1]
            for k, spec in KEYS.items()
            if k.startswith(section + ".") and (spec["only"] is None or spec["only"] == ["reference.kind", kind])
        }

    for cls, section, kind in (
        (Lemniscate, "reference", "lemniscate"),
        (Circle, "reference", "circle"),
        (Noise, "noise", None),
        (Plant, "plant", None),
    ):
        names = {f.name for f in dataclasses.fields(cls)}
        assert names == keys_of(section, kind), cls
    # Their defaults are the schema's where it has one.
    plant = delaytrack.paper_scenario().plant
    assert plant == Plant() and plant.wheel_radius == 0.033


def test_a_scenario_is_validated_once_and_taken_as_it_is():
    # The core's validated value is what simulate, the Tracker and the batch
    # runner take: a delaytrack.Scenario is one.
    from delaytrack import _core

    s = delaytrack.paper_scenario().with_(duration=1.0)
    assert isinstance(s, _core.Scenario)
    out = _core.simulate(s, ["t"])
    assert out["table"][-1, 0] == 1.0
    assert _core.Tracker(s, 0.01).stages == 3
    # A document round-trips: the core's normalised document makes the same scenario.
    assert delaytrack.Scenario(s.document()) == s


def test_scenario_error_is_one_class_with_key_and_problem():
    from delaytrack import _core

    err = _core.scenario_error("simulation.step", "must be > 0")
    assert isinstance(err, ScenarioError) and isinstance(err, ValueError)
    assert (err.key, err.problem, str(err)) == ("simulation.step", "must be > 0", "simulation.step: must be > 0")
    import pickle

    again = pickle.loads(pickle.dumps(err))
    assert (again.key, again.problem) == (err.key, err.problem)


def test_documents_nested_too_deep_are_refused_by_name():
    deep: object = 1.0
    for _ in range(2000):
        deep = [deep]
    with pytest.raises(ScenarioError) as info:
        delaytrack.paper_scenario().with_(initial_pose=deep)
    assert info.value.key == "robot.initial_pose" and "levels deep" in info.value.problem


# --- the circle: a reference kind with keys of its own ---


def test_a_circle_file_is_read_and_tracked(repo_root):
    from delaytrack.scenario import Circle

    s = load_scenario(repo_root / "scenarios" / "circle.toml")
    assert s.reference == Circle(center=(0.0, 0.0), radius=0.5, rate=0.2, phase=0.0)
    r = delaytrack.simulate(s.with_(duration=40.0))
    # The desired point by hand, (R cos(rate t), R sin(rate t)) at t = 10 s.
    i = 10_000
    assert abs(r.reference[i, 0] - 0.5 * math.cos(2.0)) < 1e-12 and abs(r.reference[i, 1] - 0.5 * math.sin(2.0)) < 1e-12
    # The chain tracks it through h = 0.12 s: the position error over the
    # last 10 s of 40 s is below a millimetre (measured: 0.30 mm RMS, and
    # 0.07 mm at t = 40 s, the file's "within 0.1 mm after 40 s").
    err = np.hypot(r.pose[-10_000:, 0] - r.reference[-10_000:, 0], r.pose[-10_000:, 1] - r.reference[-10_000:, 1])
    assert np.sqrt(np.mean(err**2)) < 1e-3


@pytest.mark.parametrize(
    "edit_from,edit_to,key,words",
    [
        ("radius = 0.5 ", "radius = 0.0 ", "reference.radius", "> 0"),
        ("rate = 0.2 ", "rate = 0.0 ", "reference.rate", "other than 0"),
        ("center = [0.0, 0.0] ", "center = [0.0] ", "reference.center", "2 numbers"),
        ("radius = 0.5 ", "radius = 0.5\nA = 0.7 ", "reference.A", 'applies only with reference.kind = "lemniscate"'),
        ("radius = 0.5 ", "", "reference.radius", "is missing"),
    ],
)
def test_circle_keys_are_checked_by_name(tmp_path, repo_root, edit_from, edit_to, key, words):
    text = (repo_root / "scenarios" / "circle.toml").read_text(encoding="utf-8")
    assert edit_from in text
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text.replace(edit_from, edit_to, 1)))
    assert info.value.key == key and words in info.value.problem, str(info.value)


def test_with_switches_the_reference_kind():
    from delaytrack.scenario import Circle

    s = delaytrack.paper_scenario().with_(reference=Circle(radius=0.7, rate=-0.15), duration=2.0)
    assert s.reference.kind == "circle" and s.get("reference.A") is None
    # The tracker's reference is the same circle, clockwise at 0.15 rad/s.
    tr = delaytrack.Tracker(s, 0.01)
    x, y, th = tr.reference(1.0)
    assert abs(x - 0.7 * math.cos(-0.15)) < 1e-12 and abs(y - 0.7 * math.sin(-0.15)) < 1e-12
    assert abs(th - (-0.15 - math.pi / 2)) < 1e-12
