"""What a short run costs from Python, by what it records.

The paper's scenario at Δ = h̄ = 0.04 s (1,500 steps), validated once:
``delaytrack.simulate`` recording every field, recording only the 12
states ``bench/compare_solvers.py`` compares (``record=["body",
"stage_states"]``), recording nothing (``record=[]``), and
``delaytrack.summarize``. The four take turns in one process, in another
order each round, so that each ratio compares runs of the same minutes of
the host; each round times a block of runs of each. Prints the medians and
each one's ratio to the run that records every field.

    .venv/bin/python bench/simulate_cost.py [--rounds 24] [--block 20]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import delaytrack


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=24)
    ap.add_argument("--block", type=int, default=20, help="runs of each kind in a row (the first one not timed)")
    args = ap.parse_args()
    s = delaytrack.paper_scenario().with_(step=0.04)
    runs = {
        "every field": lambda: delaytrack.simulate(s),
        "record = body, stage_states": lambda: delaytrack.simulate(s, record=["body", "stage_states"]),
        "record = []": lambda: delaytrack.simulate(s, record=[]),
        "summarize": lambda: delaytrack.summarize(s),
    }
    times: dict[str, list[float]] = {name: [] for name in runs}
    orders = list(itertools.permutations(runs))
    for r in range(args.rounds):
        for name in orders[r % len(orders)]:
            runs[name]()  # the block's first run warms the caches for its kind
            for _ in range(args.block):
                t0 = time.perf_counter()
                runs[name]()
                times[name].append(time.perf_counter() - t0)
    base = statistics.median(times["every field"])
    print(f"paper scenario, Δ = h̄ = 0.04 s (1,500 steps); {args.rounds} rounds of {args.block} runs of each, medians:")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"  {name:28s} {med * 1e6:7.1f} µs (fastest {min(ts) * 1e6:.1f}), {med / base:.2f} of every field")


if __name__ == "__main__":
    main()
