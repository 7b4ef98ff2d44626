"""Soak test of ``delaytrack node``: a long run at 100 Hz against
``delaytrack sim-robot`` while a second writer floods the pose topic.

The flood writes, at ``--flood-rate`` (default 1 kHz), the robot's pose
(read from its /odom) moved 3 cm and stamped now, from the node's first
predicted pose on: plausible poses that only the node's source lock
refuses. The node writes its MCAP log (unless
``--no-log``). This process samples the node's resident memory (VmRSS) every
second and, at the end, reads the node's summary. It reports

- ticks run, ticks missed (the loop a whole period late), overruns;
- the median, p99 and largest tick time (the node's own ring of the last
  4096 ticks);
- RSS after the warm-up (the node tracking and the flood on for 10 % of
  the run, at least 5 s) and at the end, and its growth;
- the node's CPU use after the warm-up (% of one core);
- the poses the node refused from the flood, and the flood's count.

Goal: no missed tick, RSS flat within 5 MB. Writes ``--out`` (JSON;
default ``bench/results/soak.json``) and prints one line per figure.

    .venv/bin/python bench/soak.py                 # 10 minutes
    .venv/bin/python bench/soak.py --duration 20   # what tests/test_soak.py runs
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
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "delaytrack.cli"]
START = "0.7,0.0,1.5707963267948966"  # the lemniscate's start, scenarios/turtlebot3.toml


def rss_mb(pid: int) -> float | None:
    """Resident memory of process ``pid`` (MB), None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """User and system CPU time of process ``pid`` so far (s), None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Flood:
    """The foreign pose writer (see the module docstring)."""

    def __init__(self, domain: int, rate: float, offset: float = 0.03):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from delaytrack.ros import msgs
        from delaytrack.ros.topics import PREDICTED_POSE_TOPIC, SENSOR_QOS, STATE_QOS, dds_topic_name

        self._msgs = msgs
        dp = DomainParticipant(domain)
        self._dp = dp
        self._writer = DataWriter(dp, Topic(dp, dds_topic_name("/vrpn_mocap/turtlebot3/pose"), msgs.PoseStamped), qos=SENSOR_QOS)
        self._odom = DataReader(dp, Topic(dp, dds_topic_name("/odom"), msgs.Odometry), qos=SENSOR_QOS)
        self._predicted = DataReader(dp, Topic(dp, dds_topic_name(PREDICTED_POSE_TOPIC), msgs.PoseStamped), qos=STATE_QOS)
        self.tracking = False
        #: When the node was first seen tracking (monotonic clock, s).
        self.tracking_since: float | None = None
        self.period = 1.0 / rate
        self.offset = offset
        self.written = 0
        self.stop = threading.Event()

    def run(self) -> None:
        msgs = self._msgs
        pose = None
        next_write = time.monotonic()
        while not self.stop.is_set():
            for o in self._odom.take(N=100):
                if isinstance(o, msgs.Odometry):
                    pose = o.pose.pose
            # From the node's first predicted pose on: it tracks, it has its source.
            if not self.tracking and self._predicted.take(N=10):
                self.tracking, self.tracking_since = True, time.monotonic()
            if self.tracking and pose is not None:
                header = msgs.Header(stamp=msgs.Time.from_seconds(time.time()), frame_id="world")
                moved = msgs.Pose(position=msgs.Point(x=pose.position.x + self.offset, y=pose.position.y), orientation=pose.orientation)
                self._writer.write(msgs.PoseStamped(header=header, pose=moved))
                self.written += 1
            next_write += self.period
            delay = next_write - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_write = time.monotonic()


def parse_summary(stdout: str) -> dict[str, Any]:
    """The node's exit summary (delaytrack.ros.node.ControllerNode.summary)."""
    ticks = re.search(r"ticks: (\d+), missed (\d+), overruns (\d+), failed (\d+)", stdout)
    times = re.search(r"tick time median ([0-9.]+) ms, p99 ([0-9.]+) ms, max ([0-9.]+) ms", stdout)
    poses = re.search(r"(\d+) poses \((\d+) refused\), (\d+) commands, (\d+) safety stops", stdout)
    foreign = re.search(r"(\d+) foreign writer\b", stdout)
    writers = re.search(r"(\d+) foreign writers", stdout)
    if not (ticks and times and poses and writers):
        raise RuntimeError(f"no summary in the node's output: {stdout!r}")
    return {
        "ticks": int(ticks.group(1)),
        "missed_ticks": int(ticks.group(2)),
        "overruns": int(ticks.group(3)),
        "failed_ticks": int(ticks.group(4)),
        "tick_median_ms": float(times.group(1)),
        "tick_p99_ms": float(times.group(2)),
        "tick_max_ms": float(times.group(3)),
        "poses": int(poses.group(1)),
        "poses_refused": int(poses.group(2)),
        "commands": int(poses.group(3)),
        "safety_stops": int(poses.group(4)),
        "foreign_refused": int(foreign.group(1)) if foreign else 0,
        "foreign_writers": int(writers.group(1)),
    }


def soak(duration: float, rate: float, flood_rate: float, domain: int, log: bool, scenario: Path) -> dict[str, Any]:
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{ROOT / 'dds' / 'loopback.xml'}", ROS_DOMAIN_ID=str(domain))
    os.environ.update(CYCLONEDDS_URI=env["CYCLONEDDS_URI"])
    flood = Flood(domain, flood_rate)
    thread = threading.Thread(target=flood.run, daemon=True)
    thread.start()
    robot = subprocess.Popen(
        [*EXE, "sim-robot", "--initial-pose", START, "--duration", str(duration + 60)], env=env, stdout=subprocess.DEVNULL
    )
    rss: list[tuple[float, float, float]] = []  # seconds since the node started, MB, CPU s
    with tempfile.TemporaryDirectory() as tmp:
        try:
            time.sleep(1.0)
            args = ["node", "--scenario", str(scenario), "--rate", str(rate), "--duration", str(duration)]
            if log:
                args += ["--log", str(Path(tmp) / "soak.mcap")]
            began = time.monotonic()
            node = subprocess.Popen([*EXE, *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            out_parts: list[str] = []
            readers = [threading.Thread(target=lambda s=s: out_parts.append(s.read()), daemon=True) for s in (node.stdout, node.stderr)]
            for r in readers:
                r.start()
            while node.poll() is None:
                m, c = rss_mb(node.pid), cpu_s(node.pid)
                if m is not None and c is not None:
                    rss.append((time.monotonic() - began, m, c))
                time.sleep(1.0)
            for r in readers:
                r.join(10)
            log_mb = (Path(tmp) / "soak.mcap").stat().st_size / 1e6 if log else 0.0
        finally:
            flood.stop.set()
            thread.join(5)
            robot.send_signal(signal.SIGINT)
            robot.wait(30)
    stdout = "\n".join(out_parts)
    if node.returncode != 0:
        raise RuntimeError(f"the node exited with status {node.returncode}: {stdout}")
    result = parse_summary(stdout)
    if flood.tracking_since is None:
        raise RuntimeError(f"the node never tracked: {stdout}")
    # Warm: the node tracking and the flood on for 10 % of the run (at least 5 s).
    warm = flood.tracking_since - began + max(5.0, 0.1 * duration)
    after = [m for t, m, _ in rss if t >= warm]
    timed = [(t, c) for t, _, c in rss if t >= warm]
    if len(after) < 2:
        raise RuntimeError(f"too few RSS samples after {warm:g} s: {rss}")
    result.update(
        duration_s=duration,
        rate_hz=rate,
        flood_rate_hz=flood_rate,
        flood_written=flood.written,
        expected_ticks=round(duration * rate),
        rss_warm_s=round(warm, 1),
        rss_warm_mb=round(after[0], 2),
        rss_end_mb=round(after[-1], 2),
        rss_max_mb=round(max(after), 2),
        rss_growth_mb=round(after[-1] - after[0], 2),
        node_cpu_percent=round(100 * (timed[-1][1] - timed[0][1]) / (timed[-1][0] - timed[0][0]), 1),
        log_mb=round(log_mb, 2),
        stops=next((line for line in stdout.splitlines() if line.startswith("safety stops: ")), ""),
        refused=next((line for line in stdout.splitlines() if line.startswith("pose samples refused: ")), ""),
        machine_cpus=os.cpu_count(),
        load_average=os.getloadavg()[0],
    )
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=600.0, metavar="S", help="length of the node's run (default 600)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="the node's control rate (default 100)")
    p.add_argument("--flood-rate", type=float, default=1000.0, metavar="HZ", help="foreign poses per second (default 1000)")
    p.add_argument("--domain", type=int, default=171, help="ROS_DOMAIN_ID of the run (default 171)")
    p.add_argument("--no-log", action="store_true", help="the node writes no MCAP log")
    p.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "turtlebot3.toml", help="the node's scenario (default turtlebot3)")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "soak.json", help="JSON report")
    a = p.parse_args()
    r = soak(a.duration, a.rate, a.flood_rate, a.domain, not a.no_log, a.scenario)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(r, indent=2) + "\n")
    print(f"{r['duration_s']:g} s at {r['rate_hz']:g} Hz, foreign flood at {r['flood_rate_hz']:g} Hz ({r['flood_written']} poses written)")
    print(f"ticks: {r['ticks']} of {r['expected_ticks']}, missed {r['missed_ticks']}, overruns {r['overruns']}, failed {r['failed_ticks']}")
    print(f"tick time: median {r['tick_median_ms']:.3f} ms, p99 {r['tick_p99_ms']:.3f} ms, max {r['tick_max_ms']:.3f} ms")
    rss = f"RSS: {r['rss_warm_mb']:.1f} MB at {r['rss_warm_s']:g} s, {r['rss_end_mb']:.1f} MB at the end"
    print(f"{rss}: growth {r['rss_growth_mb']:+.2f} MB; the node's CPU {r['node_cpu_percent']:.1f} % of one core")
    poses = f"poses: {r['poses']} taken, {r['foreign_refused']} foreign refused unread ({r['foreign_writers']} writer)"
    print(f"{poses}; {r['safety_stops']} stops ({r['stops']})")
    met = r["missed_ticks"] == 0 and abs(r["rss_growth_mb"]) <= 5.0
    load = f"load average {r['load_average']:.1f} on {r['machine_cpus']} CPUs"
    print(f"goal (no missed tick, RSS flat within 5 MB): {'met' if met else 'not met'}; {load}")


if __name__ == "__main__":
    main()
