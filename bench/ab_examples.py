"""A/B of one core example between two builds, run alternately.

Runs the same example (``batch_paper``, ``map_batch``, …) from two folders
of built examples (copies of ``target/release/examples`` from two builds),
in turns, the order swapped every round, so that a slow spell of the host
hits both alike. Reads the example's figure from its output (its first
``N runs/s``, or failing that its first ``N s``), and prints each build's
median and the per-round ratio new/old as a median with its quartiles. A
time (``s``) is reported as a time ratio (below 1: the new build is faster).

    .venv/bin/python bench/ab_examples.py OLD NEW [--rounds 16] [--threads 1] [--cpus 1] -- batch_paper 16 0.001
    .venv/bin/python bench/ab_examples.py OLD NEW --threads 2 --cpus 0,1 -- map_batch
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
from pathlib import Path

RATE = re.compile(r"([0-9][0-9.]*) runs/s")
TIME = re.compile(r"([0-9][0-9.]*) s\b")


def figure(text: str) -> tuple[float, str]:
    """The example's figure and its unit (``runs/s`` or ``s``)."""
    for pattern, unit in ((RATE, "runs/s"), (TIME, "s")):
        m = pattern.search(text)
        if m:
            return float(m.group(1)), unit
    raise SystemExit(f"no runs/s or seconds in the example's output: {text!r}")


def run(folder: Path, example: list[str], threads: int, cpus: set[int]) -> tuple[float, str]:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    out = subprocess.run(
        [str(folder / example[0]), *example[1:]],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        preexec_fn=lambda: os.sched_setaffinity(0, cpus),
    )
    return figure(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, help="folder of the old build's examples")
    ap.add_argument("new", type=Path, help="folder of the new build's examples")
    ap.add_argument("--rounds", type=int, default=16)
    ap.add_argument("--threads", type=int, default=1, help="RAYON_NUM_THREADS")
    ap.add_argument("--cpus", default="1", help="CPUs to pin to, comma-separated")
    ap.add_argument("example", nargs="+", help="the example and its arguments (after --)")
    args = ap.parse_args()
    if args.rounds < 2:
        ap.error("--rounds: at least 2")
    cpus = {int(c) for c in args.cpus.split(",")}
    values: dict[str, list[float]] = {"old": [], "new": []}
    unit = ""
    for r in range(args.rounds):
        for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
            v, unit = run(getattr(args, name), args.example, args.threads, cpus)
            values[name].append(v)
    ratios = [n / o for n, o in zip(values["new"], values["old"], strict=True)]
    q = statistics.quantiles(ratios, n=4)
    what = "time" if unit == "s" else "rate"
    old, new = statistics.median(values["old"]), statistics.median(values["new"])
    print(f"{' '.join(args.example)}: old {old:.4g} {unit}, new {new:.4g} {unit} (medians)")
    mid = statistics.median(ratios)
    print(f"  new/old {what} per round: median {mid:.3f}, quartiles {q[0]:.3f}-{q[2]:.3f} ({args.rounds} rounds)")


if __name__ == "__main__":
    main()
