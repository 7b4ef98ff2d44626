"""Shared fixtures: the repository's scenario files and a cached paper run."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import delaytrack

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper.toml"

# test_security_dds.py needs the secure stack (make install-secure's
# .venv-secure): make test-secure collects it, with DELAYTRACK_SECURE_TESTS=1.
collect_ignore = [] if os.environ.get("DELAYTRACK_SECURE_TESTS") == "1" else ["test_security_dds.py"]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return PAPER


@pytest.fixture(scope="session")
def paper_result() -> delaytrack.SimulationResult:
    return delaytrack.simulate(delaytrack.load_scenario(PAPER))
