"""Type stub of the compiled module ``delaytrack._core`` (crates/delaytrack-py)."""

from os import PathLike
from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

class ScenarioError(ValueError):
    """A scenario value was refused."""

    key: str
    problem: str

class SimulationError(RuntimeError):
    """The closed loop diverged."""

    time: float

def validate(config: dict[str, Any]) -> None: ...
def simulate(config: dict[str, Any]) -> dict[str, Any]: ...
def write_csv(path: str | PathLike[str], header: list[str], table: npt.NDArray[np.float64]) -> None: ...
def design_bounds(
    delay: float, gains: list[float], config: dict[str, Any], horizon: float | None = None
) -> dict[str, Any]: ...
def map_bounds(
    gains: npt.NDArray[np.float64], config: dict[str, Any], horizon: float | None = None
) -> dict[str, Any]: ...
def run_batch(
    config: dict[str, Any],
    overrides: dict[str, npt.NDArray[Any]],
    tolerance: float = 1e-6,
    final_window: float = 1.0,
    settle_radius: float = 0.01,
    blow_up: float = 1e3,
    tail: float | None = None,
) -> dict[str, npt.NDArray[Any]]: ...

class Tracker:
    """The discrete tracker (crates/delaytrack-core/src/tracker.rs)."""

    def __init__(self, scenario: Any, control_period: float, pose_age: float | None = None, timeout: float = 0.5) -> None: ...
    def update(self, t: float, pose: tuple[float, float, float] | None = None, stamp: float | None = None) -> tuple[float, float]: ...
    def reset(self) -> None: ...
    def reference(self, t: float) -> tuple[float, float, float]: ...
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
    def stats(self) -> dict[str, int]: ...

def fixed_age(config: dict[str, Any]) -> float | None: ...
