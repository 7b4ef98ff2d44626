"""Resuming a sweep from hostile or damaged part files (delaytrack.sweep):
each part carries its spec's digest, run ids and a checksum of its rows; a
part that fails any check is renamed to *.rejected, named on one line of
stderr, and its runs are computed again, so the output is exactly the rows of
a clean run."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from delaytrack import ScenarioError
from delaytrack.sweep import _stamped, parse_spec, read_runs, run_sweep
from fuzzing import examples

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

# Four runs of 3 s at 10 ms (h/n = 0.12, 0.06, 0.04, 0.03 s: whole steps), one per part.
DOC = {
    "scenario": "paper",
    "chunk": 1,
    "parameters": {"predictor.stages": [1, 2, 3, 4], "simulation.step": [0.01], "simulation.duration": [3.0]},
}
# Another sweep with the same columns (its part has the same schema, other rows).
OTHER = {**DOC, "parameters": {**DOC["parameters"], "simulation.duration": [2.0]}}


def interrupted(out: Path, doc: dict = DOC) -> Path:
    """Runs the sweep until every part is written, then stops before the join."""

    def stop_at_the_end(done: int, total: int) -> None:
        if done == total:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(parse_spec(doc), out, progress=stop_at_the_end)
    parts = out.with_name(out.name + ".parts")
    assert sorted(p.name for p in parts.glob("part-*.parquet")) == [f"part-{k:06d}.parquet" for k in range(4)]
    return parts


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """The rows of an uninterrupted run of DOC."""
    return read_runs(run_sweep(parse_spec(DOC), tmp_path_factory.mktemp("clean") / "runs.parquet"))


def resume(out: Path) -> tuple[object, list[str], list[int]]:
    """Resumes the sweep: its rows, the warnings and the progress calls."""
    warnings: list[str] = []
    seen: list[int] = []
    run_sweep(parse_spec(DOC), out, progress=lambda d, t: seen.append(d), warn=warnings.append)
    return pq.read_table(out), warnings, seen


def assert_clean(table, clean) -> None:
    assert_clean_rows(table, clean, 4)


def assert_clean_rows(table, clean, n: int) -> None:
    """The output holds run ids 0..N-1 once each, in order, with a clean run's rows exactly."""
    assert table.column("run").to_pylist() == list(range(n))
    assert table.schema.remove_metadata().equals(clean.schema.remove_metadata())
    for name in clean.column_names:
        np.testing.assert_array_equal(table.column(name).to_numpy(), clean.column(name).to_numpy(), err_msg=name)
    # (Table.equals would call NaN unequal to itself: settling_time is NaN where a run does not settle.)


def assert_set_aside(parts: Path, name: str, warnings: list[str], reason: str) -> None:
    """One warning, naming the file and the reason; the file kept as *.rejected."""
    assert len(warnings) == 2, warnings  # the part set aside, then the directory kept
    line = warnings[0]
    assert "\n" not in line and str(parts / name) in line and reason in line, line
    assert (parts / f"{name}.rejected").is_file()
    assert "kept" in warnings[1] and f"{name}.rejected" in warnings[1]


def test_untouched_parts_are_taken_and_the_output_is_a_clean_runs(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    table, warnings, seen = resume(out)
    assert warnings == [] and seen == [4]  # nothing run again
    assert_clean(table, clean)
    assert not parts.exists()
    # The joined file carries the spec's digest and a checksum of all its rows.
    meta = table.schema.metadata
    assert meta[b"delaytrack.spec_digest"] == parse_spec(DOC).digest.encode()
    assert meta[b"delaytrack.runs"] == b"0:4"


def test_a_doctored_value_with_the_same_schema_is_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    part = pq.read_table(parts / "part-000001.parquet")  # keeps its metadata, old checksum included
    i = part.column_names.index("rms_position_error")
    pq.write_table(part.set_column(i, "rms_position_error", pa.array([123.0])), parts / "part-000001.parquet")
    table, warnings, seen = resume(out)
    assert 123.0 not in table.column("rms_position_error").to_pylist()
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000001.parquet", warnings, "bad checksum")
    assert seen == [3, 4]  # only the doctored chunk ran again


def test_a_part_copied_over_another_is_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    shutil.copyfile(parts / "part-000000.parquet", parts / "part-000001.parquet")
    table, warnings, seen = resume(out)
    assert_clean(table, clean)  # not [0, 0, 2, 3]
    assert_set_aside(parts, "part-000001.parquet", warnings, "duplicates run 0, already taken from part-000000.parquet")
    assert seen == [3, 4]


def test_a_part_holding_another_chunk_is_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    shutil.copyfile(parts / "part-000002.parquet", parts / "part-000001.parquet")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000001.parquet", warnings, "holds chunk 2 (run 2) but its name claims chunk 1 (run 1)")


@pytest.mark.parametrize("run_id, reason", [(7, "run 7 out of range (this sweep has runs 0-3)"), (-1, "run -1 out of range")])
def test_run_ids_out_of_range_are_set_aside(tmp_path, clean, run_id, reason):
    # A consistent part (its metadata and checksum recomputed) with a run id the sweep does not have.
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    part = pq.read_table(parts / "part-000001.parquet")
    moved = part.set_column(0, "run", pa.array([run_id], type=pa.int64()))
    pq.write_table(_stamped(moved.replace_schema_metadata(None), parse_spec(DOC), 1, run_id), parts / "part-000001.parquet")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000001.parquet", warnings, reason)


def test_a_run_column_unlike_its_recorded_ids_is_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    part = pq.read_table(parts / "part-000003.parquet")
    meta = part.schema.metadata
    moved = part.set_column(0, "run", pa.array([2], type=pa.int64()))
    # Checksum recomputed, but the metadata still says run 3.
    fresh = _stamped(moved.replace_schema_metadata(None), parse_spec(DOC), 3, 3)
    meta = {**meta, b"delaytrack.sha256": fresh.schema.metadata[b"delaytrack.sha256"]}
    pq.write_table(moved.replace_schema_metadata(meta), parts / "part-000003.parquet")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000003.parquet", warnings, "its run column is not the run 3 its metadata records")


def test_doctored_parameters_with_a_recomputed_checksum_are_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    part = pq.read_table(parts / "part-000002.parquet")
    i = part.column_names.index("predictor.stages")
    forged = part.set_column(i, "predictor.stages", pa.array([9], type=pa.int64())).replace_schema_metadata(None)
    pq.write_table(_stamped(forged, parse_spec(DOC), 2, 2), parts / "part-000002.parquet")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000002.parquet", warnings, "its parameter values are not the spec's for run 2")


def test_a_truncated_part_is_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    path = parts / "part-000002.parquet"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    table, warnings, seen = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000002.parquet", warnings, "unreadable (")
    assert (parts / "part-000002.parquet.rejected").read_bytes() == data[: len(data) // 2]  # kept as it was
    assert seen == [3, 4]


def test_an_empty_part_is_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    (parts / "part-000000.parquet").write_bytes(b"")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000000.parquet", warnings, "empty file (0 bytes)")


def test_a_part_of_another_spec_is_set_aside(tmp_path, clean):
    # The other sweep's part has the same columns and run id; only its digest tells it apart.
    other = interrupted(tmp_path / "other.parquet", OTHER)
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    assert pq.read_schema(other / "part-000001.parquet").equals(pq.read_schema(parts / "part-000001.parquet"), check_metadata=False)
    shutil.copyfile(other / "part-000001.parquet", parts / "part-000001.parquet")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000001.parquet", warnings, f"foreign: from the sweep with spec digest {parse_spec(OTHER).digest!r}")


def test_a_part_without_sweep_metadata_is_set_aside(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    pq.write_table(pq.read_table(parts / "part-000001.parquet").replace_schema_metadata(None), parts / "part-000001.parquet")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000001.parquet", warnings, "foreign: no sweep metadata")


def _cast_rms(t):
    i = t.column_names.index("rms_position_error")
    return t.set_column(i, "rms_position_error", t.column(i).cast(pa.float32()))


def _rename_rms(t):
    return t.rename_columns(["rms" if c == "rms_position_error" else c for c in t.column_names])


@pytest.mark.parametrize(
    "change, reason",
    [
        (_cast_rms, "other schema (rms_position_error: float where rms_position_error: double is expected)"),
        (_rename_rms, "other schema (rms: double where rms_position_error: double is expected)"),
        (lambda t: t.append_column("extra", pa.array([1.0])), "other schema (13 columns, not 12)"),
        (lambda t: t.drop_columns(["end_time"]), "other schema (11 columns, not 12)"),
    ],
)
def test_a_part_of_another_schema_is_set_aside(tmp_path, clean, change, reason):
    # Its metadata (digest, checksum) kept: only the columns differ.
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    part = pq.read_table(parts / "part-000003.parquet")
    pq.write_table(change(part).replace_schema_metadata(part.schema.metadata), parts / "part-000003.parquet")
    table, warnings, _ = resume(out)
    assert_clean(table, clean)
    assert_set_aside(parts, "part-000003.parquet", warnings, reason)


def test_a_stray_copy_is_set_aside_and_a_second_rejection_keeps_the_first(tmp_path, clean):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    shutil.copyfile(parts / "part-000001.parquet", parts / "part-000001 (copy).parquet")
    (parts / "part-000001.parquet.rejected").write_bytes(b"an earlier rejection")
    (parts / "part-000001.parquet").write_bytes(b"PAR1 not really")
    table, warnings, seen = resume(out)
    assert_clean(table, clean)
    assert seen == [3, 4]
    assert len(warnings) == 3 and "kept" in warnings[2], warnings
    assert "part-000001 (copy).parquet" in warnings[0] and "is not named part-NNNNNN.parquet" in warnings[0]
    assert "part-000001.parquet: set aside as part-000001.parquet.rejected.1: unreadable" in warnings[1]
    assert (parts / "part-000001.parquet.rejected").read_bytes() == b"an earlier rejection"
    assert (parts / "part-000001.parquet.rejected.1").read_bytes() == b"PAR1 not really"
    assert (parts / "part-000001 (copy).parquet.rejected").is_file()


@pytest.mark.parametrize("marker", [b"{not json", b"\xff\xfe", None])
def test_an_unreadable_or_missing_marker_falls_back_on_each_parts_digest(tmp_path, clean, marker):
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    if marker is None:
        (parts / "spec.json").unlink()
    else:
        (parts / "spec.json").write_bytes(marker)
    table, warnings, seen = resume(out)
    assert_clean(table, clean)
    assert seen == [4]  # every part passed its own checks
    assert len(warnings) in (1, 2) and "spec.json" in warnings[0], warnings


def test_a_changed_spec_does_not_reuse_parts(tmp_path):
    out = tmp_path / "runs.parquet"
    interrupted(out)
    with pytest.raises(ScenarioError, match="holds the parts of a different sweep"):
        run_sweep(parse_spec(OTHER), out)


def test_parts_are_fsynced_before_the_rename_and_the_directory_after(tmp_path, monkeypatch):
    events: list[tuple[str, str]] = []
    fsync, replace = os.fsync, os.replace

    def spy_fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        return fsync(fd)

    def spy_replace(src, dst):
        events.append(("replace", f"{src} -> {dst}"))
        return replace(src, dst)

    monkeypatch.setattr(os, "fsync", spy_fsync)
    monkeypatch.setattr(os, "replace", spy_replace)
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    for k in range(4):
        part = parts / f"part-{k:06d}.parquet"
        tmp = f"{part}.{os.getpid()}.tmp"
        i = events.index(("fsync", tmp))
        assert events[i + 1] == ("replace", f"{tmp} -> {part}")
        assert events[i + 2] == ("fsync", str(parts))
    run_sweep(parse_spec(DOC), out, warn=lambda line: pytest.fail(line))
    tmp = f"{out}.{os.getpid()}.tmp"
    i = events.index(("fsync", tmp))
    assert events[i + 1 : i + 3] == [("replace", f"{tmp} -> {out}"), ("fsync", str(tmp_path))]


def test_the_command_warns_on_one_line_and_exits_0(tmp_path, clean):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'scenario = "paper"\nchunk = 1\n[parameters]\n"predictor.stages" = [1, 2, 3, 4]\n'
        '"simulation.step" = [0.01]\n"simulation.duration" = [3.0]\n'
    )
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    shutil.copyfile(parts / "part-000000.parquet", parts / "part-000002.parquet")
    exe = [sys.executable, "-m", "delaytrack.cli", "sweep", str(spec), "--out", str(out), "--quiet"]
    p = subprocess.run(exe, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 2, p.stderr
    assert lines[0] == (
        f"delaytrack: warning: {parts / 'part-000002.parquet'}: set aside as part-000002.parquet.rejected: "
        "duplicates run 0, already taken from part-000000.parquet; its runs are computed again"
    )
    assert lines[1].startswith(f"delaytrack: warning: {parts} kept")
    assert "4 runs" in p.stdout
    assert_clean(pq.read_table(out), clean)


def test_kill_9_mid_sweep_keeps_every_finished_part_and_resumes_to_a_clean_runs_rows(tmp_path):
    # Twenty-four one-run chunks of 240 s at 10 ms: the command is killed once two parts are in.
    n = 24
    params = {"noise.seed": list(range(n)), "noise.position": [1e-3], "simulation.step": [0.01], "simulation.duration": [240.0]}
    doc = {**DOC, "parameters": params}
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "paper"\nchunk = 1\n[parameters]\n' + "".join(f'"{k}" = {v}\n' for k, v in params.items()))
    out = tmp_path / "runs.parquet"
    parts = out.with_name(out.name + ".parts")
    exe = [sys.executable, "-m", "delaytrack.cli", "sweep", str(spec), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(exe, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while len(list(parts.glob("part-*.parquet"))) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.001)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL and not out.exists()
    kept = sorted(p.name for p in parts.glob("part-*.parquet"))
    assert 2 <= len(kept) < n, kept
    # Every part that made it is whole and passes its checks on resuming.
    warnings: list[str] = []
    seen: list[int] = []
    run_sweep(parse_spec(doc), out, progress=lambda d, t: seen.append(d), warn=warnings.append)
    assert warnings == [] and seen[0] == len(kept)
    clean = read_runs(run_sweep(parse_spec(doc), tmp_path / "clean.parquet"))
    assert_clean_rows(pq.read_table(out), clean, n)
    assert not parts.exists()


def test_leftovers_of_a_killed_write_are_not_taken(tmp_path, clean):
    # A temporary file the rename never reached (a part cut mid-write) is ignored, then removed.
    out = tmp_path / "runs.parquet"
    parts = interrupted(out)
    data = (parts / "part-000003.parquet").read_bytes()
    (parts / "part-000003.parquet").rename(parts / "part-000003.parquet.4242.tmp")
    (parts / "part-000003.parquet.4242.tmp").write_bytes(data[:100])
    table, warnings, seen = resume(out)
    assert warnings == [] and seen == [3, 4]
    assert_clean(table, clean)
    assert not parts.exists()


def test_an_output_that_is_a_directory_is_refused_before_any_run(tmp_path):
    (tmp_path / "runs.parquet").mkdir()
    with pytest.raises(ScenarioError, match="is a directory"):
        run_sweep(parse_spec(DOC), tmp_path / "runs.parquet", progress=lambda d, t: pytest.fail("ran"))


# --- random damage ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def finished_parts(tmp_path_factory) -> dict[str, bytes]:
    """The bytes of an interrupted sweep's four parts and marker."""
    parts = interrupted(tmp_path_factory.mktemp("damage") / "runs.parquet")
    return {p.name: p.read_bytes() for p in parts.iterdir()}


damage = st.lists(
    st.tuples(
        st.sampled_from(["flip", "truncate", "copy", "delete", "zero"]),
        st.integers(0, 3),  # the part
        st.integers(0, 3),  # the other part (copy)
        st.floats(0, 1, exclude_max=True),  # where in the file
        st.integers(1, 255),  # the xor of a flipped byte
    ),
    min_size=1,
    max_size=5,
)


@settings(max_examples=examples(25), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edits=damage)
# Found by `make fuzz`: with pyarrow 26 this flip lands in a column name of
# the part's schema, which pyarrow then fails to decode as UTF-8.
@example(edits=[("flip", 0, 0, 0.25, 128)])
def test_any_damage_to_the_parts_resumes_to_a_clean_runs_rows(tmp_path_factory, finished_parts, clean, edits):
    out = tmp_path_factory.mktemp("damaged") / "runs.parquet"
    parts = out.with_name(out.name + ".parts")
    parts.mkdir()
    for name, data in finished_parts.items():
        (parts / name).write_bytes(data)
    deleted = set()
    for op, k, other, where, xor in edits:
        path = parts / f"part-{k:06d}.parquet"
        if not path.exists():
            continue
        data = bytearray(path.read_bytes())
        i = int(where * len(data)) if data else 0
        if op == "flip" and data:
            data[i] ^= xor
        elif op == "truncate":
            del data[i:]
        elif op == "zero":
            data[i : i + 64] = bytes(len(data[i : i + 64]))
        elif op == "copy":
            data = bytearray(finished_parts[f"part-{other:06d}.parquet"])
        elif op == "delete":
            path.unlink()
            deleted.add(k)
            continue
        path.write_bytes(bytes(data))
    table, warnings, seen = resume(out)
    assert_clean(table, clean)  # whatever was done to the parts
    set_aside = [w for w in warnings if ": set aside as " in w]
    assert all("\n" not in w and w.isprintable() for w in warnings)
    assert len(set_aside) == (len(list(parts.glob("*.rejected"))) if parts.exists() else 0)
    assert seen[0] == 4 - len(set_aside) - len(deleted)  # every other part was taken as it was
