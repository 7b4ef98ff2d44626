"""Time of a 60 s closed-loop run for each reference kind, as a ratio to the lemniscate's.

``delaytrack.simulate`` of the paper's loop (scenarios/paper.toml: h = 0.12 s,
n = 3, 60 s at a 1 ms step, every row recorded) with its lemniscate swapped
for the ``[reference]`` of scenarios/circle.toml, scenarios/waypoints.toml
and scenarios/from_file.toml (a quintic spline through waypoints, timed;
one through timed samples), everything else the paper's. With ``--as-written``
each of those scenario files runs as it is instead (its own gains, error
and start; the duration cut to 60 s) against scenarios/paper.toml.

The kinds take turns, one run each per round, after one run each to warm
up, so that a slow spell of the host hits them all alike; the figure is
each kind's median over the rounds divided by the lemniscate's (docs/performance.md,
"Reference kinds"). Pin it to one CPU on a shared machine:

    taskset -c 1 .venv/bin/python bench/references.py [--rounds 15] [--as-written]
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path

import delaytrack
from delaytrack.simulate import FeasibilityWarning

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
KINDS = {"lemniscate": "paper", "circle": "circle", "waypoints": "waypoints", "file": "from_file"}


def cases(as_written: bool) -> dict[str, delaytrack.Scenario]:
    """The 60 s runs, one per kind."""
    out = {}
    for kind, name in KINDS.items():
        s = delaytrack.load_scenario(SCENARIOS / f"{name}.toml")
        out[kind] = s.with_(duration=60.0) if as_written else delaytrack.paper_scenario().with_(reference=s.reference)
        assert out[kind].duration == 60.0 and out[kind].step == 0.001 and out[kind].stages == 3 and out[kind].delay == 0.12
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--as-written", action="store_true", help="each scenario file as it is (duration 60 s), not the paper's loop")
    args = ap.parse_args()
    runs = cases(args.as_written)
    times: dict[str, list[float]] = {k: [] for k in runs}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FeasibilityWarning)
        for s in runs.values():
            delaytrack.simulate(s)
        for _ in range(args.rounds):
            for kind, s in runs.items():
                t0 = time.perf_counter()
                delaytrack.simulate(s)
                times[kind].append(time.perf_counter() - t0)
    base = statistics.median(times["lemniscate"])
    what = "scenario files as written, 60 s" if args.as_written else "the paper's loop, reference swapped"
    print(f"{what}; delaytrack.simulate, 60 s at 1 ms, median of {args.rounds} alternating rounds")
    for kind, t in times.items():
        med = statistics.median(t)
        print(f"  {kind:<10} {med * 1e3:7.1f} ms  {med / base:.3f} x lemniscate  (min {min(t) * 1e3:.1f}, max {max(t) * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
