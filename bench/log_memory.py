"""Peak memory and time of ``delaytrack identify``, ``plot`` and ``export``
on hostile rosbag2 MCAP files.

Builds (with ``tests/hostile_logs.py``) the files that once took the log
tools to gigabytes or past a MemoryError:

* ``tiny``: 2×10⁶ small messages (10⁶ Twist on /cmd_vel, 10⁶ PoseStamped
  on /pose), zstd chunks of 50,000;
* ``full``: 5×10⁶ such messages, the default message budget: the largest
  bag read;
* ``many``: 10⁷ such messages (over the default budget of 5×10⁶), no
  summary, so that only the walk can count them;
* ``paths``: three nav_msgs/Path of 10⁶ poses each, one zstd chunk each;
* ``lz4``: one lz4 chunk that says it expands to 1,000 bytes and expands
  to 2 GiB of zeros;

then runs each command on each file in a subprocess and reports its exit
status, wall time and peak RSS (``os.wait4``'s resource usage of that one
child), with the first line it wrote on stderr. Writes
``bench/results/log_memory.json``.

    .venv/bin/python bench/log_memory.py [--dir DIR] [--only tiny,full,many,paths,lz4]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXE = Path(sys.executable).parent / "delaytrack"
LIMIT_MB = 1024
LIMIT_S = 60


def build(name: str, d: Path) -> Path:
    """Builds the file in a process of its own: a child's peak RSS counts
    its parent's at the fork (Linux keeps it across exec), so this one
    stays small."""
    p = d / f"{name}.mcap"
    if not p.exists():
        t0 = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--build", name, str(p)], check=True)
        print(f"built {p.name}: {p.stat().st_size:,} bytes in {time.perf_counter() - t0:.1f} s", flush=True)
    return p


def _build(name: str, p: Path) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    import hostile_logs

    if name == "tiny":
        hostile_logs.many_messages(p, 2_000_000)
    elif name == "full":
        hostile_logs.many_messages(p, 5_000_000)
    elif name == "many":
        hostile_logs.many_messages(p, 10_000_000)
    elif name == "paths":
        hostile_logs.huge_paths(p, 3, 1_000_000)
    elif name == "lz4":
        hostile_logs.lying_lz4(p, 1000, 2 << 30)
    else:
        raise SystemExit(f"no file {name!r}")


def measure(cmd: list[str]) -> dict[str, object]:
    """Exit status, wall time (s), peak RSS (MB) and first stderr line of one run."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        lines = err.read().decode("utf-8", "replace").splitlines()
    return {
        "rc": p.returncode,
        "wall_s": round(wall, 2),
        "peak_rss_mb": round(usage.ru_maxrss / 1024, 1),
        "stderr": lines[0][:200] if lines else "",
        "stderr_lines": len(lines),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, help="where to build the files (default: a temporary directory)")
    ap.add_argument("--only", default="tiny,full,many,paths,lz4", help="comma-separated files to run")
    ap.add_argument("--build", nargs=2, metavar=("NAME", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.build:
        _build(args.build[0], Path(args.build[1]))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        d = args.dir or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        rows = []
        for name in args.only.split(","):
            log = build(name, d)
            for command in ("identify", "plot", "export"):
                out = d / f"out-{name}-{command}"
                cmd = [str(EXE), command, str(log)] + (["--out", str(out), "--force"] if command == "export" else [])
                if command == "plot":
                    cmd += ["--out", str(out)]
                r = measure(cmd)
                r.update(file=name, command=command, size=log.stat().st_size)
                ok = float(r["peak_rss_mb"]) < LIMIT_MB and float(r["wall_s"]) < LIMIT_S  # type: ignore[arg-type]
                r["within_limits"] = ok
                rows.append(r)
                print(
                    f"{name:6} {command:9} rc {r['rc']}  {r['wall_s']:7.2f} s  {r['peak_rss_mb']:7.1f} MB  "
                    f"{'ok' if ok else 'OVER'}  {r['stderr']}",
                    flush=True,
                )
    results = ROOT / "bench" / "results"
    results.mkdir(exist_ok=True)
    (results / "log_memory.json").write_text(json.dumps({"limit_mb": LIMIT_MB, "limit_s": LIMIT_S, "runs": rows}, indent=1) + "\n")
    return 0 if all(r["within_limits"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
