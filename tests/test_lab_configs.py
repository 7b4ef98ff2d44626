"""The quickstart's Cyclone DDS files (docs/quickstart-turtlebot3.md) are
configurations that discover and track: each, with its interface and
addresses set to this machine's loopback, runs sim-robot and the node in a
network namespace of the test's own (``unshare -n``: only loopback, so the
multicast one multicasts nowhere but there)."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "turtlebot3.toml"


@pytest.mark.parametrize("name", ["lab-peers.xml", "lab-multicast.xml"])
def test_a_quickstart_configuration_discovers_and_tracks(tmp_path: Path, name: str) -> None:
    text = (ROOT / "dds" / name).read_text()
    text = text.replace('name="wlan0"', 'name="lo"')
    text = re.sub(r'address="192\.168\.1\.\d+"', 'address="127.0.0.1"', text)
    config = tmp_path / name
    config.write_text(text)
    exe = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "delaytrack.cli"])
    script = (
        "ip link set lo up && ip link set lo multicast on && "
        f"({exe} sim-robot --initial-pose 0.7,0,1.5707963267948966 --duration 8 >/dev/null 2>&1 &) && sleep 1 && "
        f"{exe} node --scenario {shlex.quote(str(SCENARIO))} --quiet --duration 5"
    )
    env = {**os.environ, "CYCLONEDDS_URI": f"file://{config}", "ROS_DOMAIN_ID": "7"}
    p = subprocess.run(["unshare", "-n", "sh", "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    accepted = re.search(r"(\d+) poses \((\d+) refused\)", p.stdout)
    assert accepted and int(accepted.group(1)) - int(accepted.group(2)) > 200, p.stdout + p.stderr
    assert "0 ticks" not in p.stdout
