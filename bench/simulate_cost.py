"""What a short run costs from Python, by what it records.

The paper's scenario at Δ = h̄ = 0.04 s (1,500 steps), validated once:
``delaytrack.simulate`` recording every field, recording only the 12
states ``bench/compare_solvers.py`` compares (``record=["body",
"stage_states"]``), recording nothing (``record=[]``), and
``delaytrack.summarize``. The four take turns in one process, in another
order each round, so that each ratio compares runs of the same minutes of
the host; each round times a block of runs of each. Prints the medians and
each one's ratio to the run that records every field.

``--old DIR`` instead times ``delaytrack.simulate(s)`` (every field) in
child processes, pinned to one CPU, alternately of this build and of the
package in DIR (an older build's ``python/delaytrack`` with its
``_core.abi3.so``), and prints the ratio of the medians.

    .venv/bin/python bench/simulate_cost.py [--rounds 24] [--block 20] [--old DIR]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import delaytrack

#: One child's measurement: the median of 400 calls after 50 of warm-up.
CHILD = """
import json, statistics, time, delaytrack
s = delaytrack.paper_scenario().with_(step=0.04)
for _ in range(50):
    delaytrack.simulate(s)
ts = []
for _ in range(400):
    t0 = time.perf_counter()
    delaytrack.simulate(s)
    ts.append(time.perf_counter() - t0)
print(json.dumps(statistics.median(ts)))
"""


def against_old(old: Path, rounds: int) -> None:
    """This build against the one in ``old``, in turns, in child processes."""
    cpu = min(os.sched_getaffinity(0))
    times: dict[str, list[float]] = {"old": [], "new": []}
    for r in range(rounds):
        for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
            env = dict(os.environ)
            if name == "old":
                env["PYTHONPATH"] = str(old.parent)
            out = subprocess.run(
                [sys.executable, "-c", CHILD],
                env=env,
                capture_output=True,
                text=True,
                check=True,
                preexec_fn=lambda: os.sched_setaffinity(0, {cpu}),
            )
            times[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
    new, old_med = statistics.median(times["new"]), statistics.median(times["old"])
    print(f"delaytrack.simulate, every field, Δ = 0.04 s: this build {new * 1e6:.1f} µs, old {old_med * 1e6:.1f} µs")
    print(f"  this build / old = {new / old_med:.3f} ({rounds} rounds of one child each, medians)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=24)
    ap.add_argument("--block", type=int, default=20, help="runs of each kind in a row (the first one not timed)")
    ap.add_argument("--old", type=Path, help="compare simulate() against the package in this folder instead")
    args = ap.parse_args()
    if args.old:
        against_old(args.old.resolve(), max(2, args.rounds // 3))
        return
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
