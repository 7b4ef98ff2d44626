"""Time and peak memory of one run against its length and its stages.

The paper's loop (scenarios/paper.toml, λ = (4, 4, 4) per stage,
k = (1, 5, 2)) at h = 0.16 s and Δ = 1 ms, so that h̄ = h/n is whole steps
for n = 1, 2, 4, 5, 8, 10 and 16, run two ways:

* recorded: ``delaytrack.simulate``, every step a row of 18 + 3n numbers
  handed to numpy;
* summarised: ``_core.run_batch`` of one run (the sweep's path: no rows
  kept, one summary).

Lengths 10, 30, 100, 300 and 1,000 s at n = 4; those stages at 100 s. Each case runs in a child process of its own: its time is the
fastest of ``--repeat`` runs, its memory the growth of the process's peak
resident set (``ru_maxrss``) over the run, above what the process held
once the scenario was built. Prints a Markdown table and the slopes of a
least-squares line through each series (time per second of run, per stage;
memory likewise), with how far the worst point lies off its line; the
stages in two series, n ≤ 4 (the paper's loop in SIMD lanes where the CPU
has AVX2 and FMA) and n ≥ 5 (the portable integrator).

    .venv/bin/python bench/growth.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap

import numpy as np

LENGTHS = (10.0, 30.0, 100.0, 300.0, 1000.0)
STAGES = (1, 2, 4, 5, 8, 10, 16)
#: The most stages the SIMD lanes carry (sim/lanes.rs); more run the portable integrator.
LANE_STAGES = 4
DELAY = 0.16  # s: 160 steps of 1 ms, divisible by every n above
LENGTH_STAGES = 4  # the stages of the length series

CHILD = textwrap.dedent(
    """
    import json, resource, sys, time
    import delaytrack as dt
    from delaytrack import _core
    duration, stages, mode, repeat, delay = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), float(sys.argv[5])
    s = dt.load_scenario("scenarios/paper.toml").with_(
        delay=delay, stages=stages, predictor_gains=((4.0, 4.0, 4.0),) * stages, duration=duration
    )
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        if mode == "recorded":
            r = dt.simulate(s)
            assert r.t[-1] == duration
        else:
            out = _core.run_batch(s, {"simulation.duration": [duration]})
            assert out["end_time"][0] == duration
        best = min(best, time.perf_counter() - t0)
        r = out = None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"seconds": best, "peak_growth_mb": (peak - before) / 1024}))
    """
)


def measure(duration: float, stages: int, mode: str, repeat: int) -> dict[str, float]:
    argv = [sys.executable, "-c", CHILD, str(duration), str(stages), mode, str(repeat), str(DELAY)]
    out = subprocess.run(argv, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"the case {duration:g} s, n = {stages}, {mode} failed:\n{out.stderr}")
    return dict(json.loads(out.stdout))


def fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Slope and intercept of the least-squares line, and the largest
    relative distance of a point from it (points above 5 % of the largest)."""
    slope, intercept = np.polyfit(x, y, 1)
    line = slope * x + intercept
    big = y > 0.05 * y.max()
    worst = float(np.max(np.abs(y[big] - line[big]) / y[big])) if big.any() else float("nan")
    return float(slope), float(intercept), worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cases = [(d, LENGTH_STAGES) for d in LENGTHS] + [(100.0, n) for n in STAGES if n != LENGTH_STAGES]
    rows: dict[tuple[float, int, str], dict[str, float]] = {}
    for d, n in cases:
        for mode in ("recorded", "summarised"):
            rows[(d, n, mode)] = measure(d, n, mode, args.repeat)
            m = rows[(d, n, mode)]
            print(f"{d:g} s, n = {n}, {mode}: {m['seconds'] * 1e3:.1f} ms, +{m['peak_growth_mb']:.1f} MB", file=sys.stderr)
    print("| length [s] | stages | recorded [ms] | recorded peak [MB] | summarised [ms] | summarised peak [MB] |")
    print("|---|---|---|---|---|---|")
    for d, n in sorted(cases, key=lambda c: (c[1] != LENGTH_STAGES, c[1], c[0])):
        rec, summ = rows[(d, n, "recorded")], rows[(d, n, "summarised")]
        print(
            f"| {d:g} | {n} | {rec['seconds'] * 1e3:.1f} | {rec['peak_growth_mb']:.1f} | "
            f"{summ['seconds'] * 1e3:.1f} | {summ['peak_growth_mb']:.1f} |"
        )
    print()
    lanes = np.array([n for n in STAGES if n <= LANE_STAGES], dtype=float)
    portable = np.array([n for n in STAGES if n > LANE_STAGES], dtype=float)
    for label, xs, pick in [
        (f"per second of run (n = {LENGTH_STAGES})", np.array(LENGTHS), lambda x: (x, LENGTH_STAGES)),
        (f"per stage, n ≤ {LANE_STAGES} (100 s)", lanes, lambda x: (100.0, int(x))),
        (f"per stage, n > {LANE_STAGES} (100 s)", portable, lambda x: (100.0, int(x))),
    ]:
        for mode in ("recorded", "summarised"):
            t = np.array([rows[(*pick(x), mode)]["seconds"] for x in xs])
            mem = np.array([rows[(*pick(x), mode)]["peak_growth_mb"] for x in xs])
            ts, ti, tw = fit(xs, t)
            ms, mi, mw = fit(xs, mem)
            print(
                f"- {mode}, {label}: time {ts * 1e3:.3g} ms (+ {ti * 1e3:.3g} ms; worst point {tw:.0%} off the line), "
                f"peak memory {ms:.3f} MB (+ {mi:.2f} MB; worst {mw:.0%} off)"
            )


if __name__ == "__main__":
    main()
