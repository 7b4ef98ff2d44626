"""Scenario files: TOML in, a validated :class:`Scenario` out (DESIGN §3).

A scenario describes one closed-loop run: the robot's initial pose and
limits, the input delay ``h``, the reference path, the predictor (the chain
(10)–(12) of Báez-Hernández et al. 2023, or none), the tracking law (37) and
the integration grid. All quantities are SI: metres, radians, seconds.

Every refusal is a :class:`ScenarioError` (a ``ValueError``) whose message
begins with the dotted key at fault, e.g. ``simulation.step: ...``.

Example file (``scenarios/paper.toml``)::

    name = "paper"
    [robot]
    initial_pose = [0.7, -0.5, 1.5707963267948966]
    [delay]
    input = 0.12
    [reference]
    kind = "lemniscate"
    A = 0.7
    B = 0.4
    p = 0.15707963267948966
    [predictor]
    kind = "subpredictor"
    stages = 3
    gains = [4.0, 4.0, 4.0]
    initial = "zero"
    [controller]
    gains = [1.0, 5.0, 2.0]
    error = "paper"
    [simulation]
    duration = 60.0
    step = 0.001
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from delaytrack import _core

ScenarioError = _core.ScenarioError

PREDICTOR_KINDS = ("subpredictor", "none", "open-loop", "alvarez-aguirre")
REFERENCE_KINDS = ("lemniscate",)
INITIAL_KINDS = ("zero", "measured")
ERROR_KINDS = ("paper", "robot-frame")


def scenario_error(key: str, problem: str) -> ScenarioError:
    """A :class:`ScenarioError` for ``key`` with ``.key`` and ``.problem`` set."""
    err = ScenarioError(f"{key}: {problem}")
    err.key = key
    err.problem = problem
    return err


@dataclass(frozen=True)
class Lemniscate:
    """The paper's path ``xd = A cos(pt)``, ``yd = B sin(2pt)`` (m, m, rad/s)."""

    A: float = 0.7
    B: float = 0.4
    p: float = math.pi / 20
    kind: str = "lemniscate"


@dataclass(frozen=True)
class Noise:
    """Pose measurement noise: zero-mean Gaussian, drawn once per step and
    held over it, seeded (a motion-capture system is σ ≈ 1 mm, 0.005 rad)."""

    position: float = 0.0
    heading: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class Plant:
    """``[plant]``: what a real robot does to the command (all off by default),
    applied in this order: truncation to ``command_resolution`` (m/s and
    rad/s; Turtlebot3: 0.01, ``int32(v·100)``), the firmware's clamp
    (``max_linear_speed`` m/s, ``max_angular_speed`` rad/s; Waffle Pi 0.26,
    1.82), wheel speeds for ``drive = "differential"`` (``wheel_radius``,
    ``wheel_separation`` m, ``max_wheel_speed`` rad/s), a first-order lag
    of time constant ``lag`` (s). ``drop_rate`` (in [0, 1)) loses pose
    samples, seeded by ``drop_seed`` (sampled mode only). Remark 5 of the
    paper: none of this is in the model (1)."""

    command_resolution: float | None = None
    max_linear_speed: float | None = None
    max_angular_speed: float | None = None
    lag: float | None = None
    drive: str = "unicycle"
    wheel_radius: float = 0.033
    wheel_separation: float = 0.287
    max_wheel_speed: float | None = None
    drop_rate: float = 0.0
    drop_seed: int = 0

    def received(self, v: float, omega: float) -> tuple[float, float]:
        """The command ``(v, ω)`` (m/s, rad/s) as the robot's firmware leaves
        it: truncated toward zero to ``command_resolution`` (as a C cast of
        ``v / resolution`` does), then clamped to the speed limits; the
        core's ``PlantSpec::received``, for the Python robots."""
        if self.command_resolution:
            inv = 1.0 / self.command_resolution
            v, omega = math.trunc(v * inv) / inv, math.trunc(omega * inv) / inv
        if self.max_linear_speed:
            v = min(max(v, -self.max_linear_speed), self.max_linear_speed)
        if self.max_angular_speed:
            omega = min(max(omega, -self.max_angular_speed), self.max_angular_speed)
        return v, omega


WAFFLE_PI = Plant(command_resolution=0.01, max_linear_speed=0.26, max_angular_speed=1.82)
"""The Turtlebot3 Waffle Pi's firmware limits and command truncation."""


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run, validated.

    Built directly, by :meth:`with_` or from a file, a scenario is checked
    when it is made, by the rules a scenario file's values meet (the same
    messages, naming the dotted key: ``stages`` is ``predictor.stages``),
    then by the core's; sequences are stored as tuples of floats.

    Parameters
    ----------
    name : str
        A label for plots and tables.
    initial_pose : tuple of 3 floats
        ``(x, y, θ)`` at t = 0, m, m, rad; the robot is at rest before.
    delay : float
        The input delay ``h`` of (3), s, > 0.
    reference : Lemniscate
        The desired path.
    predictor : str
        ``"subpredictor"`` (the chain (10)–(12)), ``"none"`` (the law acts on
        the measured state), ``"open-loop"`` (the measured pose integrated
        over the last h of commands) or ``"alvarez-aguirre"`` (the
        predictor-observer of the paper's reference [25]).
    stages : int
        ``n ≥ 1``, the number of sub-predictors; ``h̄ = h/n``.
    predictor_gains : tuple of triples
        ``(λj1, λj2, λj3)``, 1/s, > 0: one triple for all stages or one per
        stage (a bare triple is taken as the one for all stages).
    initial : str
        ``"zero"`` (ŵj(0) = 0) or ``"measured"`` (ŵj(0) = ξr(0)).
    controller_gains : tuple of 3 floats
        ``(k1, k2, k3)`` of (37), > 0.
    error : str
        ``"paper"`` (34) or ``"robot-frame"`` (Kanayama's).
    duration, step : float
        Run length and RK4 step, s; ``step`` divides ``h/n``.
    max_linear_speed, max_angular_speed : float or None
        Command saturation, m/s and rad/s (None: unlimited).
    actual_delay : float or None
        The delay the plant really applies, s (None: ``delay``; 0: the
        delay-free plant). The predictor is designed for ``delay``.
    noise : Noise or None
        Pose measurement noise (None: exact measurements).
    mode : str
        ``"continuous"`` (the delay-differential loop, RK4) or ``"sampled"``
        (the discrete :class:`delaytrack.Tracker` at ``control_period``
        driving the plant through a zero-order hold; ``step`` is then the
        plant's RK4 sub-step and divides ``control_period``).
    control_period : float or None
        Ts, s (sampled mode); h̄ = h/n must be a whole number of periods.
    timestamps : str
        ``"latest"`` (the newest pose is taken as current, the paper's
        chain) or ``"fixed-age"`` (poses buffered to a fixed age D ≥ the
        jitter bound; the chain compensates h + D, constant). Sampled mode.
    jitter, jitter_seed : float, int
        Pose latency uniform in [0, jitter) s, seeded (sampled mode):
        the loop's delay is h(t) = h + latency.
    plant : Plant
        The robot's non-idealities (:class:`Plant`).
    """

    name: str
    initial_pose: tuple[float, float, float]
    delay: float
    reference: Lemniscate
    predictor: str
    stages: int
    predictor_gains: tuple[tuple[float, float, float], ...]
    initial: str
    controller_gains: tuple[float, float, float]
    error: str
    duration: float
    step: float
    max_linear_speed: float | None = None
    max_angular_speed: float | None = None
    actual_delay: float | None = None
    noise: Noise | None = None
    mode: str = "continuous"
    control_period: float | None = None
    timestamps: str = "latest"
    jitter: float = 0.0
    jitter_seed: int = 0
    plant: Plant = field(default_factory=Plant)
    source: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        # The file's rules, then the core's: a Scenario that exists is valid.
        for key, value in _check(self._document(), self.name).items():
            object.__setattr__(self, key, value)
        _core.validate(self.to_core())

    def _document(self) -> dict[str, Any]:
        """The fields as a scenario file's TOML document would hold them
        (:meth:`_keyed`, nested, unset options left out)."""
        for attr, cls, what in (("reference", Lemniscate, "a Lemniscate"), ("plant", Plant, "a Plant")):
            value = getattr(self, attr)
            if not isinstance(value, cls):
                raise scenario_error(attr, f"must be {what}, not {type(value).__name__} {value!r}")
        if self.noise is not None and not isinstance(self.noise, Noise):
            raise scenario_error("noise", f"must be a Noise or None, not {type(self.noise).__name__} {self.noise!r}")
        doc: dict[str, Any] = {"name": self.name}
        for key, value in self._keyed().items():
            section, name = key.split(".")
            if value is None and (key in _OPTIONAL_KEYS or section in ("noise", "plant")):
                continue
            doc.setdefault(section, {})[name] = value
        return doc

    def _keyed(self) -> dict[str, Any]:
        """Every field under its dotted scenario key (DESIGN §3), as plain
        lists and numbers; ``None`` for an option not set."""
        noise = self.noise
        fields_by_key = {
            "robot.initial_pose": self.initial_pose,
            "robot.max_linear_speed": self.max_linear_speed,
            "robot.max_angular_speed": self.max_angular_speed,
            "delay.input": self.delay,
            "delay.actual": self.actual_delay,
            "delay.jitter": self.jitter,
            "delay.jitter_seed": self.jitter_seed,
            "noise.position": None if noise is None else noise.position,
            "noise.heading": None if noise is None else noise.heading,
            "noise.seed": None if noise is None else noise.seed,
            "reference.kind": self.reference.kind,
            "reference.A": self.reference.A,
            "reference.B": self.reference.B,
            "reference.p": self.reference.p,
            "predictor.kind": self.predictor,
            "predictor.stages": self.stages,
            "predictor.gains": self.predictor_gains,
            "predictor.initial": self.initial,
            "controller.gains": self.controller_gains,
            "controller.error": self.error,
            "simulation.duration": self.duration,
            "simulation.step": self.step,
            "simulation.mode": self.mode,
            "simulation.control_period": self.control_period,
            "simulation.timestamps": self.timestamps,
            **{f"plant.{k}": getattr(self.plant, k) for k in _SCHEMA["plant"]},
        }
        return {k: _plain(v) for k, v in fields_by_key.items()}

    def to_core(self) -> dict[str, Any]:
        """The plain dict the Rust core reads (dotted scenario keys)."""
        return {"name": self.name, **self._keyed()}

    def with_(self, **changes: Any) -> "Scenario":
        """A copy with fields replaced, validated again.

        Switching ``predictor`` to a kind without stages without giving
        ``stages`` sets ``stages = 1``, as a file that leaves it out gets
        (the chain's count does not carry over; any other count is refused
        for those kinds, in a file too).

        Raises
        ------
        ScenarioError
            An unknown field, or a value refused (the message names the
            dotted key, e.g. ``predictor.gains`` for ``predictor_gains``).
        """
        names = [f.name for f in fields(self)]
        for key in changes:
            if key not in names:
                raise scenario_error(key, f"unknown field (expected one of: {', '.join(names)})")
        if changes.get("predictor", "subpredictor") != "subpredictor" and "stages" not in changes:
            changes["stages"] = 1
        return replace(self, **changes)

    @property
    def plant_delay(self) -> float:
        """The delay the plant applies, s."""
        return self.delay if self.actual_delay is None else self.actual_delay

    @property
    def stage_delay(self) -> float:
        """``h̄ = h/n``, s."""
        return self.delay / (self.stages if self.predictor == "subpredictor" else 1)

    def validate(self) -> None:
        """Runs the core's checks (h > 0, gains > 0, step divides h/n, ...)."""
        _core.validate(self.to_core())


# --- reading -----------------------------------------------------------------

_SCHEMA: dict[str, set[str]] = {
    "robot": {"initial_pose", "max_linear_speed", "max_angular_speed"},
    "delay": {"input", "actual", "jitter", "jitter_seed"},
    "noise": {"position", "heading", "seed"},
    "reference": {"kind", "A", "B", "p"},
    "predictor": {"kind", "stages", "gains", "initial"},
    "controller": {"gains", "error"},
    "simulation": {"duration", "step", "mode", "control_period", "timestamps"},
    "plant": {
        "command_resolution",
        "max_linear_speed",
        "max_angular_speed",
        "lag",
        "drive",
        "wheel_radius",
        "wheel_separation",
        "max_wheel_speed",
        "drop_rate",
        "drop_seed",
    },
}

MODES = ("continuous", "sampled")
TIMESTAMP_MODES = ("latest", "fixed-age")
DRIVES = ("unicycle", "differential")


def _nonnegative(key: str, value: Any) -> float:
    x = _number(key, value)
    if x < 0:
        raise scenario_error(key, f"must be >= 0, not {value!r}")
    return x


def _seed(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise scenario_error(key, f"must be an integer >= 0, not {value!r}")
    return value


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise scenario_error(key, f"must be a number, not {type(value).__name__} {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise scenario_error(key, f"must be a finite number, not {value!r}")
    return x


def _positive(key: str, value: Any) -> float:
    x = _number(key, value)
    if x <= 0:
        raise scenario_error(key, f"must be > 0, not {value!r}")
    return x


def _vector(key: str, value: Any, length: int, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise scenario_error(key, f"must be a list of {length} numbers, not {type(value).__name__} {value!r}")
    if len(value) != length:
        raise scenario_error(key, f"must have {length} numbers, not {len(value)}")
    conv = _positive if positive else _number
    return tuple(conv(key, v) for v in value)


def _choice(key: str, value: Any, options: tuple[str, ...]) -> str:
    if not isinstance(value, str):
        raise scenario_error(key, f"must be a string, one of {', '.join(options)}")
    if value not in options:
        raise scenario_error(key, f"unknown value {value!r} (expected one of: {', '.join(options)})")
    return value


def _table(doc: dict[str, Any], name: str, required: bool = True) -> dict[str, Any]:
    if name not in doc:
        if required:
            raise scenario_error(name, "section is missing")
        return {}
    t = doc[name]
    if not isinstance(t, dict):
        raise scenario_error(name, "must be a table ([" + name + "])")
    for k in t:
        if k not in _SCHEMA[name]:
            raise scenario_error(f"{name}.{k}", f"unknown key (expected one of: {', '.join(sorted(_SCHEMA[name]))})")
    return t


def _required(table: dict[str, Any], section: str, key: str) -> Any:
    if key not in table:
        raise scenario_error(f"{section}.{key}", "is missing")
    return table[key]


_OPTIONAL_KEYS = frozenset({"robot.max_linear_speed", "robot.max_angular_speed", "delay.actual", "simulation.control_period"})
"""Keys a file may leave out (``None`` in a :class:`Scenario`), besides the
``[noise]`` and ``[plant]`` tables."""


def _plain(value: Any) -> Any:
    """Tuples and numpy values as the lists and numbers TOML gives."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        return _plain(value.tolist())
    return value


def parse_scenario(doc: dict[str, Any], name: str = "scenario", source: Path | None = None) -> Scenario:
    """Validates a parsed TOML document and returns the :class:`Scenario`."""
    return Scenario(**_check(doc, name), source=source)


def _check(doc: dict[str, Any], name: str) -> dict[str, Any]:
    """A scenario document's values, checked and converted: the
    :class:`Scenario` fields (all but ``source``)."""
    for k in doc:
        if k != "name" and k not in _SCHEMA:
            raise scenario_error(k, f"unknown key (expected name or one of: {', '.join(_SCHEMA)})")
    if "name" in doc:
        if not isinstance(doc["name"], str):
            raise scenario_error("name", "must be a string")
        name = doc["name"]

    robot = _table(doc, "robot")
    pose = _vector("robot.initial_pose", _required(robot, "robot", "initial_pose"), 3)
    vmax = robot.get("max_linear_speed")
    wmax = robot.get("max_angular_speed")
    vmax = None if vmax is None else _positive("robot.max_linear_speed", vmax)
    wmax = None if wmax is None else _positive("robot.max_angular_speed", wmax)

    delay_table = _table(doc, "delay")
    delay = _positive("delay.input", _required(delay_table, "delay", "input"))
    actual = delay_table.get("actual")
    if actual is not None:
        actual = _nonnegative("delay.actual", actual)

    noise = None
    noise_table = _table(doc, "noise", required=False)
    if noise_table:
        noise = Noise(
            position=_nonnegative("noise.position", noise_table.get("position", 0.0)),
            heading=_nonnegative("noise.heading", noise_table.get("heading", 0.0)),
            seed=_seed("noise.seed", noise_table.get("seed", 0)),
        )

    ref = _table(doc, "reference")
    _choice("reference.kind", _required(ref, "reference", "kind"), REFERENCE_KINDS)
    reference = Lemniscate(
        A=_number("reference.A", _required(ref, "reference", "A")),
        B=_number("reference.B", _required(ref, "reference", "B")),
        p=_positive("reference.p", _required(ref, "reference", "p")),
    )

    pred = _table(doc, "predictor")
    kind = _choice("predictor.kind", pred.get("kind", "subpredictor"), PREDICTOR_KINDS)
    stages_raw = pred.get("stages", None if kind == "subpredictor" else 1)
    if stages_raw is None:
        raise scenario_error("predictor.stages", "is missing")
    if isinstance(stages_raw, bool) or not isinstance(stages_raw, int):
        raise scenario_error("predictor.stages", f"must be an integer, not {stages_raw!r}")
    if stages_raw < 1:
        raise scenario_error("predictor.stages", f"must be at least 1, not {stages_raw}")
    if kind != "subpredictor" and stages_raw != 1:
        raise scenario_error("predictor.stages", f"only the sub-predictor chain has stages; {kind!r} takes 1")
    gains_raw = pred.get("gains", [1.0, 1.0, 1.0] if kind in ("none", "open-loop") else None)
    if gains_raw is None:
        raise scenario_error("predictor.gains", "is missing")
    if isinstance(gains_raw, list) and gains_raw and all(isinstance(g, list) for g in gains_raw):
        if len(gains_raw) not in (1, stages_raw):
            raise scenario_error(
                "predictor.gains", f"has {len(gains_raw)} triples; give one for all stages or one per stage ({stages_raw})"
            )
        gains = tuple(_vector("predictor.gains", g, 3, positive=True) for g in gains_raw)
    else:
        gains = (_vector("predictor.gains", gains_raw, 3, positive=True),)
    initial = _choice("predictor.initial", pred.get("initial", "zero"), INITIAL_KINDS)

    ctl = _table(doc, "controller")
    kgains = _vector("controller.gains", _required(ctl, "controller", "gains"), 3, positive=True)
    error = _choice("controller.error", ctl.get("error", "paper"), ERROR_KINDS)

    sim = _table(doc, "simulation")
    duration = _positive("simulation.duration", _required(sim, "simulation", "duration"))
    step = _positive("simulation.step", _required(sim, "simulation", "step"))
    mode = _choice("simulation.mode", sim.get("mode", "continuous"), MODES)
    period = sim.get("control_period")
    period = None if period is None else _positive("simulation.control_period", period)
    stamps = _choice("simulation.timestamps", sim.get("timestamps", "latest"), TIMESTAMP_MODES)
    jitter = _number("delay.jitter", delay_table.get("jitter", 0.0))
    if jitter < 0:
        raise scenario_error("delay.jitter", f"must be >= 0, not {jitter!r}")
    jitter_seed = _seed("delay.jitter_seed", delay_table.get("jitter_seed", 0))

    pt = _table(doc, "plant", required=False)
    pkw: dict[str, Any] = {}
    for key in (
        "command_resolution",
        "max_linear_speed",
        "max_angular_speed",
        "lag",
        "wheel_radius",
        "wheel_separation",
        "max_wheel_speed",
    ):
        if key in pt:
            pkw[key] = _positive(f"plant.{key}", pt[key])
    if "drive" in pt:
        pkw["drive"] = _choice("plant.drive", pt["drive"], DRIVES)
    if "drop_rate" in pt:
        rate = _number("plant.drop_rate", pt["drop_rate"])
        if not 0 <= rate < 1:
            raise scenario_error("plant.drop_rate", f"must be in [0, 1), not {rate!r}")
        pkw["drop_rate"] = rate
    if "drop_seed" in pt:
        pkw["drop_seed"] = _seed("plant.drop_seed", pt["drop_seed"])
    plant = Plant(**pkw)

    return dict(
        name=name,
        initial_pose=pose,  # type: ignore[arg-type]
        delay=delay,
        reference=reference,
        predictor=kind,
        stages=stages_raw,
        predictor_gains=gains,  # type: ignore[arg-type]
        initial=initial,
        controller_gains=kgains,  # type: ignore[arg-type]
        error=error,
        duration=duration,
        step=step,
        max_linear_speed=vmax,
        max_angular_speed=wmax,
        actual_delay=actual,
        noise=noise,
        mode=mode,
        control_period=period,
        timestamps=stamps,
        jitter=jitter,
        jitter_seed=jitter_seed,
        plant=plant,
    )


def load_scenario(path: str | Path) -> Scenario:
    """Reads and validates a scenario TOML file.

    Raises
    ------
    ScenarioError
        The file is missing or unreadable, is not TOML, or a value is refused;
        the message names the key (or the file).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise scenario_error(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise scenario_error(str(path), f"cannot read: {e}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise scenario_error(str(path), f"not valid TOML: {e}") from None
    return parse_scenario(doc, name=path.stem, source=path)


def as_scenario(value: Scenario | str | Path, name: str = "scenario") -> Scenario:
    """``value`` if it is a :class:`Scenario`, else the scenario file it names.

    Raises
    ------
    ScenarioError
        ``value`` is neither (the message begins with ``name``), or the file
        is refused.
    """
    if isinstance(value, Scenario):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_scenario(value)
    raise scenario_error(name, f"must be a Scenario or a scenario file's path, not {type(value).__name__} {value!r}")


def paper_scenario() -> Scenario:
    """The paper's case (§V), as ``scenarios/paper.toml`` holds it."""
    return parse_scenario(
        {
            "name": "paper",
            "robot": {"initial_pose": [0.7, -0.5, math.pi / 2]},
            "delay": {"input": 0.12},
            "reference": {"kind": "lemniscate", "A": 0.7, "B": 0.4, "p": math.pi / 20},
            "predictor": {"kind": "subpredictor", "stages": 3, "gains": [4.0, 4.0, 4.0], "initial": "zero"},
            "controller": {"gains": [1.0, 5.0, 2.0], "error": "paper"},
            "simulation": {"duration": 60.0, "step": 0.001},
        },
        name="paper",
    )
