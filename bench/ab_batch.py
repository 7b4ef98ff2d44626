"""A/B of the batch runner against another build of the package.

Runs the paper's scenario through ``_core.run_batch`` on one thread pinned
to one CPU (``taskset -c 1``, ``RAYON_NUM_THREADS=1``), in child processes
that alternate between this package and the one under ``--old`` (a folder
holding an older ``delaytrack`` package with its built ``_core``), so that
a slow spell of the host hits both alike. Prints the median runs/s of each
and their ratio.

    .venv/bin/python bench/ab_batch.py --old /tmp/oldpkg --step 0.04 --runs 2000
    .venv/bin/python bench/ab_batch.py --old /tmp/oldpkg --step 0.001 --runs 8
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def child(step: float, runs: int) -> float:
    import numpy as np

    import delaytrack
    from delaytrack import _core

    s = delaytrack.paper_scenario()
    config = s.to_core() if hasattr(s, "to_core") else s  # an older build took a dict
    cols = {"simulation.step": np.full(runs, step)}
    _core.run_batch(config, cols)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        _core.run_batch(config, cols)
        times.append(time.perf_counter() - t0)
    return runs / min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="folder holding the other build's delaytrack package")
    ap.add_argument("--step", type=float, default=0.04)
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.step, args.runs)))
        return
    rates: dict[str, list[float]] = {"old": [], "new": []}
    for _ in range(args.rounds):
        for name in ("old", "new"):
            env = dict(os.environ, RAYON_NUM_THREADS="1")
            if name == "old":
                env["PYTHONPATH"] = args.old
            cmd = ["taskset", "-c", "1", sys.executable, __file__, "--child", "--old", args.old]
            cmd += ["--step", str(args.step), "--runs", str(args.runs)]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd="/tmp")
            rates[name].append(json.loads(out.stdout))
    old, new = statistics.median(rates["old"]), statistics.median(rates["new"])
    print(f"step {args.step} s, {args.runs} runs a batch, one thread: old {old:.4g} runs/s, new {new:.4g} runs/s, new/old {new / old:.3f}")
    print(f"  old {[round(r, 1) for r in rates['old']]}\n  new {[round(r, 1) for r in rates['new']]}")


if __name__ == "__main__":
    main()
