"""Figures of a platoon's run (``delaytrack simulate --plot`` of a platoon
file; docs/platoon.md, "Results"): the paths with the formation's shape at
several instants, each follower's spacing to the robot it follows, and each
follower's error to its own reference. Each takes a
:class:`~delaytrack.platoon.PlatoonResult` and returns a matplotlib Figure
(:func:`delaytrack.plots.save` writes it).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from delaytrack.platoon import LEADER, PlatoonResult
from delaytrack.platoon_map import StringMap
from delaytrack.plots import plt

#: A colour per robot, the leader's first; robots past the tenth reuse them.
COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan")


def _colour(i: int) -> str:
    return COLOURS[i % len(COLOURS)]


def _title(result: PlatoonResult, what: str) -> str:
    p = result.platoon
    delays = ", ".join(f"{n} {s.delay:g} s" for n, s in zip(p.names, p.scenarios, strict=True))
    return f"{what}: {len(p)} robots (h: {delays})"


def formation_paths(result: PlatoonResult, instants: int = 6) -> Figure:
    """Every robot's travelled path (the leader's reference dashed), and the
    formation at ``instants`` times spread over the run: each robot a dot,
    joined to the robot it follows."""
    p = result.platoon
    fig, ax = plt.subplots(figsize=(7.2, 5.6))
    leader = result.runs[LEADER]
    ax.plot(leader.reference[:, 0], leader.reference[:, 1], color="k", ls=":", lw=1.0, label="leader's reference")
    for i, name in enumerate(p.names):
        pose = result.runs[name].pose
        ax.plot(pose[:, 0], pose[:, 1], color=_colour(i), lw=1.1, label=name)
    t = result.t
    # Once every follower is in formation (past the largest gap from the leader).
    start = max(p.shift_from_leader(n)[0] for n in p.names)
    rows = np.linspace(np.searchsorted(t, min(start, t[-1])), len(t) - 1, instants).round().astype(int)
    for k in rows:
        for i, (name, link) in enumerate(zip(p.names, p.links, strict=True)):
            x, y = result.runs[name].pose[k, :2]
            ax.plot(x, y, "o", color=_colour(i), ms=4)
            if link is not None:
                fx, fy = result.runs[link.follows].pose[k, :2]
                ax.plot([x, fx], [y, fy], color="0.35", lw=0.8)
        lx, ly = leader.pose[k, :2]
        ax.annotate(f"{t[k]:.0f} s", (lx, ly), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4, fontsize=8, frameon=False)
    ax.set_title(_title(result, "Paths and formation"), fontsize=9)
    fig.tight_layout()
    return fig


def _per_follower(result: PlatoonResult, series: str, ylabel: str, what: str) -> Figure:
    p = result.platoon
    fig, ax = plt.subplots(figsize=(7.2, 3.6))
    for i, (name, link) in enumerate(zip(p.names, p.links, strict=True)):
        if link is None:
            continue
        y = result.spacing(name) if series == "spacing" else result.runs[name].position_error()
        ax.plot(result.t, y, color=_colour(i), lw=1.1, label=f"{name} (follows {link.follows})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(_title(result, what), fontsize=9)
    fig.tight_layout()
    return fig


def spacing(result: PlatoonResult) -> Figure:
    """Each follower's distance to the robot it follows over time, m."""
    return _per_follower(result, "spacing", "spacing [m]", "Spacing to the followed robot")


def follower_errors(result: PlatoonResult) -> Figure:
    """Each follower's distance to its own reference over time, m (log scale)."""
    fig = _per_follower(result, "error", "distance to its reference [m]", "Followers' tracking errors")
    fig.axes[0].set_yscale("log")
    return fig


def string_map(m: StringMap) -> Figure:
    """The largest string ratio over the followers at each (τ, h), log
    colour scale, the contour of ratio 1 (below it the error shrinks down
    the string); refused or diverged cells blank."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ratio = np.ma.masked_invalid(m.string_ratio)
    finite = ratio.compressed()
    if finite.size:
        from matplotlib.colors import LogNorm

        lo, hi = max(float(finite.min()), 1e-6), max(float(finite.max()), 1e-6)
        mesh = ax.pcolormesh(m.delays, m.time_gaps, ratio, shading="nearest", norm=LogNorm(vmin=lo, vmax=max(hi, lo * 1.01)))
        fig.colorbar(mesh, ax=ax, label="largest ‖e_i‖₂ / ‖e_f‖₂")
        if m.delays.size > 1 and m.time_gaps.size > 1 and lo < 1 < hi:
            ax.contour(m.delays, m.time_gaps, ratio.filled(np.nan), levels=[1.0], colors="k", linewidths=1.2)
    ax.set_xlabel("input delay h [s]")
    ax.set_ylabel("time gap τ [s]")
    ax.set_title(f"String ratio over (τ, h); RMS window {m.window:g} s", fontsize=9)
    fig.tight_layout()
    return fig
