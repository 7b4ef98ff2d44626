"""The flight log's integrity: every corrupt byte, bad length and missing
field is reported (where, and how much was read), a log cut short by a
crash reads to its last flush, and a node killed with SIGKILL mid-run
leaves a log that `delaytrack plot` draws and that holds every message up
to its last flush.

The node and the simulated robot run over loopback DDS
(CYCLONEDDS_URI = dds/loopback.xml), on a domain of their own.
"""

from __future__ import annotations

import io
import json
import os
import re
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = ROOT / "dds" / "loopback.xml"
os.environ["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"

from dds_domains import domain_for  # noqa: E402
from delaytrack.logs import log as flightlog  # noqa: E402
from delaytrack.logs.bag import read_bag  # noqa: E402
from delaytrack.logs.log import FlightLog, FlightLogData, LogCut, LogError, LogFieldError, read_log  # noqa: E402
from delaytrack.logs.logdata import load_run  # noqa: E402
from fuzzing import examples  # noqa: E402

EXE = [sys.executable, "-m", "delaytrack.cli"]
SCENARIO = ROOT / "scenarios" / "turtlebot3.toml"
EXAMPLES = examples(100)
"""Hypothesis examples per property (``make fuzz`` sets a large number)."""

STEPS = 3
"""Steps per chunk in the small logs below; each step writes a /pose and a /cmd_vel."""


def write_log(path: Path, chunks: int, close: bool, steps: int = STEPS) -> bytes:
    """A log of ``chunks`` chunks (one flush each) of ``steps`` steps; closed
    or left as a killed writer leaves it (flushed, no footer)."""
    log = FlightLog(path)
    for k in range(chunks * steps):
        t = 0.02 * k
        log.write("/pose", t=t, stamp=1.0e9 + t, x=0.7, y=0.01 * k, theta=1.57, valid=True)
        log.write("/cmd_vel", t=t, v=0.1 + 0.001 * k, omega=-0.2, reason="track")
        if k % steps == steps - 1:
            log.flush()
    if close:
        log.close()
    return path.read_bytes()


def read_bytes(data: bytes) -> FlightLogData:
    """read_log on bytes, without the file system (thousands of reads)."""
    return flightlog._Reader(Path("mem.mcap"), data).read()


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, body length) of the top-level records, independently
    of the reader: MCAP framing is opcode u8, length u64 LE, body."""
    out, pos = [], 8
    while pos + 9 <= len(data) and data[pos : pos + 8] != b"\x89MCAP0\r\n":
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((pos, op, length))
        pos += 9 + length
    return out


def library_bytes(data: bytes) -> range:
    """Where the Header record's library string lies (no CRC covers it)."""
    profile = struct.unpack_from("<I", data, 17)[0]
    start = 17 + 4 + profile + 4
    return range(start, start + struct.unpack_from("<I", data, start - 4)[0])


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, bytes]:
    d = tmp_path_factory.mktemp("logs")
    return {"closed": write_log(d / "closed.mcap", 2, True), "cut": write_log(d / "cut.mcap", 2, False)}


def test_a_closed_log_reads_whole_and_a_flushed_one_says_it_was_cut(logs):
    closed, cut = read_bytes(logs["closed"]), read_bytes(logs["cut"])
    assert closed.cut is None and closed.messages == 4 * STEPS
    assert dict(cut) == dict(closed)
    assert cut.cut is not None and "no footer" in cut.cut and f"{4 * STEPS} messages read" in cut.cut
    assert [c["v"] for c in closed["/cmd_vel"]] == [pytest.approx(0.1 + 0.001 * k) for k in range(2 * STEPS)]
    # The mcap library's own reader (CRCs checked) sees the same messages.
    from mcap.reader import make_reader

    topics = [ch.topic for _, ch, _ in make_reader(io.BytesIO(logs["closed"]), validate_crcs=True).iter_messages()]
    assert topics.count("/cmd_vel") == len(closed["/cmd_vel"]) and topics.count("/pose") == len(closed["/pose"])


@pytest.mark.parametrize("kind", ["closed", "cut"])
def test_every_single_byte_change_is_detected(logs, kind):
    # Each byte of the file flipped in turn (its lowest bit: the smallest
    # change). A closed log: every change raises LogError. A log cut short:
    # every change but those inside the Header's library string, which no
    # CRC covers (those leave the messages as they were).
    data, whole = logs[kind], read_bytes(logs[kind])
    missed = []
    for i in range(len(data)):
        b = bytearray(data)
        b[i] ^= 0x01
        try:
            got = read_bytes(bytes(b))
        except LogError:
            continue
        assert dict(got) == dict(whole), f"byte {i}: messages changed silently"
        missed.append(i)
    expected = [] if kind == "closed" else list(library_bytes(data))
    assert missed == expected, f"{len(data)} bytes, undetected at {missed}"


def test_a_log_cut_anywhere_reads_its_whole_chunks_and_says_so(logs):
    data, whole = logs["closed"], read_bytes(logs["closed"])
    header_end = records(data)[0][0] + 9 + records(data)[0][2]
    seen = set()
    for n in range(header_end, len(data)):
        got = read_bytes(data[:n])
        assert got.cut is not None and "cut short at byte" in got.cut, n
        for topic, rows in got.items():
            assert rows == whole[topic][: len(rows)], (n, topic)
        # Whole chunks only: a chunk is read entire or not at all.
        assert got.messages % (2 * STEPS) == 0, n
        seen.add(got.messages)
    assert seen == {0, 2 * STEPS, 4 * STEPS}
    # Cut inside the header: not a log.
    with pytest.raises(LogError, match="not an MCAP file"):
        read_bytes(data[: header_end - 1])


def chunk_offsets(data: bytes) -> list[int]:
    return [off for off, op, _ in records(data) if op == 0x06]


@pytest.mark.parametrize("close", [True, False], ids=["closed", "cut"])
@pytest.mark.parametrize("change", [-1, +1, 1 << 40], ids=["shorter", "longer", "past-the-end"])
def test_a_bad_record_length_mid_file_stops_reading_there(tmp_path, close, change):
    data = write_log(tmp_path / "a.mcap", 3, close)
    second = chunk_offsets(data)[1]
    (length,) = struct.unpack_from("<Q", data, second + 1)
    bad = bytearray(data)
    struct.pack_into("<Q", bad, second + 1, length + change)
    with pytest.raises(LogCut) as e:
        read_bytes(bytes(bad))
    assert e.value.offset == second, str(e.value)
    assert e.value.messages == 2 * STEPS == e.value.log.messages
    assert f"log cut at byte {second}" in str(e.value) and f"{2 * STEPS} messages read" in str(e.value)
    assert e.value.unread == len(data) - second and f"the last {len(data) - second} bytes not read" in str(e.value)
    assert e.value.log["/cmd_vel"] == read_bytes(data)["/cmd_vel"][:STEPS]


def test_a_corrupt_byte_in_a_message_stops_reading_at_its_chunk(tmp_path):
    data = write_log(tmp_path / "a.mcap", 3, True)
    second = chunk_offsets(data)[1]
    # A digit of a /cmd_vel body in the second chunk: the JSON still parses
    # (0.103 -> 0.113), only the chunk's CRC can tell.
    at = data.index(b'"v": 0.103', second) + len(b'"v": 0.1')
    bad = bytearray(data)
    bad[at] ^= 0x02
    assert b'"v": 0.123' in bad
    with pytest.raises(LogCut, match=f"log cut at byte {second}: chunk CRC does not match") as e:
        read_bytes(bytes(bad))
    assert e.value.messages == 2 * STEPS and len(e.value.log["/cmd_vel"]) == STEPS


def test_a_missing_or_mistyped_field_names_channel_message_and_field(tmp_path):
    log = FlightLog(tmp_path / "f.mcap")
    for k in range(5):
        log.write("/cmd_vel", t=0.02 * k, v=0.1, omega=0.0, reason="track")
    log.write("/cmd_vel", t=0.1, v=0.1, reason="track")
    log.close()
    with pytest.raises(LogFieldError) as e:
        read_log(tmp_path / "f.mcap")
    assert (e.value.topic, e.value.index, e.value.field) == ("/cmd_vel", 5, "omega")
    assert str(e.value) == f"{tmp_path / 'f.mcap'}: /cmd_vel message 5: field 'omega' missing"

    log = FlightLog(tmp_path / "g.mcap")
    log.write("/pose", t=0.0, stamp=1.0, x=0.7, y=0.0, theta=0.0, valid=True)
    log.write("/pose", t=0.0, stamp=1.0, x="0.7", y=0.0, theta=0.0, valid=True)
    log.close()
    with pytest.raises(LogFieldError, match=r"/pose message 1: field 'x' is \"0.7\", not a number"):
        read_log(tmp_path / "g.mcap")


def plot(log: Path, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*EXE, "plot", str(log), "--out", str(out)], capture_output=True, text=True, timeout=120)


def test_plot_draws_a_corrupt_log_up_to_the_cut_and_refuses_a_missing_field(tmp_path):
    data = write_log(tmp_path / "a.mcap", 3, True)
    second = chunk_offsets(data)[1]
    bad = bytearray(data)
    bad[second + 200] ^= 0x40
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    p = plot(tmp_path / "bad.mcap", tmp_path / "fig")
    # Figures of what was read; one line saying where the log was cut; exit 2.
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and f"log cut at byte {second}" in p.stderr and f"{2 * STEPS} messages read" in p.stderr
    for name in ("xy.png", "tracking_errors.png", "commands.png"):
        assert (tmp_path / "fig" / name).read_bytes()[:4] == b"\x89PNG"

    log = FlightLog(tmp_path / "f.mcap")
    log.write("/cmd_vel", t=0.0, v=0.1, omega=0.0)
    log.close()
    p = plot(tmp_path / "f.mcap", tmp_path / "fig2")
    assert p.returncode == 2 and p.stderr == f"delaytrack: error: {tmp_path / 'f.mcap'}: /cmd_vel message 0: field 'reason' missing\n"
    assert not (tmp_path / "fig2" / "xy.png").exists()


def test_a_log_written_before_chunking_still_reads(tmp_path):
    # The format the node wrote before: unchunked JSON messages, no CRC.
    from mcap.writer import CompressionType, Writer

    with (tmp_path / "old.mcap").open("wb") as f:
        w = Writer(f, compression=CompressionType.NONE, use_chunking=False)
        w.start(profile="", library="delaytrack")
        cid = w.register_channel("/cmd_vel", "json", w.register_schema("delaytrack.cmd_vel", "jsonschema", b"{}"))
        for k in range(4):
            body = json.dumps({"t": k, "v": 0.1, "omega": 0.0, "reason": "track"}).encode()
            w.add_message(cid, log_time=k, publish_time=k, sequence=k, data=body)
        w.finish()
    got = read_log(tmp_path / "old.mcap")
    assert got.cut is None and [c["t"] for c in got["/cmd_vel"]] == [0, 1, 2, 3]


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 1 << 20), st.integers(1, 255)),
    st.tuples(st.just("set"), st.integers(0, 1 << 20), st.integers(0, 255)),
    st.tuples(st.just("insert"), st.integers(0, 1 << 20), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("delete"), st.integers(0, 1 << 20), st.integers(1, 64)),
    st.tuples(st.just("truncate"), st.integers(0, 1 << 20), st.just(0)),
)


def mutate(data: bytes, changes: list) -> bytes:
    b = bytearray(data)
    for kind, where, what in changes:
        i = where % (len(b) + 1)
        if kind == "flip" and i < len(b):
            b[i] ^= what
        elif kind == "set" and i < len(b):
            b[i] = what
        elif kind == "insert":
            b[i:i] = what
        elif kind == "delete":
            del b[i : i + what]
        elif kind == "truncate":
            del b[i:]
    return bytes(b)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["closed", "cut"]), changes=st.lists(mutation, min_size=1, max_size=4))
def test_a_mutated_log_gives_its_messages_or_a_log_error(logs, kind, changes):
    data = mutate(logs[kind], changes)
    whole = read_bytes(logs[kind])
    start = time.perf_counter()
    try:
        got = read_bytes(data)
    except LogError:
        return
    finally:
        assert time.perf_counter() - start < 1.0
    # Nothing invented: each channel is the original's, or a part of it
    # from its start (a cut).
    for topic, rows in got.items():
        assert rows == whole[topic][: len(rows)], topic
    assert got.messages == sum(len(r) for r in got.values())


# --- kill -9 of the node, for real -------------------------------------------


def env(domain: int) -> dict[str, str]:
    e = dict(os.environ)
    e["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"
    e["ROS_DOMAIN_ID"] = str(domain)
    return e


def test_sigkill_of_the_node_leaves_every_message_up_to_the_last_flush(tmp_path):
    domain = domain_for("sigkill")
    log = tmp_path / "killed.mcap"
    rate, flush_every = 50, 1.0
    robot = subprocess.Popen(
        [*EXE, "sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "60"],
        env=env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    node = subprocess.Popen(
        [*EXE, "node", "--scenario", str(SCENARIO), "--rate", str(rate), "--log", str(log)],
        env=env(domain),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # Until the node tracks (commands logged: a loaded machine starts
        # Python slowly), then 3.5 s more, then SIGKILL: the first commands
        # appear at a flush, so the kill falls half-way between two.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and node.poll() is None:
            if log.exists() and len(load_run(log).cmd_t) > 0:
                break
            time.sleep(0.2)
        if node.poll() is not None:
            raise AssertionError(f"the node ended before the kill (status {node.returncode}): {node.communicate()[1]!r}")
        time.sleep(3.5)
        killed_at = time.time()
        node.send_signal(signal.SIGKILL)
        node.wait(10)
    finally:
        if node.poll() is None:
            node.kill()
        node.wait(10)
        robot.send_signal(signal.SIGINT)
        out, err = robot.communicate(timeout=30)
    assert node.returncode == -signal.SIGKILL

    # The node's log is a rosbag2 MCAP; never raises: a cut, not corruption.
    bag = read_bag(log)
    run = load_run(log)
    assert bag.cut is not None and "no footer" in bag.cut and run.cut == bag.cut
    commands = run.cmd_t
    assert len(commands) > 2 * rate and run.pose_valid.sum() > 0
    # Up to within a flush of the kill: log times are the wall clock.
    last = max(commands[-1], run.pose_t[-1])
    assert killed_at - last < flush_every + 0.5, f"last message {killed_at - last:.2f} s before the kill"
    # Contiguous: no gap between commands longer than a few ticks.
    gaps = np.diff(commands)
    assert max(gaps) < 0.5, f"a gap of {max(gaps):.2f} s in the commands"
    # None missing: the robot obeyed every command the node published; the
    # log holds all of them but those written after its last flush.
    received = int(re.search(r"(\d+) commands", out).group(1))
    lost = received - len(commands)
    assert -2 <= lost <= rate * flush_every + 5, f"robot obeyed {received}, log holds {len(commands)}"
    # Sequences count from 0 on every channel (read_bag checks each against
    # its index), and the mcap library's reader sees the same messages.
    from mcap.stream_reader import StreamReader

    seen: dict[int, list[int]] = {}
    try:
        for record in StreamReader(log.open("rb"), validate_crcs=True).records:
            if type(record).__name__ == "Message":
                seen.setdefault(record.channel_id, []).append(record.sequence)
    except Exception:
        pass  # its reader stops at the incomplete last record
    assert sorted(len(s) for s in seen.values()) == sorted(info.count for info in bag.topics.values() if info.count)
    assert all(s == list(range(len(s))) for s in seen.values())

    p = subprocess.run([*EXE, "plot", str(log), "--out", str(tmp_path / "fig")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stderr.startswith("delaytrack: note: ") and "cut short at byte" in p.stderr and p.stderr.count("\n") == 1
    assert (tmp_path / "fig" / "commands.png").read_bytes()[:4] == b"\x89PNG"
    print(
        f"kill -9: {len(commands)} commands logged, {received} obeyed by the robot, "
        f"the last logged {killed_at - last:.2f} s before the kill"
    )
