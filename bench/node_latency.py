"""Command latency of ``delaytrack node``: from a pose's header stamp (set
by the simulated robot when it publishes) to the publication of the command
computed from it, at 50 Hz and 100 Hz control rates, no injected delay; and
the node's own share, from the tick's start (poses taken from DDS) to the
publication.

Runs ``delaytrack sim-robot`` and ``delaytrack node`` as separate processes
over loopback DDS (dds/loopback.xml) for 20 s per rate and prints the
node's median and p99. Writes ``bench/results/node_latency.json``.

    .venv/bin/python bench/node_latency.py
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]


def measure(rate: int, seconds: float, domain: int) -> dict:
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{ROOT / 'dds' / 'loopback.xml'}", ROS_DOMAIN_ID=str(domain))
    robot = subprocess.Popen([*EXE, "sim-robot", "--initial-pose", "0.7,0,1.5707963267948966", "--duration", str(seconds + 10)], env=env)
    try:
        time.sleep(1.0)
        node = subprocess.run(
            [*EXE, "node", "--scenario", str(ROOT / "scenarios" / "turtlebot3.toml"), "--rate", str(rate), "--duration", str(seconds)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    finally:
        robot.send_signal(signal.SIGINT)
        robot.wait()
    m = re.search(r"median ([0-9.]+) ms, p99 ([0-9.]+) ms over (\d+)", node.stdout)
    c = re.search(r"tick compute .*: median ([0-9.]+) ms, p99 ([0-9.]+) ms", node.stdout)
    if not (m and c):
        raise RuntimeError(f"no latency line in: {node.stdout}")
    return {
        "rate_hz": rate,
        "median_ms": float(m.group(1)),
        "p99_ms": float(m.group(2)),
        "compute_median_ms": float(c.group(1)),
        "compute_p99_ms": float(c.group(2)),
        "commands": int(m.group(3)),
    }


def main() -> None:
    rows = [measure(rate, 20.0, 150 + i) for i, rate in enumerate((50, 100))]
    (ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
    (ROOT / "bench" / "results" / "node_latency.json").write_text(json.dumps(rows, indent=2) + "\n")
    for r in rows:
        print(
            f"{r['rate_hz']:>4} Hz: pose stamp -> cmd_vel median {r['median_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms; "
            f"tick compute median {r['compute_median_ms']:.3f} ms, p99 {r['compute_p99_ms']:.3f} ms ({r['commands']} commands)"
        )


if __name__ == "__main__":
    main()
