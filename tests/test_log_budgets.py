"""The log tools (identify, plot, export) on hostile rosbag2 MCAP files:
streamed within budgets, refusals that name the budget, exports that keep
every topic apart and never overwrite or follow a link. The files are
built byte by byte (tests/hostile_logs.py), small; bench/log_memory.py
runs the full-size ones and measures peak RSS."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
os.environ["CYCLONEDDS_URI"] = f"file://{ROOT / 'dds' / 'loopback.xml'}"

import hostile_logs as h  # noqa: E402
from delaytrack.identify import IdentificationError, identify_delay  # noqa: E402
from delaytrack.logs import bag, logdata, walker  # noqa: E402
from delaytrack.ros import msgs  # noqa: E402

EXE = [sys.executable, "-m", "delaytrack.cli"]


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120)


def one_line(p: subprocess.CompletedProcess[str]) -> bool:
    return p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


# --------------------------------------------------------------------------
# Memory: a stream into arrays, not a list of messages
# --------------------------------------------------------------------------


def test_a_run_is_read_into_arrays_not_message_objects(tmp_path: Path) -> None:
    # 2×10⁶ tiny messages once took 2 to 3.5 GB: every message kept as
    # Python objects (about 1 kB each). Read as a stream, a message costs
    # the arrays' few tens of bytes; the peak is those and one chunk.
    n = 40_000
    log = h.many_messages(tmp_path / "tiny.mcap", n, per_chunk=2_000)
    tracemalloc.start()
    try:
        run = logdata.load_run(log)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(run.cmd_t) == len(run.pose_t) == n // 2
    assert np.all(np.diff(run.pose_t) > 0) and np.allclose(run.pose_stamp, run.pose_t, rtol=0, atol=1e-6)
    # Arrays: t, order (8 B each), stamp (8 B), 4 values (32 B) a pose; the
    # chunk of 2,000 records (~200 kB) and its decompressed copy besides.
    assert peak / n < 150, f"{peak / n:.0f} bytes a message"


def test_export_streams_rows_to_disk(tmp_path: Path) -> None:
    n = 40_000
    log = h.many_messages(tmp_path / "tiny.mcap", n, per_chunk=2_000)
    tracemalloc.start()
    try:
        written, cut, notes = logdata.export_csv(log, tmp_path / "csv")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sorted((p.name, rows) for p, rows in written) == [("cmd_vel.csv", n // 2), ("pose.csv", n // 2)]
    assert cut is None and notes == []
    # The row offsets, times and widths (24 B a row) are all that is kept.
    assert peak / n < 100, f"{peak / n:.0f} bytes a message"
    lines = (tmp_path / "csv" / "pose.csv").read_text().splitlines()
    assert len(lines) == n // 2 + 1 and lines[0].startswith("t,header.stamp.sec,header.stamp.nanosec,header.frame_id,pose.position.x")


def test_an_old_json_log_is_read_into_arrays_too(tmp_path: Path) -> None:
    n = 20_000
    log = h.json_log(tmp_path / "old.mcap", n, per_chunk=1_000)
    tracemalloc.start()
    try:
        run = logdata.load_run(log)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert run.kind == "json" and len(run.pose_t) == n and run.pose_valid.all() and run.x[-1] == pytest.approx(0.001 * (n - 1))
    # Kept as dicts, a message took over 600 bytes.
    assert peak / n < 150, f"{peak / n:.0f} bytes a message"
    written, _, _ = logdata.export_csv(log, tmp_path / "csv")
    assert ("pose.csv", n) in [(p.name, rows) for p, rows in written]


def _example(cls: type, k: int) -> object:
    """A message of ``cls`` with every float field a different value."""
    msg = cls()
    names = bag.flat_getter(cls)[0]  # type: ignore[index]
    for i, name in enumerate(names):
        *path, last = name.replace("[", ".[").split(".")
        obj = msg
        for part in path:
            obj = obj[int(part[1:-1])] if part.startswith("[") else getattr(obj, part)
        if last.startswith("["):
            obj[int(last[1:-1])] = 0.5 * i + k
        elif isinstance(getattr(obj, last), float):
            setattr(obj, last, 0.25 * i - k)
        elif isinstance(getattr(obj, last), str):
            setattr(obj, last, f"frame{k}" * (k + 1))
        else:
            setattr(obj, last, 1000 * k + i)
    return msg


@pytest.mark.parametrize("cls", sorted(bag._FLAT_RAW, key=lambda c: c.__name__), ids=lambda c: c.__name__)
def test_values_read_without_building_the_message_are_the_messages(cls: type) -> None:
    # What the streaming readers take straight from the CDR is what the
    # decoded message gives, to the bit.
    for k in range(3):
        msg = _example(cls, k)
        payload = bag.encode(msg)
        flat = bag.flat_getter(cls)
        assert flat is not None and bag.flat_values(cls, payload) == tuple(bag.flatten(msg).values()) == flat[1](msg)
        planar = bag.planar_values(cls, payload)
        decoded = bag.decode(cls, payload)
        if isinstance(decoded, msgs.PoseStamped | msgs.Odometry):
            st = decoded.header.stamp
            assert planar == (st.sec, st.nanosec, *bag.planar_pose(decoded))
        elif isinstance(decoded, msgs.Twist | msgs.TwistStamped):
            assert planar == bag.planar_command(decoded)
        else:
            assert planar is None
    assert bag.flat_values(cls, b"\x00\x01\x00\x00") is None  # too short: left to the decoder


# --------------------------------------------------------------------------
# The message budget
# --------------------------------------------------------------------------


def test_a_bag_over_the_message_budget_is_refused_by_name(tmp_path: Path) -> None:
    # 10⁷ messages once ended in a MemoryError (exit 1). A bag without a
    # summary is counted before it is decoded; over the budget, one line.
    log = h.many_messages(tmp_path / "many.mcap", 2_001, per_chunk=500)
    for command in ("identify", "plot", "export"):
        out = [] if command == "identify" else ["--out", str(tmp_path / command)]
        p = cli(command, str(log), *out, "--max-messages", "2000")
        assert one_line(p) and "over 2000 messages, the message budget" in p.stderr and "--max-messages" in p.stderr, p.stderr
    assert not list((tmp_path / "export").glob("*.csv")), "nothing is exported from a refused log"
    with pytest.raises(bag.BagTooLarge) as e:
        bag.read_bag(log, budget=walker.Budget(messages=2_000))
    assert e.value.budget == "messages"
    # At the budget it reads.
    run = logdata.load_run(log, budget=walker.Budget(messages=2_001))
    assert len(run.cmd_t) + len(run.pose_t) == 2_001


def test_a_closed_bag_over_the_budget_is_refused_from_its_summary(tmp_path: Path) -> None:
    path = tmp_path / "stats.mcap"
    with bag.BagWriter(path) as w:
        w.add_topic("/cmd_vel", msgs.Twist)
        for k in range(301):
            w.write("/cmd_vel", msgs.twist(0.1, 0.0), h.T0 + k * 10_000_000)
    with pytest.raises(bag.BagTooLarge, match="its summary counts 301 messages, over the budget of 300"):
        bag.read_bag(path, budget=walker.Budget(messages=300))
    assert len(bag.read_bag(path, budget=walker.Budget(messages=301)).messages) == 301


def test_a_summary_that_counts_too_few_messages_stops_the_walk_there(tmp_path: Path) -> None:
    # The statistics are believed only as far as the walk bears them out: a
    # file that says 10 messages is not walked past its 11th.
    path = tmp_path / "stats.mcap"
    with bag.BagWriter(path) as w:
        w.add_topic("/cmd_vel", msgs.Twist)
        for k in range(300):
            w.write("/cmd_vel", msgs.twist(0.1, 0.0), h.T0 + k * 10_000_000)
    data = bytearray(path.read_bytes())
    start = int.from_bytes(data[-28:-20], "little")  # the footer's summary start
    pos = start
    while data[pos] != 0x0B:  # to the Statistics record
        pos += 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
    data[pos + 9 : pos + 17] = (10).to_bytes(8, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(bag.BagCorrupt, match="more messages than the 10 the summary counts"):
        bag.read_bag(path)


def test_the_default_budget_is_documented_with_its_figure() -> None:
    text = (ROOT / "docs" / "safety.md").read_text()
    b = walker.DEFAULT_BUDGET
    for figure in (f"{b.messages:,}", f"{b.chunk_bytes // walker.MiB} MiB", f"{b.path_poses:,}"):
        assert figure in text, figure


# --------------------------------------------------------------------------
# Paths: poses counted before they are decoded
# --------------------------------------------------------------------------


def test_three_million_pose_paths_in_a_small_file_are_refused_quickly(tmp_path: Path) -> None:
    # Three nav_msgs/Path of 10⁶ poses, 24 kB of zstd: once 3 GB and over
    # 180 s. Each chunk says it expands to 80 MB, over the chunk budget:
    # refused before it is decompressed.
    log = h.huge_paths(tmp_path / "paths.mcap", 3, 1_000_000)
    assert log.stat().st_size < 30_000
    t0 = time.perf_counter()
    p = cli("export", str(log), "--out", str(tmp_path / "csv"))
    assert one_line(p) and "over the budget of 67108864 bytes a chunk" in p.stderr, p.stderr
    assert time.perf_counter() - t0 < 20


def test_a_path_over_the_pose_budget_is_refused_before_decoding(tmp_path: Path) -> None:
    log = h.huge_paths(tmp_path / "plan.mcap", 1, 100_001)
    with pytest.raises(bag.BagTooLarge, match=r"/plan message 0 is a path of 100001 poses, over the budget of 100000") as e:
        bag.read_bag(log)
    assert e.value.budget == "path_poses"
    # Poses count against the message budget too.
    small = h.huge_paths(tmp_path / "small.mcap", 2, 600)
    with pytest.raises(bag.BagTooLarge, match="messages and path poses"):
        bag.read_bag(small, budget=walker.Budget(messages=1_000))
    data = bag.read_bag(small, budget=walker.Budget(messages=1_202))
    assert [len(m.msg.poses) for m in data.messages] == [600, 600]


def test_a_path_that_declares_more_poses_than_its_bytes_hold_is_corrupt(tmp_path: Path) -> None:
    payload = bytearray(h.path(10))
    payload[24:28] = (90_000).to_bytes(4, "little")  # the sequence length, after the header
    log = tmp_path / "liar.mcap"
    log.write_bytes(h.preamble((3,)) + h.chunk(h.message(3, 0, h.T0, bytes(payload)), h.T0, h.T0) + h.closing())
    with pytest.raises(bag.BagCorrupt, match="declares 90000 poses in 828 bytes"):
        bag.read_bag(log)


# --------------------------------------------------------------------------
# Chunks that lie about their size
# --------------------------------------------------------------------------


def test_an_lz4_chunk_that_expands_past_its_size_is_stopped_there(tmp_path: Path) -> None:
    # It says 1,000 bytes and expands to 64 MiB (once 2.8 GB for a larger
    # one): decompressed to 1,001 bytes and refused as corrupt.
    log = h.lying_lz4(tmp_path / "lz4.mcap", 1000, 64 << 20)
    tracemalloc.start()
    try:
        with pytest.raises(bag.BagCorrupt, match="chunk expands to more than the 1000 bytes its header says") as e:
            bag.read_bag(log)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < (4 << 20) + 2 * log.stat().st_size, peak
    assert e.value.offset == len(h.preamble((1,)))


def test_a_zstd_chunk_whose_frame_disagrees_with_its_size_is_corrupt(tmp_path: Path) -> None:
    import zstandard

    records = h.message(1, 0, h.T0, h.twist(0.1, 0.1))
    # The frame says 10 MB; the chunk says the records' size.
    stored = zstandard.ZstdCompressor().compress(records + bytes(10_000_000))
    log = tmp_path / "zstd.mcap"
    log.write_bytes(h.preamble((1,)) + h.chunk(records, h.T0, h.T0, "zstd", stored=stored) + h.closing())
    with pytest.raises(bag.BagCorrupt, match="its compressed frame 10000083"):
        bag.read_bag(log)
    # Without a content size in the frame, the bounded decompression stops it.
    stored = zstandard.ZstdCompressor(write_content_size=False).compress(records + bytes(10_000_000))
    log.write_bytes(h.preamble((1,)) + h.chunk(records, h.T0, h.T0, "zstd", stored=stored) + h.closing())
    with pytest.raises(bag.BagCorrupt, match="chunk expands to more than the 83 bytes"):
        bag.read_bag(log)


def test_a_chunk_over_the_chunk_budget_is_refused_before_decompressing(tmp_path: Path) -> None:
    records = b"".join(h.message(1, k, h.T0 + k, h.twist(0.0, 0.0)) for k in range(1000))
    log = tmp_path / "big.mcap"
    log.write_bytes(h.preamble((1,)) + h.chunk(records, h.T0, h.T0 + 999) + h.closing())
    with pytest.raises(bag.BagTooLarge, match=f"holds {len(records)} bytes uncompressed, over the budget of 1000 bytes a chunk"):
        bag.read_bag(log, budget=walker.Budget(chunk_bytes=1000))
    with pytest.raises(bag.BagTooLarge, match="over 1000 bytes of uncompressed records"):
        bag.read_bag(log, budget=walker.Budget(total_bytes=1000))
    assert len(bag.read_bag(log).messages) == 1000


# --------------------------------------------------------------------------
# identify's search range
# --------------------------------------------------------------------------


def test_identify_bounds_its_search_range(tmp_path: Path) -> None:
    # --max-delay 1e9 once asked for 745 GiB. Refused before the log is read.
    log = h.many_messages(tmp_path / "log.mcap", 100, per_chunk=50)
    t0 = time.perf_counter()
    p = cli("identify", str(log), "--max-delay", "1e9")
    assert one_line(p) and "max_delay 1e+09 s is over the 10 s searched at most" in p.stderr, p.stderr
    assert time.perf_counter() - t0 < 20
    p = cli("identify", str(log), "--max-delay", "10")
    assert p.returncode == 2 and "barely moves" in p.stderr, p.stderr  # read, then found static
    t = np.arange(100) * 0.02
    with pytest.raises(IdentificationError, match="max_lag 11 s is over"):
        identify_delay(t, t, t, t, t, t, t, max_lag=11.0)


# --------------------------------------------------------------------------
# export: one file per topic, never over a file or through a link
# --------------------------------------------------------------------------


def _three_topics(path: Path) -> Path:
    with bag.BagWriter(path) as w:
        for name in ("/a/b", "/a_b", "/a.b"):
            w.add_topic(name, msgs.Twist)
        k = 0
        for name, n in (("/a/b", 3), ("/a_b", 4), ("/a.b", 4)):
            for _ in range(n):
                w.write(name, msgs.twist(0.1 * k, 0.0), h.T0 + k * 1_000_000)
                k += 1
    return path


def test_export_keeps_every_topic_apart(tmp_path: Path) -> None:
    # /a/b, /a_b and /a.b once all went to a_b.csv: 8 of 11 rows lost.
    log = _three_topics(tmp_path / "three.mcap")
    p = cli("export", str(log), "--out", str(tmp_path / "csv"))
    assert p.returncode == 0, p.stderr
    files = {f.name: len(f.read_text().splitlines()) - 1 for f in (tmp_path / "csv").glob("*.csv")}
    assert files == {"a.b.csv": 3, "a_b.csv": 4, "a%2Eb.csv": 4}
    assert sum(files.values()) == 11
    for name in files:
        assert logdata.csv_name(logdata.topic_of_csv_name(name)) == name


@pytest.mark.parametrize(
    "topic",
    ["/cmd_vel", "/a/b", "/a_b", "/a.b", "/a__b", "/a%2Eb", "/ü/β", "/", "no_slash", "%00x", "/a b", "/-x", "/.hidden", "//x"],
)
def test_the_csv_name_escaping_is_reversible(topic: str) -> None:
    name = logdata.csv_name(topic)
    assert logdata.topic_of_csv_name(name) == topic
    assert "/" not in name and name.endswith(".csv")


def test_the_csv_names_of_distinct_topics_differ() -> None:
    topics = ["/a/b", "/a_b", "/a.b", "/a__b", "/a%2Eb", "a/b", "a.b", "/a/b/", "/A/b"]
    assert len({logdata.csv_name(t) for t in topics}) == len(topics)


def test_export_never_overwrites_without_force(tmp_path: Path) -> None:
    log = _three_topics(tmp_path / "three.mcap")
    out = tmp_path / "csv"
    out.mkdir()
    (out / "a_b.csv").write_text("mine\n")
    p = cli("export", str(log), "--out", str(out))
    assert one_line(p) and "a_b.csv: exists; not overwritten (--force to replace it)" in p.stderr, p.stderr
    assert (out / "a_b.csv").read_text() == "mine\n"
    assert sorted(f.name for f in out.iterdir()) == ["a_b.csv"], "nothing else written, no temporary left"
    p = cli("export", str(log), "--out", str(out), "--force")
    assert p.returncode == 0, p.stderr
    assert len((out / "a_b.csv").read_text().splitlines()) == 5


def test_export_never_writes_through_a_link(tmp_path: Path) -> None:
    log = _three_topics(tmp_path / "three.mcap")
    out = tmp_path / "csv"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep\n")
    (out / "a.b.csv").symlink_to(victim)
    for force in ([], ["--force"]):
        p = cli("export", str(log), "--out", str(out), *force)
        assert one_line(p) and "a.b.csv: is a symbolic link; not written through or replaced" in p.stderr, p.stderr
        assert victim.read_text() == "keep\n" and (out / "a.b.csv").is_symlink()
    (out / "a.b.csv").unlink()
    (out / "a.b.csv").mkdir()
    p = cli("export", str(log), "--out", str(out), "--force")
    assert one_line(p) and "exists and is not a regular file" in p.stderr, p.stderr
    assert sorted(f.name for f in out.iterdir()) == ["a.b.csv"]


# --------------------------------------------------------------------------
# Schema encodings delaytrack does not read
# --------------------------------------------------------------------------


def test_a_schema_encoding_not_read_is_noted_and_skipped(tmp_path: Path) -> None:
    # A schema of encoding omgidl was once decoded as ros2msg without a word.
    records = b"".join(
        h.message(
            1 + k % 2,
            k // 2,
            h.T0 + k * 10_000_000,
            h.twist(0.1, 0.1) if k % 2 == 0 else h.pose_stamped(h.T0 + k * 10_000_000, 0.01 * k, 0.0),
        )
        for k in range(40)
    )
    head = h.MAGIC + h.header() + h.schema(1, "geometry_msgs/msg/Twist") + h.channel(1, 1, "/cmd_vel")
    head += h.schema(2, "geometry_msgs/msg/PoseStamped", "omgidl") + h.channel(2, 2, "/pose")
    log = tmp_path / "idl.mcap"
    log.write_bytes(head + h.chunk(records, h.T0, h.T0 + 39 * 10_000_000) + h.closing())
    data = bag.read_bag(log)
    assert "schema encoding 'omgidl'" in data.skipped["/pose"] and not data.topics["/pose"].known
    assert {m.topic for m in data.messages} == {"/cmd_vel"}
    p = cli("export", str(log), "--out", str(tmp_path / "csv"))
    assert p.returncode == 0 and "note: /pose: not exported (/pose: schema encoding 'omgidl'" in p.stderr, p.stderr
    assert sorted(f.name for f in (tmp_path / "csv").iterdir()) == ["cmd_vel.csv"]
    p = cli("plot", str(log), "--out", str(tmp_path / "fig"), "--pose-topic", "/pose")
    assert one_line(p) and "schema encoding 'omgidl'" in p.stderr and "cannot be the pose topic" in p.stderr, p.stderr
    p = cli("plot", str(log), "--out", str(tmp_path / "fig"))
    assert one_line(p) and "no pose topic" in p.stderr, p.stderr
    with pytest.raises(logdata.RunError, match="no pose topic"):
        logdata.load_run(log)


def test_the_note_of_a_skipped_schema_reaches_stderr(tmp_path: Path) -> None:
    # With a pose topic that is read, the one that is not is named in a note.
    records = []
    for k in range(60):
        t = h.T0 + k * 10_000_000
        records.append(h.message(1, k, t, h.twist(0.1, 0.1)))
        records.append(h.message(2, k, t, h.pose_stamped(t, 0.01 * k, 0.0)))
        records.append(h.message(3, k, t, h.pose_stamped(t, 0.01 * k, 0.0)))
    head = h.MAGIC + h.header() + h.schema(1, "geometry_msgs/msg/Twist") + h.channel(1, 1, "/cmd_vel")
    head += h.schema(2, "geometry_msgs/msg/PoseStamped") + h.channel(2, 2, "/pose")
    head += h.schema(3, "geometry_msgs/msg/PoseStamped", "omgidl") + h.channel(3, 3, "/mocap/pose")
    log = tmp_path / "two.mcap"
    log.write_bytes(head + h.chunk(b"".join(records), h.T0, h.T0 + 59 * 10_000_000) + h.closing())
    run = logdata.load_run(log)
    assert run.pose_topic == "/pose" and len(run.pose_t) == 60
    assert run.notes == ["/mocap/pose: schema encoding 'omgidl', which delaytrack does not read (it reads ros2msg); not decoded"]
    p = cli("plot", str(log), "--out", str(tmp_path / "fig"))
    assert p.returncode == 0 and p.stderr.count("\n") == 1 and "note: /mocap/pose: schema encoding 'omgidl'" in p.stderr, p.stderr


# --------------------------------------------------------------------------
# A corrupt chunk: what came before it stays, what was in it does not
# --------------------------------------------------------------------------


def test_a_corrupt_chunk_takes_back_what_it_delivered(tmp_path: Path) -> None:
    good = b"".join(h.message(1, k, h.T0 + k, h.twist(0.1, 0.0)) for k in range(10))
    bad = b"".join(h.message(1, 10 + k, h.T0 + 10 + k, h.twist(0.1, 0.0)) for k in range(10))
    bad += h.record(0x02, b"")  # a Footer inside a chunk: corrupt, after 10 messages were delivered
    log = tmp_path / "bad.mcap"
    log.write_bytes(h.preamble((1,)) + h.chunk(good, h.T0, h.T0 + 9) + h.chunk(bad, h.T0 + 10, h.T0 + 19) + h.closing())
    with pytest.raises(logdata.RunCorrupt) as e:
        logdata.load_run(log)
    assert len(e.value.run.cmd_t) == 10 and "a Footer record inside a chunk (in the chunk's compressed records)" in str(e.value)
    with pytest.raises(logdata.RunCorrupt):
        logdata.export_csv(log, tmp_path / "csv")
    assert len((tmp_path / "csv" / "cmd_vel.csv").read_text().splitlines()) == 11
    assert sorted(f.name for f in (tmp_path / "csv").iterdir()) == ["cmd_vel.csv"]


def test_extreme_values_read_without_a_crash(tmp_path: Path) -> None:
    # Log times are u64 (up to 2^64 − 1 ns); a JSON integer may be too
    # large for a float. Neither may take a reader down with an OverflowError.
    top = 2**64 - 1
    records = h.message(1, 0, top - 1, h.twist(0.1, 0.0)) + h.message(2, 0, top, h.pose_stamped(h.T0, 1.0, 2.0))
    log = tmp_path / "late.mcap"
    log.write_bytes(h.preamble() + h.chunk(records, top - 1, top) + h.closing())
    run = logdata.load_run(log)
    assert run.cmd_t.tolist() == [(top - 1) * 1e-9] and run.x.tolist() == [1.0]
    written, _, _ = logdata.export_csv(log, tmp_path / "csv")
    assert sorted(rows for _, rows in written) == [1, 1]
    import json

    def pose(k: int) -> bytes:
        x = 10**400 if k == 5 else 0.001 * k
        return json.dumps({"t": k * 0.01, "stamp": k * 0.01, "x": x, "y": 0.0, "theta": 0.0, "valid": True}).encode()

    old = tmp_path / "old.mcap"
    head = h.MAGIC + h.header("", "delaytrack") + h.channel(1, 0, "/pose", "json")
    old.write_bytes(head + h.chunk(b"".join(h.message(1, k, h.T0 + k, pose(k)) for k in range(20)), h.T0, h.T0 + 19) + h.closing())
    run = logdata.load_run(old)
    assert run.kind == "json" and run.x[5] == np.inf and len(run.x) == 20
    p = cli("identify", str(old))
    assert one_line(p), p.stderr
