"""Property tests of the scenario reader: whatever a document or a file
holds, the answer is a valid Scenario or a ScenarioError naming a key of the
document (or the file), never another exception and never more than 1 s, and
a Scenario's own document reads back as itself. The nesting the file reader
counts on the text is the nesting the TOML parser finds."""

from __future__ import annotations

import atexit
import copy
import json
import math
import random
import shutil
import tempfile
import time
import tomllib
import unicodedata
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

import delaytrack
from delaytrack import ScenarioError, _core
from delaytrack.scenario import KEYS, SECTIONS
from delaytrack.textfile import MAX_DEPTH, InputFileError, check_depth
from fuzzing import examples as fuzz_examples
from fuzzing import plain


def examples(default: int) -> settings:
    """Bounded under `make test`, minutes under `make fuzz` (:func:`fuzzing.examples`)."""
    return settings(max_examples=fuzz_examples(default), deadline=None, suppress_health_check=[HealthCheck.too_slow])


PAPER = _core.paper_document()
SECTION_NAMES = {s["name"] for s in SECTIONS}


@examples(300)
@given(key=st.sampled_from(sorted(KEYS)), value=plain)
def test_any_value_under_any_key_is_taken_or_refused_by_name(key: str, value: Any) -> None:
    doc = copy.deepcopy(PAPER)
    section, _, name = key.rpartition(".")
    (doc.setdefault(section, {}) if section else doc)[name] = value
    try:
        s = delaytrack.Scenario(doc)
    except ScenarioError as e:
        # The refusal names the key set, or one the core checks with it
        # (a step that no longer divides h/n, a section the value broke),
        # or a place inside the value (an integer beyond 64 bits in a table).
        assert e.key in KEYS or e.key in SECTION_NAMES or e.key == "scenario" or e.key.startswith(key + "."), e
        assert str(e) == f"{e.key}: {e.problem}"
    else:
        assert delaytrack.Scenario(s.document()) == s


@example(name="a\nb", value=1)  # once named raw: a message over two lines
@examples(150)
@given(name=st.text(min_size=1, max_size=10), value=plain)
def test_unknown_keys_and_sections_are_refused(name: str, value: Any) -> None:
    doc = copy.deepcopy(PAPER)
    if name in SECTION_NAMES or name == "name" or value is None:
        return
    doc[name] = value
    try:
        delaytrack.Scenario(doc)
    except ScenarioError as e:
        if any(unicodedata.category(c) == "Cc" for c in name):
            # Control characters are shown escaped: the key stays one line.
            assert not any(unicodedata.category(c) == "Cc" for c in e.key) and str(e) == f"{e.key}: {e.problem}", e
        else:
            assert e.key == name or e.key.startswith(name + "."), e
    else:
        raise AssertionError(f"{name!r} was accepted")


@examples(100)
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


# --- whole documents and TOML text: a Scenario or a ScenarioError, within 1 s ---------------

PAPER_TEXT = (Path(__file__).resolve().parent.parent / "scenarios" / "paper.toml").read_text()
SCRATCH = Path(tempfile.mkdtemp(prefix="delaytrack-fuzz-"))  # one file, rewritten by each example
atexit.register(shutil.rmtree, SCRATCH, True)

awkward_floats = st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e-9, 1e-7, 0.001, 0.12, 1.0, 60.0, 1e6, 1e12, 1e308, -1e308, -1.0])
numbers = (
    st.floats(allow_nan=True, allow_infinity=True)
    | awkward_floats
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.integers(min_value=-3, max_value=10**7)
)
series = st.lists(numbers, max_size=40) | st.lists(st.floats(min_value=-10, max_value=10), min_size=2, max_size=40).map(sorted)


def value_for(key: str) -> st.SearchStrategy[Any]:
    """Values for one schema key: of its own type (edges included), of
    another type, or nested junk."""
    spec = KEYS[key]
    kind = spec["kind"]
    own: st.SearchStrategy[Any]
    if spec["choices"]:
        own = st.sampled_from(spec["choices"]) | st.text(max_size=12)
    elif kind == "float":
        own = numbers
    elif kind == "int":
        own = st.integers(min_value=-(2**65), max_value=2**65) | st.integers(min_value=0, max_value=10**7) | awkward_floats
    elif kind == "bool":
        own = st.booleans()
    elif kind == "str":
        own = st.text(max_size=20) | st.sampled_from(["", ".", "/", "/dev/null", "scenarios/s_curve.csv", "\x00"])
    elif kind == "triple":
        own = st.lists(numbers, min_size=2, max_size=4) | st.lists(st.lists(numbers, min_size=3, max_size=3), max_size=30)
    elif kind == "series":
        own = series
    else:  # points
        own = st.lists(st.lists(numbers, min_size=2, max_size=2), max_size=30) | st.lists(numbers, max_size=6)
    return own | plain


@st.composite
def documents(draw: st.DrawFn) -> dict[str, Any]:
    """A scenario document: the paper's (or nothing) with keys of the real
    schema set to random values, sections dropped or replaced by junk."""
    doc: dict[str, Any] = copy.deepcopy(PAPER) if draw(st.booleans()) else {}
    for key in draw(st.lists(st.sampled_from(sorted(KEYS)), max_size=10)):
        section, _, name = key.rpartition(".")
        table = doc.setdefault(section, {}) if section else doc
        if isinstance(table, dict):
            table[name] = draw(value_for(key))
    for name in draw(st.lists(st.sampled_from(sorted(SECTION_NAMES)), max_size=2)):
        if draw(st.booleans()):
            doc.pop(name, None)
        else:
            doc[name] = draw(plain)
    return doc


def answers(build: Callable[[], Any]) -> Any:
    """``build()``'s Scenario or ScenarioError, within 1 s (a second try
    when the first was slower: a loaded machine, not a hang, passes it)."""
    for attempt in (1, 2):
        t0 = time.perf_counter()
        try:
            out = build()
        except ScenarioError as e:
            out = e
        elapsed = time.perf_counter() - t0
        if elapsed < 1.0:
            break
        assert attempt == 1, f"{elapsed:.2f} s"
    assert isinstance(out, (delaytrack.Scenario, ScenarioError)), out
    if isinstance(out, ScenarioError):
        assert str(out) == f"{out.key}: {out.problem}" and "\n" not in out.key, out
    else:
        assert delaytrack.Scenario(out.document()) == out
    return out


@examples(200)
@given(doc=documents())
def test_any_document_is_a_scenario_or_a_scenario_error(doc: dict[str, Any]) -> None:
    out = answers(lambda: delaytrack.Scenario(doc))
    event("a Scenario" if isinstance(out, delaytrack.Scenario) else "a ScenarioError")


@example(stages=1_000_000, step=1e-7, duration=1.0, delay=0.1)  # once valid: 10^13 stage-steps
@examples(200)
@given(
    stages=st.integers(min_value=1, max_value=10**9),
    step=st.floats(min_value=1e-12, max_value=1.0),
    duration=st.floats(min_value=1e-6, max_value=1e12),
    delay=st.floats(min_value=1e-9, max_value=1e6),
)
def test_big_work_is_refused_not_started(stages: int, step: float, duration: float, delay: float) -> None:
    # Products of stages and steps: validated (not allocated) within 1 s.
    doc = copy.deepcopy(PAPER)
    doc["predictor"]["stages"] = stages
    doc["predictor"].pop("gains", None)
    doc["predictor"]["gains"] = [4.0, 4.0, 4.0]
    doc["simulation"].update(step=step, duration=duration)
    doc["delay"]["input"] = delay
    out = answers(lambda: delaytrack.Scenario(doc))
    if isinstance(out, delaytrack.Scenario):
        # The core's work budget (MAX_STAGE_STEPS in crates/delaytrack-core/src/scenario.rs).
        assert stages * duration / step <= getattr(_core, "MAX_STAGE_STEPS", 1e9) * (1 + 1e-9)


# TOML text: the paper's file cut, spliced and sprinkled with what matters to a parser.
SNIPPETS = st.sampled_from(
    ["[", "]", "{", "}", "=", ".", ",", '"', "'", '"""', "'''", "#", "\n", "\\", "[[", "]]", "a.b.c", "nan", "inf", "-inf"]
    + ["1e308", "1e-320", "-0", "0x7fffffffffffffff", "9" * 30, "9" * 5000, "\ufeff", "\x00", "\x7f", "é", "1979-05-27", "true"]
    + ["[" * 200, "{a=" * 40, "a." * 300 + "a = 1\n", "[reference]\n", 'kind = "file"\npath = "/"\n', "stages = 1000000\n"]
)


@st.composite
def mutated_text(draw: st.DrawFn) -> str:
    text = PAPER_TEXT
    for _ in range(draw(st.integers(min_value=1, max_value=6))):
        i = draw(st.integers(min_value=0, max_value=len(text)))
        j = draw(st.integers(min_value=i, max_value=min(len(text), i + 40)))
        op = draw(st.sampled_from(["insert", "delete", "replace", "duplicate"]))
        if op == "insert":
            text = text[:i] + draw(SNIPPETS | st.text(max_size=6)) + text[i:]
        elif op == "delete":
            text = text[:i] + text[j:]
        elif op == "replace":
            text = text[:i] + draw(SNIPPETS) + text[j:]
        else:
            text = text[:j] + text[i:j] * draw(st.integers(min_value=1, max_value=50)) + text[j:]
    return text


def load_text(data: bytes) -> Any:
    path = SCRATCH / "fuzz.toml"
    path.write_bytes(data)
    out = answers(lambda: delaytrack.load_scenario(path))
    by = "the reader" if isinstance(out, InputFileError) else "the core"
    event("a Scenario" if isinstance(out, delaytrack.Scenario) else f"refused by {by}")
    return out


@examples(200)
@given(text=mutated_text())
def test_mutated_scenario_files_are_a_scenario_or_a_scenario_error(text: str) -> None:
    load_text(text.encode("utf-8", "surrogatepass"))


@examples(200)
@given(data=st.binary(max_size=300) | st.text(alphabet="[]{}=.,\"'#\n \\abc123", max_size=300).map(str.encode))
def test_random_bytes_are_a_scenario_error(data: bytes) -> None:
    out = load_text(data)
    assert isinstance(out, ScenarioError), out
    event(type(out).__name__)


# --- the nesting count on the text is the parser's --------------------------------------------

keys = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6)
scalars = (
    st.integers(min_value=-(2**63), max_value=2**63 - 1)
    | st.floats(allow_nan=False)
    | st.booleans()
    | st.text(alphabet=st.characters(blacklist_categories=("Cs",)) | st.sampled_from("[]{}.\"#'\\\n"), max_size=10)
)


def _wrap(value: Any, shells: list[str]) -> Any:
    for shell in shells:
        value = [value] if shell == "list" else {"k": value}
    return value


toml_values = st.builds(
    _wrap,
    st.recursive(scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(keys, inner, max_size=3), max_leaves=8),
    st.integers(min_value=0, max_value=22).flatmap(lambda n: st.lists(st.sampled_from(["list", "dict"]), min_size=n, max_size=n)),
)


def _key(k: str, rnd: random.Random) -> str:
    if k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k) and rnd.random() < 0.7:
        return k
    if "'" not in k and "\n" not in k and k.isprintable() and rnd.random() < 0.3:
        return f"'{k}'"
    return _basic(k)


def _basic(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _value(v: Any, rnd: random.Random, inline: bool) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        if not inline and "'''" not in v and not v.endswith("'") and all(c.isprintable() or c in "\n\t" for c in v) and rnd.random() < 0.3:
            return f"'''{v}'''"
        return _basic(v)
    if isinstance(v, list):
        if not inline and rnd.random() < 0.3:  # one item a line, each with a comment of brackets
            return "[\n" + "".join(f"{_value(x, rnd, inline)}, # [[{{\n" for x in v) + "]"
        return "[" + ", ".join(_value(x, rnd, inline) for x in v) + "]"
    return "{" + ", ".join(_pairs(v, rnd)) + "}"


def _pairs(table: dict[str, Any], rnd: random.Random, prefix: str = "") -> list[str]:
    """``key = value`` entries of a table, dotted keys for some sub-tables."""
    out = []
    for k, v in table.items():
        key = prefix + _key(k, rnd)
        if isinstance(v, dict) and v and rnd.random() < 0.5:
            out += _pairs(v, rnd, key + ".")
        else:
            out.append(f"{key} = {_value(v, rnd, inline=True)}")
    return out


def to_toml(doc: dict[str, Any], rnd: random.Random) -> str:
    lines, tables = [], []
    for k, v in doc.items():
        if isinstance(v, dict) and v and rnd.random() < 0.5:
            tables.append((_key(k, rnd), v))
        else:
            lines.append(f"{_key(k, rnd)} = {_value(v, rnd, inline=False)}")
    for header, table in tables:
        # A chain of one-key tables becomes a dotted header.
        while len(table) == 1 and isinstance(next(iter(table.values())), dict) and next(iter(table.values())) and rnd.random() < 0.7:
            ((k, table),) = table.items()
            header += "." + _key(k, rnd)
        lines.append(f"[{header}]")
        lines += [f"{pair}" for pair in _pairs(table, rnd)]
    return "\n".join(lines) + "\n"


def _depth(value: Any) -> int:
    if isinstance(value, (dict, list)):
        items = value.values() if isinstance(value, dict) else value
        return max((1 + _depth(v) if isinstance(v, (dict, list)) else 1 for v in items), default=1)
    return 0


@examples(200)
@given(doc=st.dictionaries(keys, toml_values, min_size=1, max_size=4), rnd=st.randoms(use_true_random=False))
def test_the_nesting_counted_on_the_text_is_the_parsed_nesting(doc: dict[str, Any], rnd: random.Random) -> None:
    text = to_toml(doc, rnd)
    parsed = tomllib.loads(text)
    try:
        check_depth(text, "x.toml", "test file")
    except InputFileError:
        event("refused: deeper than 16")
        assert _depth(parsed) > MAX_DEPTH, text
    else:
        event("taken: 16 deep at most")
        assert _depth(parsed) <= MAX_DEPTH, text
