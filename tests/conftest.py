"""Shared fixtures: the repository's scenario files, a cached paper run and
the node's clean lemniscate over loopback DDS; and the grouping of tests
for ``pytest -n 2 --dist loadgroup`` (make test-python-parallel).

Under pytest-xdist every module runs whole on one worker (its module-scoped
fixtures run once). The modules that run the node, sim-robot or a DDS
participant of their own (``REALTIME``) are in two real-time lanes, each
run test after test on one worker, so that at most two such tests run at
once and never two with a CPU-bound test beside them until a lane is done:
they hold real-time bounds (ticks, stops, tracking errors). The lanes
never share a DDS domain: lane 2 holds only modules whose every domain is
dds_domains.domain_for's (``LANE_2``), which draws those from 201..232
(``DELAYTRACK_TEST_DOMAINS``), a range no other test uses; lane 1 holds
every other real-time module, whatever its domains (1..200 or fixed).

A module in ``SOLO`` needs the machine to itself: its tests are marked
``solo``, which make test-python-parallel leaves out of the parallel run
(``-m "not solo"``) and runs after it, one test at a time (``-m solo``).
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

# A module whose source names one of these opens DDS participants (a
# domain of its own, a participant, a robot's --domain): a real-time module.
REALTIME = re.compile(r"domain_for|ROS_DOMAIN_ID|DomainParticipant|--domain")
# Real-time modules whose every DDS domain is dds_domains.domain_for's (none
# fixed, none from a copy of it): lane 2, balanced against lane 1 by their
# durations (pytest --durations=0: about 300 s each on a 2-core machine).
LANE_2 = frozenset(
    {"test_ros.py", "test_node_hostile.py", "test_node_reference.py", "test_rosbag_log.py", "test_node_console.py", "test_ros_graph.py"}
)
LANE_2_DOMAINS = "201-232"
# Real-time modules whose bounds need the machine to themselves: the
# column of three robots (three nodes and a fleet's sim-robot at once)
# held its 5 mm in every run alone and missed it (12.9 mm) in both runs
# beside another worker.
SOLO = frozenset({"test_platoon_node.py"})


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "solo: run with the machine to itself (make test-python-parallel runs these after the parallel run)")
    # pytest-xdist's own mark, known also where xdist is not installed (.venv-secure).
    config.addinivalue_line("markers", "xdist_group(name): the tests of a group run on one worker (pytest-xdist)")


def _group(path: Path, cache: dict[Path, str]) -> str:
    if path not in cache:
        try:
            realtime = REALTIME.search(path.read_text(encoding="utf-8")) is not None
        except OSError:
            realtime = False
        cache[path] = ("realtime-2" if path.name in LANE_2 else "realtime-1") if realtime else path.name
    return cache[path]


@pytest.hookimpl(tryfirst=True)  # before -m selects by the marks set here
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    cache: dict[Path, str] = {}
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(_group(item.path, cache)))
        if item.path.name in SOLO:
            item.add_marker(pytest.mark.solo)
    if "PYTEST_XDIST_WORKER" in os.environ:
        # The lanes first (with --no-loadscope-reorder, the order the
        # workers are given groups): each worker starts on one, and the
        # other modules fill in after them.
        lane = {"realtime-2": 0, "realtime-1": 1}
        items.sort(key=lambda item: lane.get(cache.get(item.path, ""), 2))


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    # Before the test's fixtures: the domains dds_domains.domain_for draws
    # from, under pytest-xdist (a run without it has one test at a time).
    if item.path.name in LANE_2 and "PYTEST_XDIST_WORKER" in os.environ:
        os.environ["DELAYTRACK_TEST_DOMAINS"] = LANE_2_DOMAINS
    else:
        os.environ.pop("DELAYTRACK_TEST_DOMAINS", None)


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
