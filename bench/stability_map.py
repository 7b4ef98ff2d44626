"""Wall time of a 100 × 100 stability map of 20 s runs.

``delaytrack.stability_map(duration=20.0)``, its defaults otherwise: λ = 1..20 1/s (100 values)
× h̄ = 5..500 ms (100 multiples of the 5 ms step), one stage (h = h̄), the
paper's scenario otherwise, 20 s per run: 10,000 closed-loop runs on the
core's batch runner (rayon, GIL released). Prints the wall time of the
simulations (median of ``--repeat``), the time of the whole call (bounds
included), and what the map says about the bounds. Each repeat also runs the
same 10,000 runs λ first, in 50 chunks: the order before the map
went delay first, in which no chunk holds enough runs of one h̄ to pack them
into SIMD lanes, so every run runs alone. The two alternate in this process
and the bench prints the ratio. It also runs the map in 50 chunks, its
default before it took one per ``MAP_CHUNK_RUNS`` runs (ten), and prints
that ratio too. Writes ``bench/results/stability_map.json``; ``--figure PATH`` also
draws the map with its default run lengths, max(20, 60/λ) s (``docs/stability_map.png``). It also times building the
map's runs from its columns (each run two steps).

    .venv/bin/python bench/stability_map.py [--repeat N] [--figure PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

import delaytrack
from delaytrack import _core
from delaytrack.design import _whole_duration

ROOT = Path(__file__).resolve().parent.parent


def _steal_seconds() -> float | None:
    """CPU time the hypervisor has taken from this VM so far (Linux), s."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _map_columns(m: delaytrack.StabilityMap, *, lambda_first: bool, steps: int | None = None) -> dict[str, np.ndarray]:
    """The map's runs as ``_core.run_batch`` override columns: λ first (the
    order before the map went delay first) or h̄ first (the map's own), each
    run its whole duration or ``steps`` steps."""
    L, H = m.hbar.shape
    step = np.full(L * H, m.step)
    hbar = m.hbar.ravel() if lambda_first else m.hbar.T.ravel()
    lambdas = np.repeat(m.lambdas, H) if lambda_first else np.tile(m.lambdas, H)
    return {
        "delay.input": np.ascontiguousarray(hbar),
        "predictor.stages": np.ones(L * H, dtype=np.int64),
        "predictor.gains": lambdas[:, None] * np.ones((1, 3)),
        "simulation.step": step,
        "simulation.duration": _whole_duration(m.duration, step) if steps is None else steps * step,
    }


def _lambda_first_seconds(m: delaytrack.StabilityMap, chunks: int = 50) -> tuple[float, int]:
    """Wall time of the map's runs λ first in ``chunks`` chunks (every run
    alone), and how many converged."""
    cols = _map_columns(m, lambda_first=True)
    n = len(cols["simulation.step"])
    edges = np.linspace(0, n, chunks + 1).astype(int)
    converged = 0
    t0 = time.perf_counter()
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        part = _core.run_batch(m.base, {k: np.ascontiguousarray(v[a:b]) for k, v in cols.items()}, tolerance=m.tolerance)
        converged += int(np.sum(part["converged"]))
    return time.perf_counter() - t0, converged


def _build_seconds(m: delaytrack.StabilityMap, rounds: int = 20) -> list[float]:
    """Wall times of the map's runs built from its columns and run two
    steps each (``_core.run_batch``): what building the runs costs."""
    cols = _map_columns(m, lambda_first=False, steps=2)
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        _core.run_batch(m.base, cols, tolerance=m.tolerance)
        times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--figure", type=Path, help="also write the map's PNG here")
    args = ap.parse_args()
    sims, calls, cpus, steals, alones, fifties = [], [], [], [], [], []
    m = None
    for _ in range(args.repeat):
        s0, c0 = _steal_seconds(), time.process_time()
        t0 = time.perf_counter()
        m = delaytrack.stability_map(duration=20.0)
        calls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        s1 = _steal_seconds()
        steals.append(None if s0 is None or s1 is None else s1 - s0)
        sims.append(m.wall_time)
        fifty = delaytrack.stability_map(duration=20.0, chunks=50)
        assert np.array_equal(fifty.converged, m.converged), "the chunks do not change a run"
        fifties.append(fifty.wall_time)
        alone_s, alone_converged = _lambda_first_seconds(m)
        alones.append(alone_s)
        assert alone_converged == int(m.converged.sum()), "the runs alone classify as the map"
    assert m is not None
    builds = _build_seconds(m)
    emp = m.empirical_boundary()
    inside = np.isfinite(emp) & (emp < m.values[-1])
    r_c1 = emp[inside] / m.bounds["corollary1"][inside]
    r_sc = emp[inside] / m.bounds["scalar"][inside]
    i4 = int(np.argmin(np.abs(m.lambdas - 4.0)))
    res = {
        "runs": int(m.converged.size),
        "duration_s": m.duration,
        "step_s": m.step,
        "cpus": os.cpu_count(),
        "simulation_median_s": statistics.median(sims),
        "simulation_min_s": min(sims),
        "every_run_alone_median_s": statistics.median(alones),
        "alone_over_packed_median": statistics.median(a / p for a, p in zip(alones, sims, strict=True)),
        "fifty_chunks_median_s": statistics.median(fifties),
        "fifty_chunks_over_default_median": statistics.median(f / p for f, p in zip(fifties, sims, strict=True)),
        "call_median_s": statistics.median(calls),
        "build_runs_median_s": statistics.median(builds),
        "build_runs_min_s": min(builds),
        "process_cpu_median_s": statistics.median(cpus),
        "stolen_cpu_s": steals,
        "repeat": args.repeat,
        "converged": int(m.converged.sum()),
        "blew_up": int(np.isfinite(m.diverged_at).sum()),
        "empirical_over_corollary1_median": float(np.median(r_c1)),
        "empirical_over_corollary1_range": [float(r_c1.min()), float(r_c1.max())],
        "empirical_over_scalar_median": float(np.median(r_sc)),
        "empirical_over_scalar_range": [float(r_sc.min()), float(r_sc.max())],
        "lambdas_inside_grid": int(inside.sum()),
        "lambda_near_4": float(m.lambdas[i4]),
        "empirical_hbar_max_near_4": float(emp[i4]),
        "corollary1_near_4": float(m.bounds["corollary1"][i4]),
        "scalar_near_4": float(m.bounds["scalar"][i4]),
    }
    out = ROOT / "bench" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "stability_map.json").write_text(json.dumps(res, indent=2) + "\n")
    print(
        f"stability map {m.lambdas.size} x {m.values.size} = {res['runs']} runs of {m.duration:g} s at "
        f"{m.step * 1e3:g} ms on {res['cpus']} CPUs: simulations {res['simulation_median_s']:.2f} s "
        f"(median of {args.repeat}; {', '.join(f'{s:.2f}' for s in sims)}), whole call {res['call_median_s']:.2f} s, "
        f"process CPU {res['process_cpu_median_s']:.2f} s"
    )
    print(
        f"  the same runs alone (lambda first, as before): {res['every_run_alone_median_s']:.2f} s (median; "
        f"{', '.join(f'{s:.2f}' for s in alones)}): {res['alone_over_packed_median']:.2f} x the packed map's time"
    )
    print(
        f"  the map in 50 chunks (the default before): {res['fifty_chunks_median_s']:.2f} s (median; "
        f"{', '.join(f'{s:.2f}' for s in fifties)}): {res['fifty_chunks_over_default_median']:.2f} x the default's time"
    )
    print(
        f"  building the runs from the map's columns (two steps a run, 20 calls): {res['build_runs_median_s'] * 1e3:.1f} ms "
        f"median, {res['build_runs_min_s'] * 1e3:.1f} ms fastest"
    )
    if all(s is not None for s in steals):
        print(f"  CPU time taken by the hypervisor during each call (steal): {', '.join(f'{s:.2f}' for s in steals)} s")
    print(
        f"  {res['converged']} converged, {res['blew_up']} blew up; empirical boundary / Corollary 1 = "
        f"{res['empirical_over_corollary1_median']:.2f} (median, {r_c1.min():.2f}-{r_c1.max():.2f}), "
        f"/ pi/(2 lambda) = {res['empirical_over_scalar_median']:.3f} ({r_sc.min():.3f}-{r_sc.max():.3f}) "
        f"over the {res['lambdas_inside_grid']} lambdas whose boundary is inside the grid"
    )
    print(
        f"  lambda = {res['lambda_near_4']:.3f}: empirical {res['empirical_hbar_max_near_4']:.3f} s, "
        f"Corollary 1 {res['corollary1_near_4']:.4f} s, pi/(2 lambda) {res['scalar_near_4']:.4f} s"
    )
    if args.figure:
        from delaytrack import plots

        args.figure.parent.mkdir(parents=True, exist_ok=True)
        # The figure is the map as delaytrack stability-map draws it: each
        # row's runs max(20, 60/λ) s long (design.run_duration), not the 20 s timed above.
        print(f"wrote {plots.save(plots.stability_map(delaytrack.stability_map()), args.figure)}")


if __name__ == "__main__":
    main()
