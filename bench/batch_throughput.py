"""Batch throughput of the core: paper-length (60 s) runs per second.

Runs the paper's scenario (scenarios/paper.toml) with the initial pose
perturbed per run through ``_core.run_batch`` (rayon over every core, GIL
released, each run summarised, no trajectory kept), at two RK4 steps:

* Δ = h̄ = 0.04 s, the coarsest step the core allows, whose end state is
  within 3e-8 of a Δ = 1e-4 s run (bench/compare_solvers.py): matched
  accuracy (1e-6) for the solver comparison;
* Δ = 1 ms, the scenario file's own step (end-state error ~1e-14).

Each batch runs once untimed before its timed repeats: the first batch in
a process ran up to 1.9× slower (the thread pool's start, the first touch
of memory), a cost a sweep of many batches pays once. Each figure is the
median batch, with the fastest beside it: on a shared host one build has
measured 1.8x apart within minutes.

Also times one run on one thread (``RAYON_NUM_THREADS=1`` in a child
process) for the time per step, against a floor from counting the
floating-point operations a step cannot do without (paper scenario, n = 3,
summarised as a batch run is):

    4 right-hand sides of ~73 flops (law (37) ~30 with its short
    sin/cos/sinc series, plant (5) ~4, chain (10)-(12) 3 x 13) and the law
    at the midpoint (~30): ~320; the RK4 stage states and sum: 144; the
    Hermite midpoint of 12 states: ~60; two reference samples (rotation
    recurrence, sqrt, three divisions, heading increment): ~100; the
    summary (world pose, distance, prediction errors): ~70
    = ~700 flops, at most 3 scalar flops per cycle (two FMA ports and the
    fast adder) plus ~25 cycles of divisions and square roots
    = ~260 cycles a step.

The clock comes from ``examples/fp_latency.rs`` (a chain of dependent
integer adds, one cycle each); the floor in ns is printed with it.
``valgrind --tool=callgrind target/release/examples/run_paper 2 summary``
counts the instructions the core actually executes.

Writes bench/results/batch_throughput.json.

    .venv/bin/python bench/batch_throughput.py [--runs 2000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FLOOR_CYCLES_PER_STEP = 260.0  # the estimate above
# Runs per second on two CPUs (docs/performance.md).
TARGETS = {"step_0p04": 20_000, "step_0p001": 1_000, "noisy_step_0p001": 300}


def clock_ghz() -> float | None:
    """This machine's clock as examples/fp_latency.rs estimates it (None
    without cargo)."""
    try:
        out = subprocess.run(
            ["cargo", "run", "-q", "--release", "-p", "delaytrack-core", "--example", "fp_latency"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    if "clock ≈ " not in out:  # not estimated on this CPU
        return None
    return float(out.split("clock ≈ ")[1].split(" GHz")[0])


def batch(step: float, runs: int, repeat: int) -> dict:
    from delaytrack import _core, load_scenario

    s = load_scenario(ROOT / "scenarios" / "paper.toml")
    rng = np.random.default_rng(0)
    pose = np.asarray(s.initial_pose) + rng.uniform(-0.05, 0.05, size=(runs, 3))
    cols = {"simulation.step": np.full(runs, step), "robot.initial_pose": np.ascontiguousarray(pose)}
    config = s
    # One batch untimed first: the thread pool's start and the first touch
    # of the memory go to it, as a sweep of many batches pays them once.
    _core.run_batch(config, cols)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = _core.run_batch(config, cols)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return {
        "step_s": step,
        "runs": runs,
        "times_s": times,
        "median_s": med,
        "runs_per_s": runs / med,
        "converged": int(out["converged"].sum()),
        "steps_per_run": round(s.duration / step),
    }


def noisy_seeds(runs: int, repeat: int) -> dict:
    """Paper-length runs at 1 ms under motion-capture noise (σ = 1 mm,
    5 mrad), one seed per run, as a seed sweep runs them: one batch with a
    ``noise.seed`` column (its runs packed eight to a SIMD group), and
    alternately the same runs alone, one batch of one run each on as many
    threads as CPUs (what the batch did before noisy runs packed). Each
    packed row is checked against its run alone, field for field."""
    from concurrent.futures import ThreadPoolExecutor

    from delaytrack import _core, load_scenario
    from delaytrack.scenario import Noise

    s = load_scenario(ROOT / "scenarios" / "paper.toml").with_(noise=Noise(position=1e-3, heading=5e-3, seed=0))
    seeds = np.arange(runs, dtype=np.int64)

    def alone(seed: np.int64) -> dict:
        return _core.run_batch(s, {"noise.seed": np.array([seed])})

    times, alone_times = [], []
    with ThreadPoolExecutor(os.cpu_count()) as pool:
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = _core.run_batch(s, {"noise.seed": seeds})
            times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            rows = list(pool.map(alone, seeds))
            alone_times.append(time.perf_counter() - t0)
    for k, row in enumerate(rows):
        for key, col in row.items():
            a, b = np.asarray(out[key])[k], np.asarray(col)[0]
            if not (a == b or (a != a and b != b)):
                raise SystemExit(f"seed {k}: {key} {a!r} packed, {b!r} alone")
    med, med_alone = statistics.median(times), statistics.median(alone_times)
    return {
        "step_s": 0.001,
        "runs": runs,
        "times_s": times,
        "median_s": med,
        "runs_per_s": runs / med,
        "alone_times_s": alone_times,
        "alone_runs_per_s": runs / med_alone,
        "packed_over_alone": med_alone / med,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2000, help="runs per batch at Δ = 0.04 s (a tenth of it at 1 ms)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=200, help="runs of the noisy seed sweep")
    ap.add_argument("--single", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.single:  # child: one thread, one run per batch, many batches
        r = batch(0.001, 1, 7)
        print(json.dumps(r))
        return
    coarse = batch(0.04, args.runs, args.repeat)
    # A tenth: enough groups of packed runs to keep every CPU busy.
    fine = batch(0.001, max(2, args.runs // 10), args.repeat)
    noisy = noisy_seeds(args.seeds, args.repeat)
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    child = subprocess.run([sys.executable, __file__, "--single"], env=env, capture_output=True, text=True, check=True)
    single = json.loads(child.stdout)
    ns_per_step = single["median_s"] / single["steps_per_run"] * 1e9
    ghz = clock_ghz()
    floor_ns = FLOOR_CYCLES_PER_STEP / ghz if ghz else None
    res = {
        "cpus": os.cpu_count(),
        "matched_accuracy_step_0p04": coarse,
        "scenario_step_0p001": fine,
        "noisy_seed_sweep_step_0p001": noisy,
        "single_run_one_thread_step_0p001_s": single["median_s"],
        "ns_per_step_one_thread": ns_per_step,
        "floor_cycles_per_step_estimate": FLOOR_CYCLES_PER_STEP,
        "clock_ghz": ghz,
        "floor_ns_per_step_estimate": floor_ns,
        "target_runs_per_s": TARGETS,
    }
    out = ROOT / "bench" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "batch_throughput.json").write_text(json.dumps(res, indent=2) + "\n")
    for name, r, target in (
        ("Δ = 0.04 s (matched accuracy)", coarse, TARGETS["step_0p04"]),
        ("Δ = 1 ms (scenario step)", fine, TARGETS["step_0p001"]),
    ):
        verdict = "meets" if r["runs_per_s"] >= target else "misses"
        print(
            f"{name}: {r['runs']} runs of 60 s in {r['median_s']:.3f} s (median of {args.repeat}) = "
            f"{r['runs_per_s']:.0f} runs/s on {os.cpu_count()} CPUs, fastest batch {r['runs'] / min(r['times_s']):.0f} "
            f"({verdict} the {target:,} runs/s target)"
        )
    print(
        f"Δ = 1 ms under mocap noise, one seed per run (one batch): {noisy['runs']} runs in "
        f"{noisy['median_s']:.3f} s = {noisy['runs_per_s']:.0f} runs/s, fastest batch "
        f"{noisy['runs'] / min(noisy['times_s']):.0f} (target {TARGETS['noisy_step_0p001']}); "
        f"the same runs alone {noisy['alone_runs_per_s']:.0f} runs/s: packed {noisy['packed_over_alone']:.2f}x"
    )
    line = f"one run, one thread, Δ = 1 ms: {single['median_s'] * 1e3:.1f} ms = {ns_per_step:.0f} ns/step"
    if floor_ns:
        line += (
            f" against an estimated floor of ~{FLOOR_CYCLES_PER_STEP:.0f} cycles = {floor_ns:.0f} ns/step "
            f"at {ghz:.2f} GHz ({ns_per_step / floor_ns:.1f}x)"
        )
    print(line)


if __name__ == "__main__":
    main()
