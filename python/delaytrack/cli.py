"""The ``delaytrack`` command.

``delaytrack simulate SCENARIO.toml --out DIR`` runs a scenario and writes
``DIR/trajectory.csv`` (its columns: docs/numerics.md, "The trajectory
CSV"); ``--plot`` adds ``DIR/xy.png``.

``delaytrack design --delay H --gains L1,L2,L3`` prints how many
sub-predictors the delay needs and every delay bound (Corollary 1, Theorem 1,
the exact scalar margin; ``--simulate`` adds the simulated one; ``--json``
prints one JSON object instead).

``delaytrack stability-map --out DIR`` simulates a (λ, h̄) grid (or, with
``--delay``, a (λ, n) grid) and writes ``DIR/stability_map.png`` (the map
with the bounds overlaid), ``DIR/stability_map.csv`` (one row per run) and
``DIR/stability_bounds.csv`` (the bounds per λ), with a progress bar on
stderr.

``delaytrack sweep SPEC.toml --out runs.parquet`` runs a grid or a seeded
random sample of scenarios (one Parquet row per run, with a progress bar),
locally or with ``--scheduler tcp://HOST:PORT`` on a Dask cluster; an
interrupted sweep resumes (see :mod:`delaytrack.sweep`).

``delaytrack paper --out DIR`` reproduces the paper: Figs. 5–8, 12 and 13
and ``results.md``/``results.csv``, the predictors compared (see
:mod:`delaytrack.paper`).

Exit status: 0 on success, 2 on a bad scenario, spec or reference file or
bad arguments (one line on stderr naming the problem), 1 when a well-formed
run fails (the loop diverged), the output cannot be written, or on an
internal error (one line too; ``DELAYTRACK_TRACEBACK=1`` shows the
traceback instead).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from delaytrack.scenario import ScenarioError, scenario_error

if TYPE_CHECKING:
    from delaytrack.scenario import Scenario


class UsageError(Exception):
    """Bad command-line arguments."""


class OutputError(Exception):
    """The output cannot be written (exit status 1, as a failed run)."""


def _output_directory(out: Path) -> None:
    """Makes ``--out`` (and its parents) or raises :class:`OutputError`."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"--out {out}: cannot create directory ({e.strerror})") from None


MAX_MAP_RUNS = 1_000_000
"""The most runs a stability map may ask for (the default is 100 × 100),
checked before any grid is made."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that reports errors as one line (exit 2)."""

    def error(self, message: str) -> NoReturn:  # noqa: D401 - argparse API
        raise UsageError(message)


def _positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, not {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, not {text!r}")
    return x


def _topic(text: str) -> str:
    """argparse type: a ROS 2 topic name, made absolute (``cmd_vel`` → ``/cmd_vel``)."""
    from delaytrack.ros.names import TopicNameError, ros_topic_name

    try:
        return ros_topic_name(text)
    except TopicNameError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _topic_as_given(text: str) -> str:
    """argparse type: a ROS 2 topic name kept as given (relative, absolute or
    private ``~/x``), put in the node's namespace once that is known."""
    from delaytrack.ros.names import TopicNameError
    from delaytrack.ros.namespace import check_topic

    try:
        return check_topic(text)
    except TopicNameError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _finite(text: str) -> float:
    """argparse type: a finite number."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, not {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, not {text!r}")
    return x


def _fleet_robot(text: str) -> Any:
    """argparse type: ``NAME,DELAY,X,Y,THETA`` (delaytrack.ros.sim_fleet)."""
    from delaytrack.ros.sim_fleet import FleetError, parse_robot

    try:
        return parse_robot(text)
    except FleetError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _count(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, not {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, not {text!r}")
    return n


def _numbers(count: int, what: str) -> Callable[[str], tuple[float, ...]]:
    """argparse type: ``count`` comma-separated finite numbers > 0."""

    def parse(text: str) -> tuple[float, ...]:
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != count:
            raise argparse.ArgumentTypeError(f"expected {what}, not {text!r}")
        return tuple(_positive(p) for p in parts)

    return parse


def _list_of_positive(text: str) -> tuple[float, ...]:
    """argparse type: one or more comma-separated finite numbers > 0."""
    return tuple(_positive(p.strip()) for p in text.split(","))


def _grid(text: str) -> tuple[float, float, int]:
    """argparse type: ``MIN,MAX,N`` with 0 < MIN <= MAX and N >= 1."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected MIN,MAX,N, not {text!r}")
    lo, hi, n = _positive(parts[0]), _positive(parts[1]), _count(parts[2])
    if hi < lo:
        raise argparse.ArgumentTypeError(f"MAX must not be below MIN in {text!r}")
    return lo, hi, n


def _parser() -> argparse.ArgumentParser:
    from delaytrack import __version__

    p = _Parser(prog="delaytrack", description="Delay-compensated trajectory tracking (Báez-Hernández et al. 2023).")
    p.add_argument("--version", action="version", version=f"delaytrack {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sim = sub.add_parser("simulate", help="run a scenario file and write DIR/trajectory.csv")
    sim.add_argument("scenario", type=Path, help="scenario TOML file")
    sim.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    sim.add_argument("--plot", action="store_true", help="also draw DIR/xy.png (desired and travelled paths)")
    sim.add_argument("--live", action="store_true", help="then play the run in Foxglove at real time x --speed (see --foxglove)")
    sim.add_argument(
        "--foxglove",
        type=_foxglove_address,
        default="127.0.0.1:8765",
        metavar="[HOST:]PORT",
        help="with --live: the Foxglove WebSocket address to serve (default %(default)s; docs/deploying.md)",
    )
    sim.add_argument("--speed", type=_positive, default=1.0, help="with --live: times real time (default 1)")

    des = sub.add_parser("design", help="how many sub-predictors a delay needs, and every delay bound")
    des.add_argument("--delay", type=_positive, metavar="H", help="input delay h, s (required unless --scenario is a platoon)")
    des.add_argument(
        "--gains",
        type=_numbers(3, "three numbers L1,L2,L3"),
        metavar="L1,L2,L3",
        help="sub-predictor gains λj1, λj2, λj3 (1/s), the same for every stage (required unless --scenario is a platoon)",
    )
    des.add_argument("--json", action="store_true", help="print one JSON object instead of words")
    des.add_argument("--simulate", action="store_true", help="also find the largest h̄ by simulating the closed loop")
    des.add_argument(
        "--scenario",
        type=Path,
        help="base scenario for the reference and the simulations (default: the paper's); a platoon file: every robot's design",
    )
    des.add_argument("--duration", type=_positive, metavar="S", help="length of each simulated run, s (default max(20, 60/min λ))")
    des.add_argument("--step", type=_positive, default=0.005, metavar="S", help="largest RK4 step of the runs, s (default 0.005)")
    des.add_argument("--tolerance", type=_positive, default=1e-6, help="convergence threshold of the prediction error (default 1e-6)")

    pmap = sub.add_parser("platoon-map", help="a platoon's string stability over a grid of time gaps and delays")
    pmap.add_argument("platoon", type=Path, help="platoon file (a scenario file with [[follower]] tables)")
    pmap.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    pmap.add_argument("--time-gaps", type=_list_of_positive, required=True, metavar="T1,T2,...", help="time gaps τ, s")
    pmap.add_argument("--delays", type=_list_of_positive, required=True, metavar="H1,H2,...", help="followers' input delays h, s")
    pmap.add_argument("--window", type=_positive, default=None, metavar="S", help="RMS error window, s (default min(10, duration/2))")

    smap = sub.add_parser("stability-map", help="simulate a (λ, h̄) or (λ, n) grid and draw it with the bounds")
    smap.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    smap.add_argument(
        "--lambda",
        dest="lambdas",
        type=_grid,
        default=(1.0, 20.0, 100),
        metavar="MIN,MAX,N",
        help="predictor gains λ (all three), 1/s (default 1,20,100)",
    )
    smap.add_argument(
        "--hbar",
        type=_grid,
        default=None,
        metavar="MIN,MAX,N",
        help="per-stage delays h̄, s, each a whole number of --step (default 0.005,0.5,100)",
    )
    smap.add_argument("--stages", type=_count, default=1, metavar="N", help="stages n of the (λ, h̄) map, h = n·h̄ (default 1)")
    smap.add_argument("--delay", type=_positive, metavar="H", help="make a (λ, n) map at this delay h, s, over n = 1..--max-stages")
    smap.add_argument("--max-stages", type=_count, default=20, metavar="N", help="largest n of a (λ, n) map (default 20)")
    smap.add_argument(
        "--duration", type=_positive, metavar="S", help="length of each run, s (default max(20, 60/λ) per λ, as design --simulate)"
    )
    smap.add_argument("--step", type=_positive, default=0.005, metavar="S", help="RK4 step, s (default 0.005)")
    smap.add_argument("--tolerance", type=_positive, default=1e-6, help="convergence threshold of the prediction error (default 1e-6)")
    smap.add_argument("--scenario", type=Path, help="base scenario (default: the paper's)")
    smap.add_argument("--quiet", action="store_true", help="no progress bar")
    swp = sub.add_parser("sweep", help="run a grid or random sample of scenarios, one Parquet row per run")
    swp.add_argument("spec", type=Path, help="sweep spec TOML file (see delaytrack.sweep)")
    swp.add_argument("--out", type=Path, required=True, help="Parquet file to write (OUT.parts/ while it runs)")
    swp.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run the chunks on this Dask scheduler (warned of unless on loopback)")
    swp.add_argument(
        "--max-work",
        type=_positive,
        metavar="STEPS",
        help="the work budget: the most steps (duration / step, summed over the runs) a spec may ask for (default 1e10)",
    )
    swp.add_argument("--quiet", action="store_true", help="no progress bar")
    pap = sub.add_parser("paper", help="reproduce the paper's figures 5-8, 12, 13 and the predictor comparison table")
    pap.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    _ros_parsers(sub)
    _security_parsers(sub)
    return p


def _security_parsers(sub: argparse._SubParsersAction[_Parser]) -> None:
    """``keystore`` (delaytrack.keystore) and the node's and sim-robot's
    ``--security-enclave`` (delaytrack.ros.security)."""
    from delaytrack.keystore import add_parser

    add_parser(sub)
    for name in ("node", "sim-robot"):
        sub.choices[name].add_argument(
            "--security-enclave",
            metavar="NAME",
            help="the SROS2 enclave to use with ROS_SECURITY_ENABLE=true (overrides ROS_SECURITY_ENCLAVE_OVERRIDE; docs/safety.md)",
        )


def _security(args: argparse.Namespace) -> None:
    """The SROS2 environment checked before any participant exists: with
    ROS_SECURITY_ENABLE=true and ROS_SECURITY_STRATEGY=Enforce, a missing
    keystore file is a usage error naming it (exit 2)."""
    from delaytrack.ros.security import SecurityError, check, set_enclave

    try:
        set_enclave(args.security_enclave)
        check()
    except SecurityError as e:
        raise UsageError(str(e)) from None


def _keystore(args: argparse.Namespace) -> int:
    from delaytrack.keystore import KeystoreError, run_command

    try:
        return run_command(args)
    except KeystoreError as e:
        raise UsageError(str(e)) from None


def _ros_parsers(sub: argparse._SubParsersAction[_Parser]) -> None:
    """``node``, ``sim-robot`` and ``plot`` (the ROS 2 side; see delaytrack.ros.node)."""
    node = sub.add_parser("node", help="run the tracker as a ROS 2 node over DDS (needs delaytrack[ros])")
    node.add_argument(
        "--config",
        type=Path,
        metavar="FILE.toml",
        help="every option from a TOML file under the flags' own names (rate = 100); flags override it (scenarios/node.toml)",
    )
    node.add_argument("--scenario", type=Path, required=True, help="scenario TOML (gains, delay, reference)")
    node.add_argument(
        "--pose-topic",
        type=_topic_as_given,
        default="vrpn_mocap/turtlebot3/pose",
        help="pose input topic (relative: in --namespace; default %(default)s)",
    )
    node.add_argument(
        "--pose-type", choices=("pose", "odom"), default="pose", help="PoseStamped (vrpn_mocap) or Odometry (turtlebot3_node)"
    )
    node.add_argument(
        "--cmd-topic", type=_topic_as_given, default="cmd_vel", help="command output topic (relative: in --namespace; default %(default)s)"
    )
    node.add_argument(
        "--namespace",
        default="/",
        metavar="NAME",
        help="the node's ROS namespace: relative topics and its own ~/ topics go under /NAME (default: the root)",
    )
    node.add_argument("--follow", metavar="NAME", help="follow the robot whose node runs in namespace NAME (docs/platoon.md)")
    node.add_argument(
        "--time-gap", type=_finite, metavar="S", help="with --follow: the time gap τ behind it, s (at least this robot's delay.input)"
    )
    node.add_argument(
        "--offset", type=_finite, default=0.0, metavar="M", help="with --follow: lateral offset d to the left of its path, m (default 0)"
    )
    node.add_argument(
        "--follow-pose-topic",
        type=_topic_as_given,
        metavar="TOPIC",
        help="with --follow: the followed robot's pose topic (default: --pose-topic, relative, in its namespace)",
    )
    node.add_argument("--stamped", action="store_true", help="publish TwistStamped instead of Twist")
    node.add_argument("--rate", type=_positive, default=50.0, metavar="HZ", help="control rate (default 50, at most 1000)")
    node.add_argument(
        "--inject-delay",
        type=_nonnegative,
        default=0.0,
        metavar="S",
        help="delay added to the commands before publication (the paper's programmed delay)",
    )
    node.add_argument("--log", type=Path, metavar="FILE.mcap", help="MCAP flight log")
    node.add_argument(
        "--foxglove", type=_foxglove_address, metavar="[HOST:]PORT", help="serve the run live to Foxglove here (host default 127.0.0.1)"
    )
    node.add_argument("--duration", type=_positive, metavar="S", help="stop after this many seconds")
    node.add_argument(
        "--pose-timeout", type=_positive, default=0.2, metavar="S", help="zero velocity when no pose for this long (default 0.2)"
    )
    node.add_argument(
        "--reference",
        type=Path,
        metavar="FILE",
        help="the path to track instead of the scenario's: a [reference] table (TOML) or a CSV of t,x,y (t = 0: the first pose)",
    )
    node.add_argument(
        "--path-speed",
        type=_positive,
        default=0.15,
        metavar="M/S",
        help="cruise speed of a live path with zero stamps, unless the reference is waypoints (default 0.15)",
    )
    node.add_argument(
        "--max-clock-skew", type=_positive, default=0.5, metavar="S", help="refuse poses stamped further ahead of this clock (default 0.5)"
    )
    node.add_argument("--workspace", type=_positive, default=100.0, metavar="M", help="refuse poses further from the origin (default 100)")
    node.add_argument(
        "--max-pose-speed",
        type=_positive,
        default=5.0,
        metavar="M/S",
        help="refuse poses implying a faster move from the last accepted one (default 5)",
    )
    node.add_argument("--any-pose-source", action="store_true", help="accept poses from every writer, not only the one the node locks onto")
    node.add_argument(
        "--delay-window",
        type=_nonnegative,
        default=10.0,
        metavar="S",
        help="sliding window of the live delay estimate (default 10, 2 to 120; 0: no estimate)",
    )
    node.add_argument(
        "--adapt-delay", action="store_true", help="rebuild the tracker for the estimated delay once the estimate is steady for 5 s"
    )
    node.add_argument(
        "--max-delay",
        type=_positive,
        default=None,
        metavar="S",
        help="the largest delay --adapt-delay builds for (default: twice the scenario's delay.input; at most 10)",
    )
    node.add_argument(
        "--any-path-source", action="store_true", help="accept paths from every writer, not only the first one whose path was accepted"
    )
    node.add_argument(
        "--max-path-poses", type=int, default=10_000, metavar="N", help="refuse a path of more poses, before decoding it (default 10000)"
    )
    node.add_argument(
        "--max-path-bytes",
        type=int,
        default=4_000_000,
        metavar="BYTES",
        help="refuse a path sample of more bytes, before decoding it (default 4000000)",
    )
    node.add_argument("--quiet", action="store_true", help="no status line once a second on stderr (warnings still)")
    node.add_argument(
        "--ros-distro",
        choices=("jazzy", "humble"),
        default="jazzy",
        help="the ROS 2 graph layout to publish (ros_discovery_info): jazzy (Iron on, default) or humble",
    )
    node.add_argument(
        "--no-motion-check",
        action="store_true",
        help="do not stop when the poses do not move as the commands ask (a robot on blocks, a pose held still)",
    )
    node.add_argument(
        "--max-path-jump", type=_positive, default=1.0, metavar="M", help="refuse a path that starts farther from the robot (default 1)"
    )
    robot = sub.add_parser("sim-robot", help="a simulated Turtlebot3 Waffle Pi on the same topics")
    robot.add_argument(
        "--initial-pose", type=_pose, default=None, metavar="X,Y,THETA", help="start pose (default: the paper's 0.7,-0.5,pi/2)"
    )
    robot.add_argument("--network-delay", type=_nonnegative, default=0.0, metavar="S", help="delay on the command path (default 0)")
    robot.add_argument(
        "--robot",
        type=_fleet_robot,
        action="append",
        default=[],
        metavar="NAME,DELAY,X,Y,THETA",
        help="one robot of several in this process, in namespace /NAME, its command delay s and start pose (repeatable)",
    )
    robot.add_argument(
        "--truth", type=Path, metavar="FILE.csv", help="with --robot: each robot's true pose and velocities at the pose rate"
    )
    robot.add_argument(
        "--pose-topic",
        type=_topic_as_given,
        default="vrpn_mocap/turtlebot3/pose",
        metavar="TOPIC",
        help="where the robot's pose is published, geometry_msgs/PoseStamped (default: %(default)s)",
    )
    robot.add_argument(
        "--odom-topic", type=_topic_as_given, default="odom", metavar="TOPIC", help="its odometry, nav_msgs/Odometry (default: %(default)s)"
    )
    robot.add_argument(
        "--cmd-topic",
        type=_topic_as_given,
        default="cmd_vel",
        metavar="TOPIC",
        help="the commands it obeys, geometry_msgs/Twist (default: %(default)s)",
    )
    robot.add_argument("--duration", type=_positive, metavar="S", help="stop after this many seconds")
    robot.add_argument(
        "--plant", choices=("kinematic", "mujoco"), default="kinematic", help="kinematic unicycle or the MuJoCo robot (needs mujoco)"
    )
    robot.add_argument(
        "--network-delay-change",
        type=_delay_change,
        action="append",
        default=[],
        metavar="T,D",
        help="from T s after the start, the network delay is D s (queued commands keep theirs; repeatable)",
    )
    robot.add_argument(
        "--pose-noise", type=_pose_noise, metavar="SIGMA_M,SIGMA_RAD", help="Gaussian noise on the published pose's position and yaw"
    )
    robot.add_argument("--lag", type=_positive, metavar="TAU", help="first-order actuator lag on the body velocities, time constant s")
    robot.add_argument("--seed", type=int, default=0, help="seed of the pose noise (default 0)")
    robot.add_argument("--quiet", action="store_true", help="no warning on stderr while no command comes")
    robot.add_argument(
        "--foxglove",
        type=_foxglove_address,
        metavar="[HOST:]PORT",
        help="serve the robot's pose live to Foxglove here (host default 127.0.0.1)",
    )
    plot = sub.add_parser("plot", help="draw a run's figures from a node's log or any rosbag2 MCAP with poses and cmd_vel")
    plot.add_argument("log", type=Path, help="FILE.mcap (delaytrack node --log, ros2 bag record) or a bag directory")
    plot.add_argument("--out", type=Path, required=True, help="output directory")
    _log_topic_arguments(plot)
    plot.add_argument("--scenario", type=Path, help="the reference of a bag without the node's: the tracking error against it")
    _log_budget_arguments(plot)
    export = sub.add_parser("export", help="one CSV per topic of a log, for MATLAB and spreadsheets")
    export.add_argument("log", type=Path, help="FILE.mcap (delaytrack node --log, ros2 bag record) or a bag directory")
    export.add_argument("--out", type=Path, required=True, help="output directory")
    export.add_argument("--force", action="store_true", help="replace CSV files already there (never a link, nor what is not a file)")
    _log_budget_arguments(export)
    ident = sub.add_parser("identify", help="estimate the loop's input delay from a log, and the chain to build for it")
    ident.add_argument("log", type=Path, help="FILE.mcap (delaytrack node --log, ros2 bag record) or a bag directory")
    _log_topic_arguments(ident)
    ident.add_argument("--lag", action="store_true", help="fit a first-order lag as well as the delay")
    ident.add_argument("--scenario", type=Path, help="whose stage gains size the chain (default: the log's scenario, else the paper's)")
    ident.add_argument(
        "--inject-delay", type=_nonnegative, metavar="S", help="delay added in software before publishing (default: the logged node's)"
    )
    ident.add_argument("--max-delay", type=_positive, default=2.0, metavar="S", help="the longest delay searched (default 2 s, at most 10)")
    _log_budget_arguments(ident)
    ident.add_argument("--json", action="store_true", help="print one JSON object")


def _log_budget_arguments(p: argparse.ArgumentParser) -> None:
    """``--max-messages`` of the commands that read logs (the reading budget, docs/safety.md)."""
    from delaytrack.logs.walker import DEFAULT_BUDGET

    p.add_argument(
        "--max-messages",
        type=_count,
        default=DEFAULT_BUDGET.messages,
        metavar="N",
        help=f"refuse a log of more messages (and path poses) than N (default {DEFAULT_BUDGET.messages:,})",
    )


def _log_budget(args: argparse.Namespace) -> Any:
    """The reading budget the command line asks for."""
    import dataclasses

    from delaytrack.logs.walker import DEFAULT_BUDGET

    return dataclasses.replace(DEFAULT_BUDGET, messages=args.max_messages)


def _log_topic_arguments(p: argparse.ArgumentParser) -> None:
    """``--pose-topic``, ``--cmd-topic``, ``--pose-type`` of the commands that read logs."""
    p.add_argument("--pose-topic", type=_topic, help="the pose or odometry topic (default: the node's, or the bag's one pose topic)")
    p.add_argument("--cmd-topic", type=_topic, help="the velocity command topic (default: /cmd_vel, or the bag's one command topic)")
    p.add_argument("--pose-type", choices=("pose", "odom"), help="take the pose topic of this type (PoseStamped or Odometry)")


def _pose(text: str) -> tuple[float, float, float]:
    """argparse type: ``x,y,theta``, three finite numbers."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected x,y,theta (three finite numbers), not {text!r}")
    return values[0], values[1], values[2]


def _pair(text: str, what: str) -> tuple[float, float]:
    """Two finite numbers >= 0, ``a,b``."""
    try:
        values = tuple(float(p) for p in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) and v >= 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected {what} (two finite numbers >= 0), not {text!r}")
    return values[0], values[1]


def _delay_change(text: str) -> tuple[float, float]:
    """argparse type: ``T,D``, a time and a delay (s)."""
    return _pair(text, "T,D")


def _pose_noise(text: str) -> tuple[float, float]:
    """argparse type: ``sigma_m,sigma_rad``."""
    return _pair(text, "SIGMA_M,SIGMA_RAD")


def _nonnegative(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(x) and x >= 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number >= 0")
    return x


def _node(args: argparse.Namespace) -> int:
    scenario = _scenario_file(args.scenario)
    try:
        from delaytrack.ros.node import NodeConfig
        from delaytrack.ros.node import main as node_main
    except ImportError as e:
        raise UsageError(f"the ROS 2 node needs the extra delaytrack[ros] (cyclonedds): {e}") from None
    if args.reference is not None:
        from delaytrack.reference_file import load_reference, with_reference

        try:
            scenario = with_reference(scenario, load_reference(args.reference))
        except ScenarioError as e:
            name = str(args.reference)
            raise ScenarioError(str(e) if str(e).startswith(name) else f"{name}: {e}") from None
    if args.log is not None:
        # Checked before the node starts, so a typo is one line, not a robot
        # that drives without its log.
        if args.log.is_dir():
            raise UsageError(f"--log {args.log}: is a directory, not a file")
        if not args.log.parent.is_dir():
            raise UsageError(f"--log {args.log}: no such directory {args.log.parent}")
        if not os.access(args.log.parent, os.W_OK):
            raise UsageError(f"--log {args.log}: cannot write to {args.log.parent}")
    try:
        config = NodeConfig(
            scenario=scenario,
            pose_topic=args.pose_topic,
            pose_type=args.pose_type,
            cmd_topic=args.cmd_topic,
            stamped=args.stamped,
            rate=args.rate,
            inject_delay=args.inject_delay,
            log=args.log,
            duration=args.duration,
            pose_timeout=args.pose_timeout,
            path_speed=args.path_speed,
            max_clock_skew=args.max_clock_skew,
            workspace=args.workspace,
            max_pose_speed=args.max_pose_speed,
            any_pose_source=args.any_pose_source,
            delay_window=args.delay_window or None,
            adapt_delay=args.adapt_delay,
            max_delay=args.max_delay,
            any_path_source=args.any_path_source,
            max_path_poses=args.max_path_poses,
            max_path_bytes=args.max_path_bytes,
            max_path_jump=args.max_path_jump,
            motion_check=not args.no_motion_check,
            quiet=args.quiet,
            foxglove=args.foxglove,
            ros_distro=args.ros_distro,
            namespace=args.namespace,
            follow=args.follow,
            time_gap=args.time_gap,
            offset=args.offset,
            follow_pose_topic=args.follow_pose_topic,
            max_linear_speed=scenario.max_linear_speed or NodeConfig.max_linear_speed,
            max_angular_speed=scenario.max_angular_speed or NodeConfig.max_angular_speed,
        )
    except ValueError as e:
        raise UsageError(str(e)) from None
    _check_reference_limits(scenario, config.max_linear_speed, config.max_angular_speed)
    _security(args)
    _check_foxglove(args.foxglove)
    return node_main(config)


def _check_reference_limits(scenario: Scenario, max_linear: float, max_angular: float) -> None:
    """Refuses a reference whose peak ``vd`` or ``|ωd|`` over the run exceeds
    the node's limits (a robot cannot follow it); warns, one line each, above
    80 % of one (the law needs room to correct), and of a waypoints path that
    strays from its polyline. The peaks are the core's, as ``simulate`` and
    ``design`` state them (``Scenario.reference_peaks``)."""
    from delaytrack.scenario import reference_warnings

    peaks = scenario.reference_peaks()
    for name, limit, unit in (("peak_v", max_linear, "m/s"), ("peak_omega", max_angular, "rad/s")):
        peak, where = peaks[name], f"its {peaks[name + '_text']}"
        if peak > limit:
            raise scenario_error("reference", f"{where} exceeds the node's limit of {limit:g} {unit}; slow the path down")
        if peak > 0.8 * limit:
            share = f"{100 * peak / limit:.0f} % of the node's limit of {limit:g} {unit}"
            print(f"delaytrack: warning: reference: {where} is {share}", file=sys.stderr)
    for line in reference_warnings(scenario):
        print(f"delaytrack: warning: {line}", file=sys.stderr)


def _sim_robot(args: argparse.Namespace) -> int:
    try:
        from delaytrack.ros.sim_robot import RobotConfig
        from delaytrack.ros.sim_robot import main as robot_main
    except ImportError as e:
        raise UsageError(f"sim-robot needs the extra delaytrack[ros] (cyclonedds): {e}") from None
    from delaytrack.ros.namespace import expand_topic

    config = RobotConfig(
        network_delay=args.network_delay,
        pose_topic=expand_topic(args.pose_topic),
        odom_topic=expand_topic(args.odom_topic),
        cmd_topic=expand_topic(args.cmd_topic),
        duration=args.duration,
        plant=args.plant,
        network_delay_changes=tuple(args.network_delay_change),
        pose_noise=args.pose_noise,
        lag=args.lag,
        seed=args.seed,
        foxglove=args.foxglove,
        quiet=args.quiet,
    )
    if args.initial_pose is not None:
        config.initial_pose = tuple(args.initial_pose)
    if args.robot:
        return _sim_fleet(args, config)
    if args.truth is not None:
        raise UsageError("--truth needs --robot NAME,DELAY,X,Y,THETA (a fleet, of one robot or more)")
    _security(args)
    _check_foxglove(args.foxglove)
    return robot_main(config)


def _sim_fleet(args: argparse.Namespace, config: Any) -> int:
    """``sim-robot --robot ...``: several robots in one process (delaytrack.ros.sim_fleet)."""
    from delaytrack.ros.sim_fleet import FleetError, robot_configs
    from delaytrack.ros.sim_fleet import main as fleet_main

    if args.initial_pose is not None or args.network_delay != 0.0 or args.foxglove is not None:
        raise UsageError("with --robot, each robot's delay and start pose are in its --robot; --foxglove shows a single robot")
    try:
        configs = robot_configs(config, args.robot, (args.pose_topic, args.odom_topic, args.cmd_topic))
    except FleetError as e:
        raise UsageError(str(e)) from None
    if args.truth is not None and not args.truth.parent.is_dir():
        raise UsageError(f"--truth {args.truth}: no such directory {args.truth.parent}")
    _security(args)
    return fleet_main(configs, [r.namespace for r in args.robot], args.truth)


def _log_path(args: argparse.Namespace) -> None:
    """Refuses a log that does not exist and an --out that cannot be made."""
    if not args.log.exists():
        raise UsageError(f"{args.log}: no such file")
    _output_directory(args.out)


def _plot_log(args: argparse.Namespace) -> int:
    """Draws a run's figures from a log (the node's rosbag2 MCAP, another
    program's rosbag2 MCAP or bag directory, an old JSON flight log; see
    delaytrack.logs.logdata). A log cut short at its end (the writer was
    killed) is drawn up to its last flush, with one note on stderr, exit 0.
    A corrupt log is drawn up to the corrupt record, with one line on stderr
    naming its byte offset and the messages read, exit 2. A message without
    a field (old JSON logs), a file that is not a log, no pose or command
    topic, a topic named that the log lacks: one line, exit 2, no figures."""
    try:
        from delaytrack.logs.logdata import RunCorrupt, RunError, load_run
        from delaytrack.logs.logplot import plot_log
    except ImportError as e:
        raise UsageError(f"plot needs the extra delaytrack[ros] (mcap): {e}") from None

    _log_path(args)
    scenario = _scenario_file(args.scenario) if args.scenario is not None else None
    cut: RunCorrupt | None = None
    try:
        run = load_run(args.log, args.pose_topic, args.cmd_topic, args.pose_type, _log_budget(args))
    except RunCorrupt as e:
        cut, run = e, e.run
    except RunError as e:
        raise UsageError(str(e)) from None
    try:
        written = plot_log(run, args.out, cut_at=cut.offset if cut else None, scenario=scenario)
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    for path in written:
        print(f"wrote {path}")
    if cut is not None:
        print(f"delaytrack: error: {_one_line(cut)} (the figures show those)", file=sys.stderr)
        return 2
    for note in run.notes:
        print(f"delaytrack: note: {note}", file=sys.stderr)
    if run.cut is not None:
        print(f"delaytrack: note: {run.cut}", file=sys.stderr)
    return 0


def _export(args: argparse.Namespace) -> int:
    """One CSV per topic of a log (delaytrack.logs.logdata.export_csv). Exit
    codes as plot's: a cut log exports what it holds (a note, exit 0); a
    corrupt one what was read before the corrupt record (one line, exit 2)."""
    try:
        from delaytrack.logs.logdata import RunCorrupt, RunError, export_csv
    except ImportError as e:
        raise UsageError(f"export needs the extra delaytrack[ros] (mcap): {e}") from None

    _log_path(args)
    try:
        written, cut, notes = export_csv(args.log, args.out, force=args.force, budget=_log_budget(args))
    except RunCorrupt as e:
        print(f"delaytrack: error: {_one_line(e)} (the CSV files hold those)", file=sys.stderr)
        return 2
    except RunError as e:
        raise UsageError(str(e)) from None
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    for path, rows in written:
        print(f"wrote {path} ({rows} rows)")
    for note in notes:
        print(f"delaytrack: note: {note}", file=sys.stderr)
    if cut is not None:
        print(f"delaytrack: note: {cut}", file=sys.stderr)
    return 0


def _identify(args: argparse.Namespace) -> int:
    """The loop's input delay from a log (delaytrack.identify.identify_run):
    d ± its standard error, the residual, and the suggested delay.input and
    predictor.stages. A log that cannot tell the delay (too few samples, a
    robot that barely moves or never turns, stamps out of order, values not
    finite), a file that is not a log, no pose or command topic: one line,
    exit 2. A corrupt log is refused too (a delay fitted on part of a run
    would be taken for the run's)."""
    try:
        from delaytrack.identify import IdentificationError, check_max_delay, identify_run
        from delaytrack.logs.logdata import RunError, load_run
    except ImportError as e:
        raise UsageError(f"identify needs the extra delaytrack[ros] (mcap): {e}") from None

    if not args.log.exists():
        raise UsageError(f"{args.log}: no such file")
    try:
        check_max_delay(args.max_delay)
    except IdentificationError as e:
        raise UsageError(f"--max-delay: {e}") from None
    scenario = _scenario_file(args.scenario) if args.scenario is not None else None
    try:
        run = load_run(args.log, args.pose_topic, args.cmd_topic, args.pose_type, _log_budget(args))
        result = identify_run(run, lag=args.lag, scenario=scenario, injected=args.inject_delay, max_delay=args.max_delay)
    except (RunError, IdentificationError) as e:
        raise UsageError(f"{args.log}: {e}" if str(args.log) not in str(e) else str(e)) from None
    for note in run.notes:
        print(f"delaytrack: note: {note}", file=sys.stderr)
    if run.cut is not None:
        print(f"delaytrack: note: {run.cut}", file=sys.stderr)
    if args.json:
        print(json.dumps(result))
        return 0
    lag = f", lag τ = {result['lag'] * 1e3:.1f} ± {result['lag_stderr'] * 1e3:.1f} ms" if result["lag"] is not None else ""
    if result["pose_time"] == "stamp":
        basis = f"from publication to the motion at the poses' stamps; they arrive {result['pose_latency'] * 1e3:.1f} ms later"
    else:
        basis = "from publication to the poses' receipt"
    print(f"delay d = {result['delay'] * 1e3:.1f} ± {result['delay_stderr'] * 1e3:.1f} ms{lag} ({basis})")
    print(f"residual: {result['residual'] * 1e3:.2f} mm, {result['residual_heading'] * 1e3:.2f} mrad RMS over {result['samples']} poses")
    n, n_min, periods = result["suggested_stages"], result["n_min"], round(result["suggested_input_delay"] / result["control_period"])
    if n > n_min:
        why = (
            f"more than the design tool's n_min = {n_min} because h̄ = h/n must be a whole number of control periods: "
            f"the least n >= {n_min} that divides the delay's {periods} periods is {n}"
        )
    elif n < n_min:
        why = f"fewer than the design tool's n_min = {n_min}: h̄ cannot be shorter than one control period; raise the rate"
    else:
        why = f"the design tool's n_min = {n_min}"
    print(
        f"suggested: delay.input = {result['suggested_input_delay']:.6g} s (injected {result['injected_delay']:g} s, the delay, "
        f"the pose latency, on the {result['control_period'] * 1e3:.6g} ms control grid), "
        f"predictor.stages = {n} ({why})"
    )
    return 0


def _paper(args: argparse.Namespace) -> int:
    from delaytrack.paper import reproduce

    _output_directory(args.out)
    try:
        reproduce(args.out)
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    return 0


def _scenario_file(path: Path) -> Scenario:
    """The scenario file ``path``; a refusal names the file, then the key."""
    from delaytrack.scenario import load_scenario

    try:
        return load_scenario(path)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}" if str(path) not in str(e) else str(e)) from None


def _base_scenario(path: Path | None) -> Scenario | None:
    return None if path is None else _scenario_file(path)


def _design(args: argparse.Namespace) -> int:
    from delaytrack.design import design

    platoon = _platoon_file(args.scenario) if args.scenario is not None else None
    if platoon is not None:
        from delaytrack.platoon_design import design_platoon

        if args.delay is not None or args.gains is not None or args.simulate:
            raise UsageError("--scenario names a platoon: each robot's delay and gains are its own (drop --delay, --gains, --simulate)")
        plan = design_platoon(platoon)
        print(json.dumps(plan.to_dict()) if args.json else plan.describe())
        return 0
    if args.delay is None or args.gains is None:
        raise UsageError("design needs --delay and --gains (or --scenario naming a platoon file)")
    report = design(
        args.delay,
        args.gains,
        scenario=_base_scenario(args.scenario),
        simulate=args.simulate,
        duration=args.duration,
        step=args.step,
        tolerance=args.tolerance,
    )
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print(report.describe())
    return 0


def _stability_map(args: argparse.Namespace) -> int:
    import numpy as np

    from delaytrack.design import stability_map
    from delaytrack.progress import bar

    base = _base_scenario(args.scenario)
    lo, hi, n = args.lambdas
    columns, flag = (args.max_stages, "--max-stages") if args.delay is not None else ((args.hbar or (0, 0, 100))[2], "--hbar")
    if n * columns > MAX_MAP_RUNS:
        raise UsageError(f"--lambda and {flag}: {n:,} × {columns:,} runs, more than {MAX_MAP_RUNS:,}; make the grid coarser")
    lambdas = np.linspace(lo, hi, n)
    if args.delay is not None:
        if args.hbar is not None:
            raise UsageError("--hbar and --delay exclude each other: --hbar makes a (λ, h̄) map, --delay a (λ, n) map")
        kw: dict[str, Any] = dict(delay=args.delay, stages=np.arange(1, args.max_stages + 1))
    else:
        lo, hi, n = args.hbar or (args.step, 100 * args.step, 100)
        kw = dict(hbars=np.linspace(lo, hi, n), stages=args.stages)
    _output_directory(args.out)
    m = stability_map(
        lambdas,
        scenario=base,
        duration=args.duration,
        step=args.step,
        tolerance=args.tolerance,
        progress=None if args.quiet else bar("stability map"),
        **kw,
    )
    try:
        from delaytrack import plots

        print(f"wrote {m.to_csv(args.out / 'stability_map.csv')}")
        print(f"wrote {m.bounds_to_csv(args.out / 'stability_bounds.csv')}")
        print(f"wrote {plots.save(plots.stability_map(m), args.out / 'stability_map.png')}")
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    runs = m.converged.size
    span = f"{m.durations.min():g}" if m.durations.min() == m.durations.max() else f"{m.durations.min():g}–{m.durations.max():g}"
    print(f"{runs} runs of {span} s in {m.wall_time:.2f} s; {int(m.converged.sum())} converged")
    if m.axis == "hbar":
        emp = m.empirical_boundary()
        ok = np.isfinite(emp) & (emp < m.values[-1])
        if ok.any():
            r1 = emp[ok] / m.bounds["corollary1"][ok]
            rs = emp[ok] / m.bounds["scalar"][ok]
            print(
                f"empirical boundary / Corollary 1: {np.median(r1):.2f} (median over {int(ok.sum())} λ inside the grid, "
                f"range {r1.min():.2f}-{r1.max():.2f}); / scalar margin π/(2λ): {np.median(rs):.3f} "
                f"(range {rs.min():.3f}-{rs.max():.3f})"
            )
    return 0


def _platoon_file(path: Path) -> Any:
    """The platoon file ``path`` (one with ``[[follower]]`` tables), or
    None for a file without them; a refusal names the file, then the key."""
    from delaytrack.platoon import Platoon, is_platoon
    from delaytrack.scenario import resolve_paths
    from delaytrack.textfile import read_toml

    try:
        doc = read_toml(path, "scenario file")
        if not is_platoon(doc):
            return None
        return Platoon(resolve_paths(doc, path.parent), source=path)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}" if str(path) not in str(e) else str(e)) from None


def _simulate_platoon(args: argparse.Namespace, platoon: Any) -> int:
    """``simulate`` of a platoon file: every robot's rows in one CSV, a
    column group per robot; the followers' metrics; ``--plot``: the paths
    and formation, the spacings, the errors."""
    import warnings

    from delaytrack.platoon import simulate_platoon
    from delaytrack.simulate import SimulationError

    if args.live:
        raise UsageError("--live plays one robot's run; a platoon's is not streamed yet (docs/platoon.md)")
    _output_directory(args.out)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = simulate_platoon(platoon)
        for w in caught:
            print(f"delaytrack: warning: {w.message}", file=sys.stderr)
    except SimulationError as e:
        print(f"delaytrack: {args.scenario}: {e}", file=sys.stderr)
        return 1
    try:
        print(f"wrote {result.to_csv(args.out / 'trajectory.csv')}")
        if args.plot:
            from delaytrack import platoon_plots, plots

            for figure, name in [
                (platoon_plots.formation_paths, "xy.png"),
                (platoon_plots.spacing, "spacing.png"),
                (platoon_plots.follower_errors, "errors.png"),
            ]:
                print(f"wrote {plots.save(figure(result), args.out / name)}")
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    for m in result.metrics():
        ratio = "inf" if m.string_ratio == float("inf") else f"{m.string_ratio:.3g}"
        print(
            f"{m.name} (follows {m.follows}): RMS error {m.rms_error * 1e3:.3g} mm over the last {m.window:g} s, "
            f"minimum spacing {m.min_spacing:.3f} m, string ratio {ratio}"
        )
    return 0


def _platoon_map(args: argparse.Namespace) -> int:
    """``platoon-map``: the string ratio over (τ, h), a CSV and its figure."""
    import time

    import numpy as np

    from delaytrack import platoon_plots, plots
    from delaytrack.platoon_map import string_map

    platoon = _platoon_file(args.platoon)
    if platoon is None:
        raise UsageError(f"{args.platoon}: has no [[follower]] table: a string ratio needs a follower (docs/platoon.md)")
    _output_directory(args.out)
    t0 = time.perf_counter()
    try:
        m = string_map(platoon, args.time_gaps, args.delays, window=args.window)
    except ValueError as e:
        raise UsageError(str(e)) from None
    wall = time.perf_counter() - t0
    try:
        print(f"wrote {m.to_csv(args.out / 'string_map.csv')}")
        print(f"wrote {plots.save(platoon_plots.string_map(m), args.out / 'string_map.png')}")
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    ran = int(np.isfinite(m.string_ratio).sum())
    print(f"{ran} of {m.string_ratio.size} cells ran in {wall:.2f} s; {len(m.notes)} refused or diverged")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from delaytrack.simulate import SimulationError, simulate

    platoon = _platoon_file(args.scenario)
    if platoon is not None:
        return _simulate_platoon(args, platoon)
    scenario = _scenario_file(args.scenario)
    _output_directory(args.out)
    view = _live_view(args.foxglove) if args.live else None
    import warnings

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = simulate(scenario)
        for w in caught:
            print(f"delaytrack: warning: {w.message}", file=sys.stderr)
    except SimulationError as e:
        print(f"delaytrack: {args.scenario}: {e}", file=sys.stderr)
        return 1
    try:
        csv = result.to_csv(args.out / "trajectory.csv")
        print(f"wrote {csv}")
        if args.plot:
            from delaytrack import plots

            png = plots.save(plots.xy_paths(result), args.out / "xy.png")
            print(f"wrote {png}")
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    if view is not None:
        _play(view, result, args.speed)
    return 0


def _foxglove_address(text: str) -> str:
    """argparse type: ``[HOST:]PORT`` (delaytrack.live_view.parse_address)."""
    from delaytrack.live_view import LiveViewError, parse_address

    try:
        parse_address(text)
    except LiveViewError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix(f"--foxglove {text!r}: ")) from None
    return text


def _check_foxglove(address: str | None) -> None:
    """A ``--foxglove`` port in use: one line, exit 2, before any DDS participant exists."""
    if address is not None:
        from delaytrack.live_view import LiveViewError, check_address

        try:
            check_address(address)
        except LiveViewError as e:
            raise UsageError(str(e)) from None


def _live_view(address: str) -> Any:
    from delaytrack.live_view import LiveView, LiveViewError

    try:
        view = LiveView(address, name="delaytrack simulate")
    except LiveViewError as e:
        raise UsageError(str(e)) from None
    print(f"serving the run to Foxglove on ws://{view.host}:{view.port} (docs/deploying.md, Live view in Foxglove)", flush=True)
    return view


def _play(view: Any, result: Any, speed: float) -> None:
    """``simulate --live``: the run at real time x ``speed`` (delaytrack.live_view.stream)."""
    from delaytrack.live_view import stream

    try:
        sent = stream(view, result, speed=speed)
        print(f"played {sent} ticks live", flush=True)
    finally:
        view.close()


def _sweep(args: argparse.Namespace) -> int:
    import importlib.util

    from delaytrack.progress import bar
    from delaytrack.sweep import MAX_WORK, load_spec, read_runs, run_sweep, scheduler_address

    if args.scheduler is not None:
        scheduler_address(args.scheduler)  # a malformed address: one line, exit 2, before the spec is read
    spec = load_spec(args.spec, max_work=MAX_WORK if args.max_work is None else args.max_work)
    if importlib.util.find_spec("pyarrow") is None:
        raise UsageError('sweep writes Parquet files and needs pyarrow: pip install "delaytrack[sweep]"')
    try:
        # A part found damaged or foreign on resuming is set aside with one
        # line on stderr and run again (delaytrack.sweep); the exit stays 0.
        out = run_sweep(spec, args.out, scheduler=args.scheduler, progress=None if args.quiet else bar("sweep"))
    except KeyboardInterrupt:
        print(f"delaytrack: interrupted; finished chunks kept in {args.out}.parts (run again to resume)", file=sys.stderr)
        return 130
    except OSError as e:
        print(f"delaytrack: {e}", file=sys.stderr)
        return 1
    table = read_runs(out)
    if "converged" in table.column_names:
        conv = int(sum(table.column("converged").to_pylist()))
        print(f"wrote {out}: {table.num_rows} runs, {conv} converged")
    else:
        ratios = [r for r in table.column("string_ratio").to_pylist() if r == r]  # not NaN
        failed = sum(1 for f in table.column("failure").to_pylist() if f)
        stable = sum(1 for r in ratios if r < 1.0)
        print(f"wrote {out}: {table.num_rows} platoon runs, {stable} string-stable (every follower's ratio < 1), {failed} failed")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``delaytrack`` command; returns the exit status."""
    parser = _parser()
    try:
        _config_file(parser, list(sys.argv[1:] if argv is None else argv))
        args = parser.parse_args(argv)
        if args.command is None:
            raise UsageError("a command is required (simulate, design, stability-map, platoon-map, sweep, paper); see delaytrack --help")
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "design":
            return _design(args)
        if args.command == "stability-map":
            return _stability_map(args)
        if args.command == "platoon-map":
            return _platoon_map(args)
        if args.command == "paper":
            return _paper(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "node":
            return _node(args)
        if args.command == "sim-robot":
            return _sim_robot(args)
        if args.command == "plot":
            return _plot_log(args)
        if args.command == "export":
            return _export(args)
        if args.command == "identify":
            return _identify(args)
        if args.command == "keystore":
            return _keystore(args)
        raise UsageError(f"unknown command {args.command!r}")
    except (UsageError, ScenarioError) as e:
        print(f"delaytrack: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except OutputError as e:
        print(f"delaytrack: error: {_one_line(e)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("delaytrack: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if type(e).__name__ != "DDSException" or "NOT_ALLOWED_BY_SECURITY" not in str(e):
            return _internal_error(e)
        # A participant whose enclave does not grant a topic it opens: the
        # keystore does not fit the command, a usage error.
        print(
            "delaytrack: error: DDS Security refused a topic this process opens: its enclave's permissions do not grant it; "
            "make the enclave for this command (delaytrack keystore enclave DIR NAME --role node or sim-robot, with the same "
            "--namespace, --follow, --robot and topic options; docs/safety.md)",
            file=sys.stderr,
        )
        return 2
    except BaseException as e:
        return _internal_error(e)


def _internal_error(e: BaseException) -> int:
    """What remains once every bad input is refused is a bug (a core panic is
    a BaseException): one line, unless the traceback is asked for. Called
    while ``e`` is being handled."""
    if not (isinstance(e, Exception) or type(e).__name__ == "PanicException") or os.environ.get("DELAYTRACK_TRACEBACK"):
        raise e
    print(f"delaytrack: internal error: {type(e).__name__}: {_one_line(e)} (DELAYTRACK_TRACEBACK=1 shows where)", file=sys.stderr)
    return 1


def _config_file(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """``node --config FILE``: the file's options become the node flags'
    defaults before the command line is read (delaytrack.config_file)."""
    if argv[:1] != ["node"]:
        return
    path = next((argv[k + 1] for k, a in enumerate(argv[:-1]) if a == "--config"), None)
    path = next((a.split("=", 1)[1] for a in argv if a.startswith("--config=")), path)
    if path is None:
        return
    from delaytrack.config_file import ConfigFileError, apply

    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    try:
        apply(subparsers.choices["node"], Path(path))
    except ConfigFileError as e:
        raise UsageError(str(e)) from None


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


if __name__ == "__main__":
    sys.exit(main())
