"""Figures of a run (matplotlib, Agg backend: no display needed).

The paper's figures (Figs. 5–8, 12 and 13 of Báez-Hernández et al. 2023)
each take a :class:`~delaytrack.simulate.SimulationResult` and return a
matplotlib Figure; :func:`save` writes it (PNG, 150 dpi). The same module
draws the X–Y path of a node's flight log (:mod:`delaytrack.logs.logplot`)
and the design tool's stability map (:func:`stability_map`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from delaytrack.simulate import SimulationResult  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.artist import Artist

    from delaytrack.design import StabilityMap

DPI = 150


def describe(result: SimulationResult) -> str:
    """One line naming the scenario and its delay, predictor and gains."""
    s = result.scenario
    if s.predictor == "subpredictor":
        lam = ", ".join(f"{g:g}" for g in s.predictor_gains[0]) if len(s.predictor_gains) == 1 else "per stage"
        pred = f"n = {s.stages} sub-predictors, λ = ({lam})"
    else:
        pred = {"none": "no predictor"}.get(s.predictor, f"{s.predictor} predictor")
    return f"{s.name}: h = {s.delay:g} s, {pred}, k = {tuple(s.controller_gains)}"


def path_figure(
    reference_xy: np.ndarray,
    paths: Mapping[str, np.ndarray],
    title: str,
    start: Sequence[float] | np.ndarray | None = None,
    styles: Mapping[str, Mapping[str, Any]] | None = None,
) -> Figure:
    """Desired path and travelled paths in the X–Y plane (m).

    ``reference_xy`` and each value of ``paths`` (keyed by legend label) are
    (N, ≥2) arrays of x, y (a reference of no rows, a log's without one,
    is left out of the figure and its legend); ``start`` an optional (x, y)
    marked with a dot; ``styles`` the line style of a path by its label
    (matplotlib keywords: ``color``, ``ls``, ``lw``), so that a method is
    drawn alike in every figure; the others take the next of five styles.
    """
    fig, ax = plt.subplots(figsize=(6.8, 5.2))
    if len(reference_xy):
        ax.plot(reference_xy[:, 0], reference_xy[:, 1], "r-", lw=1.6, label="desired (virtual robot)")
    # Five line styles: a sixth path and beyond are not drawn.
    for (label, xy), style in zip(paths.items(), ["b--", "g-.", "m:", "c--", "k-."], strict=False):
        own = (styles or {}).get(label)
        if own is None:
            ax.plot(xy[:, 0], xy[:, 1], style, lw=1.2, label=label)
        else:
            ax.plot(xy[:, 0], xy[:, 1], label=label, **{"lw": 1.2, **own})
    if start is not None:
        ax.plot(start[0], start[1], "ko", ms=4, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    # Below the plot, never over the paths.
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=8, frameon=False)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def xy_paths(result: SimulationResult) -> Figure:
    """Desired against travelled path in the X–Y plane (cf. the paper's Fig. 12)."""
    return path_figure(result.reference, {"robot (simulated)": result.pose}, describe(result), start=result.pose[0])


#: The example scenarios of other paths (scenarios/), as the README shows them.
REFERENCE_EXAMPLES = ("circle", "waypoints", "from_file")


def references_figure(scenarios: Sequence[str | Path] | None = None) -> Figure:
    """Each scenario's reference and the simulated robot's path side by side
    in the X–Y plane (m); default: :data:`REFERENCE_EXAMPLES` in
    ``scenarios/`` (a circle, a waypoints course, a path from a CSV file,
    all at h = 0.12 s)."""
    from delaytrack.simulate import simulate

    root = Path(__file__).resolve().parents[2] / "scenarios"
    paths = [root / f"{name}.toml" for name in REFERENCE_EXAMPLES] if scenarios is None else [Path(p) for p in scenarios]
    fig, axes = plt.subplots(1, len(paths), figsize=(4.2 * len(paths), 4.2), squeeze=False)
    for ax, path in zip(axes[0], paths, strict=True):
        r = simulate(path)
        ax.plot(r.reference[:, 0], r.reference[:, 1], "r-", lw=1.6, label="desired")
        ax.plot(r.pose[:, 0], r.pose[:, 1], "b--", lw=1.2, label="robot (simulated)")
        ax.plot(r.pose[0, 0], r.pose[0, 1], "ko", ms=4, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{r.scenario.reference.kind} ({path.name}), h = {r.scenario.delay:g} s", fontsize=9)
    # One legend for all, below the plots, never over a path.
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    return fig


def save(fig: Figure, path: str | Path) -> Path:
    """Saves a figure as PNG at 150 dpi and closes it."""
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


_COMPONENTS = ("x_r [m]", "y_r [m]", "θ_r [rad]")


def _stacked(result: SimulationResult, series: np.ndarray, what: str, symbol: str, title: str, t_max: float = 10.0) -> Figure:
    """Three stacked panels (x_r, y_r, θ_r) with one line per stage, over
    the first ``t_max`` seconds (the errors vanish after the transient)."""
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.4), sharex=True)
    for c, ax in enumerate(axes):
        for j in range(series.shape[0]):
            ax.plot(result.t, series[j, :, c], lw=1.0, label=f"{symbol}{j + 1}")
        ax.set_ylabel(f"{what} {_COMPONENTS[c]}")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=series.shape[0])
    axes[-1].set_xlim(0.0, min(t_max, float(result.t[-1])))
    axes[-1].set_xlabel(f"t [s] (first {min(t_max, float(result.t[-1])):g} s of {float(result.t[-1]):g} s)")
    fig.suptitle(f"{title}\n{describe(result)}", fontsize=9)
    fig.tight_layout()
    return fig


def fig5_prediction_errors(result: SimulationResult) -> Figure:
    """Fig. 5: prediction errors w̃j(t) = ξr(t + j h̄) − ŵj(t) (13) of every stage."""
    return _stacked(result, result.prediction_errors(), "w̃", "w̃", "Fig. 5 — prediction errors (13)")


def fig7_injection_errors(result: SimulationResult) -> Figure:
    """Fig. 7: injection errors e_wj(t) (11)–(12): stage 1 converges first."""
    return _stacked(result, result.injection_errors(), "e_w", "e_w", "Fig. 7 — injection errors (11)–(12)")


def fig6_tracking_errors(result: SimulationResult) -> Figure:
    """Fig. 6: tracking errors es(t) (34) of the robot against the reference."""
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.4), sharex=True)
    labels = ("e_s1 [m]", "e_s2 [m]", "e_s3 [rad]")
    for c, ax in enumerate(axes):
        ax.plot(result.t, result.tracking_error[:, c], "b-", lw=1.0)
        ax.set_ylabel(labels[c])
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Fig. 6 — tracking errors (34), {result.scenario.error} definition\n{describe(result)}", fontsize=9)
    fig.tight_layout()
    return fig


def fig8_commands(result: SimulationResult) -> Figure:
    """Fig. 8: the commands v(t), ω(t) computed by (37)."""
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 4.8), sharex=True)
    axes[0].plot(result.t, result.command[:, 0], "b-", lw=1.0)
    axes[0].set_ylabel("v [m/s]")
    axes[1].plot(result.t, result.command[:, 1], "r-", lw=1.0)
    axes[1].set_ylabel("ω [rad/s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Fig. 8 — commands (37)\n{describe(result)}", fontsize=9)
    fig.tight_layout()
    return fig


def xy_comparison(results: dict[str, SimulationResult], title: str, styles: Mapping[str, Mapping[str, Any]] | None = None) -> Figure:
    """Desired path and several runs' paths in the X–Y plane (Figs. 12, 13);
    ``styles`` as :func:`path_figure`'s."""
    first = next(iter(results.values()))
    return path_figure(first.reference, {label: r.pose for label, r in results.items()}, title, start=first.pose[0], styles=styles)


def fig12_xy(result: SimulationResult) -> Figure:
    """Fig. 12: desired against simulated path, h = 0.12 s."""
    return xy_comparison({"robot (simulated)": result}, f"Fig. 12 — X–Y paths\n{describe(result)}")


def stability_map(m: StabilityMap) -> Figure:
    """The simulated stability map with the bounds of §III-D overlaid.

    Each cell is one closed-loop run, coloured by its outcome: converged
    (prediction error below the tolerance over the final second), still
    decaying at the end, not converging, or blown up. Lines: Corollary 1
    (31), Theorem 1 (24) by numerical search (markers), the exact scalar
    margin ``π/(2λ)``, the frozen-ω margin ``π/(2(λ + |ω|max))``, and the
    empirical boundary of the grid.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    decaying = ~m.converged & np.isnan(m.diverged_at) & (m.prediction_error_trend < 1.0)
    blown = ~np.isnan(m.diverged_at)
    cls = np.where(m.converged, 0, np.where(decaying, 1, np.where(blown, 3, 2)))
    colours = ["#66bd63", "#fee08b", "#fdae61", "#d73027"]
    labels = ["converged", "decaying, not yet converged", "not converging", "blew up"]
    fig, ax = plt.subplots(figsize=(9.6, 5.2))
    x, y = m.lambdas, m.values.astype(float)

    def edges(v: np.ndarray) -> np.ndarray:
        # Cell edges halfway between the grid values (±0.5 for a single value).
        if len(v) == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = 0.5 * (v[1:] + v[:-1])
        return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])

    ax.pcolormesh(edges(x), edges(y), cls.T, cmap=ListedColormap(colours), vmin=-0.5, vmax=3.5, shading="flat")
    b = m.bound_columns()
    ax.plot(x, b["scalar"], "b--", lw=1.6)
    ax.plot(x, b["frozen_omega"], "b:", lw=1.6)
    ax.plot(x, b["corollary1"], "k-", lw=1.8)
    every = max(1, len(x) // 12)
    ax.plot(x[::every], b["theorem1"][::every], "o", ms=5, mfc="white", mec="k")
    # The empirical boundary on the cell edges: above the last converged h̄,
    # or below the least converged n; across each λ's whole cell, from the
    # grid's left edge to its right one.
    emp = m.empirical_boundary()
    ye = edges(y)
    at = np.full(len(x), np.nan)
    for i, v in enumerate(emp):
        if np.isfinite(v):
            k = int(np.argmin(np.abs(y - v)))
            at[i] = ye[k + 1] if m.axis == "hbar" else ye[k]
    bx, by = np.repeat(edges(x), 2)[1:-1], np.repeat(at, 2)
    ax.plot(bx, by, color="white", lw=3.2)
    ax.plot(bx, by, color="k", lw=1.0)
    if m.axis == "hbar":
        ax.set_ylabel("per-stage delay h̄ = h/n [s]")
        if x[0] <= 4.0 <= x[-1] and y[0] <= 0.04 <= y[-1]:
            ax.plot([4.0], [0.04], "*", ms=13, mfc="m", mec="k", zorder=5)
        head = "n = 1 (h = h̄)" if m.stages == 1 else f"n = {m.stages} (h = {m.stages}·h̄)"
    else:
        ax.set_ylabel("number of sub-predictors n")
        head = f"h = {m.delay:g} s, h̄ = h/n"
    ax.set_xlabel("predictor gain λ = λj1 = λj2 = λj3 [1/s]")
    ax.set_xlim(edges(x)[0], edges(x)[-1])
    ax.set_ylim(edges(y)[0], edges(y)[-1])
    gains = tuple(m.base.controller_gains)
    lo, hi = float(m.durations.min()), float(m.durations.max())
    runs = f"{lo:g} s runs" if lo == hi else f"max(20, 60/λ) s runs ({lo:g}–{hi:g} s)"
    ax.set_title(
        f"{m.base.name}: {head}, k = {gains}; {runs} at {m.step * 1e3:g} ms,\n"
        f"converged = prediction error < {m.tolerance:g} over the final second",
        fontsize=9,
    )
    handles: list[Artist] = [Patch(color=c, label=lab) for c, lab in zip(colours, labels, strict=True)]
    handles += [
        Line2D([], [], color="k", lw=1.8, label="Corollary 1 (31): 1/(λe)"),
        Line2D([], [], ls="none", marker="o", mfc="white", mec="k", label="Theorem 1 (24), numerical search"),
        Line2D([], [], color="b", ls="--", lw=1.6, label="exact scalar margin π/(2λ)"),
        Line2D([], [], color="b", ls=":", lw=1.6, label=f"π/(2(λ+|ω|max)), |ω|max = {m.omega_max:.2f}"),
        Line2D([], [], color="k", lw=1.0, label="empirical boundary (this grid)"),
    ]
    if m.axis == "hbar" and any(isinstance(h, Line2D) and h.get_marker() == "*" for h in ax.lines):
        handles.append(Line2D([], [], ls="none", marker="*", ms=11, mfc="m", mec="k", label="paper: λ = 4, h̄ = 0.04 s"))
    # Beside the map, never over its cells.
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=7)
    fig.tight_layout()
    return fig


__all__ = [
    "DPI",
    "describe",
    "fig5_prediction_errors",
    "fig6_tracking_errors",
    "fig7_injection_errors",
    "fig8_commands",
    "fig12_xy",
    "path_figure",
    "plt",
    "save",
    "stability_map",
    "xy_comparison",
    "xy_paths",
]
