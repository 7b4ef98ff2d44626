"""Input files and sweeps made by an attacker: a FIFO or a device where a
file should be, a reference CSV whose error would echo a whole line, a CSV
the core and the node judged differently, a path ending between control
periods, a sweep of 45 minutes, a scheduler off this machine, a foreign
sweep part that decompresses to gigabytes. Each is refused (or run) as
docs/safety.md's "Files" table says; none waits, none crashes."""

from __future__ import annotations

import io
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest

import delaytrack
from delaytrack import ScenarioError, sweep, textfile
from delaytrack.cli import main
from delaytrack.reference_file import load_reference, with_reference
from delaytrack.sweep import MAX_WORK, load_spec, parse_spec, run_sweep, scheduler_address
from delaytrack.textfile import InputFileError
from test_sweep_resume import DOC, assert_clean, clean, interrupted, resume  # noqa: F401 (clean: a fixture)

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

ROOT = Path(__file__).resolve().parent.parent
TURTLEBOT = ROOT / "scenarios" / "turtlebot3.toml"
SPEC_TEXT = 'scenario = "paper"\nmode = "grid"\n[parameters]\n"delay.input" = [0.12]\n'


@pytest.fixture(autouse=True)
def _loopback(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CYCLONEDDS_URI", f"file://{ROOT}/dds/loopback.xml")


def cli(argv: list[str]) -> tuple[int, str]:
    """``delaytrack ARGV`` in this process: the exit status and stderr."""
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


def within(seconds: float, call: Callable[[], Any]) -> BaseException | Any:
    """``call()``'s result or exception; fails if it has not returned within
    ``seconds`` (it is left blocked on a daemon thread, which never keeps the
    test process alive)."""
    box: list[Any] = []

    def target() -> None:
        try:
            box.append(call())
        except BaseException as e:  # noqa: BLE001 - handed back to the test
            box.append(e)

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"still waiting after {seconds} s"
    return box[0]


def fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def csv_rows(rows: list[tuple[float, float, float]], header: bool = True) -> str:
    return ("t,x,y\n" if header else "") + "".join(f"{t!r},{x!r},{y!r}\n" for t, x, y in rows)


def arc_rows(n: int, dt: float = 0.05) -> list[tuple[float, float, float]]:
    """``n`` samples, ``dt`` s apart from t = 0, of a circle of radius 0.3 m
    about (0.4, 0) from the turtlebot3 scenario's start, at 0.3 rad/s."""
    return [(round(dt * k, 10), 0.4 + 0.3 * math.cos(0.3 * dt * k), 0.3 * math.sin(0.3 * dt * k)) for k in range(n)]


# -- files that are not regular files -----------------------------------------


READERS: dict[str, Callable[[Path], Any]] = {
    "scenario file": delaytrack.load_scenario,
    "sweep spec": load_spec,
    "reference TOML": load_reference,
    "reference CSV": lambda p: with_reference(delaytrack.load_scenario(TURTLEBOT), load_reference(p)),
    "file kind": lambda p: delaytrack.paper_scenario().with_(reference={"kind": "file", "path": str(p)}),
}


@pytest.mark.parametrize("reader", sorted(READERS))
def test_a_fifo_is_refused_before_it_is_opened(tmp_path: Path, reader: str) -> None:
    # Before: open() waited for a writer that never came (the command hung).
    path = fifo(tmp_path / ("pipe.csv" if reader in ("reference CSV", "file kind") else "pipe.toml"))
    t0 = time.perf_counter()
    e = within(10, lambda: READERS[reader](path))
    assert isinstance(e, ScenarioError), e
    assert f"{path}: is a FIFO (named pipe), not a regular file" in str(e) and "\n" not in str(e), e
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize("device, kind", [("/dev/zero", "a character device"), ("/dev/null", "a character device")])
def test_a_device_is_refused_by_every_reader(device: str, kind: str) -> None:
    for name, read in READERS.items():
        e = within(10, lambda read=read: read(Path(device)))
        assert isinstance(e, ScenarioError) and f"{device}: is {kind}, not a regular file" in str(e), (name, e)


def test_a_file_swapped_for_a_fifo_after_the_check_is_refused_by_its_descriptor(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The name is checked with os.stat, then opened with O_NONBLOCK: were it
    # swapped for a FIFO in between, the open does not wait and fstat tells.
    path = fifo(tmp_path / "swapped.toml")
    regular = os.stat(ROOT / "scenarios" / "paper.toml")
    real_stat = os.stat
    monkeypatch.setattr(textfile.os, "stat", lambda p, *a, **k: regular if Path(p) == path else real_stat(p, *a, **k))
    e = within(10, lambda: delaytrack.load_scenario(path))
    assert isinstance(e, InputFileError) and "is a FIFO (named pipe), not a regular file" in e.problem, e
    assert "changed while it was opened" in e.problem


def test_a_fifo_on_the_command_line_is_one_line_and_exit_2(tmp_path: Path) -> None:
    pipe = fifo(tmp_path / "pipe.toml")
    argvs = [
        ["simulate", str(pipe), "--out", str(tmp_path / "o")],
        ["sweep", str(pipe), "--out", str(tmp_path / "runs.parquet"), "--quiet"],
        ["design", "--delay", "0.12", "--gains", "4,4,4", "--scenario", str(pipe)],
        ["node", "--scenario", str(TURTLEBOT), "--reference", str(fifo(tmp_path / "pipe.csv")), "--duration", "0.1"],
    ]
    env = {**os.environ, "CYCLONEDDS_URI": f"file://{ROOT}/dds/loopback.xml"}
    procs = [subprocess.Popen([sys.executable, "-m", "delaytrack.cli", *a], stderr=subprocess.PIPE, text=True, env=env) for a in argvs]
    for argv, p in zip(argvs, procs, strict=True):
        _, err = p.communicate(timeout=60)
        lines = err.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and "pipe." in lines[0], (argv, err)
        assert ": is a FIFO (named pipe), not a regular file" in lines[0], (argv, err)


def test_a_fifo_among_a_sweeps_parts_or_as_its_marker_is_set_aside(tmp_path: Path, clean: Any) -> None:  # noqa: F811
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    (parts / "part-000002.parquet").unlink()
    fifo(parts / "part-000002.parquet")
    (parts / "spec.json").unlink()
    fifo(parts / "spec.json")
    table, warnings, _ = within(60, lambda: resume(out))
    assert_clean(table, clean)
    assert any("spec.json: unreadable, set aside" in w for w in warnings), warnings
    assert any("part-000002.parquet: set aside" in w and "is a FIFO (named pipe), not a regular file" in w for w in warnings), warnings


# -- errors quote at most 40 characters of a file -------------------------------

LONG = "a" * 40 + "SECRET" + "b" * 200  # nothing past the 40th character may be echoed


@pytest.mark.parametrize(
    "make",
    [
        # A cell of a reference CSV (the core's reader; the node's before was Python's, echoing the line).
        lambda p: p.with_suffix(".csv").write_text(csv_rows(arc_rows(3)) + f"0.2,{LONG},0\n" + csv_rows(arc_rows(8)[5:], False)),
        # A whole row without separators.
        lambda p: p.with_suffix(".csv").write_text(csv_rows(arc_rows(3)) + f"{LONG};{LONG};{LONG}\n"),
        # A scenario value (the core's message quotes it).
        lambda p: p.write_text((ROOT / "scenarios" / "turtlebot3.toml").read_text().replace('error = "paper"', f'error = "{LONG}"')),
        # A section that is a string.
        lambda p: p.write_text(f'noise = "{LONG}"\n' + (ROOT / "scenarios" / "paper.toml").read_text()),
    ],
    ids=["csv cell", "csv row", "scenario value", "section"],
)
def test_an_error_quotes_at_most_40_characters_of_a_line(tmp_path: Path, make: Callable[[Path], None]) -> None:
    # Before: a reference CSV's offending line was echoed whole by the node.
    base = tmp_path / "bad.toml"
    make(base)
    path = base.with_suffix(".csv") if base.with_suffix(".csv").exists() else base
    if path.suffix == ".csv":
        answers = [
            within(10, lambda: with_reference(delaytrack.load_scenario(TURTLEBOT), load_reference(path))),
            within(10, lambda: delaytrack.paper_scenario().with_(reference={"kind": "file", "path": str(path)}, duration=1.0)),
        ]
        rc, err = cli(["node", "--scenario", str(TURTLEBOT), "--reference", str(path), "--duration", "0.1"])
    else:
        answers = [within(10, lambda: delaytrack.load_scenario(path))]
        rc, err = cli(["simulate", str(path), "--out", str(tmp_path / "o")])
    for e in answers:
        assert isinstance(e, ScenarioError), e
        assert "SECRET" not in str(e) and "a" * 30 in str(e) and "a" * 40 not in str(e) and "\u2026" in str(e), str(e)
    assert rc == 2 and "SECRET" not in err and len(err.strip().splitlines()) == 1, err


def test_quote_escapes_and_cuts() -> None:
    assert textfile.quote("t,x,y") == '"t,x,y"'
    assert textfile.quote("x" * 40) == '"' + "x" * 40 + '"'
    assert textfile.quote("x" * 41) == '"' + "x" * 39 + '\u2026"'
    assert textfile.quote('a\nb\x00"\ufeff') == '"a\\nb\\x00\\"\\ufeff"'
    assert len(textfile.quote("\x01" * 100)) <= 42


# -- one CSV reader for the core and the node ------------------------------------

ROWS = csv_rows(arc_rows(40), header=False)  # 0 ... 1.95 s
BOM = "\ufeff"
CSVS = {
    "BOM, no header": (BOM + ROWS, "byte-order mark"),
    "BOM and header": (BOM + "t,x,y\n" + ROWS, "byte-order mark"),
    "header": ("t,x,y\n" + ROWS, None),
    "comments": ("# a path\n\n" + "t,x,y\n# sampled at 20 Hz\n" + ROWS + "# end\n", None),
    "bad row": ("t,x,y\n" + ROWS + "2.0,0.7\n", "row 42: needs 3 columns t, x, y, not 2"),
    "too few rows": ("t,x,y\n" + csv_rows(arc_rows(3), False), "has 3 rows of samples; a path takes at least 6"),
    "not increasing": ("t,x,y\n" + ROWS + ROWS.splitlines()[-1] + "\n", "does not increase"),
    "no header": (ROWS, None),
}


def verdict(call: Callable[[], Any]) -> str:
    try:
        call()
    except ScenarioError as e:
        return str(e)
    return "accepted"


@pytest.mark.parametrize("case", sorted(CSVS))
def test_the_node_and_the_file_kind_judge_a_csv_alike(tmp_path: Path, case: str) -> None:
    # Before: a BOM with no header was refused by the core's reader (kind =
    # "file") and read by the node's own (Python) reader, which also had its
    # own rules (2 rows enough) and messages.
    text, words = CSVS[case]
    path = tmp_path / "ref.csv"
    path.write_text(text, encoding="utf-8")
    scenario = delaytrack.load_scenario(TURTLEBOT)
    by_kind = verdict(lambda: scenario.with_(reference={"kind": "file", "path": str(path)}, duration=1.0))
    by_node = verdict(lambda: with_reference(scenario, load_reference(path)))
    assert by_kind == by_node, (by_kind, by_node)
    if words is None:
        assert by_node == "accepted"
    else:
        assert by_node.startswith(f"reference.path: {path}") and words in by_node, by_node
    rc, err = cli(["node", "--scenario", str(TURTLEBOT), "--reference", str(path), "--duration", "0.1"])
    if words is not None:
        assert rc == 2 and words in err and len(err.strip().splitlines()) == 1, err


def test_a_reference_csv_becomes_the_file_kind_with_an_absolute_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "ref.csv").write_text("t,x,y\n" + ROWS)
    monkeypatch.chdir(tmp_path)
    assert load_reference(Path("ref.csv")) == {"kind": "file", "path": str(tmp_path / "ref.csv")}


# -- a path of any end time -------------------------------------------------------


def test_a_path_ending_between_control_periods_runs_to_its_end_and_holds_it(tmp_path: Path) -> None:
    # Before: 400 rows ending at 19.95 s gave simulation.duration 19.83 s (whole
    # steps of 1 ms, h = 0.12 s), not a whole number of 0.02 s control periods:
    # refused. Now 19.82 s (991 periods), and the path rests at its last row.
    rows = arc_rows(400)
    assert rows[-1][0] == 19.95
    path = tmp_path / "long.csv"
    path.write_text(csv_rows(rows))
    scenario = with_reference(delaytrack.load_scenario(TURTLEBOT), load_reference(path))
    assert scenario.duration == pytest.approx(19.82, abs=1e-12) and scenario.duration + scenario.delay <= 19.95
    ref = scenario.reference_at([0.0, 10.0, 19.95, 25.0, 100.0])
    assert ref.x[0] == pytest.approx(rows[0][1], abs=1e-12) and ref.y[2] == pytest.approx(rows[-1][2], abs=1e-12)
    assert list(ref.x[2:]) == [ref.x[2]] * 3 and list(ref.y[2:]) == [ref.y[2]] * 3 and list(ref.v[3:]) == [0.0, 0.0]
    tracker = delaytrack.Tracker(scenario, 0.02)
    assert tracker.reference(60.0)[:2] == pytest.approx((rows[-1][1], rows[-1][2]), abs=1e-12)
    # Ends from 0.14 s (h plus one period) to 2.05 s, 13.7 ms apart, 8 rows each:
    # each runs the longest whole number of periods that fits.
    base = delaytrack.load_scenario(TURTLEBOT)
    for k in range(140):
        end = 0.14 + 0.0137 * k
        rows = arc_rows(8, dt=end / 7)
        path.write_text(csv_rows(rows))
        s = with_reference(base, load_reference(path))
        periods = s.duration / 0.02
        assert abs(periods - round(periods)) < 1e-9 and round(periods) >= 1, (end, s.duration)
        assert s.duration + s.delay <= rows[-1][0] + 1e-9 < s.duration + s.delay + 0.02, (end, s.duration)


# -- sweeps -----------------------------------------------------------------------------


def test_a_sweep_over_the_work_budget_is_refused_before_any_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Before: a random spec of 10^6 paper runs (6e10 steps, about 45 minutes
    # here) started running.
    def never(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("a run was started")

    monkeypatch.setattr(sweep._core, "run_batch", never)
    spec = tmp_path / "big.toml"
    spec.write_text('scenario = "paper"\nmode = "random"\nsamples = 1000000\n[parameters]\n"noise.seed" = {low = 0, high = 1000000}\n')
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as info:
        load_spec(spec)
    assert time.perf_counter() - t0 < 20
    e = info.value
    assert e.key == "samples" and "1,000,000 runs × 6e+04 steps" in e.problem and "6e+10 steps of work" in e.problem, e
    assert f"the budget is {MAX_WORK:.3g} steps" in e.problem and "--max-work" in e.problem, e
    rc, err = cli(["sweep", str(spec), "--out", str(tmp_path / "runs.parquet"), "--quiet"])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "the budget is 1e+10 steps" in lines[0], err
    assert not (tmp_path / "runs.parquet.parts").exists()


def test_the_work_budget_counts_each_runs_steps_and_can_be_raised(tmp_path: Path) -> None:
    # Two runs: 3 s at 10 ms (300 steps) and 6 s at 10 ms (600): 900 steps.
    doc = {"scenario": "paper", "parameters": {"simulation.step": [0.01], "simulation.duration": [3.0, 6.0]}}
    assert sweep.work(parse_spec(doc).base, parse_spec(doc).runs) == pytest.approx(900)
    with pytest.raises(ScenarioError, match=r"^parameters: 2 runs × 450 steps .* is 900 steps of work; the budget is 899 steps"):
        parse_spec(doc, max_work=899)
    assert len(parse_spec(doc, max_work=900).runs) == 2
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "paper"\n[parameters]\n"simulation.step" = [0.01]\n"simulation.duration" = [3.0, 6.0]\n')
    rc, err = cli(["sweep", str(spec), "--out", str(tmp_path / "r.parquet"), "--quiet", "--max-work", "899"])
    assert rc == 2 and "the budget is 899 steps" in err, err
    rc, err = cli(["sweep", str(spec), "--out", str(tmp_path / "r.parquet"), "--quiet", "--max-work", "900"])
    assert rc == 0 and (tmp_path / "r.parquet").exists(), err


@pytest.mark.parametrize(
    "address",
    ["garbage", "tcp://", "tcp://host", "tcp://host:0", "tcp://host:65536", "tcp://host:port", "http://127.0.0.1:8786",
     "tcp://[::1:8786", "tcp://[nothex]:8786", "tcp://a b:8786", "tcp://-bad-:8786", "tcp://1.2.3:8786", "\x1b[31m:1", ""],
)  # fmt: skip
def test_a_malformed_scheduler_address_is_one_line_and_exit_2(tmp_path: Path, address: str) -> None:
    # Before: "garbage" gave an internal error and exit 1, from inside Dask.
    with pytest.raises(ScenarioError) as info:
        scheduler_address(address)
    assert info.value.key == "--scheduler" and "is not a Dask scheduler address" in info.value.problem
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC_TEXT)
    rc, err = cli(["sweep", str(spec), "--out", str(tmp_path / "runs.parquet"), "--quiet", "--scheduler", address])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("delaytrack: error: --scheduler: "), err
    assert lines[0].isprintable() and not (tmp_path / "runs.parquet.parts").exists()


@pytest.mark.parametrize(
    "address, local",
    [
        ("tcp://127.0.0.1:8786", True),
        ("127.0.0.5:8786", True),
        ("tcp://localhost:8786", True),
        ("tcp://[::1]:8786", True),
        ("inproc://10.0.0.1/1234/1", True),
        ("tcp://203.0.113.5:8786", False),
        ("tls://[2001:db8::1]:8786", False),
        ("tcp://scheduler.lab.example:8786", False),
        ("tcp://0.0.0.0:8786", False),
    ],
)
def test_the_scheduler_address_is_checked_without_connecting(address: str, local: bool) -> None:
    assert scheduler_address(address) == (address, local)


def test_a_scheduler_off_loopback_is_warned_of_before_anything_connects(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Before: no word that the runs (and code) go to another machine over an
    # unauthenticated protocol. The Client is replaced: nothing connects.
    distributed = pytest.importorskip("distributed")
    asked: list[str] = []

    class NoClient:
        def __init__(self, address: str, **kwargs: Any) -> None:
            asked.append(address)
            raise OSError(f"not connecting to {address} in a test")

    monkeypatch.setattr(distributed, "Client", NoClient)
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC_TEXT)
    rc, err = cli(["sweep", str(spec), "--out", str(tmp_path / "runs.parquet"), "--quiet", "--scheduler", "tcp://203.0.113.5:8786"])
    lines = err.strip().splitlines()
    assert asked == ["tcp://203.0.113.5:8786"] and rc == 1, (asked, err)
    assert lines[0].startswith('delaytrack: warning: --scheduler "tcp://203.0.113.5:8786" is not on this machine\'s loopback'), err
    assert "unauthenticated" in lines[0]
    asked.clear()
    rc, err = cli(["sweep", str(spec), "--out", str(tmp_path / "runs.parquet"), "--quiet", "--scheduler", "tcp://127.0.0.1:8786"])
    assert asked == ["tcp://127.0.0.1:8786"] and "warning" not in err, err


def _foreign(rows: int) -> Any:
    """A Parquet table of ``rows`` int64 zeros with no sweep metadata."""
    import numpy as np

    return pa.table({"x": np.zeros(rows, dtype=np.int64)})


def test_a_foreign_part_is_set_aside_without_reading_its_columns(tmp_path: Path, clean: Any, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: F811
    # Before: every part was read whole (pq.read_table) and then judged: a
    # 1.7 MB foreign file took 3.8 GB. Now its footer is judged first.
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    pq.write_table(_foreign(1_000_000), parts / "part-000001.parquet")
    own = pq.read_table(parts / "part-000002.parquet")
    # A part with this sweep's metadata that holds 1,000 rows where it claims one.
    pq.write_table(pa.concat_tables([own] * 1000).replace_schema_metadata(own.schema.metadata), parts / "part-000002.parquet")
    reads: list[int] = []
    real_read = pq.ParquetFile.read

    def counted(self: Any, *args: Any, **kwargs: Any) -> Any:
        reads.append(self.metadata.num_rows)
        return real_read(self, *args, **kwargs)

    monkeypatch.setattr(pq.ParquetFile, "read", counted)
    monkeypatch.setattr(pq, "read_table", lambda *a, **k: pytest.fail("a part was read whole"))
    warnings: list[str] = []
    run_sweep(parse_spec(DOC), out, warn=warnings.append)
    assert reads == [1, 1], reads  # parts 0 and 3: read after their footers passed
    assert "part-000001.parquet: set aside" in warnings[0] and "foreign: no sweep metadata" in warnings[0], warnings
    assert "its columns were not read" in warnings[0]
    assert "part-000002.parquet: set aside" in warnings[1] and "1,000 rows, not the run 2 its metadata records" in warnings[1], warnings
    monkeypatch.undo()
    assert_clean(pq.read_table(out), clean)


def test_a_part_whose_footer_declares_more_bytes_than_a_chunk_holds_is_refused_unread(tmp_path: Path) -> None:
    # Its metadata, schema and row count are this sweep's; its columns claim
    # 10 GB (a page that decompresses to them): refused from the footer.
    parts = interrupted(tmp_path / "runs.parquet")
    pf = pq.ParquetFile(parts / "part-000001.parquet")

    class Column:
        total_uncompressed_size = 10**10

    class Footer:
        def __init__(self, md: Any) -> None:
            self._md = md

        def __getattr__(self, name: str) -> Any:
            return getattr(self._md, name)

        def row_group(self, i: int) -> Any:
            return type("RowGroup", (), {"column": lambda self, j: Column()})()

    class Doctored:
        metadata = Footer(pf.metadata)
        schema_arrow = pf.schema_arrow

    spec = parse_spec(DOC)
    assert sweep._footer_problem(spec, pf, None) is None
    reason = sweep._footer_problem(spec, Doctored(), None)
    assert reason is not None and "bytes of columns for 1 rows, over the" in reason and "not read" in reason, reason


def test_a_socket_is_refused_by_every_reader(tmp_path: Path) -> None:
    import socket

    for name, read in READERS.items():
        path = tmp_path / ("sock.csv" if name in ("reference CSV", "file kind") else "sock.toml")
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.bind(str(path))
            e = within(10, lambda read=read, path=path: read(path))
        path.unlink()
        assert isinstance(e, ScenarioError) and f"{path}: is a socket, not a regular file" in str(e), (name, e)
