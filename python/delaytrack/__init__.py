"""delaytrack: delay-compensated trajectory tracking for differential-drive robots.

The non-linear sub-predictor chain of J. A. Báez-Hernández et al.,
"Non-linear prediction-based trajectory tracking for non-holonomic mobile
robots", IEEE Access 11 (2023) 124272: a unicycle whose command reaches the
wheels h seconds late, a chain of n sub-predictors estimating its state h
ahead, and a tracking law fed by that estimate.

Examples
--------
>>> import delaytrack
>>> result = delaytrack.simulate(delaytrack.load_scenario("scenarios/paper.toml"))  # doctest: +SKIP
>>> result.to_csv("trajectory.csv")  # doctest: +SKIP
"""

from delaytrack._core import ScenarioError, SimulationError, Tracker, __version__
from delaytrack.design import DesignReport, StabilityMap, design, stability_map
from delaytrack.scenario import (
    WAFFLE_PI,
    Circle,
    File,
    Lemniscate,
    Plant,
    ReferencePoints,
    Samples,
    Scenario,
    Waypoints,
    load_scenario,
    paper_scenario,
    parse_scenario,
)
from delaytrack.simulate import FIELDS, NotRecordedError, RunSummary, SimulationResult, simulate, summarize
from delaytrack.textfile import InputFileError

__all__ = [
    "FIELDS",
    "Circle",
    "DesignReport",
    "File",
    "InputFileError",
    "Lemniscate",
    "NotRecordedError",
    "Plant",
    "ReferencePoints",
    "RunSummary",
    "Samples",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "SimulationResult",
    "StabilityMap",
    "Tracker",
    "WAFFLE_PI",
    "Waypoints",
    "__version__",
    "design",
    "load_scenario",
    "paper_scenario",
    "parse_scenario",
    "simulate",
    "stability_map",
    "summarize",
]
