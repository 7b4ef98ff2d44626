"""Hostile and broken input files: scenario files, sweep specs, the node's
reference files. Each bad file is refused by name, before it is parsed,
as one InputFileError through the Python API and as one line on stderr with
exit status 2 through the command line; a UTF-8 byte-order mark is accepted."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest

import delaytrack
from delaytrack import ScenarioError, textfile
from delaytrack.cli import main
from delaytrack.reference_file import load_reference, with_reference
from delaytrack.sweep import load_spec
from delaytrack.textfile import MAX_BYTES, MAX_CSV_BYTES, MAX_DEPTH, InputFileError, check_depth, parse_toml

ROOT = Path(__file__).resolve().parent.parent
PAPER_TEXT = (ROOT / "scenarios" / "paper.toml").read_text()
SPEC_TEXT = 'scenario = "paper"\nmode = "grid"\n[parameters]\n"delay.input" = [0.12]\n'
REFERENCE_TEXT = '[reference]\nkind = "circle"\ncenter = [0.0, 0.0]\nradius = 0.5\nrate = 0.2\n'

# Each bad file: its bytes (None: a directory; absent: missing) and the words of the refusal.
BAD: dict[str, tuple[Callable[[Path], None], str]] = {
    "deep": (lambda p: p.write_text("a = " + "[" * 2000 + "]" * 2000 + "\n"), "nested more than 16 levels deep at line 1"),
    "dotted": (lambda p: p.write_text("a" + ".a" * 100_000 + " = 1\n"), "nested more than 16 levels deep at line 1"),
    "header": (lambda p: p.write_text("[" + "a." * 100_000 + "a]\n"), "nested more than 16 levels deep at line 1"),
    "inline": (lambda p: p.write_text("a = " + "{b = " * 2000 + "1" + "}" * 2000 + "\n"), "nested more than 16 levels deep"),
    "large": (lambda p: p.write_text(PAPER_TEXT + ("#" * 99 + "\n") * 11_000), "larger than 1 MB (1,000,000 bytes)"),
    "latin1": (lambda p: p.write_bytes(b'name = "caf\xe9"\n'), "not UTF-8 text (byte 0xe9 at offset 11)"),
    "directory": (lambda p: p.mkdir(), "is a directory"),
    "missing": (lambda p: None, "no such file"),
    "syntax": (lambda p: p.write_text("name = \n[[["), "not valid TOML"),
    "bigint": (lambda p: p.write_text("a = " + "9" * 5000 + "\n"), "not valid TOML: Exceeds the limit (4300 digits)"),
}

KINDS: dict[str, tuple[Callable[[Path], Any], Callable[[Path, Path], list[str]]]] = {
    "scenario file": (delaytrack.load_scenario, lambda f, d: ["simulate", str(f), "--out", str(d / "out")]),
    "sweep spec": (load_spec, lambda f, d: ["sweep", str(f), "--out", str(d / "runs.parquet"), "--quiet"]),
    "reference file": (
        load_reference,
        lambda f, d: ["node", "--scenario", str(ROOT / "scenarios" / "paper.toml"), "--reference", str(f), "--duration", "0.1"],
    ),
}


def bad_file(tmp_path: Path, case: str) -> Path:
    path = tmp_path / f"{case}.toml"
    BAD[case][0](path)
    return path


def cli(argv: list[str]) -> tuple[int, str]:
    """``delaytrack ARGV`` in this process: the exit status and stderr."""
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


@pytest.fixture(autouse=True)
def _loopback(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CYCLONEDDS_URI", f"file://{ROOT}/dds/loopback.xml")


@pytest.mark.parametrize("case", sorted(BAD))
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_bad_file_is_one_typed_error_naming_it(tmp_path: Path, kind: str, case: str) -> None:
    path = bad_file(tmp_path, case)
    load, _ = KINDS[kind]
    t0 = time.perf_counter()
    with pytest.raises(InputFileError) as info:
        load(path)
    elapsed = time.perf_counter() - t0
    e = info.value
    assert isinstance(e, ScenarioError) and isinstance(e, ValueError)
    assert e.key == str(path) and e.path == path and str(e) == f"{path}: {e.problem}"
    assert BAD[case][1] in e.problem, e
    assert "\n" not in str(e)
    if case in ("deep", "dotted", "header", "directory", "missing"):
        assert kind in e.problem or case == "missing", e  # what the file was meant to be
    # Refused before parsing: 100,000 dotted levels took minutes in tomllib.
    assert elapsed < 0.5, f"{case}: {elapsed:.2f} s"


@pytest.mark.parametrize("case", sorted(BAD))
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_bad_file_exits_2_with_one_line(tmp_path: Path, kind: str, case: str) -> None:
    path = bad_file(tmp_path, case)
    rc, err = cli(KINDS[kind][1](path, tmp_path))
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, (rc, err)
    assert lines[0].startswith(f"delaytrack: error: {path}: ") and BAD[case][1] in lines[0], lines[0]


@pytest.mark.parametrize("case", ["deep", "dotted"])
def test_the_real_command_refuses_them_without_a_traceback(tmp_path: Path, case: str) -> None:
    # The installed command, in processes of its own (the same refusals).
    path = bad_file(tmp_path, case)
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "delaytrack.cli", *make(path, tmp_path / kind.replace(" ", "_"))],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "CYCLONEDDS_URI": f"file://{ROOT}/dds/loopback.xml"},
        )
        for kind, (_, make) in KINDS.items()
    ]
    for p in procs:
        _, err = p.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and "nested more than 16 levels deep" in lines[0], err


@pytest.mark.parametrize(
    "argv",
    [
        ["design", "--delay", "0.12", "--gains", "4,4,4", "--scenario", "{bad}"],
        ["stability-map", "--out", "{dir}/m", "--quiet", "--scenario", "{bad}"],
        ["sweep", "{spec}", "--out", "{dir}/runs.parquet", "--quiet"],
    ],
)
def test_every_command_that_takes_a_scenario_file_refuses_it_by_name(tmp_path: Path, argv: list[str]) -> None:
    bad = bad_file(tmp_path, "dotted")
    spec = _write(tmp_path / "spec.toml", SPEC_TEXT.replace('"paper"', f'"{bad.name}"'))
    rc, err = cli([a.format(bad=bad, dir=tmp_path, spec=spec) for a in argv])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and f"{bad}: nested more than 16 levels deep" in lines[0], err


def test_a_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    bom = b"\xef\xbb\xbf"
    scenario = tmp_path / "bom.toml"
    scenario.write_bytes(bom + PAPER_TEXT.encode())
    assert delaytrack.load_scenario(scenario) == delaytrack.load_scenario(ROOT / "scenarios" / "paper.toml")
    spec = tmp_path / "spec.toml"
    spec.write_bytes(bom + SPEC_TEXT.encode())
    assert load_spec(spec).digest == load_spec(_write(tmp_path / "plain.toml", SPEC_TEXT)).digest
    reference = tmp_path / "ref.toml"
    reference.write_bytes(bom + REFERENCE_TEXT.encode())
    assert load_reference(reference) == tomllib.loads(REFERENCE_TEXT)["reference"]
    # A reference CSV is the one exception: the core's CSV reader, which
    # the scenario's file kind and the node's --reference share, cannot
    # skip the mark, so it is refused by name (tests/test_hostile_files.py).
    rc, err = cli(["simulate", str(scenario), "--out", str(tmp_path / "out")])
    assert rc == 0 and (tmp_path / "out" / "trajectory.csv").exists(), err


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_reference_csv_over_its_limit_is_refused_unread(tmp_path: Path) -> None:
    big = tmp_path / "big.csv"
    with big.open("wb") as f:
        f.truncate(MAX_CSV_BYTES + 1)  # sparse: nothing is written
    # The node's --reference: the same file kind, the same refusal.
    with pytest.raises(ScenarioError, match=r"^reference\.path: .*big\.csv: larger than 16 MB"):
        with_reference(delaytrack.paper_scenario(), load_reference(big))
    # The core's CSV reference kind: refused by name before the core reads it.
    with pytest.raises(ScenarioError, match=r"^reference\.path: .*big\.csv: larger than 16 MB") as info:
        delaytrack.paper_scenario().with_(reference={"kind": "file", "path": str(big)})
    assert info.value.key == "reference.path"
    for path, words in ((tmp_path, "is a directory"), (Path("/dev/zero"), "is a character device, not a regular file")):
        with pytest.raises(ScenarioError, match=f"^reference\\.path: .*{words}"):
            delaytrack.paper_scenario().with_(reference={"kind": "file", "path": str(path)})


def test_a_file_at_the_size_limit_is_read(tmp_path: Path) -> None:
    text = PAPER_TEXT + "#" * (MAX_BYTES - len(PAPER_TEXT.encode()) - 1) + "\n"
    path = _write(tmp_path / "edge.toml", text)
    assert path.stat().st_size == MAX_BYTES
    assert delaytrack.load_scenario(path).delay == delaytrack.paper_scenario().delay
    path.write_text(text + "\n")
    with pytest.raises(InputFileError, match="larger than 1 MB"):
        delaytrack.load_scenario(path)


def _depth(value: Any) -> int:
    """Levels of tables and arrays below the document's top (a key of the
    top table is at level 1)."""
    if isinstance(value, dict):
        return max((1 + _depth(v) if isinstance(v, (dict, list)) else 1 for v in value.values()), default=1)
    if isinstance(value, list):
        return max((1 + _depth(v) if isinstance(v, (dict, list)) else 1 for v in value), default=1)
    return 0


NESTINGS: dict[str, Callable[[int], str]] = {
    # Each makes a document whose deepest value is `n` levels below the top.
    "arrays": lambda n: "a = " + "[" * (n - 1) + "1" + "]" * (n - 1),
    "dotted key": lambda n: ".".join(["k"] * n) + " = 1",
    "quoted dotted key": lambda n: ".".join(['"k.k"'] * n) + " = 1",
    "header and key": lambda n: "[" + ".".join(["t"] * (n - 1)) + "]\nk = 1",
    "header, key, array": lambda n: "[" + ".".join(["t"] * (n - 3)) + "]\nk.j = [1]",
    "inline tables": lambda n: "a = " + "{ b = " * (n - 1) + "1" + " }" * (n - 1),
    "arrays of inline tables": lambda n: (
        ".".join(["x"] * (n - 2 * ((n - 1) // 2))) + " = " + "[{b = " * ((n - 1) // 2) + "1" + "}]" * ((n - 1) // 2)
    ),
    "multi-line array": lambda n: "a = " + "[\n" * (n - 1) + "1" + "\n]" * (n - 1),
}


@pytest.mark.parametrize("shape", sorted(NESTINGS))
def test_the_depth_counted_on_the_text_is_the_parsed_depth(shape: str) -> None:
    # At the limit the text is parsed; one level more and it is refused.
    text = NESTINGS[shape](MAX_DEPTH)
    assert _depth(parse_toml(text, "ok.toml", "test file")) == MAX_DEPTH, text
    deeper = NESTINGS[shape](MAX_DEPTH + 1)
    assert _depth(tomllib.loads(deeper)) == MAX_DEPTH + 1
    with pytest.raises(InputFileError, match="nested more than 16 levels deep"):
        parse_toml(deeper, "deep.toml", "test file")


@pytest.mark.parametrize(
    "text",
    [
        'a = "' + "[" * 100 + '"',  # brackets in strings do not count
        "a = '" + "{" * 100 + "'",
        'a = """\n' + "[" * 100 + '\n"""',
        "a = '''\n" + "[" * 100 + "\n'''",
        'a = """\\"""' + "[" * 100 + '"""',  # an escaped quote does not end it
        "# " + "[" * 100 + "\na = 1",  # nor in comments
        "a = 1.5e3\nb = 1979-05-27T07:32:00.999Z\nc = [1.0, 2.5, 3.25]",  # dots of values are not keys
        '"a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p.q.r" = 1',  # one quoted key
        "a = []\nb = {}\nc = [[], {}, [{}]]",
    ],
)
def test_what_is_not_nesting_is_not_counted(text: str) -> None:
    check_depth(text, "x.toml", "test file")
    assert _depth(tomllib.loads(text)) <= 4


def test_the_depth_check_is_linear_in_the_text() -> None:
    # The largest files the reader takes, of the shapes that cost the scan the
    # most tokens, and quote patterns that would make a naive scan quadratic.
    texts = [
        "".join(f"k{i} = [1, 2, 3]\n" for i in range(50_000)),
        '"\\"' * 300_000,
        '"""\\"' * 200_000,
        "a = '" + "x" * 900_000,
    ]
    for text in texts:
        assert len(text.encode()) <= MAX_BYTES
        t0 = time.perf_counter()
        try:
            check_depth(text, "x.toml", "test file")
        except InputFileError:
            pass
        assert time.perf_counter() - t0 < 10.0  # seconds on a loaded 2-core machine; quadratic would be hours


def test_names_no_file_can_have_are_refused_by_name() -> None:
    for name, words in (("a\x00b.toml", "the name holds a NUL byte"), ("x" * 5000, "File name too long")):
        with pytest.raises(InputFileError, match=words) as info:
            delaytrack.load_scenario(name)
        assert info.value.key == name


def test_an_input_file_error_survives_pickling() -> None:
    import pickle

    e = InputFileError("some/file.toml", "no such file")
    again = pickle.loads(pickle.dumps(e))
    assert type(again) is InputFileError and (again.key, again.problem, str(again)) == (e.key, e.problem, str(e))


def test_stability_map_grids_beyond_the_budget_exit_2(tmp_path: Path) -> None:
    # 10^8 λ values once ended in a MemoryError traceback; 10^8 h̄ values hung.
    for extra in (["--lambda", "1,2,100000000"], ["--hbar", "0.005,0.5,100000000"], ["--delay", "0.1", "--max-stages", "100000000"]):
        t0 = time.perf_counter()
        rc, err = cli(["stability-map", "--out", str(tmp_path / "m"), "--quiet", *extra])
        assert rc == 2 and len(err.strip().splitlines()) == 1 and "make the grid coarser" in err, err
        assert time.perf_counter() - t0 < 5.0


def test_stages_beyond_the_work_budget_exit_2(tmp_path: Path) -> None:
    # 10^8 stages of one step each once aborted the process (an allocation of
    # 4·10^17 bytes failed in the core), so in a process of its own.
    argv = [
        "stability-map",
        "--out",
        str(tmp_path / "m"),
        "--quiet",
        "--lambda",
        "1,2,2",
        "--hbar",
        "0.005,0.005,1",
        "--stages",
        "100000000",
    ]
    p = subprocess.run([sys.executable, "-m", "delaytrack.cli", *argv], capture_output=True, text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("delaytrack: error: "), p.stderr[-2000:]


def test_an_internal_error_is_one_line_and_exit_1(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def broken(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("a bug\nover two lines")

    monkeypatch.setattr(sys.modules["delaytrack.simulate"], "simulate", broken)
    monkeypatch.delenv("DELAYTRACK_TRACEBACK", raising=False)
    rc, err = cli(["simulate", str(ROOT / "scenarios" / "paper.toml"), "--out", str(tmp_path)])
    assert rc == 1 and err.strip().splitlines() == [
        "delaytrack: internal error: RuntimeError: a bug over two lines (DELAYTRACK_TRACEBACK=1 shows where)"
    ]
    monkeypatch.setenv("DELAYTRACK_TRACEBACK", "1")
    with pytest.raises(RuntimeError):
        cli(["simulate", str(ROOT / "scenarios" / "paper.toml"), "--out", str(tmp_path)])


def test_the_reader_is_the_one_every_loader_uses() -> None:
    # No loader reads a file or parses TOML by itself.
    package = ROOT / "python" / "delaytrack"
    for path in sorted(package.rglob("*.py")):
        if path.name == "textfile.py":
            continue
        source = path.read_text()
        assert "tomllib" not in source, path
    assert textfile.MAX_DEPTH == 16 and textfile.MAX_BYTES == 1_000_000
