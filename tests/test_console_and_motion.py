"""The node's console (delaytrack.ros.console) and its check that poses
move as the commands ask (delaytrack.ros.motion_check), without DDS."""

from __future__ import annotations

import fcntl
import os
import time

from delaytrack.ros.console import CAPACITY, Console, clip
from delaytrack.ros.motion_check import MIN_DISTANCE, REASON, MotionCheck


def test_clip_cuts_and_escapes() -> None:
    assert clip("abc") == "'abc'"
    assert clip("a\nb\x1b") == "'a\\nb\\x1b'"
    cut = clip("x" * 1000)
    assert cut == "'" + "x" * 80 + "…' (1000 characters)"


def test_a_full_stream_drops_lines_without_waiting_and_counts_them() -> None:
    read_end, write_end = os.pipe()
    fcntl.fcntl(write_end, fcntl.F_SETPIPE_SZ, 4096)
    with os.fdopen(write_end, "w") as stream:
        console = Console("node: ", stream)
        began = time.monotonic()
        for k in range(10 * CAPACITY):
            console.say(f"line {k} " + "y" * 100)
        took = time.monotonic() - began
        assert took < 0.5, took  # nobody reads: the caller never waits
        assert console.dropped > 5 * CAPACITY
        began = time.monotonic()
        console.close(timeout=0.2)  # gives up on a stream nobody reads
        assert time.monotonic() - began < 0.5
        # Now read it all, so that the writer ends before its descriptor closes.
        os.set_blocking(read_end, False)
        data = b""
        deadline = time.monotonic() + 10.0
        while console._thread.is_alive() and time.monotonic() < deadline:
            try:
                data += os.read(read_end, 65536)
            except BlockingIOError:
                time.sleep(0.01)
        assert not console._thread.is_alive()
    os.close(read_end)
    assert data.decode().startswith("node: line 0 ")


def test_lines_of_one_kind_go_out_once_a_second_with_a_count(tmp_path) -> None:
    out = tmp_path / "err.txt"
    with out.open("w") as stream:
        console = Console("", stream)
        assert console.limited("path", "path refused: a", now=10.0)
        assert not console.limited("path", "path refused: b", now=10.3)
        assert not console.limited("path", "path refused: c", now=10.9)
        assert console.limited("other", "another kind", now=10.9)
        assert console.limited("path", "path refused: d", now=11.1)
        console.close()
    lines = out.read_text().splitlines()
    assert lines == ["path refused: a", "another kind", "path refused: d (and 2 more like it in the last 1.1 s)"]
    assert console.held_back == 2


def drive(check: MotionCheck, seconds: float, v: float, moving: bool, t0: float = 0.0) -> float:
    """Commands of ``v`` m/s every 20 ms and poses every 10 ms, moving as
    commanded (h = 0.12 s late) or frozen; returns the end time."""
    t = t0
    while t < t0 + seconds:
        t = round(t + 0.01, 6)
        if round(t * 100) % 2 == 0:
            check.command(t, v, 0.0)
        x = v * max(0.0, t - 0.12) if moving else 0.0
        check.pose(t, x, 0.0, 0.0)
    return t


def test_poses_that_follow_the_commands_are_not_frozen() -> None:
    check = MotionCheck(delay=0.12)
    drive(check, 3.0, 0.2, moving=True)
    assert check.frozen(3.0) is None
    # 0.6 s at 0.2 m/s: 120 mm asked for, and moved.
    assert abs(check.expected(3.0)[0] - 0.12) < 1e-9


def test_poses_that_stand_still_under_commands_are_frozen() -> None:
    check = MotionCheck(delay=0.12)
    drive(check, 3.0, 0.2, moving=False)
    reason = check.frozen(3.0)
    assert reason is not None and reason.startswith(REASON) and "120 mm" in reason


def test_too_little_motion_asked_for_is_not_judged() -> None:
    check = MotionCheck(delay=0.12)
    # 0.6 s at v below MIN_DISTANCE / 0.6 s: the poses may stand still.
    drive(check, 3.0, 0.9 * MIN_DISTANCE / 0.6, moving=False)
    assert check.frozen(3.0) is None
    assert MotionCheck.moved_from((0.0, 0.0, 0.0), (0.02, 0.0, 0.0))
    assert not MotionCheck.moved_from((0.0, 0.0, 0.0), (0.001, 0.0, 0.01))
