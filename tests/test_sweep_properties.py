"""Property tests of the sweep spec reader (delaytrack.sweep): whatever a spec
document holds, as a dict or as TOML text, the answer is a valid SweepSpec or
one ScenarioError on one line (exit status 2 from ``delaytrack sweep``), never
another exception, each within a second.

``make test`` runs a bounded number of examples; DELAYTRACK_FUZZ_EXAMPLES
sets the number (``make fuzz`` sets it large)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

from delaytrack import ScenarioError, cli
from delaytrack.scenario import KEYS
from delaytrack.sweep import MAX_RUNS, SUMMARY_KEYS, SweepSpec, load_spec, parse_spec
from fuzzing import examples, plain

FUZZ = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large]}
SWEEPABLE = sorted(k for k, v in KEYS.items() if v["sweep"])
LIMIT_S = 1.0  # each document is answered within this

# Values near the ones a spec holds: small steps and delays, stages, gains, the string choices.
number = (
    st.sampled_from([0.01, 0.02, 0.03, 0.04, 0.06, 0.12, 1.0, 2.0, 3.0, 0.0, -1.0, 1e308, 1e-300])
    | st.floats(min_value=-10, max_value=10)
    | st.integers(-3, 8)
)
near = (
    number
    | st.lists(number, min_size=3, max_size=3)
    | st.sampled_from(["paper", "robot-frame", "exact", "zero", "fixed", "x", "", "\n"])
    | st.sampled_from([2**63, -(2**63) - 1, 2**64, 10**400])
)
value = near | plain
grid_values = st.lists(value, max_size=4) | value
rule = (
    grid_values
    | st.fixed_dictionaries({"choices": st.lists(value, max_size=4)})
    | st.fixed_dictionaries({"low": value, "high": value})
    | st.dictionaries(st.sampled_from(["low", "high", "choices", "step"]), value, max_size=3)
)
parameter_key = st.sampled_from(SWEEPABLE) | st.text(max_size=10) | st.sampled_from(["name", "reference.points", "a\nb"])
parameters = st.dictionaries(parameter_key, rule, max_size=4) | plain
# A base of short runs that the rest of a document varies.
FAST = {"simulation.step": [0.01], "simulation.duration": [3.0]}
top = {
    "scenario": st.just("paper") | st.text(max_size=12) | plain,
    "mode": st.sampled_from(["grid", "random"]) | plain,
    "samples": st.integers(-2, 40) | st.sampled_from([0, MAX_RUNS, MAX_RUNS + 1, 2**63, 2**64 + 1]) | plain,
    "seed": st.integers(-2, 2**64) | plain,
    "chunk": st.integers(-1, 100) | st.sampled_from([2**63, 2**70]) | plain,
    "summary": st.dictionaries(st.sampled_from(sorted(SUMMARY_KEYS)) | st.text(max_size=6), value, max_size=3) | plain,
    "parameters": parameters,
}


@st.composite
def documents(draw: st.DrawFn) -> dict[str, Any]:
    """A spec document: some of the spec's keys (with near or arbitrary values), now and then an unknown one."""
    doc = {k: draw(s) for k, s in top.items() if draw(st.booleans())}
    if draw(st.booleans()) and isinstance(doc.get("parameters"), dict):
        doc["parameters"] = {**FAST, **doc["parameters"]}  # mostly valid runs, then what the draw changed
    if draw(st.integers(0, 9)) == 9:
        doc[draw(st.text(max_size=8))] = draw(plain)
    if doc.get("mode") == "random" and draw(st.booleans()):
        doc["samples"] = draw(st.integers(1, 40))  # keep a valid random sample's work small
    return doc


# Values a valid run may take, by kind (the paper scenario's step is 1 ms; FAST sets 10 ms).
GOOD = {
    "int": st.integers(1, 3),
    "float": st.sampled_from([0.06, 0.12, 0.24]),
    "triple": st.lists(st.floats(0.5, 8.0), min_size=3, max_size=3),
    "str": st.sampled_from(["paper", "robot-frame"]),
}
GOOD_KEYS = ["predictor.stages", "delay.input", "controller.gains", "predictor.gains", "noise.seed", "controller.error"]


@st.composite
def near_valid(draw: st.DrawFn) -> dict[str, Any]:
    """A valid spec of short runs (grid or random), then now and then one entry replaced by any value."""
    keys = draw(st.lists(st.sampled_from(GOOD_KEYS), min_size=1, max_size=3, unique=True))
    mode = draw(st.sampled_from(["grid", "random"]))
    params: dict[str, Any] = {}
    for key in keys:
        good = GOOD[str(KEYS[key]["kind"])]
        if mode == "grid" or draw(st.booleans()):
            params[key] = draw(st.lists(good, min_size=1, max_size=3))
        elif KEYS[key]["kind"] in ("int", "float") and draw(st.booleans()):
            params[key] = {"choices": draw(st.lists(good, min_size=1, max_size=3))}
        else:
            lo, hi = sorted(draw(st.lists(good, min_size=2, max_size=2)))
            params[key] = {"low": lo, "high": hi}
    doc: dict[str, Any] = {"scenario": "paper", "mode": mode, "chunk": draw(st.integers(1, 8)), "parameters": {**params, **FAST}}
    if mode == "random":
        doc.update(samples=draw(st.integers(1, 20)), seed=draw(st.integers(0, 2**64 - 1)))
    if draw(st.booleans()):
        where = doc["parameters"] if draw(st.booleans()) else doc
        where[draw(st.sampled_from(sorted(where)))] = draw(value)
    return doc


def tally(what: str) -> None:
    """Counts an outcome in a hypothesis test (pytest --hypothesis-show-statistics shows the shares)."""
    if currently_in_test_context():
        event(what)


def check(doc: Any, root: Path) -> SweepSpec | ScenarioError:
    """parse_spec's answer: a SweepSpec, or its typed error on one printable line; within LIMIT_S."""
    t0 = time.perf_counter()
    try:
        spec = parse_spec(doc, root=root)
    except ScenarioError as e:
        answer: SweepSpec | ScenarioError = e
        text = str(e)
        assert text.isprintable() and text == f"{e.key}: {e.problem}", text
        assert len(text) < 2000, text
        tally(f"refused at {e.key.split('.')[0][:12]!r}")
    else:
        answer = spec
        tally("a valid spec")
        assert 1 <= len(spec.runs) <= MAX_RUNS
        assert sum(len(c) for c in spec.chunks()) == len(spec.runs)
        assert all(set(r) == set(spec.keys) for r in spec.runs)
    elapsed = time.perf_counter() - t0
    assert elapsed < LIMIT_S, f"{elapsed:.2f} s for {doc!r}"
    return answer


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("specs")


@settings(max_examples=examples(300), **FUZZ)
@given(doc=documents() | near_valid())
def test_any_spec_document_gives_a_spec_or_one_typed_error(root: Path, doc: dict[str, Any]) -> None:
    answer = check(doc, root)
    if isinstance(answer, SweepSpec):
        again = parse_spec(doc, root=root)
        assert again.digest == answer.digest and again.runs == answer.runs


@settings(max_examples=examples(100), **FUZZ)
@given(doc=plain)
def test_any_value_as_a_whole_document(root: Path, doc: Any) -> None:
    assert isinstance(check(doc, root), ScenarioError) or isinstance(doc, dict)


# --- TOML text ------------------------------------------------------------------------


def toml_value(v: Any) -> str:
    """A value as inline TOML (None, which TOML lacks, as an empty table)."""
    if v is None:
        return "{}"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_text(doc: dict[str, Any]) -> str:
    """A document as TOML: its top-level values, then its tables."""
    lines = [f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(str(k))}]")
            lines += [f"{json.dumps(str(kk))} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


VALID = toml_text({"scenario": "paper", "mode": "random", "samples": 4, "seed": 3, "chunk": 2, "parameters": {
    "predictor.stages": {"low": 1, "high": 3}, "controller.gains": {"low": [1.0, 4.0, 2.0], "high": [2.0, 6.0, 3.0]},
    "delay.input": {"choices": [0.06, 0.12]}, **FAST}})  # fmt: skip


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    """The valid spec's bytes with a few deleted, inserted or replaced."""
    data = bytearray(VALID.encode())
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(data)))
        op = draw(st.sampled_from(["delete", "insert", "replace"]))
        chunk = draw(st.binary(min_size=1, max_size=4) | st.sampled_from([b"[", b"]", b"=", b'"', b"\n", b"{", b"0" * 30, b"\xef\xbb\xbf"]))
        if op == "delete":
            del data[i : i + len(chunk)]
        elif op == "insert":
            data[i:i] = chunk
        else:
            data[i : i + len(chunk)] = chunk
    return bytes(data)


texts = st.builds(lambda d: toml_text(d).encode(), documents() | near_valid()) | mutated() | st.text(max_size=200).map(str.encode)


def check_file(data: bytes, root: Path) -> None:
    """load_spec answers the file with a spec or its typed error; the command with exit 2 and one line."""
    path = root / "spec.toml"
    path.write_bytes(data)
    t0 = time.perf_counter()
    try:
        load_spec(path)
    except ScenarioError as e:
        assert str(e).isprintable(), str(e)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = cli.main(["sweep", str(path), "--out", str(root / "never.parquet"), "--quiet"])
        lines = err.getvalue().splitlines()
        assert rc == 2 and len(lines) == 1 and lines[0].startswith("delaytrack: error: "), (rc, err.getvalue())
        assert not (root / "never.parquet").exists()
    elapsed = time.perf_counter() - t0
    assert elapsed < LIMIT_S * 2, f"{elapsed:.2f} s (read and refused twice) for {data!r}"


@settings(max_examples=examples(200), **FUZZ)
@given(data=texts)
def test_any_spec_file_gives_a_spec_or_one_line_and_exit_2(root: Path, data: bytes) -> None:
    check_file(data, root)


def test_the_valid_text_is_a_spec(root: Path) -> None:
    # The mutations start from a spec that is valid, so they probe near a real one.
    (root / "valid.toml").write_text(VALID)
    spec = load_spec(root / "valid.toml")
    assert len(spec.runs) == 4 and len(spec.chunks()) == 2


@pytest.mark.parametrize(
    "doc, key",
    [
        ({"mode": "random", "samples": 10**12, "parameters": {"predictor.stages": [2]}}, "samples"),
        ({"mode": "random", "samples": MAX_RUNS + 1, "parameters": {"predictor.stages": [2]}}, "samples"),
        ({"parameters": {f"noise.{k}": list(range(1, 200)) for k in ("seed", "position", "heading")}}, "parameters"),
        ({"parameters": {"noise.seed": [2**64]}}, "parameters.noise.seed"),
        ({"parameters": {"delay.input": [10**400]}}, "parameters.delay.input"),
        ({"mode": "random", "samples": 2, "parameters": {"noise.seed": {"low": -(2**70), "high": 0}}}, "parameters.noise.seed.low"),
        ({"mode": "random", "samples": 2, "parameters": {"delay.actual": {"low": -1e308, "high": 1e308}}}, "parameters.delay.actual.high"),
        ({"scenario": "a\x00b", "parameters": {"noise.seed": [1]}}, "scenario"),
        ({"scenario": "x" * 5000, "parameters": {"noise.seed": [1]}}, "scenario"),
        ({"scenario": "", "parameters": {"noise.seed": [1]}}, "scenario"),
        ({"parameters": {"a\nb": [1]}}, "parameters.a\\nb"),
        ({"mode": ["grid"], "parameters": {"noise.seed": [1]}}, "mode"),
        ({"parameters": {3: [1]}}, "parameters.3"),
    ],
)
def test_hostile_documents_found_by_the_fuzzer(root: Path, doc: dict[str, Any], key: str) -> None:
    # Each of these ended in another exception (OverflowError, ValueError,
    # MemoryError, a grid of 7.8 million runs) or a message on two lines.
    answer = check(doc, root)
    assert isinstance(answer, ScenarioError) and answer.key == key, answer


def test_a_whole_document_that_is_not_a_table(root: Path) -> None:
    for doc in ([], "spec", 3, None):
        answer = check(doc, root)
        assert isinstance(answer, ScenarioError) and answer.key == "spec"
