"""The design of a platoon before it runs (``delaytrack design --scenario
platoon.toml``; docs/platoon.md, "Design"): per robot, the stages its delay
and gains need and the bounds (Theorem 1 (24), Corollary 1 (31)); per
follower, the least time gap and its offset against the path's curvature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from delaytrack.design import DesignReport, design
from delaytrack.platoon import Platoon


@dataclass(frozen=True)
class RobotDesign:
    """One robot's design.

    Attributes
    ----------
    name : str
    stages : int
        The stages it runs (its own ``predictor.stages``, or the default:
        the least that meets Corollary 1 and splits its delay into whole steps).
    report : DesignReport
        :func:`delaytrack.design.design` of its delay and first gain triple,
        on the leader's path (a follower's ``ωd`` is the followed robot's).
    follows : str or None
    time_gap, offset : float or None
        τ (s) and d (m) of its link.
    min_time_gap : float or None
        The least τ the exact semantics allow: its input delay h (its law
        aims at the followed robot's motion τ − h ahead of now, which must
        be past). The node adds the poses' age (docs/platoon.md, "The gap rule").
    total_offset : float or None
        Its offset from the leader's path, summed along its chain, m.
    min_radius : float or None
        The leader's path's smallest radius of curvature ``|vd/ωd|`` over
        the run, m, on the side the offset points to (inf: it never turns that way).
    folds : bool or None
        Whether ``vd`` of its reference changes sign (the offset passes
        that radius): its reference folds back.
    """

    name: str
    stages: int
    report: DesignReport
    follows: str | None = None
    time_gap: float | None = None
    offset: float | None = None
    min_time_gap: float | None = None
    total_offset: float | None = None
    min_radius: float | None = None
    folds: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers, JSON-ready."""
        keys = ("name", "stages", "follows", "time_gap", "offset", "min_time_gap", "total_offset", "min_radius", "folds")
        d = {k: getattr(self, k) for k in keys}
        if d["min_radius"] is not None and math.isinf(d["min_radius"]):
            d["min_radius"] = None
        d["design"] = self.report.to_dict()
        return d


@dataclass(frozen=True)
class PlatoonDesign:
    """Every robot's design, in :attr:`Platoon.names`' order, and the warnings."""

    robots: tuple[RobotDesign, ...]
    warnings: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"robots": [r.to_dict() for r in self.robots], "warnings": list(self.warnings)}

    def describe(self) -> str:
        """The report in words (what ``delaytrack design --scenario`` prints for a platoon)."""
        lines = [f"A platoon of {len(self.robots)} robots."]
        for r in self.robots:
            rep = r.report
            head = f"{r.name}: h = {rep.delay:g} s, λ = ({', '.join(f'{x:g}' for x in rep.gains)}) 1/s"
            lines.append(
                f"{head}: n_min = {rep.n_min} (Corollary 1 (31), h̄max = {rep.hbar_max_corollary1:.4f} s), "
                f"Theorem 1 (24) h̄max = {rep.hbar_max_theorem1:.4f} s (n >= {rep.n_min_theorem1}); runs {r.stages} stages"
                + (f", h̄ = {rep.delay / r.stages:.4g} s." if r.stages else ".")
            )
            if r.follows is None:
                continue
            assert r.time_gap is not None and r.min_time_gap is not None and r.offset is not None
            gap_ok = "meets it" if r.time_gap >= r.min_time_gap else "is BELOW it"
            lines.append(
                f"  follows {r.follows} at τ = {r.time_gap:g} s (the least gap is its delay, {r.min_time_gap:g} s: τ {gap_ok}), "
                f"offset {r.offset:g} m ({r.total_offset:g} m from the leader's path)."
            )
            if r.total_offset:
                radius = "never turns that way" if r.min_radius is None or math.isinf(r.min_radius) else f"{r.min_radius:.3f} m"
                verdict = "its reference FOLDS BACK (vd changes sign)" if r.folds else "the parallel path keeps its direction"
                lines.append(f"  The leader's path's smallest radius of curvature on that side: {radius}; {verdict}.")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _first_triple(gains: Any) -> tuple[float, float, float]:
    """The first stage's gains of ``predictor.gains`` (one triple for every stage, or one per stage)."""
    first = gains[0] if isinstance(gains[0], (tuple, list)) else gains
    return (float(first[0]), float(first[1]), float(first[2]))


def design_platoon(platoon: Platoon, samples: int = 20_000) -> PlatoonDesign:
    """The platoon's design (no closed-loop run): per robot its stage
    bounds, per follower its least time gap and its offset against the
    leader's path's curvature, sampled at ``samples`` points over the run."""
    leader = platoon.scenarios[0]
    t = np.linspace(0.0, leader.duration, samples)
    ref = leader.reference_columns(t)
    v, omega = ref["v"], ref["omega"]
    robots = []
    for name, s, link in zip(platoon.names, platoon.scenarios, platoon.links, strict=True):
        report = design(s.delay, _first_triple(s.predictor_gains), scenario=leader)
        if link is None:
            robots.append(RobotDesign(name=name, stages=s.stages, report=report))
            continue
        _, total = platoon.shift_from_leader(name)
        # A parallel at offset D to the left has speed v − D ω: it folds
        # where D ω > v, in the turns towards its side (ω D > 0).
        side = omega * total > 0
        radius = float(np.min(np.abs(v[side] / omega[side]))) if side.any() else math.inf
        folds = bool(np.any((v > 0) & (v - total * omega < 0)))
        robots.append(
            RobotDesign(
                name=name,
                stages=s.stages,
                report=report,
                follows=link.follows,
                time_gap=link.time_gap,
                offset=link.offset,
                min_time_gap=s.delay,
                total_offset=total,
                min_radius=radius,
                folds=folds,
            )
        )
    return PlatoonDesign(robots=tuple(robots), warnings=tuple(platoon.warnings()))
