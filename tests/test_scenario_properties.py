"""Property tests of the scenario reader: whatever a document holds, the
core answers with a valid Scenario or a ScenarioError naming a key of the
document, never a crash, and a Scenario's own document reads back as itself."""

from __future__ import annotations

import copy
import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

import delaytrack
from delaytrack import ScenarioError, _core
from delaytrack.scenario import KEYS, SECTIONS

PAPER = _core.paper_document()
SECTION_NAMES = {s["name"] for s in SECTIONS}

# Any plain value a TOML document (or a careless caller) may hold.
plain = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(key=st.sampled_from(sorted(KEYS)), value=plain)
def test_any_value_under_any_key_is_taken_or_refused_by_name(key: str, value: Any) -> None:
    doc = copy.deepcopy(PAPER)
    section, _, name = key.rpartition(".")
    (doc.setdefault(section, {}) if section else doc)[name] = value
    try:
        s = delaytrack.Scenario(doc)
    except ScenarioError as e:
        # The refusal names the key set, or one the core checks with it
        # (a step that no longer divides h/n, a section the value broke).
        assert e.key in KEYS or e.key in SECTION_NAMES or e.key == "scenario", e
        assert str(e) == f"{e.key}: {e.problem}"
    else:
        assert delaytrack.Scenario(s.document()) == s


@settings(max_examples=150, deadline=None)
@given(name=st.text(min_size=1, max_size=10), value=plain)
def test_unknown_keys_and_sections_are_refused(name: str, value: Any) -> None:
    doc = copy.deepcopy(PAPER)
    if name in SECTION_NAMES or name == "name" or value is None:
        return
    doc[name] = value
    try:
        delaytrack.Scenario(doc)
    except ScenarioError as e:
        assert e.key == name or e.key.startswith(name + "."), e
    else:
        raise AssertionError(f"{name!r} was accepted")


@settings(max_examples=100, deadline=None)
@given(delay=st.floats(min_value=0.01, max_value=2.0), stages=st.integers(min_value=1, max_value=8))
def test_the_stage_delay_is_whole_steps_or_refused_by_step(delay: float, stages: int) -> None:
    # The cross-key rule, by hand: h/n must be a whole number of steps.
    s = delaytrack.paper_scenario()
    steps = delay / stages / s.step
    try:
        t = s.with_(delay=delay, stages=stages, duration=1.0)
    except ScenarioError as e:
        assert e.key in ("simulation.step", "predictor.stages", "delay.input"), e
        assert abs(steps - round(steps)) > 1e-9 * steps or round(steps) < 1
    else:
        assert math.isclose(t.stage_delay / t.step, round(steps), rel_tol=1e-9)
