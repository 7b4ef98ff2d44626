"""Reproducing the paper: Figs. 5–8, 12 and 13, and a comparison table of
predictors under conditions a lab has.

``delaytrack paper --out DIR`` calls :func:`reproduce`.

The runs
--------
- h = 0.12 s (``scenarios/paper.toml``): n = 3, λ = (4, 4, 4), k = (1, 5, 2);
  Figs. 5–8 and 12.
- h = 1.7 s (Fig. 13): the chain at n = 1 and n = 3 and the predictor of the
  paper's reference [25]. The paper's Table 2 (its gains) is not in the
  text; each gain here is the largest round value below its own stability
  bound, Corollary 1 (31) per stage: h̄ < 1/(λ e) (for [25], the same bound
  with its single stage spanning all of h).

Every method gets gains that satisfy its own stability condition, and the
table states them.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delaytrack import plots
from delaytrack import plots as figures
from delaytrack.scenario import Noise, Scenario, paper_scenario
from delaytrack.simulate import SimulationError, SimulationResult, simulate

LONG_DELAY = 1.7
#: Step for the h = 1.7 s runs: divides h/3 = 0.5667 s, h = 1.7 s and 1.1 h.
LONG_STEP = 1.0 / 600.0
MOCAP_NOISE = Noise(position=1e-3, heading=5e-3, seed=1)
MISMATCH = 1.10
SETTLE_BOUND = 0.01


@dataclass(frozen=True)
class Method:
    """One predictor with its gains, and the stability condition they meet."""

    label: str
    changes: dict
    condition: str


def corollary1_gain(hbar: float) -> float:
    """The largest gain with two significant digits below 1/(e h̄) (31)."""
    bound = 1.0 / (math.e * hbar)
    digits = 1 - math.floor(math.log10(bound))
    g = math.floor(bound * 10**digits) / 10**digits
    return g if g < bound else g - 10**-digits


def methods_for(h: float) -> list[Method]:
    """The predictors compared at delay ``h``, each with admissible gains."""
    l1 = corollary1_gain(h)
    l3 = 4.0 if h < 0.2 else corollary1_gain(h / 3)
    return [
        Method("none", {"predictor": "none", "stages": 1}, "no predictor (the delay ignored)"),
        Method("open-loop", {"predictor": "open-loop", "stages": 1}, "no gains (exact for an exact model)"),
        Method(
            "alvarez-aguirre [25]",
            {"predictor": "alvarez-aguirre", "stages": 1, "predictor_gains": ((l1, l1, l1),), "initial": "zero"},
            f"k = {l1:g}: h = {h:g} < 1/(k e) = {1 / (l1 * math.e):.3g} s",
        ),
        Method(
            "chain n = 1",
            {"predictor": "subpredictor", "stages": 1, "predictor_gains": ((l1, l1, l1),)},
            f"λ = {l1:g}: h̄ = {h:g} < 1/(λ e) = {1 / (l1 * math.e):.3g} s",
        ),
        Method(
            "chain n = 3",
            {"predictor": "subpredictor", "stages": 3, "predictor_gains": ((l3, l3, l3),)},
            f"λ = {l3:g}: h̄ = {h / 3:.4g} < 1/(λ e) = {1 / (l3 * math.e):.3g} s",
        ),
    ]


#: Length of the table's runs: three laps, so the last lap is past every
#: method's transient.
TABLE_DURATION = 120.0


def base_scenario(h: float) -> Scenario:
    """The paper's scenario at delay ``h``, three laps long."""
    s = paper_scenario()
    if h == s.delay:
        return s.with_(duration=TABLE_DURATION)
    return s.with_(name=f"paper, h = {h:g} s", delay=h, step=LONG_STEP, duration=TABLE_DURATION)


CONDITIONS: dict[str, Callable[[Scenario], Scenario]] = {
    "exact": lambda s: s,
    "mocap noise": lambda s: s.with_(noise=MOCAP_NOISE),
    "delay +10 %": lambda s: s.with_(actual_delay=round(MISMATCH * s.delay, 12)),
}


# --- metrics -------------------------------------------------------------------


def lap_time(s: Scenario) -> float:
    """One lap of the lemniscate, 2π/p, s."""
    return 2 * math.pi / s.reference.p


def metrics(r: SimulationResult) -> dict[str, float]:
    """Numbers of the results table, all from the run itself.

    ``rms_last_lap``: RMS distance to the reference over the last lap, m.
    ``settle_time``: time after which that distance stays below 1 cm, s
    (NaN if it never does). ``peak_v``, ``peak_omega``: max |v|, |ω|.
    ``omega_roughness``: RMS of the step-to-step change of ω over the last
    lap, rad/s (how much measurement noise reaches the wheels).
    ``prediction_miss``: distance between the pose predicted at T − h_actual
    and the pose reached at T, m (h_actual: the plant's delay).

    ``rms_last_lap``, ``settle_time``, ``peak_v`` and ``peak_omega`` are the
    core's batch summary (``rms_position_error``, ``settling_time``,
    ``peak_linear_speed``, ``peak_angular_speed``) by another route, and a
    test holds them equal; the summary's ``final_prediction_error`` is a
    different number (every stage, body frame, over the final second), so
    this one is named apart.
    """
    s = r.scenario
    err = r.position_error()
    last = r.t >= r.t[-1] - lap_time(s) - 1e-9
    above = np.nonzero(err >= SETTLE_BOUND)[0]
    if len(above) == 0:
        settle = 0.0
    elif above[-1] == len(err) - 1:
        settle = math.nan
    else:
        settle = float(r.t[above[-1] + 1])
    k = round(s.plant_delay / s.step)
    i = len(r.t) - 1 - k
    pred = r.prediction[i]
    true = r.body[-1]
    # Body-frame positions differ by a rotation only when headings differ;
    # compare in the world frame.
    c, sn = math.cos(pred[2]), math.sin(pred[2])
    pw = np.array([c * pred[0] - sn * pred[1], sn * pred[0] + c * pred[1]])
    return {
        "rms_last_lap": float(np.sqrt(np.mean(err[last] ** 2))),
        "settle_time": settle,
        "peak_v": float(np.abs(r.command[:, 0]).max()),
        "peak_omega": float(np.abs(r.command[:, 1]).max()),
        "omega_roughness": float(np.sqrt(np.mean(np.diff(r.command[last, 1]) ** 2))),
        "prediction_miss": float(np.hypot(*(pw - r.pose[-1, :2]))),
    }


# --- the reproduction ----------------------------------------------------------


def _run(s: Scenario) -> tuple[SimulationResult | None, str]:
    try:
        return simulate(s), ""
    except SimulationError as e:
        return None, f"diverged at t = {e.time:.3g} s"


def reproduce(out: str | Path, log: Callable[[str], None] = print) -> dict[str, Path]:
    """Writes the figures and the table into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    t0 = time.perf_counter()

    paper = simulate(paper_scenario())
    for name, fig in [
        ("fig5_prediction_errors", figures.fig5_prediction_errors),
        ("fig6_tracking_errors", figures.fig6_tracking_errors),
        ("fig7_injection_errors", figures.fig7_injection_errors),
        ("fig8_commands", figures.fig8_commands),
        ("fig12_xy", figures.fig12_xy),
    ]:
        written[name] = plots.save(fig(paper), out / f"{name}.png")
        log(f"wrote {written[name]}")

    rows = []
    long_runs: dict[str, SimulationResult] = {}
    for h in (paper_scenario().delay, LONG_DELAY):
        base = base_scenario(h)
        for method in methods_for(h):
            for cond, alter in CONDITIONS.items():
                s = alter(base.with_(**method.changes))
                r, failure = _run(s)
                row = {"delay": h, "method": method.label, "condition": cond, "gains": method.condition}
                if r is None:
                    row.update(dict.fromkeys(METRICS, math.nan))
                    row["note"] = failure
                else:
                    row.update(metrics(r))
                    row["note"] = ""
                rows.append(row)
                if h == LONG_DELAY and cond == "exact" and r is not None:
                    long_runs[method.label] = (method, r)

    fig13 = figures.xy_comparison(
        {
            f"{label}: {long_runs[label][0].condition.split(':')[0]}": long_runs[label][1]
            for label in ("alvarez-aguirre [25]", "chain n = 1", "chain n = 3")
            if label in long_runs
        },
        f"Fig. 13 — X–Y paths at h = {LONG_DELAY:g} s, {TABLE_DURATION:g} s: [25] and the chain at n = 1, 3\n"
        "gains: the largest below each method's Corollary 1 bound; law (37), k = (1, 5, 2)",
    )
    written["fig13_xy_long_delay"] = plots.save(fig13, out / "fig13_xy_long_delay.png")
    log(f"wrote {written['fig13_xy_long_delay']}")

    written["results.csv"] = _write_csv(rows, out / "results.csv")
    written["results.md"] = _write_md(rows, out / "results.md")
    log(f"wrote {written['results.csv']} and {written['results.md']} ({time.perf_counter() - t0:.1f} s)")
    return written


METRICS = ["rms_last_lap", "settle_time", "peak_v", "peak_omega", "omega_roughness", "prediction_miss"]
COLUMNS = ["delay", "method", "condition", *METRICS, "gains", "note"]


def _write_csv(rows: list[dict], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return path


def _fmt(x: float, scale: float = 1.0, digits: int = 3) -> str:
    if isinstance(x, float) and math.isnan(x):
        return "—"
    return f"{x * scale:.{digits}g}"


def _write_md(rows: list[dict], path: Path) -> Path:
    lines = [
        "# Predictors compared on the paper's lemniscate",
        "",
        "Same law (37), k = (1, 5, 2), for every method; only the prediction differs.",
        f"Conditions: *exact* model and measurement; *mocap noise* σ = {MOCAP_NOISE.position * 1e3:g} mm,"
        f" {MOCAP_NOISE.heading:g} rad (seed {MOCAP_NOISE.seed}); *delay +10 %*: the plant's delay is"
        f" {MISMATCH:g} h while the predictor is designed for h.",
        f"Runs of {TABLE_DURATION:g} s (three laps), from the paper's initial pose with the predictor started at zero.",
        "RMS over the last lap (40 s); settle: time after which the position error stays below 1 cm"
        " (— never); ω roughness: RMS step-to-step change of ω over the last lap; prediction miss: distance between the pose predicted at T − h and the pose reached at T.",
        "",
        "| h [s] | method | condition | RMS last lap [mm] | settle [s] | peak \\|v\\| [m/s] | peak \\|ω\\| [rad/s] | ω roughness [mrad/s] | prediction miss [mm] | gains and their condition |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        note = f" ({r['note']})" if r["note"] else ""
        lines.append(
            f"| {r['delay']:g} | {r['method']} | {r['condition']}{note} | {_fmt(r['rms_last_lap'], 1e3)} | "
            f"{_fmt(r['settle_time'], 1, 4)} | {_fmt(r['peak_v'])} | {_fmt(r['peak_omega'])} | {_fmt(r['omega_roughness'], 1e3)} | "
            f"{_fmt(r['prediction_miss'], 1e3)} | {r['gains']} |"
        )
    path.write_text("\n".join(lines) + "\n")
    return path
