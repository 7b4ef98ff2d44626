"""String stability over time gaps and delays (``delaytrack platoon-map``;
docs/platoon.md, "String stability"): the platoon run at every (τ, h) of a
grid, every follower given the gap τ and the input delay h, its stages the
least that meets Corollary 1 for h (unless it names its own), the runs side
by side on the core's thread pool (a sampled platoon's one after another,
:func:`delaytrack.platoon_sweep.summarize_sampled`); per cell the largest string ratio
``‖e_i‖₂ / ‖e_f‖₂`` over the followers, the largest RMS error over the last
window and the least spacing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from delaytrack import ScenarioError, _core
from delaytrack.platoon import Platoon
from delaytrack.platoon_sweep import run_document, summarize_sampled

#: The most platoons one map runs (a grid of 400 five-robot platoons of
#: 60 s at 1 ms is 120 million steps: minutes on two cores).
MAX_CELLS = 400


@dataclass(frozen=True)
class StringMap:
    """The map: one row per τ, one column per h.

    Attributes
    ----------
    time_gaps, delays : ndarray
        The grid's τ (s) and h (s).
    string_ratio, rms_error, min_spacing : ndarray, shape (len(time_gaps), len(delays))
        Over the followers: the largest ``‖e_i‖₂ / ‖e_f‖₂``, the largest RMS
        error over the last window (m), the least spacing in formation (m);
        NaN where the cell is refused (τ < h, or a key of its platoon) or
        its run diverged.
    notes : dict
        Why a cell is NaN, by ``(i, j)``.
    window : float
        The RMS window, s.
    """

    time_gaps: np.ndarray
    delays: np.ndarray
    string_ratio: np.ndarray
    rms_error: np.ndarray
    min_spacing: np.ndarray
    notes: dict[tuple[int, int], str]
    window: float

    def to_csv(self, path: str | Path) -> Path:
        """One line per cell: ``time_gap,delay,string_ratio,rms_error,min_spacing,note``."""
        path = Path(path)
        lines = ["time_gap,delay,string_ratio,rms_error,min_spacing,note"]
        for i, tau in enumerate(self.time_gaps):
            for j, h in enumerate(self.delays):
                note = self.notes.get((i, j), "").replace(",", ";").replace("\n", " ")
                row = (float(tau), float(h), float(self.string_ratio[i, j]), float(self.rms_error[i, j]), float(self.min_spacing[i, j]))
                lines.append(",".join(repr(x) for x in row) + f",{note}")
        path.write_text("\n".join(lines) + "\n")
        return path


def _cell_document(document: dict[str, Any], tau: float, h: float) -> dict[str, Any]:
    """The platoon of cell (τ, h): every follower given the gap and the delay."""
    return run_document(document, {"followers.time_gap": tau, "followers.delay.input": h})


def string_map(platoon: Platoon, time_gaps: Sequence[float], delays: Sequence[float], window: float | None = None) -> StringMap:
    """Runs ``platoon`` at every (τ, h) of the grid (see the module's text).

    Raises
    ------
    ValueError
        An empty grid, a value that is not finite and > 0, more than
        :data:`MAX_CELLS` cells, or a platoon without followers.
    """
    taus, hs = np.asarray(time_gaps, dtype=float), np.asarray(delays, dtype=float)
    for name, values in (("time gaps", taus), ("delays", hs)):
        if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values) & (values > 0)):
            raise ValueError(f"{name}: {list(values.ravel())} must be one or more finite numbers > 0")
    if taus.size * hs.size > MAX_CELLS:
        raise ValueError(f"{taus.size} × {hs.size} cells, more than {MAX_CELLS}; make the grid coarser")
    if len(platoon) < 2:
        raise ValueError("the platoon has no follower: a string ratio needs one")
    duration = platoon.scenarios[0].duration
    window = min(10.0, duration / 2) if window is None else float(window)
    shape = (taus.size, hs.size)
    out = {k: np.full(shape, math.nan) for k in ("string_ratio", "rms_error", "min_spacing")}
    notes: dict[tuple[int, int], str] = {}
    cells, runs = [], []
    for i, tau in enumerate(taus):
        for j, h in enumerate(hs):
            if tau < h:
                notes[(i, j)] = f"refused: τ = {tau:g} s < h = {h:g} s"
                continue
            try:
                runs.append(Platoon(_cell_document(platoon.document, float(tau), float(h))))
            except ScenarioError as e:  # a follower's own stages that do not split h, say
                notes[(i, j)] = f"refused: {e}"
                continue
            cells.append((i, j))
    results: list[Any]
    if platoon.sampled:  # tick by tick in Python, one after another
        results = [summarize_sampled(p.document, window) for p in runs]
    else:
        results = _core.summarize_platoons([p._core for p in runs], window)
    for (i, j), result in zip(cells, results, strict=True):
        if isinstance(result, str):
            notes[(i, j)] = result
            continue
        followers = result[1:]
        out["string_ratio"][i, j] = max(r["string_ratio"] for r in followers)
        out["rms_error"][i, j] = max(r["rms_error"] for r in followers)
        out["min_spacing"][i, j] = min(r["min_spacing"] for r in followers)
    return StringMap(time_gaps=taus, delays=hs, notes=notes, window=window, **out)
