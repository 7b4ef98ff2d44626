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
    .venv/bin/python bench/platoon_deployed.py --join-after 2     # the followers join a moving column

The followers are started before the leader (``delaytrack.ros.column_run``),
each once it holds a reference, unless ``--join-after``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from delaytrack.ros import platoon_truth as pt
from delaytrack.ros.column_run import ColumnRobot, delayed_scenario, run_column

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = ROOT / "dds" / "loopback.xml"
HALF_PI = "1.5707963267948966"


def column(offset: float) -> list[ColumnRobot]:
    """The column: /r0 (h = 0.12 s), /r1 following it (0.2 s), /r2
    following /r1 (0.1 s) ``offset`` m to its left, 0.25 m apart."""
    return [
        ColumnRobot("r0", 0.12, f"0.7,0,{HALF_PI}"),
        ColumnRobot("r1", 0.2, f"0.7,-0.25,{HALF_PI}", "r0"),
        ColumnRobot("r2", 0.1, f"0.65,-0.5,{HALF_PI}", "r1", offset),
    ]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--time-gap", type=float, default=3.5, help="τ of each follower, s (default 3.5)")
    p.add_argument("--offset", type=float, default=0.05, help="/r2's offset d, m (default 0.05)")
    p.add_argument("--duration", type=float, default=40.0, help="the leader's run, s (default 40)")
    p.add_argument("--since", type=float, default=10.0, help="errors and spacing after this many seconds of the leader's run (default 10)")
    p.add_argument("--domain", type=int, default=211, help="the DDS domain (default 211)")
    p.add_argument(
        "--join-after",
        type=float,
        default=None,
        metavar="S",
        help="start the leader first and the followers S s later (default: followers first)",
    )
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        directory, robots = Path(tmp), column(args.offset)
        env = dict(os.environ, CYCLONEDDS_URI=f"file://{LOOPBACK}", ROS_DOMAIN_ID=str(args.domain))
        scenario = ROOT / "scenarios" / "turtlebot3.toml"
        run = run_column(
            directory,
            robots,
            lambda h: delayed_scenario(scenario, directory, h),
            args.duration,
            args.time_gap,
            env,
            join_after=args.join_after,
        )
        truth = pt.read_truth(run.truth)
        since, finish = run.leader_started + args.since, run.leader_ended
        print(f"platoon: τ = {args.time_gap:g} s, /r2 offset {args.offset:g} m, {args.duration:g} s; errors after {args.since:g} s")
        for r in robots:
            if r.follows is None:
                continue
            name, followed, d = r.name, r.follows, r.offset
            me, f = truth["/" + name], truth["/" + followed]
            deployed, heading = pt.deployed_against_exact(run.logs[name], f, args.time_gap, d, since, finish)
            # The leader's last 10 s.
            tracking = pt.tracking_against_exact(me, f, args.time_gap, d, finish - 10.0, finish)
            gap = pt.spacing(me, f, since, finish)
            print(f"/{name} follows /{followed}: deployed reference against exact: {deployed}; heading max {heading * 1e3:.3f} mrad")
            print(f"/{name}: true position against the exact reference, last 10 s: {tracking}; least spacing {gap:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
