"""A 20 s version of bench/soak.py: the node at 100 Hz against sim-robot
while a second writer floods the pose topic at 1 kHz.

The bounds are loose enough for a loaded 2-core machine (ticks missed to
load, not to the node) and tight enough to catch a stall (ticks stop, a
tick takes seconds) or memory that grows with the samples taken: between
the warm-up (the node tracking for 5 s) and the end the flood alone is
about 12,000 samples, so keeping 400 bytes of each would grow the node's
RSS by 5 MB.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from dds_domains import domain_for

ROOT = Path(__file__).resolve().parent.parent


def test_twenty_seconds_under_a_foreign_flood(tmp_path):
    out = tmp_path / "soak.json"
    p = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "soak.py"), "--duration", "20", "--domain", str(domain_for("soak")), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    r = json.loads(out.read_text())
    print(p.stdout)
    # The loop kept going: every period either ticked or was counted missed,
    # and most ticked.
    assert r["ticks"] + r["missed_ticks"] >= 0.95 * r["expected_ticks"], r
    assert r["missed_ticks"] <= 0.2 * r["expected_ticks"], r
    assert r["failed_ticks"] == 0, r
    # No stall: no tick near a second, p99 well within the pose timeout.
    assert r["tick_max_ms"] < 1000.0 and r["tick_p99_ms"] < 100.0, r
    # The node tracked (a command most ticks) and refused the flood unread.
    assert r["commands"] >= 0.7 * r["ticks"], r
    assert r["foreign_writers"] == 1 and r["foreign_refused"] >= 0.5 * r["flood_written"] > 5000, r
    # Flat memory after the warm-up.
    assert abs(r["rss_growth_mb"]) < 5.0, r
