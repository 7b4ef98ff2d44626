"""The live view's cost to a control tick (delaytrack.live_view.LiveView.tick),
with 0 and with 20 Foxglove clients connected and subscribed to every
channel, in one process: 1500 ticks at 50 Hz each (the node's default
rate), the path sent once, a log line every 50 ticks; and first 3000
calls back to back with no client. The clients are
Foxglove's own (@foxglove/ws-protocol in Node.js, tests/foxglove_client:
`make foxglove-client`), counting what they receive. Prints the per-call
median, 99th percentile and worst, the ratio of the medians, and what each
client received.

    .venv/bin/python bench/live_view_tick.py [--clients 20] [--ticks 1500]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from delaytrack.live_view import LiveView

ROOT = Path(__file__).resolve().parent.parent
CLIENT = ROOT / "tests" / "foxglove_client" / "watch.cjs"
CHANNELS = 8
RATE = 50.0


def ticks(view: LiveView, n: int) -> tuple[list[float], list[float]]:
    """`n` ticks at RATE Hz (a robot on a circle); each call's wall time
    and its thread's CPU time, s (wall beyond CPU: the call was preempted
    or waited)."""
    took, cpu = [], []
    start = time.perf_counter()
    view.path([math.cos(k / 100) for k in range(629)], [math.sin(k / 100) for k in range(629)], time.time())
    for k in range(n):
        t = k / RATE
        pose = (math.cos(t / 10), math.sin(t / 10), t / 10 + math.pi / 2)
        now = time.time()
        t0, c0 = time.perf_counter(), time.thread_time()
        view.tick(now, pose, pose, pose, (0.001, -0.002, 0.003), (0.1, 0.01), 0.12, t)
        if k % 50 == 0:
            view.log("info", f"tick {k}", now)
        took.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        time.sleep(max(0.0, start + (k + 1) / RATE - time.perf_counter()))
    return took, cpu


def summary(took: list[float]) -> tuple[float, float, float]:
    s = sorted(took)
    return statistics.median(s), s[len(s) * 99 // 100], s[-1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--ticks", type=int, default=1500)
    args = parser.parse_args()
    view = LiveView("127.0.0.1:0")
    try:
        tight = []
        for k in range(3000):
            t0 = time.perf_counter()
            view.tick(time.time(), (k * 1e-3, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), None)
            tight.append(time.perf_counter() - t0)
        alone, alone_cpu = ticks(view, args.ticks)
        seconds = args.ticks / RATE + 15
        with tempfile.TemporaryDirectory() as tmp:
            outs = [Path(tmp) / f"{i}.json" for i in range(args.clients)]
            spec = {"url": f"ws://127.0.0.1:{view.port}", "seconds": seconds, "count_only": True}
            clients = [subprocess.Popen(["node", str(CLIENT), json.dumps({**spec, "out": str(out)})]) for out in outs]
            deadline = time.monotonic() + 60
            while view.subscriptions < args.clients * CHANNELS:
                if time.monotonic() > deadline:
                    raise SystemExit(f"only {view.subscriptions} of {args.clients * CHANNELS} subscriptions after 60 s")
                time.sleep(0.05)
            crowd, crowd_cpu = ticks(view, args.ticks)
            for c in clients:
                c.wait(timeout=seconds + 30)
            received = [json.loads(out.read_text())["counts"].get("/pose", 0) for out in outs]
    finally:
        view.close()
    (m0, p0, w0), (m1, p1, w1) = summary(alone), summary(crowd)
    print(f"live view tick, 0 clients, 3000 calls back to back: median {statistics.median(tight) * 1e6:.1f} µs")
    print(f"live view tick, 0 clients:  median {m0 * 1e6:.1f} µs, p99 {p0 * 1e6:.1f} µs, worst {w0 * 1e3:.2f} ms")
    print(f"live view tick, {args.clients} clients: median {m1 * 1e6:.1f} µs, p99 {p1 * 1e6:.1f} µs, worst {w1 * 1e3:.2f} ms")
    c0, c1 = statistics.median(alone_cpu), statistics.median(crowd_cpu)
    print(f"its thread's CPU time, median: {c0 * 1e6:.1f} µs with 0 clients, {c1 * 1e6:.1f} µs with {args.clients}")
    print(f"ratio of the medians ({args.clients} / 0 clients): wall {m1 / m0:.1f}, CPU {c1 / c0:.1f}")
    print(f"p99 with {args.clients} clients: {100 * p1 * RATE:.2f} % of the {1e3 / RATE:.0f} ms period")
    print(f"/pose messages received per client: min {min(received)}, max {max(received)} of {args.ticks} (failures {view.failures})")


if __name__ == "__main__":
    main()
