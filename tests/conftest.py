"""Shared fixtures: the repository's scenario files and a cached paper run."""

from __future__ import annotations

from pathlib import Path

import pytest

import delaytrack

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper.toml"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return PAPER


@pytest.fixture(scope="session")
def paper_result() -> delaytrack.SimulationResult:
    return delaytrack.simulate(delaytrack.load_scenario(PAPER))
