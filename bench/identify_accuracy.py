"""Accuracy of ``delaytrack identify`` on closed-loop logs over DDS.

For each case, ``delaytrack node`` (scenarios/turtlebot3.toml at 100 Hz,
``--inject-delay 0.12``, its ``delay.input`` the total 0.12 s + network
delay and ``predictor.stages`` the least n >= n_min that puts h/n on the
control grid, from :func:`delaytrack.identify.suggest_chain`) tracks the
lemniscate against ``delaytrack sim-robot`` (started at the paper's
(0.7, −0.5, π/2), off the path, so the log opens with a transient) over
loopback DDS (dds/loopback.xml, its own ROS_DOMAIN_ID), with the given
``--network-delay``, ``--pose-noise`` and ``--lag``; then
``delaytrack identify LOG --json`` (``--lag`` where the row says so) reads
the node's log.

The truth: ``identify`` measures from a command's publication to the
motion at the pose's header stamp; that is the robot's network delay plus
sim-robot's own (its 1 kHz step: the command waits up to 1 ms to be polled
and up to 1 ms more for the step that delivers it; each pose is stamped with
the instant it holds) and the loopback DDS latency: 0 to 2 ms.
The error below is against the network delay alone, except in the row of
the lagged robot fitted without ``--lag``: a pure delay model takes the lag
for delay there, and its truth is the network delay plus τ. Pass: within
5 ms or 5 % of the truth (and, where a lag is fitted, τ within 5 ms or 5 %
of the robot's).

    .venv/bin/python bench/identify_accuracy.py [--duration 45] [--domain 91]

Prints a Markdown table (and each case's command lines with ``-v``);
writes ``bench/results/identify_accuracy.json``. Seven recordings (the
lagged one is identified twice): 6 min 40 s at the default 45 s each, on a
2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]
SCENARIO = ROOT / "scenarios" / "turtlebot3.toml"
INJECTED = 0.12  # s, the node's --inject-delay
RATE = 100.0  # Hz: 0.15, 0.22 and 0.37 s are whole periods (not all at 50 Hz)
NOISE = (0.001, 0.005)  # m, rad: the motion capture's σ


@dataclass(frozen=True)
class Case:
    network_delay: float  # s
    noise: tuple[float, float] | None  # (m, rad)
    lag: float | None  # s, the robot's
    fit_lag: bool  # identify --lag


CASES = [
    *(Case(d, noise, None, False) for d in (0.03, 0.10, 0.25) for noise in (None, NOISE)),
    Case(0.10, None, 0.05, False),
    Case(0.10, None, 0.05, True),
]


def scenario_for(total: float, directory: Path) -> Path:
    """turtlebot3.toml with ``delay.input`` = ``total``, the stages the
    suggestion gives for it and ``simulation.control_period``, all at the
    bench's rate."""
    from delaytrack.identify import suggest_chain

    chain = suggest_chain(total, 1.0 / RATE, (4.0, 4.0, 4.0))
    text = SCENARIO.read_text()
    text, k1 = re.subn(r"(?m)^input = [0-9.]+", f"input = {chain.input_delay:.6g}", text)
    text, k2 = re.subn(r"(?m)^stages = \d+", f"stages = {chain.stages}", text)
    # The file's own sampled simulation checks h against its control period.
    text, k3 = re.subn(r"(?m)^control_period = [0-9.]+", f"control_period = {1.0 / RATE:g}", text)
    if (k1, k2, k3) != (1, 1, 1):
        raise RuntimeError(f"{SCENARIO}: no delay.input, predictor.stages or simulation.control_period line to set")
    path = directory / f"h{round(total * 1000)}.toml"
    path.write_text(text)
    return path


def record(case: Case, log: Path, scenario: Path, duration: float, domain: int, verbose: bool) -> None:
    """One closed-loop run of ``duration`` s, logged to ``log``."""
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{ROOT / 'dds' / 'loopback.xml'}", ROS_DOMAIN_ID=str(domain))
    robot_args = ["sim-robot", "--network-delay", str(case.network_delay), "--duration", str(duration + 10)]
    if case.noise is not None:
        robot_args += ["--pose-noise", f"{case.noise[0]},{case.noise[1]}", "--seed", "1"]
    if case.lag is not None:
        robot_args += ["--lag", str(case.lag)]
    node_args = ["node", "--scenario", str(scenario), "--rate", f"{RATE:g}", "--inject-delay", str(INJECTED)]
    node_args += ["--duration", str(duration), "--log", str(log)]
    if verbose:
        print("  delaytrack", " ".join(robot_args), file=sys.stderr)
        print("  delaytrack", " ".join(node_args), file=sys.stderr)
    robot = subprocess.Popen([*EXE, *robot_args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)
        node = subprocess.run([*EXE, *node_args], env=env, capture_output=True, text=True, timeout=duration + 60)
    finally:
        robot.send_signal(signal.SIGINT)
        robot.communicate(timeout=20)
    if node.returncode != 0:
        raise RuntimeError(f"node exited {node.returncode}: {node.stderr.strip()}")


def identify(log: Path, fit_lag: bool) -> dict:
    args = [*EXE, "identify", str(log), "--json", *(["--lag"] if fit_lag else [])]
    out = subprocess.run(args, capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        return {"error": out.stderr.strip() or out.stdout.strip()}
    return json.loads(out.stdout)


def within(estimate: float, truth: float) -> bool:
    """Within 5 ms or 5 % of the truth."""
    return abs(estimate - truth) <= max(0.005, 0.05 * truth)


def row(case: Case, result: dict) -> dict:
    out = {
        "network_delay": case.network_delay,
        "noise": case.noise,
        "lag": case.lag,
        "fit_lag": case.fit_lag,
        **{
            k: result.get(k) for k in ("delay", "delay_stderr", "lag", "lag_stderr", "residual", "residual_heading", "samples", "pose_time")
        },
    }
    out["robot_lag"] = case.lag
    out["fitted_lag"] = result.get("lag")
    if "error" in result:
        out.update(error=result["error"], passed=False)
        return out
    # A lag left out of the fit is taken for delay: d + τ is what a pure
    # delay model should find then (the row shows it is not told apart).
    truth = case.network_delay + (0.0 if case.fit_lag or case.lag is None else case.lag)
    out["truth"] = truth
    out["error_s"] = result["delay"] - truth
    passed = within(result["delay"], truth)
    if case.fit_lag:
        passed = passed and result["lag"] is not None and within(result["lag"], case.lag or 0.0)
    out["passed"] = passed
    return out


def markdown(rows: list[dict]) -> str:
    lines = [
        "| network delay (s) | noise σ | robot lag τ (s) | fit | d ± stderr (ms) | τ fitted (ms) "
        "| truth d (ms) | error (ms) | error (%) | pass |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        noise = "—" if r["noise"] is None else f"{r['noise'][0] * 1e3:g} mm, {r['noise'][1] * 1e3:g} mrad"
        lag = "—" if r["robot_lag"] is None else f"{r['robot_lag']:g}"
        fit = "d, τ (`--lag`)" if r["fit_lag"] else "d"
        if "error" in r:
            lines.append(f"| {r['network_delay']:g} | {noise} | {lag} | {fit} | refused: {r['error']} | | | | | no |")
            continue
        tau = "—" if r["fitted_lag"] is None else f"{r['fitted_lag'] * 1e3:.1f} ± {r['lag_stderr'] * 1e3:.2f}"
        err_ms = r["error_s"] * 1e3
        pct = 100 * r["error_s"] / r["truth"]
        truth = f"{r['truth'] * 1e3:.0f}" + (" (d + τ)" if r["robot_lag"] and not r["fit_lag"] else "")
        d = f"{r['delay'] * 1e3:.1f} ± {r['delay_stderr'] * 1e3:.2f}"
        verdict = "yes" if r["passed"] else "NO"
        lines.append(
            f"| {r['network_delay']:g} | {noise} | {lag} | {fit} | {d} | {tau} | {truth} | {err_ms:+.1f} | {pct:+.1f} | {verdict} |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=45.0, help="seconds per run (default 45)")
    parser.add_argument("--domain", type=int, default=91, help="ROS_DOMAIN_ID of the runs (default 91)")
    parser.add_argument("--keep", type=Path, help="keep the logs in this directory")
    parser.add_argument("-v", "--verbose", action="store_true", help="print each run's command lines")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        directory = args.keep or Path(tmp)
        directory.mkdir(parents=True, exist_ok=True)
        logs: dict[tuple[float, tuple[float, float] | None, float | None], Path] = {}
        for case in CASES:
            key = (case.network_delay, case.noise, case.lag)
            if key not in logs:
                name = (
                    f"d{round(case.network_delay * 1000)}"
                    + ("_noise" if case.noise else "")
                    + (f"_lag{round(case.lag * 1000)}" if case.lag else "")
                )
                logs[key] = directory / f"{name}.mcap"
                print(f"recording {logs[key].name} ({args.duration:g} s)", file=sys.stderr)
                scenario = scenario_for(INJECTED + case.network_delay, directory)
                record(case, logs[key], scenario, args.duration, args.domain, args.verbose)
            rows.append(row(case, identify(logs[key], case.fit_lag)))
    (ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
    (ROOT / "bench" / "results" / "identify_accuracy.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(markdown(rows))
    return 0 if all(r["passed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
