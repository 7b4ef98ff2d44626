"""Type stub of the compiled module ``delaytrack._core`` (crates/delaytrack-py).

What crosses the boundary: a scenario document (plain values) in, a
validated :class:`Scenario` out; runs take that value and return the
TypedDicts below (SI units throughout)."""

from collections.abc import Mapping, Sequence
from os import PathLike
from typing import Any, TypedDict, final

import numpy as np
import numpy.typing as npt
from typing_extensions import disjoint_base

__version__: str
__all__ = [
    "MAX_ROBOTS",
    "Platoon",
    "PreparedReference",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "Tracker",
    "__version__",
    "design_bounds",
    "key_table",
    "map_bounds",
    "paper_document",
    "prepare_reference",
    "reference_at",
    "run_batch",
    "scenario_error",
    "schema",
    "sections",
    "simulate",
    "simulate_platoon",
    "summarize",
    "summarize_platoons",
    "write_csv",
]

_FloatArray = npt.NDArray[np.float64]

class ScenarioError(ValueError):
    """A scenario value was refused: ``key: problem``."""

    key: str
    problem: str

class SimulationError(RuntimeError):
    """A well-formed run failed (the closed loop diverged)."""

    time: float

def scenario_error(key: str, problem: str) -> ScenarioError: ...

_Document = Mapping[str, Any]
"""A scenario file's TOML as plain values: a dict of sections (docs/scenario.md)."""

@disjoint_base
class Scenario:
    """A scenario document validated once by the core."""

    def __new__(cls, document: _Document) -> Scenario: ...
    def document(self) -> dict[str, Any]: ...
    def get(self, key: str) -> Any: ...
    def with_values(self, changes: Mapping[str, Any]) -> Scenario: ...
    def reference_columns(self, t: npt.NDArray[np.float64]) -> dict[str, npt.NDArray[np.float64]]: ...
    def feasibility(self) -> list[str]: ...
    def reference_peaks(self) -> dict[str, Any]: ...
    @property
    def name(self) -> str: ...
    def fixed_age(self) -> float | None: ...
    def received(self, v: float, omega: float) -> tuple[float, float]: ...

class _KeySpec(TypedDict):
    """One scenario key of the core's schema."""

    key: str
    section: str
    name: str
    type: str
    kind: str
    choices: list[str]
    default: str
    required: bool
    unit: str
    field: str
    sweep: bool
    only: list[str] | None
    doc: str

class _SectionSpec(TypedDict):
    """One section of a scenario file."""

    name: str
    required: bool
    off_when_absent: bool
    field: str
    doc: str

def schema() -> list[_KeySpec]: ...
def sections() -> list[_SectionSpec]: ...
def key_table() -> str: ...
def paper_document() -> dict[str, Any]: ...

class _Table(TypedDict):
    """``simulate``'s recorded fields, one row per step, in one buffer."""

    stages: int
    table: _FloatArray
    fields: dict[str, tuple[int, int]]

def simulate(scenario: Scenario, record: Sequence[str] | None = None) -> _Table: ...
def write_csv(path: str | PathLike[str], header: list[str], table: _FloatArray) -> None: ...

class _Link(TypedDict):
    """How a follower follows."""

    follows: str
    time_gap: float
    offset: float

@final
class Platoon:
    """A platoon file validated once by the core: the leader and its followers."""

    def __new__(cls, document: _Document) -> Platoon: ...
    @property
    def names(self) -> list[str]: ...
    def links(self) -> list[_Link | None]: ...
    def documents(self) -> list[dict[str, Any]]: ...
    def warnings(self) -> list[str]: ...
    def shift_from_leader(self, index: int) -> tuple[float, float]: ...
    def __len__(self) -> int: ...

MAX_ROBOTS: int

def simulate_platoon(platoon: Platoon, record: Sequence[str] | None = None) -> list[_Table]: ...

class _RobotSummary(TypedDict):
    """One robot of a platoon, summarised."""

    rms_error: float
    error_norm: float
    min_spacing: float
    string_ratio: float

def summarize_platoons(platoons: list[Platoon], window: float) -> list[list[_RobotSummary] | str]: ...

class _Theorem1(TypedDict):
    hbar_max: float
    first_term: float
    heading_term: float
    alpha: float
    beta: float
    epsilon: float
    eta: float
    p_bar: float
    evaluations: int

class _DesignBounds(TypedDict):
    """Every delay bound for one delay and gain triple (s, rad/s)."""

    delay: float
    gains: list[float]
    lambda_j: float
    n_min: int
    hbar_max_corollary1: float
    hbar_max_theorem1: float
    hbar_max_scalar: float
    hbar_max_frozen_omega: float
    omega_max: float
    n_min_theorem1: int
    n_min_scalar: int
    n_min_frozen_omega: int
    horizon: float
    theorem1: _Theorem1

class _MapBounds(TypedDict):
    """Per-stage bounds for N gain triples (s, arrays (N,))."""

    corollary1: _FloatArray
    theorem1: _FloatArray
    scalar: _FloatArray
    frozen_omega: _FloatArray
    omega_max: float

def design_bounds(delay: float, gains: Sequence[float], config: Scenario, horizon: float | None = None) -> _DesignBounds: ...
def map_bounds(gains: _FloatArray, config: Scenario, horizon: float | None = None) -> _MapBounds: ...

class _BatchSummaries(TypedDict):
    """One summary per run, arrays (N,); NaN where a value does not exist."""

    converged: npt.NDArray[np.bool_]
    final_prediction_error: _FloatArray
    prediction_error_trend: _FloatArray
    rms_position_error: _FloatArray
    tail: _FloatArray
    settling_time: _FloatArray
    peak_linear_speed: _FloatArray
    peak_angular_speed: _FloatArray
    diverged_at: _FloatArray
    end_time: _FloatArray

def run_batch(
    config: Scenario,
    overrides: Mapping[str, npt.NDArray[Any] | Sequence[Any]],
    tolerance: float = 1e-6,
    final_window: float = 1.0,
    settle_radius: float = 0.01,
    blow_up: float = 1e3,
    tail: float | None = None,
) -> _BatchSummaries: ...
def summarize(
    config: Scenario,
    tolerance: float = 1e-6,
    final_window: float = 1.0,
    settle_radius: float = 0.01,
    blow_up: float = 1e3,
    tail: float | None = None,
) -> _BatchSummaries: ...

class _TrackerStats(TypedDict):
    """Counts of accepted and rejected input."""

    ticks: int
    accepted: int
    nonfinite: int
    out_of_order: int
    repeated: int
    future: int
    too_old: int
    blind_ticks: int
    stopped_ticks: int
    waiting_ticks: int
    refused_ticks: int

@final
class Tracker:
    """The discrete tracker (crates/delaytrack-core/src/tracker.rs)."""

    def __new__(cls, scenario: Scenario, control_period: float, pose_age: float | None = None, timeout: float = 0.5) -> Tracker: ...
    def update(self, t: float, pose: tuple[float, float, float] | None = None, stamp: float | None = None) -> tuple[float, float]: ...
    def reset(self) -> None: ...
    def reference(self, t: float) -> tuple[float, float, float]: ...
    def set_reference(self, reference: Mapping[str, Any], start: float, blend: float = 1.0) -> None: ...
    def set_prepared_reference(self, reference: PreparedReference, start: float, blend: float = 1.0) -> None: ...
    @property
    def predicted_pose(self) -> tuple[float, float, float]: ...
    def tracking_error(self, t: float, pose: tuple[float, float, float]) -> tuple[float, float, float]: ...
    @property
    def prediction(self) -> tuple[float, float, float]: ...
    @property
    def stage_states(self) -> list[float]: ...
    @property
    def stages(self) -> int: ...
    @property
    def control_period(self) -> float: ...
    @property
    def horizon(self) -> float: ...
    @property
    def stats(self) -> _TrackerStats: ...

@final
class PreparedReference:
    """A [reference] table read and fitted once (crates/delaytrack-py/src/tracker.rs)."""

    def at(self, t: float) -> tuple[float, float, float]: ...
    def peaks(self, start: float, end: float, step: float) -> tuple[float, float, float, float]: ...

def prepare_reference(scenario: Scenario, reference: Mapping[str, Any]) -> PreparedReference: ...
def reference_at(table: Mapping[str, Any], t: npt.NDArray[np.float64]) -> dict[str, npt.NDArray[np.float64]]: ...
