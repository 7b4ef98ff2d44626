"""What a platoon costs on the continuous loop, against its robots run alone.

A platoon of N robots (the docs' wedge, ``scenarios/platoon-wedge.toml``, 4
robots, or a column of N robots behind the paper's leader, ``--column N``)
is run by ``delaytrack.platoon.simulate_platoon``; the baseline is the N
single runs of the same length: each robot's own scenario (its delay,
stages, gains) run alone by ``delaytrack.simulate`` on the leader's path.
Both record every field. The two take turns in one process, rounds
alternating which goes first, so each ratio compares the same minutes of
the host. Prints the medians and the ratio platoon / (N single runs): the
design budget is 1.2 (docs/platoon.md, "Cost").

The allocator is told to keep freed memory (glibc's trim and mmap
thresholds raised, by re-running itself with ``GLIBC_TUNABLES``): a loop of
single runs frees and reallocates one 11 MB table at a time, which glibc
keeps, while a platoon holds N tables and recordings at once, which it
would hand back to the kernel after each run and fault in again; the
ratio would then time the page faults. ``--default-allocator`` keeps
glibc's defaults.

    .venv/bin/python bench/platoon_cost.py [--rounds 9] [--duration 60] [--column N] [--record t]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import tomllib
import warnings
from pathlib import Path

import delaytrack
from delaytrack.platoon import Platoon, simulate_platoon

ROOT = Path(__file__).resolve().parent.parent


def platoon_document(duration: float, column: int | None) -> dict:
    """The wedge, or a column of ``column`` robots, ``duration`` s long."""
    if column is None:
        doc = tomllib.loads((ROOT / "scenarios" / "platoon-wedge.toml").read_text())
    else:
        doc = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text())
        delays = [0.2, 0.1, 0.16, 0.12]
        doc["follower"] = [
            {"name": f"r{i}", "follows": "leader" if i == 1 else f"r{i - 1}", "time_gap": 3.0, "delay": {"input": delays[i % 4]}}
            for i in range(1, column)
        ]
    doc["simulation"]["duration"] = duration
    return doc


#: glibc keeps what is freed (docs above).
TUNABLES = "glibc.malloc.trim_threshold=4000000000:glibc.malloc.mmap_threshold=4000000000"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--column", type=int, default=None, metavar="N", help="a column of N robots instead of the wedge")
    ap.add_argument("--record", default=None, help="the fields to record, comma-separated (default: all)")
    ap.add_argument("--default-allocator", action="store_true", help="keep glibc's trim and mmap thresholds")
    args = ap.parse_args()
    if not args.default_allocator and os.environ.get("GLIBC_TUNABLES") != TUNABLES:
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, "GLIBC_TUNABLES": TUNABLES})
    record = None if args.record is None else args.record.split(",")
    warnings.simplefilter("ignore")  # the wedge's fold-back warnings, once is enough
    platoon = Platoon(platoon_document(args.duration, args.column))
    singles = platoon.scenarios  # each robot's own scenario, on the leader's path
    times: dict[str, list[float]] = {"platoon": [], "singles": []}

    def run_platoon() -> None:
        simulate_platoon(platoon, record=record)

    def run_singles() -> None:
        for s in singles:
            delaytrack.simulate(s, record=record)

    jobs = {"platoon": run_platoon, "singles": run_singles}
    run_platoon(), run_singles()  # warm-up
    for r in range(args.rounds):
        for name in ("platoon", "singles") if r % 2 == 0 else ("singles", "platoon"):
            t0 = time.perf_counter()
            jobs[name]()
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    ratios = sorted(p / s for p, s in zip(times["platoon"], times["singles"], strict=True))
    n = len(platoon)
    allocator = "glibc defaults" if args.default_allocator else "freed memory kept"
    what = "every field" if record is None else ", ".join(record)
    print(f"{n} robots, {args.duration:g} s at {platoon.scenarios[0].step:g} s, recording {what}, {args.rounds} rounds, {allocator}")
    print(f"platoon: median {med['platoon']:.3f} s; {n} single runs: median {med['singles']:.3f} s")
    print(f"ratio platoon / singles: median {statistics.median(ratios):.3f} (range {ratios[0]:.3f}-{ratios[-1]:.3f}; budget 1.2)")


if __name__ == "__main__":
    main()
