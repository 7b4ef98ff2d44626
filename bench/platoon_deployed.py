"""A three-robot platoon over loopback DDS, deployed against exact
(docs/platoon.md, "Deployed against exact").

One ``sim-robot`` process simulates /r0, /r1 and /r2 (delays 0.12, 0.2 and
0.1 s); /r0's node tracks the lemniscate, /r1's follows /r0 and /r2's
follows /r1 (a column, time gap τ each, /r2 offset by d). Each follower's
log holds the reference its law acted on each tick
(``/delaytrack/follow_reference``, ξd_i(t + h_i)); the sim-robot's
``--truth`` CSV the robots' true poses. Printed, per follower: its deployed
reference against the exact one (the followed robot's true pose at t − τ,
offset), RMS and max, over the run after ``--since`` s; its true position
against the exact reference over the last 10 s; the least spacing after
``--since`` s.

    .venv/bin/python bench/platoon_deployed.py                    # τ = 3.5 s: the poses reach t + h − τ
    .venv/bin/python bench/platoon_deployed.py --time-gap 0.2     # τ = h of /r1: dead-reckoned on the commands
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = ROOT / "dds" / "loopback.xml"
EXE = [sys.executable, "-m", "delaytrack.cli"]
HALF_PI = "1.5707963267948966"
#: (namespace, delay s, start pose, followed, offset factor): the column.
ROBOTS = (
    ("r0", 0.12, f"0.7,0,{HALF_PI}", None, 0.0),
    ("r1", 0.2, f"0.7,-0.25,{HALF_PI}", "r0", 0.0),
    ("r2", 0.1, f"0.65,-0.5,{HALF_PI}", "r1", 1.0),
)


def scenario(directory: Path, delay: float) -> Path:
    """scenarios/turtlebot3.toml with input delay ``delay`` (s) and 5 stages
    where 3 do not divide it into whole control periods."""
    text = (ROOT / "scenarios" / "turtlebot3.toml").read_text()
    text = text.replace("input = 0.12 ", f"input = {delay} ")
    if round(delay / 3 / 0.02, 9) % 1:
        text = text.replace("stages = 3", "stages = 5")
    path = directory / f"h{delay}.toml"
    path.write_text(text)
    return path


def run_platoon(directory: Path, duration: float, time_gap: float, offset: float, domain: int) -> dict[str, Path]:
    """Runs the platoon for ``duration`` s; the truth CSV and the logs."""
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{LOOPBACK}", ROS_DOMAIN_ID=str(domain))
    truth = directory / "truth.csv"
    fleet = [a for name, h, pose, _, _ in ROBOTS for a in ("--robot", f"{name},{h},{pose}")]
    robot = subprocess.Popen([*EXE, "sim-robot", *fleet, "--truth", str(truth)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    nodes = []
    try:
        time.sleep(1.0)
        for name, h, _, followed, share in ROBOTS:
            args = [*EXE, "node", "--scenario", str(scenario(directory, h)), "--namespace", name, "--duration", str(duration)]
            args += ["--log", str(directory / f"{name}.mcap"), "--quiet"]
            if followed is not None:
                args += ["--follow", followed, "--time-gap", str(time_gap), "--offset", str(share * offset)]
            nodes.append(subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        for node in nodes:
            out, err = node.communicate(timeout=duration + 60)
            if node.returncode != 0:
                raise SystemExit(f"a node failed ({node.returncode}): {err.strip()[-2000:]}")
    finally:
        for node in nodes:
            if node.poll() is None:
                node.kill()
        robot.send_signal(signal.SIGINT)
        robot.communicate(timeout=30)
    return {"truth": truth, **{name: directory / f"{name}.mcap" for name, *_ in ROBOTS}}


def main() -> int:
    from delaytrack.ros import platoon_truth as pt

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--time-gap", type=float, default=3.5, help="τ of each follower, s (default 3.5)")
    p.add_argument("--offset", type=float, default=0.05, help="/r2's offset d, m (default 0.05)")
    p.add_argument("--duration", type=float, default=40.0, help="the nodes' run, s (default 40)")
    p.add_argument("--since", type=float, default=10.0, help="errors and spacing after this many seconds of the run (default 10)")
    p.add_argument("--domain", type=int, default=211, help="the DDS domain (default 211)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        files = run_platoon(Path(tmp), args.duration, args.time_gap, args.offset, args.domain)
        truth = pt.read_truth(files["truth"])
        start = min(t.t[0] for t in truth.values())
        end = min(t.t[-1] for t in truth.values())
        print(f"platoon: τ = {args.time_gap:g} s, /r2 offset {args.offset:g} m, {args.duration:g} s; errors after {args.since:g} s")
        for name, _, _, followed, share in ROBOTS:
            if followed is None:
                continue
            me, f = truth["/" + name], truth["/" + followed]
            d = share * args.offset
            deployed, heading = pt.deployed_against_exact(
                files[name], f, args.time_gap, d, start + args.since, min(end, start + 1.0 + args.duration)
            )
            # The nodes ran `duration` s from about a second after the robots: their last 10 s.
            finish = min(end, start + 1.0 + args.duration)
            tracking = pt.tracking_against_exact(me, f, args.time_gap, d, finish - 10.0, finish)
            gap = pt.spacing(me, f, start + args.since, end)
            print(f"/{name} follows /{followed}: deployed reference against exact: {deployed}; heading max {heading * 1e3:.3f} mrad")
            print(f"/{name}: true position against the exact reference, last 10 s: {tracking}; least spacing {gap:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
