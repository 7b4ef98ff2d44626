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

- h = 1.7 s at equal gains (``fig13_equal_gains.png``): the same λ =
  :data:`EQUAL_GAIN` in [25] and in every stage of the chain, so that only
  n differs. A single stage then spans h = 1.7 s, past the exact delay
  margin π/(2λ) of its channels, while each of three stages spans
  h̄ = 0.567 s, inside it.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from delaytrack import plots
from delaytrack.scenario import Noise, Scenario, paper_scenario
from delaytrack.simulate import SimulationError, SimulationResult, simulate

if TYPE_CHECKING:
    from matplotlib.figure import Figure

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
    changes: dict[str, Any]
    condition: str


def corollary1_gain(hbar: float) -> float:
    """The largest gain with two significant digits below 1/(e h̄) (31)."""
    bound = 1.0 / (math.e * hbar)
    digits = 1 - math.floor(math.log10(bound))
    g = math.floor(bound * 10.0**digits) / 10.0**digits
    return g if g < bound else g - 10.0**-digits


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


#: The one gain of the equal-gain comparison, 1/s: λ h = 1.7 > π/2, so a
#: single stage spanning h is unstable (the heading channel (23b),
#: ė = −λ e(t − h̄), alone loses stability at λ h̄ = π/2), while three
#: stages (λ h̄ = 0.567) are well inside. At λ = 0.8 (λ h = 1.36 < π/2) the
#: single stage is not unstable, only slow: its RMS error falls about
#: tenfold a lap and is still 11 mm in the third.
EQUAL_GAIN = 1.0
#: The equal gains of the results table: λ = 0.8 too, where one stage is
#: slow rather than unstable.
EQUAL_GAINS = (0.8, EQUAL_GAIN)

#: The methods of the equal-gain comparison, in the order drawn.
FIG13_LABELS = ("alvarez-aguirre [25]", "chain n = 1", "chain n = 3")


def equal_gain_condition(lam: float) -> str:
    """The results table's condition for the equal-gain rows."""
    return f"equal gains λ = {lam:g}"


@dataclass(frozen=True)
class StageBounds:
    """The per-stage delay bounds for one gain λ in every channel, s.

    ``corollary1``: (31), min{1/(λ e), π/(2 λ3)} = 1/(λ e) for equal gains;
    ``scalar``: the exact margin π/(2λ) of ė = −λ e(t − h̄) (exact for the
    heading channel (23b)); ``frozen_omega``: π/(2(λ + |ω|max)), the 2-D
    channel (23a)'s margin with ω frozen at the reference's largest |ωd|.
    All from the core (``delaytrack.design``).
    """

    lam: float
    corollary1: float
    scalar: float
    frozen_omega: float
    omega_max: float


def stage_bounds(h: float, lam: float) -> StageBounds:
    """:class:`StageBounds` for gains (λ, λ, λ) on the paper's reference."""
    from delaytrack.design import design

    d = design(h, (lam, lam, lam), scenario=base_scenario(h))
    return StageBounds(lam, d.hbar_max_corollary1, d.hbar_max_scalar, d.hbar_max_frozen_omega, d.omega_max)


def equal_gain_methods(h: float, lam: float = EQUAL_GAIN) -> list[Method]:
    """[25], n = 1 and n = 3 at delay ``h``, all with gain ``lam``, and where
    each stage's delay stands against the bounds of :func:`stage_bounds`."""
    b = stage_bounds(h, lam)
    out = []
    for m in methods_for(h):
        if m.label not in FIG13_LABELS:
            continue
        hbar = h / m.changes["stages"]
        # [25]: one stage over all of h, its gains called k.
        sym, span = ("k", "h") if m.label.startswith("alvarez") else ("λ", "h̄")

        def rel(bound: float, hbar: float = hbar) -> str:
            return "<" if hbar < bound else ">"

        out.append(
            Method(
                m.label,
                {**m.changes, "predictor_gains": ((lam, lam, lam),)},
                f"{sym} = {lam:g}: {span} = {hbar:.4g} {rel(b.corollary1)} 1/({sym} e) = {b.corollary1:.3g} s,"
                f" {rel(b.scalar)} π/(2{sym}) = {b.scalar:.3g} s",
            )
        )
    return out


def run_until_divergence(s: Scenario) -> tuple[SimulationResult | None, str]:
    """Runs ``s``; if it diverges (:class:`SimulationError`), runs it again
    up to one second before the divergence, so what exists can be drawn.

    Returns the run (None if nothing before the divergence is left) and a
    note, ``"diverged at t = … s"`` or empty.
    """
    try:
        return simulate(s), ""
    except SimulationError as e:
        note = f"diverged at t = {e.time:.4g} s"
        # The state is finite until e.time; back off a second (whole steps)
        # so the truncated run ends on finite numbers.
        steps = math.floor((e.time - 1.0) / s.step)
        if steps < 1:
            return None, note
        try:
            return simulate(s.with_(duration=steps * s.step)), note
        except SimulationError:
            return None, note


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


#: The condition of the rows that identify the delay from the mismatched run
#: and design again for it.
IDENTIFIED = "delay +10 %, identified"

#: How often the identification reads a run's commands and poses, s: a
#: motion-capture log's rate, not the integrator's step.
IDENTIFY_PERIOD = 0.005


@dataclass(frozen=True)
class Redesign:
    """A mismatched run's delay identified, and the method designed again for it.

    ``scenario``: the run with ``delay.input`` the identified delay (on the
    grid of h/n in whole steps) and the method's gains chosen for it as
    :func:`methods_for` chooses them; the plant keeps its delay.
    ``identified``, ``stderr``: the estimate and its standard error, s.
    """

    scenario: Scenario
    method: Method
    identified: float
    stderr: float


def identified_redesign(mismatched: SimulationResult, label: str) -> Redesign:
    """What a user reaches from the run ``mismatched`` of method ``label``:
    :func:`delaytrack.identify.identify_delay` on its commands and poses, read
    every :data:`IDENTIFY_PERIOD` (as a log holds them), then ``delay.input``
    set to the delay found and the method's gains chosen again for it.

    Each command read stands for the continuous command over the interval
    about it, so it is taken as published half an interval early; held
    from its own time instead, it would bias the estimate by that half.
    """
    from delaytrack.identify import identify_delay

    s = mismatched.scenario
    every = max(1, round(IDENTIFY_PERIOD / s.step))
    t, cmd, pose = mismatched.t[::every], mismatched.command[::every], mismatched.pose[::every]
    est = identify_delay(
        t - every * s.step / 2, cmd[:, 0], cmd[:, 1], t, pose[:, 0], pose[:, 1], pose[:, 2], max_delay=2 * s.plant_delay + 1.0
    )
    stages = s.stages if s.predictor == "subpredictor" else 1
    grid = stages * s.step
    h = round(est.delay / grid) * grid
    method = next(m for m in methods_for(h) if m.label == label)
    designed = s.with_(delay=round(h, 12), **method.changes)
    return Redesign(scenario=designed, method=method, identified=est.delay, stderr=est.delay_stderr)


# --- metrics -------------------------------------------------------------------


def lap_time(s: Scenario) -> float:
    """One lap of the lemniscate, 2π/p, s."""
    p: float = s.reference.p
    return 2 * math.pi / p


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


def _identified_row(h: float, method: Method, mismatched: SimulationResult | None) -> _Row:
    """The row of ``method`` designed again for the delay identified from
    its run ``mismatched`` (None: it diverged, and nothing is identified)."""
    row: _Row = {"delay": h, "method": method.label, "condition": IDENTIFIED}
    if mismatched is None:
        row.update(dict.fromkeys(METRICS, math.nan), gains=method.condition, note="the mismatched run diverged")
        return row
    redesign = identified_redesign(mismatched, method.label)
    r, failure = _run(redesign.scenario)
    row.update(metrics(r) if r is not None else dict.fromkeys(METRICS, math.nan))
    row["gains"] = redesign.method.condition
    found = f"{redesign.identified:.4f} ± {redesign.stderr:.1g} s found, h = {redesign.scenario.delay:.4g} s designed"
    row["note"] = f"{found}; {failure}" if failure else found
    return row


def reproduce(out: str | Path, log: Callable[[str], None] = print) -> dict[str, Path]:
    """Writes the figures and the table into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    t0 = time.perf_counter()

    paper = simulate(paper_scenario())
    for name, fig in [
        ("fig5_prediction_errors", plots.fig5_prediction_errors),
        ("fig6_tracking_errors", plots.fig6_tracking_errors),
        ("fig7_injection_errors", plots.fig7_injection_errors),
        ("fig8_commands", plots.fig8_commands),
        ("fig12_xy", plots.fig12_xy),
    ]:
        written[name] = plots.save(fig(paper), out / f"{name}.png")
        log(f"wrote {written[name]}")

    rows: list[_Row] = []
    long_runs: dict[str, tuple[Method, SimulationResult]] = {}
    for h in (paper_scenario().delay, LONG_DELAY):
        base = base_scenario(h)
        for method in methods_for(h):
            for cond, alter in CONDITIONS.items():
                s = alter(base.with_(**method.changes))
                r, failure = _run(s)
                row: _Row = {"delay": h, "method": method.label, "condition": cond, "gains": method.condition}
                if r is None:
                    row.update(dict.fromkeys(METRICS, math.nan))
                    row["note"] = failure
                else:
                    row.update(metrics(r))
                    row["note"] = ""
                rows.append(row)
                if h == LONG_DELAY and cond == "exact" and r is not None:
                    long_runs[method.label] = (method, r)
                if cond == "delay +10 %" and method.label != "none":
                    rows.append(_identified_row(h, method, r))

    shown = [label for label in ("alvarez-aguirre [25]", "chain n = 1", "chain n = 3") if label in long_runs]
    names = {label: f"{label}: {long_runs[label][0].condition.split(':')[0]}" for label in shown}
    fig13 = plots.xy_comparison(
        {names[label]: long_runs[label][1] for label in shown},
        f"Fig. 13 — X–Y paths at h = {LONG_DELAY:g} s, {TABLE_DURATION:g} s: [25] and the chain at n = 1, 3\n"
        "gains: the largest below each method's Corollary 1 bound; law (37), k = (1, 5, 2)",
        # One style per method, as in fig13_equal_gains.
        styles={names[label]: FIG13_STYLES[label] for label in shown},
    )
    written["fig13_xy_long_delay"] = plots.save(fig13, out / "fig13_xy_long_delay.png")
    log(f"wrote {written['fig13_xy_long_delay']}")

    # Fig. 13 again with one gain for all: what n buys at a given λ.
    equal_runs: dict[float, dict[str, tuple[Method, SimulationResult | None, str]]] = {}
    for lam in EQUAL_GAINS:
        equal_runs[lam] = {}
        for method in equal_gain_methods(LONG_DELAY, lam):
            r, failure = run_until_divergence(base_scenario(LONG_DELAY).with_(**method.changes))
            row = {"delay": LONG_DELAY, "method": method.label, "condition": equal_gain_condition(lam), "gains": method.condition}
            # A run cut short by divergence is drawn, not measured.
            row.update(metrics(r) if r is not None and not failure else dict.fromkeys(METRICS, math.nan))
            row["note"] = failure
            rows.append(row)
            equal_runs[lam][method.label] = (method, r, failure)
    fig13_equal = fig13_equal_gains({k: (m, r, "") for k, (m, r) in long_runs.items()}, equal_runs[EQUAL_GAIN], EQUAL_GAIN)
    written["fig13_equal_gains"] = plots.save(fig13_equal, out / "fig13_equal_gains.png")
    log(f"wrote {written['fig13_equal_gains']}")
    slow = {lam: equal_runs[lam]["chain n = 1"][1] for lam in EQUAL_GAINS if lam != EQUAL_GAIN}
    explanation = fig13_text(rows, stage_bounds(LONG_DELAY, EQUAL_GAIN), {lam: lap_rms(r) for lam, r in slow.items() if r is not None})

    written["results.csv"] = _write_csv(rows, out / "results.csv")
    written["results.md"] = _write_md(rows, out / "results.md", explanation)
    log(f"wrote {written['results.csv']} and {written['results.md']} ({time.perf_counter() - t0:.1f} s)")
    return written


METRICS = ["rms_last_lap", "settle_time", "peak_v", "peak_omega", "omega_roughness", "prediction_miss"]
COLUMNS = ["delay", "method", "condition", *METRICS, "gains", "note"]

_Row = dict[str, Any]
"""One row of the results table: each of :data:`COLUMNS` to its value (a float, or a str)."""


def _write_csv(rows: list[_Row], path: Path) -> Path:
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


def _write_md(rows: list[_Row], path: Path, extra: str = "") -> Path:
    lines = [
        "# Predictors compared on the paper's lemniscate",
        "",
        "Same law (37), k = (1, 5, 2), for every method; only the prediction differs.",
        f"Conditions: *exact* model and measurement; *mocap noise* σ = {MOCAP_NOISE.position * 1e3:g} mm,"
        f" {MOCAP_NOISE.heading:g} rad (seed {MOCAP_NOISE.seed}); *delay +10 %*: the plant's delay is"
        f" {MISMATCH:g} h while the predictor is designed for h; *{IDENTIFIED}*: that run's delay identified from its"
        f" commands and poses (read every {IDENTIFY_PERIOD * 1e3:g} ms, as `delaytrack identify` reads a log), and the method"
        " designed again for it (h, and its gains at their bound for that h).",
        f"Runs of {TABLE_DURATION:g} s (three laps), from the paper's initial pose with the predictor started at zero.",
        "RMS over the last lap (40 s); settle: time after which the position error stays below 1 cm"
        " (— never); ω roughness: RMS step-to-step change of ω over the last lap;"
        " prediction miss: distance between the pose predicted at T − h and the pose reached at T.",
        "",
        "| h [s] | method | condition | RMS last lap [mm] | settle [s] | peak \\|v\\| [m/s] | peak \\|ω\\| [rad/s]"
        " | ω roughness [mrad/s] | prediction miss [mm] | gains and their condition |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        note = f" ({r['note']})" if r["note"] else ""
        lines.append(
            f"| {r['delay']:g} | {r['method']} | {r['condition']}{note} | {_fmt(r['rms_last_lap'], 1e3)} | "
            f"{_fmt(r['settle_time'], 1, 4)} | {_fmt(r['peak_v'])} | {_fmt(r['peak_omega'])} | {_fmt(r['omega_roughness'], 1e3)} | "
            f"{_fmt(r['prediction_miss'], 1e3)} | {r['gains']} |"
        )
    if extra:
        lines += ["", extra.rstrip("\n")]
    path.write_text("\n".join(lines) + "\n")
    return path


# --- Fig. 13 at equal gains ----------------------------------------------------

#: Line styles as the paper draws Fig. 13: [25] purple dotted, n = 1 green
#: and n = 3 blue, broken lines.
FIG13_STYLES = {
    "alvarez-aguirre [25]": dict(color="#9b30c0", ls=":", lw=1.6),
    "chain n = 1": dict(color="#1a9641", ls="-.", lw=1.3),
    "chain n = 3": dict(color="#1f4fd6", ls="--", lw=1.3),
}


def _length(x: float) -> str:
    """A distance in mm, or in m from a metre up."""
    if math.isnan(x):
        return "—"
    # From 0.9995 m up, "1e+03 mm" would be the millimetre form.
    return f"{x:.3g} m" if x >= 0.9995 else f"{x * 1e3:.3g} mm"


def _last_lap_rms(r: SimulationResult) -> float:
    e = r.position_error()
    last = r.t >= r.t[-1] - lap_time(r.scenario) - 1e-9
    return float(np.sqrt(np.mean(e[last] ** 2)))


def lap_rms(r: SimulationResult) -> list[float]:
    """RMS position error of each whole lap (2π/p) of a run, m."""
    e, T = r.position_error(), lap_time(r.scenario)
    laps = int((r.t[-1] + 1e-9) // T)
    return [float(np.sqrt(np.mean(e[(r.t >= k * T - 1e-9) & (r.t < (k + 1) * T - 1e-9)] ** 2))) for k in range(laps)]


def fig13_equal_gains(
    at_bound: dict[str, tuple[Method, SimulationResult | None, str]],
    equal: dict[str, tuple[Method, SimulationResult | None, str]],
    lam: float,
) -> Figure:
    """Fig. 13 twice: each method at its own Corollary 1 bound (left) and
    every method at the one gain ``lam`` (right); X–Y paths (top) and the
    position error against time, log scale (bottom).

    Each dict maps a method's label to ``(method, run, note)``: ``run`` may
    end early (a divergence, named by ``note``) or be None. Paths that
    leave the frame are marked where they leave it; runs that diverged,
    where they end.
    """
    plt = plots.plt
    # Constrained layout: room for the suptitle and the legends below the axes.
    fig, axes = plt.subplots(2, 2, figsize=(13.0, 12.0), gridspec_kw={"height_ratios": [1.45, 1.0]}, layout="constrained")
    runs = [r for d in (at_bound, equal) for _, r, _ in d.values() if r is not None]
    if not runs:
        raise ValueError("no run to draw")
    ref = runs[0].reference[:, :2]
    # The frame: the reference, and every path that stays within a metre of it.
    inside = [ref] + [r.pose[:, :2] for r in runs if r.position_error().max() < 1.0]
    lo = np.min([a.min(axis=0) for a in inside], axis=0) - 0.1
    hi = np.max([a.max(axis=0) for a in inside], axis=0) + 0.1
    tops = []
    for col, (runs_of, head) in enumerate(
        [
            (at_bound, "each at its own Corollary 1 bound (as fig13_xy_long_delay)"),
            (equal, f"equal gains: λ = {lam:g} in [25] and in every stage"),
        ]
    ):
        ax_xy, ax_e = axes[0, col], axes[1, col]
        ax_xy.plot(ref[:, 0], ref[:, 1], "r-", lw=1.8, label="desired (virtual robot)")
        for label in FIG13_LABELS:
            if label not in runs_of:
                continue
            method, r, note = runs_of[label]
            style = FIG13_STYLES[label]
            gain = method.condition.split(":")[0]
            if r is None:
                ax_xy.plot([], [], **style, label=f"{label}, {gain}: {note}, nothing to draw")
                continue
            xy, e = r.pose[:, :2], r.position_error()
            out_of_frame = np.nonzero(np.any((xy < lo) | (xy > hi), axis=1))[0]
            what = f"last-lap RMS {_length(_last_lap_rms(r))}" if not note else note
            # A path that wanders off is drawn up to the frame's edge: what
            # it does out there is in the error panel below.
            j = out_of_frame[0] if len(out_of_frame) else len(xy)
            left = f", leaves the frame at t = {r.t[j]:.3g} s (×)" if j < len(xy) else (" (×: end)" if note else "")
            ax_xy.plot(xy[:j, 0], xy[:j, 1], **style, label=f"{label}, {gain}: {what}{left}")
            if j < len(xy) or note:
                ax_xy.plot(*xy[j - 1], "x", color=style["color"], ms=10, mew=2.4, zorder=5, clip_on=False)
            ax_e.semilogy(r.t, np.maximum(e, 1e-12), **style, label=f"{label}, {gain}")
            if note:
                ax_e.plot(r.t[-1], e[-1], "x", color=style["color"], ms=9, mew=2.2)
                ax_e.annotate(note, (r.t[-1], e[-1]), xytext=(-8, 6), textcoords="offset points", ha="right", fontsize=8)
            tops.append(float(np.max(e[np.isfinite(e)])))
        ax_xy.plot(*runs[0].pose[0, :2], "ko", ms=4, label="start")
        ax_xy.set_xlim(lo[0], hi[0])
        ax_xy.set_ylim(lo[1], hi[1])
        ax_xy.set_aspect("equal", adjustable="box")
        ax_xy.set_xlabel("x [m]")
        ax_xy.set_ylabel("y [m]")
        ax_xy.grid(True, alpha=0.3)
        # Below the axes: inside, it would hide the transients.
        ax_xy.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=7.5, framealpha=0.92)
        ax_xy.set_title(f"X–Y paths, {head}", fontsize=9)
        last = runs[0].t[-1]
        ax_e.axvspan(last - lap_time(runs[0].scenario), last, color="0.9", zorder=0, label="last lap (RMS window)")
        ax_e.axhline(SETTLE_BOUND, color="0.5", lw=0.8, ls="-")
        ax_e.set_xlabel("t [s]")
        ax_e.set_ylabel("position error ‖(x, y) − (xd, yd)‖ [m]")
        ax_e.grid(True, which="major", alpha=0.3)
        ax_e.legend(loc="lower left", fontsize=7.5, framealpha=0.92)
        ax_e.set_xlim(0.0, last)
        ax_e.set_title(f"position error, {head}; grey line: 1 cm", fontsize=9)
    top = 10 ** math.ceil(math.log10(max(tops))) if tops else 1.0
    for ax in axes[1]:
        ax.set_ylim(1e-6, top)
    fig.suptitle(
        f"Fig. 13 — h = {LONG_DELAY:g} s, {TABLE_DURATION:g} s, law (37) with k = (1, 5, 2): [25] and the chain at n = 1, 3\n"
        f"left: the largest gains each method's Corollary 1 bound allows; right: one gain λ = {lam:g} for all, so only n differs",
        fontsize=10,
    )
    return fig


def fig13_text(rows: list[_Row], b: StageBounds, slow: dict[float, list[float]]) -> str:
    """What the two Fig. 13 figures show, with the numbers of ``rows`` (the
    results table), the per-stage bounds ``b`` at the equal gain, and
    ``slow``: for each other equal gain, n = 1's RMS error lap by lap, m."""
    h, lam = LONG_DELAY, b.lam

    def rms(label: str, condition: str) -> str:
        (r,) = [r for r in rows if r["delay"] == h and r["method"] == label and r["condition"] == condition]
        return r["note"] or _length(r["rms_last_lap"])

    eq = equal_gain_condition(lam)
    bound_gains = {m.label: m.condition.split(":")[0] for m in methods_for(h)}
    return "\n".join(
        [
            f"## Fig. 13 (h = {h:g} s): at the bound and at equal gains",
            "",
            f"**fig13_xy_long_delay.png** gives every method the largest gain its own Corollary 1 bound allows,"
            f" (31) read per stage: h̄ < min{{1/(λj e), π/(2λj3)}}, which for equal gains is 1/(λ e)"
            f" ([25]: its one stage spans all of h). That is {bound_gains['alvarez-aguirre [25]']} for [25],"
            f" {bound_gains['chain n = 1']} for n = 1 (h̄ = {h:g} s) and {bound_gains['chain n = 3']} for n = 3"
            f" (h̄ = {h / 3:.4g} s). Each then converges and the three track alike: last-lap RMS position error"
            f" {rms('alvarez-aguirre [25]', 'exact')} ([25]), {rms('chain n = 1', 'exact')} (n = 1),"
            f" {rms('chain n = 3', 'exact')} (n = 3). More stages bought a larger admissible gain, not better"
            " tracking at that gain.",
            "",
            f"**fig13_equal_gains.png** gives all three the same gain, λ = {lam:g} in [25] and in every stage,"
            f" so that only n differs. A single stage spans h = {h:g} s, three stages h̄ = {h / 3:.4g} s each."
            f" Corollary 1 allows h̄ < 1/(λ e) = {b.corollary1:.4g} s (from the core's `corollary1_hbar_max`,"
            f" the same formula as (31) with λj = λj3 = λ): h/1 = {h:g} s and h/3 = {h / 3:.4g} s are both"
            f" above it, so the corollary, a sufficient condition, guarantees neither (it would need"
            f" n ≥ {math.floor(h / b.corollary1) + 1}). What separates them is the exact delay margin of a stage's"
            f" channels, ė = −λ e(t − h̄), stable only for λ h̄ < π/2, that is h̄ < π/(2λ) = {b.scalar:.4g} s"
            f" (exact for the heading channel (23b), and for [25]'s, whose heading error obeys the same"
            f" equation over h; Corollary 1 is below it by the factor πe/2 ≈ 4.27). One stage over"
            f" {h:g} s is past that margin and diverges; three stages of {h / 3:.4g} s are inside it, and"
            f" inside the 2-D channel's frozen-ω margin π/(2(λ + |ω|max)) = {b.frozen_omega:.4g} s"
            f" (|ω|max = {b.omega_max:.3g} rad/s). Last-lap RMS position error at λ = {lam:g}:"
            f" {rms('alvarez-aguirre [25]', eq)} ([25]), {rms('chain n = 1', eq)} (n = 1),"
            f" {rms('chain n = 3', eq)} (n = 3): the chain with n = 3 ahead of n = 1 and of [25], as the"
            " paper's Fig. 13 draws it.",
        ]
        + [
            line
            for g, laps in slow.items()
            for line in (
                "",
                f"Why λ = {lam:g} for the figure and not {g:g}: at λ = {g:g}, λh = {g * h:.3g} < π/2, so one stage is"
                f" slow, not unstable. Its RMS error lap by lap is {', '.join(_length(x) for x in laps)}: falling, but"
                f" still above 5 mm in the last lap of {TABLE_DURATION:g} s (table rows *{equal_gain_condition(g)}*:"
                f" {rms('alvarez-aguirre [25]', equal_gain_condition(g))} for [25], {rms('chain n = 1', equal_gain_condition(g))}"
                f" for n = 1, {rms('chain n = 3', equal_gain_condition(g))} for n = 3). At λ = {lam:g} the single"
                " stage fails by instability, however long the run.",
            )
        ]
    )
