"""Shared fixtures: the repository's scenario files, a cached paper run and
the node's clean lemniscate over loopback DDS; and the grouping of tests
for ``pytest -n 2 --dist loadgroup`` (make test-python).

Under pytest-xdist every module runs whole on one worker (its module-scoped
fixtures run once), and every module that runs the node, sim-robot or a
DDS participant of its own (``REALTIME``) is in one group, ``realtime``, run
test after test on one worker: those tests hold real-time bounds (ticks,
stops, tracking errors), and two of them at once would share the CPU and
the loopback interface. The other worker runs the rest meanwhile.
"""

from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

import delaytrack

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper.toml"

# test_security_dds.py needs the secure stack (make install-secure's
# .venv-secure): make test-secure collects it, with DELAYTRACK_SECURE_TESTS=1.
collect_ignore = [] if os.environ.get("DELAYTRACK_SECURE_TESTS") == "1" else ["test_security_dds.py"]

# A module whose source names one of these opens DDS participants or
# starts the node or sim-robot (a domain of its own, a participant, the
# sim-robot command, a robot's --domain): it runs in the realtime group.
REALTIME = re.compile(r"domain_for|ROS_DOMAIN_ID|DomainParticipant|\"sim-robot\"|--domain")


def _group(path: Path, cache: dict[Path, str]) -> str:
    if path not in cache:
        try:
            realtime = REALTIME.search(path.read_text(encoding="utf-8")) is not None
        except OSError:
            realtime = False
        cache[path] = "realtime" if realtime else path.name
    return cache[path]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    cache: dict[Path, str] = {}
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(_group(item.path, cache)))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return PAPER


@pytest.fixture(scope="session")
def paper_result() -> delaytrack.SimulationResult:
    return delaytrack.simulate(delaytrack.load_scenario(PAPER))


@dataclass(frozen=True)
class NodeRun:
    """A node run: its exit status, stdout, stderr and log
    (test_ros.read_log's channels)."""

    rc: int
    out: str
    err: str
    log: dict[str, Any]


@pytest.fixture(scope="session")
def clean_lemniscate_run(tmp_path_factory: pytest.TempPathFactory) -> NodeRun:
    """The node tracking the Turtlebot3 scenario's lemniscate over loopback
    DDS, with nothing else on its domain: sim-robot from (0.7 m, 0 m, π/2),
    started 1 s before the node; the node at 50 Hz with 0.12 s injected,
    for 31 s, logged. One run (33 s of real time) for test_ros's
    convergence test and test_node_hostile's comparisons with a clean run."""
    from test_ros import SCENARIO, domain_for, finish, read_log, start

    domain = domain_for("clean-lemniscate")
    log = tmp_path_factory.mktemp("clean-lemniscate") / "run.mcap"
    robot = start(["sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "45"], domain)
    try:
        time.sleep(1.0)
        node = start(
            ["node", "--scenario", str(SCENARIO), "--rate", "50", "--inject-delay", "0.12", "--duration", "31", "--log", str(log)],
            domain,
        )
        rc, out, err = finish(node, 90)
    finally:
        robot.terminate()
        finish(robot, 10)
    return NodeRun(rc, out, err, read_log(log) if rc == 0 else {})
