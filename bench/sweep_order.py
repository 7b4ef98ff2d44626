"""A grid sweep's time by the order of its parameters.

The same 608 runs (19 input delays × 32 controller gains, the paper's
scenario, 20 s at Δ = 2 ms, chunks of 64), listed with the delay first (it
varies slowest: a chunk holds the runs of one or two delays, which share a
structure and run eight to a SIMD group) and with the delay last (it varies
fastest: a chunk holds about three runs of each delay, too few to pack, so
they run alone). The two run alternately in this process, and their rows
are checked to agree to 1e-12 (a packed run is its run through the
portable integrator; a run alone takes the SIMD lanes within one run,
whose roundings differ).

Writes bench/results/sweep_order.json.

    .venv/bin/python bench/sweep_order.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GAINS = [[1.0 + 0.05 * k, 5.0, 2.0] for k in range(32)]
DELAYS = [round(0.06 + 0.03 * k, 2) for k in range(19)]  # multiples of n Δ = 6 ms


def spec(first: str):  # noqa: ANN201 - a SweepSpec
    from delaytrack.sweep import parse_spec

    axes = {"delay.input": DELAYS, "controller.gains": GAINS}
    order = [first] + [k for k in axes if k != first]
    params: dict = {k: axes[k] for k in order}
    params["simulation.step"] = [0.002]
    params["simulation.duration"] = [20.0]
    return parse_spec({"scenario": "paper", "mode": "grid", "chunk": 64, "parameters": params})


def rows(path: Path) -> dict[tuple, tuple]:
    """Each run's numbers by its parameter values."""
    from delaytrack.sweep import read_runs

    t = read_runs(path).to_pydict()
    keys = ["delay.input", "controller.gains_1"]
    out = ["rms_position_error", "final_prediction_error", "peak_angular_speed"]
    return {tuple(t[k][i] for k in keys): tuple(t[k][i] for k in out) for i in range(len(t["run"]))}


def main() -> None:
    from delaytrack.sweep import run_sweep

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    specs = {"delay first": spec("delay.input"), "delay last": spec("controller.gains")}
    times: dict[str, list[float]] = {k: [] for k in specs}
    with tempfile.TemporaryDirectory() as d:
        for rep in range(args.repeat):
            for name, s in specs.items():
                t0 = time.perf_counter()
                run_sweep(s, Path(d) / f"{name.replace(' ', '_')}_{rep}.parquet")
                times[name].append(time.perf_counter() - t0)
        first, last = rows(Path(d) / "delay_first_0.parquet"), rows(Path(d) / "delay_last_0.parquet")
    worst = max(abs(a - b) for k in first for a, b in zip(first[k], last[k], strict=True))
    if first.keys() != last.keys() or not worst <= 1e-12:
        raise SystemExit(f"the two orders disagree on the same runs (by {worst:.3g})")
    med = {k: statistics.median(v) for k, v in times.items()}
    res = {
        "runs": len(specs["delay first"].runs),
        "times_s": times,
        "median_s": med,
        "delay_last_over_first": med["delay last"] / med["delay first"],
    }
    out = ROOT / "bench" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep_order.json").write_text(json.dumps(res, indent=2) + "\n")
    print(
        f"{res['runs']} runs: delay first {med['delay first']:.3f} s, delay last {med['delay last']:.3f} s "
        f"(median of {args.repeat}): {res['delay_last_over_first']:.2f}x the time with the delay varying fastest"
    )


if __name__ == "__main__":
    main()
