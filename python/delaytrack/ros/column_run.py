"""A column of nodes over one ``sim-robot`` process, started as a platoon is
started: every follower before the robot it follows moves (docs/platoon.md,
"In the node", "Starting a column").

A follower whose first poses find the robot ahead standing takes it to have
stood there before, and tracks at once; one whose first poses find it moving
waits τ, until its reference reaches that first pose, and then starts with
the whole start gap as its error (a lateral error the law (37) takes tens of
seconds to remove). So the last follower is started first, each follower is
waited for until its status line says it holds a reference (it has heard the
robot ahead standing), and the leader last.

Used by the platoon's node tests and ``bench/platoon_deployed.py``; the
caller's environment (``env``) carries ``CYCLONEDDS_URI`` and
``ROS_DOMAIN_ID``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

#: The node and the sim-robot, as the command line runs them.
EXE = [sys.executable, "-m", "delaytrack.cli"]
#: How long a follower may take to start tracking, s (a cold start of a node
#: on a loaded 2-core machine takes some 3 s).
READY_TIMEOUT = 60.0
#: How long the sim-robot is given to come up before the first node, s.
FLEET_START = 1.0


def delayed_scenario(base: Path, directory: Path, delay: float) -> Path:
    """``base`` (a scenario with ``input = 0.12`` and ``stages = 3``, as
    scenarios/turtlebot3.toml) with input delay ``delay`` (s), written to
    ``directory``; 5 stages where 3 do not split it into whole 20 ms
    periods (0.2 s, 0.1 s)."""
    text = base.read_text().replace("input = 0.12 ", f"input = {delay} ")
    if round(delay / 3 / 0.02, 9) % 1:
        text = text.replace("stages = 3", "stages = 5")
    path = directory / f"h{delay}.toml"
    path.write_text(text)
    return path


#: A follower's status lines (stderr, once a second) once it holds a
#: reference: tracking, or (τ < h_i + the poses' age, and no command yet
#: from the robot ahead) waiting for its reference to reach t + h_i − τ.
HOLDS_REFERENCE = ("delaytrack node: tracking |", "its motion at t + h - τ is not known (known to")


class ColumnError(RuntimeError):
    """A node of the column failed, or a follower never held a reference."""


@dataclass(frozen=True)
class ColumnRobot:
    """One robot: its namespace, input delay h (s), start pose ``"x,y,θ"``
    (m, m, rad), the namespace it follows (None: the leader, on the
    scenario's reference) and its offset d (m, to the left)."""

    name: str
    delay: float
    pose: str
    follows: str | None = None
    offset: float = 0.0


@dataclass(frozen=True)
class ColumnRun:
    """What a run left: the sim-robot's ``--truth`` CSV, each node's MCAP
    log and summary (its stdout), by namespace, and the wall times (s since
    the epoch) at which the leader's node was started and its run ended."""

    truth: Path
    logs: dict[str, Path]
    summaries: dict[str, str]
    leader_started: float
    leader_ended: float


class _Lines:
    """A pipe read line by line in a thread of its own (a node's stderr
    must be drained, or its status lines fill the pipe and block it)."""

    def __init__(self, pipe: IO[str] | None) -> None:
        assert pipe is not None
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe: IO[str]) -> None:
        for line in pipe:
            self.lines.append(line.rstrip("\n"))

    def text(self) -> str:
        self._thread.join(5.0)
        return "\n".join(self.lines)


def _wait_ready(
    name: str, node: subprocess.Popen[str], stderr: _Lines, timeout: float, sim: subprocess.Popen[str], sim_stderr: _Lines
) -> None:
    """Returns once ``node``'s newest status line says it holds a reference
    (:data:`HOLDS_REFERENCE`); raises :class:`ColumnError` at once if the
    node or the sim-robot ``sim`` exits first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if node.poll() is not None:
            raise ColumnError(f"{name}: the node exited ({node.returncode}) before it tracked: {stderr.text()[-2000:]}")
        if sim.poll() is not None:
            raise ColumnError(f"the sim-robot exited ({sim.returncode}) before {name} tracked: {sim_stderr.text()[-2000:]}")
        if stderr.lines and any(s in stderr.lines[-1] for s in HOLDS_REFERENCE):
            return
        time.sleep(0.05)
    raise ColumnError(f"{name}: no reference after {timeout:g} s: {' | '.join(stderr.lines[-5:])}")


def run_column(
    directory: Path,
    robots: list[ColumnRobot],
    scenario: Callable[[float], Path],
    duration: float,
    time_gap: float,
    env: dict[str, str],
    *,
    sim_args: Sequence[str] = (),
    node_args: Callable[[str], list[str]] = lambda name: [],
    join_after: float | None = None,
    ready_timeout: float = READY_TIMEOUT,
) -> ColumnRun:
    """Runs ``robots`` (the leader first, each follower after the robot it
    follows) in one sim-robot process: the followers from the last, each
    tracking before the next is started, then the leader for ``duration``
    s; the followers are stopped (SIGINT: zero velocity, the log closed)
    once it ends. ``scenario(h)`` is the scenario file of a robot of input
    delay h (s); ``time_gap`` is every follower's τ (s); ``sim_args`` and
    ``node_args(name)`` are more arguments of the sim-robot and of each
    node (an enclave, say). Logs and the truth go to ``directory``.

    ``join_after`` (s): the leader first instead, and the followers
    ``join_after`` s after it, without waiting: followers joining a column
    already on the move."""
    if not robots or robots[0].follows is not None:
        raise ValueError("the column's first robot is its leader (follows None)")
    for k, r in enumerate(robots[1:], 1):
        if r.follows not in {q.name for q in robots[:k]}:
            raise ValueError(f"{r.name} follows {r.follows!r}, not a robot before it in the column")
    truth = directory / "truth.csv"
    fleet = [a for r in robots for a in ("--robot", f"{r.name},{r.delay},{r.pose}")]
    sim = subprocess.Popen(
        [*EXE, "sim-robot", *fleet, "--truth", str(truth), *sim_args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    sim_output = (_Lines(sim.stdout), _Lines(sim.stderr))
    logs = {r.name: directory / f"{r.name}.mcap" for r in robots}
    nodes: dict[str, tuple[subprocess.Popen[str], _Lines, _Lines]] = {}
    summaries: dict[str, str] = {}
    try:
        time.sleep(FLEET_START)
        started = time.time()
        for r in reversed(robots) if join_after is None else robots:
            if r.follows is None:
                started = time.time()
            elif join_after is not None:
                time.sleep(max(0.0, started + join_after - time.time()))
            args = [*EXE, "node", "--scenario", str(scenario(r.delay)), "--namespace", r.name, "--log", str(logs[r.name])]
            args += node_args(r.name)
            if r.follows is None:
                args += ["--duration", str(duration), "--quiet"]
            else:
                args += ["--follow", r.follows, "--time-gap", str(time_gap), "--offset", str(r.offset)]
            node = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            nodes[r.name] = (node, _Lines(node.stdout), _Lines(node.stderr))
            if r.follows is not None and join_after is None:
                _wait_ready(r.name, node, nodes[r.name][2], ready_timeout, sim, sim_output[1])
        leader = robots[0].name
        nodes[leader][0].wait(timeout=duration + 60)
        ended = time.time()
        for name, (node, _, _) in nodes.items():
            if name != leader:
                node.send_signal(signal.SIGINT)
        for name, (node, stdout, stderr) in nodes.items():
            node.wait(timeout=30)
            summaries[name] = stdout.text()
            if node.returncode != 0:
                raise ColumnError(f"{name}: the node failed ({node.returncode}): {stderr.text()[-2000:]}")
    finally:
        for node, _, _ in nodes.values():
            if node.poll() is None:
                node.kill()
                node.wait()
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=30)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
        for lines in sim_output:
            lines.text()
    return ColumnRun(truth, logs, summaries, started, ended)
