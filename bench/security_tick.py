"""The node's tick with DDS Security on against off, on the secure stack.

Runs ``delaytrack sim-robot`` and ``delaytrack node`` (50 Hz, 0.12 s of
delay injected, as tests/test_ros.py runs them) as separate
processes over loopback DDS (dds/loopback.xml), on the secure stack's
Cyclone DDS 0.10.2 (``make install-secure``), alternately unsecured and in
their own enclaves of a fresh SROS2 keystore (SROS2's default governance:
discovery and data encrypted, RTPS messages signed), ROUNDS rounds of
SECONDS s each. Each run gives the node's tick time (median and p99: the
whole tick, DDS take and publish included) and the RMS tracking error over
the run's last half. Prints the per-round ratios (secured / unsecured) and
their median, and writes
``bench/results/security_tick.json``.

    .venv-secure/bin/python bench/security_tick.py [ROUNDS] [SECONDS]
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]
SCENARIO = ROOT / "scenarios" / "turtlebot3.toml"


def rms(log: Path, seconds: float) -> float:
    """RMS distance (m) of the robot from the scenario's reference over the
    log's last ``seconds``."""
    import numpy as np

    from delaytrack.logs.logdata import flight_rows, load_run
    from delaytrack.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    A, B, p = sc.reference.A, sc.reference.B, sc.reference.p
    poses = [q for q in flight_rows(load_run(log))["/pose"] if q["valid"]]
    t = np.array([q["t"] for q in poses])
    err = np.array([math.hypot(q["x"] - A * math.cos(p * q["t"]), q["y"] - B * math.sin(2 * p * q["t"])) for q in poses])
    window = t >= t[-1] - seconds
    return float(np.sqrt(np.mean(err[window] ** 2)))


def run(seconds: float, domain: int, keystore: Path | None, log: Path) -> dict:
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{ROOT / 'dds' / 'loopback.xml'}", ROS_DOMAIN_ID=str(domain))
    robot_extra: list[str] = []
    node_extra: list[str] = []
    if keystore is not None:
        env.update(ROS_SECURITY_ENABLE="true", ROS_SECURITY_STRATEGY="Enforce", ROS_SECURITY_KEYSTORE=str(keystore))
        robot_extra = ["--security-enclave", "/delaytrack/sim_robot"]
        node_extra = ["--security-enclave", "/delaytrack/node"]
    robot = subprocess.Popen(
        [*EXE, "sim-robot", "--initial-pose", "0.7,0,1.5707963267948966", "--duration", str(seconds + 10), *robot_extra],
        env=env,
        stdout=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        node = subprocess.run(
            [
                *EXE,
                "node",
                "--scenario",
                str(SCENARIO),
                "--rate",
                "50",
                "--inject-delay",
                "0.12",
                "--duration",
                str(seconds),
                "--log",
                str(log),
            ]
            + node_extra,
            env=env,
            capture_output=True,
            text=True,
        )
    finally:
        robot.send_signal(signal.SIGINT)
        robot.wait()
    if node.returncode != 0:
        raise RuntimeError(f"the node exited {node.returncode}: {node.stderr[-3000:]}")
    tick = re.search(r"tick time median ([0-9.]+) ms, p99 ([0-9.]+) ms", node.stdout)
    if not tick:
        raise RuntimeError(f"no tick time in: {node.stdout}")
    return {
        "secured": keystore is not None,
        "tick_median_ms": float(tick.group(1)),
        "tick_p99_ms": float(tick.group(2)),
        "rms_mm": 1e3 * rms(log, seconds / 2),
    }


def main() -> None:
    from delaytrack import keystore as ks
    from delaytrack.ros.security import has_plugins

    if not has_plugins():
        raise SystemExit(f"{sys.executable}: no DDS Security plugins; run with .venv-secure/bin/python (make install-secure)")
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 20.0
    domain = 180
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        store = ks.create_keystore(Path(tmp) / "ks", domain=domain)
        ks.create_enclave(store, "/delaytrack/node", ks.node_grants(), domain=domain)
        ks.create_enclave(store, "/delaytrack/sim_robot", ks.robot_grants(), domain=domain)
        for r in range(rounds):
            # Alternating which goes first, so a drift of the host's load favours neither.
            order = (None, store) if r % 2 == 0 else (store, None)
            pair = {}
            for which in order:
                row = run(seconds, domain, which, Path(tmp) / f"r{r}-{which is not None}.mcap")
                pair[row["secured"]] = row
                rows.append({"round": r, **row})
                print(
                    f"round {r} {'secured  ' if row['secured'] else 'unsecured'}: tick median {row['tick_median_ms']:.3f} ms"
                    f" (p99 {row['tick_p99_ms']:.3f}), RMS {row['rms_mm']:.3f} mm",
                    flush=True,
                )
            rows[-1]["tick_ratio"] = pair[True]["tick_median_ms"] / pair[False]["tick_median_ms"]
            rows[-1]["tick_p99_ratio"] = pair[True]["tick_p99_ms"] / pair[False]["tick_p99_ms"]
    ratios = {k: [row[k] for row in rows if k in row] for k in ("tick_ratio", "tick_p99_ratio")}
    for k, values in ratios.items():
        print(f"{k} (secured / unsecured, per round): {', '.join(f'{v:.3f}' for v in values)}; median {statistics.median(values):.3f}")
    (ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
    out = ROOT / "bench" / "results" / "security_tick.json"
    out.write_text(json.dumps({"rounds": rows, "median_ratios": {k: statistics.median(v) for k, v in ratios.items()}}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
