"""Peak memory of resuming a sweep whose parts directory holds one foreign
part: a small Parquet file of int64 zeros (no sweep metadata) that
decompresses to ``8 × ROWS`` bytes.

    .venv/bin/python bench/foreign_part_rss.py [--rows 200000000] [--module SWEEP.py]

``--module`` loads ``delaytrack.sweep`` from another file (an older
version, e.g. ``git show REV:python/delaytrack/sweep.py > /tmp/old_sweep.py``)
to compare. Each measurement runs in a fresh process and prints the file's
size, the peak resident set size (``ru_maxrss``) of a process that only
imports the package (the baseline) and of one that resumes the sweep
(``sweep._prepare``: the part is checked and set aside), and the time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import importlib.util, json, resource, sys, time  # noqa: E401
from pathlib import Path
import delaytrack.sweep
module, parts_out, resume = sys.argv[1], Path(sys.argv[2]), sys.argv[3] == "1"
if module:
    spec_ = importlib.util.spec_from_file_location("sweep_under_test", module)
    sweep = importlib.util.module_from_spec(spec_)
    sys.modules["sweep_under_test"] = sweep  # (dataclasses look their module up)
    spec_.loader.exec_module(sweep)
else:
    sweep = delaytrack.sweep
import pyarrow.parquet  # imported by both versions before a part is read
spec = sweep.parse_spec({"scenario": "paper", "chunk": 1, "parameters": {"simulation.step": [0.01], "simulation.duration": [3.0]}})
warnings = []
t0 = time.perf_counter()
if resume:
    sweep._prepare(spec, parts_out, warnings.append)
wall = time.perf_counter() - t0
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "wall_s": wall, "warnings": warnings}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int, default=200_000_000, help="rows of the foreign part (default 2e8: 1.6 GB decoded)")
    ap.add_argument("--module", default="", help="a sweep.py to load instead of delaytrack.sweep")
    args = ap.parse_args()

    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from delaytrack import sweep

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "runs.parquet"
        parts = out.with_name(out.name + ".parts")
        parts.mkdir()
        spec = sweep.parse_spec({"scenario": "paper", "chunk": 1, "parameters": {"simulation.step": [0.01], "simulation.duration": [3.0]}})
        sweep._write_marker(spec, parts)
        part = parts / "part-000000.parquet"
        block = pa.table({"x": np.zeros(min(args.rows, 10_000_000), dtype=np.int64)})
        with pq.ParquetWriter(part, block.schema) as w:
            left = args.rows
            while left > 0:
                w.write_table(block.slice(0, min(left, block.num_rows)))
                left -= block.num_rows
        del block
        size = part.stat().st_size
        result = {}
        for name, resume in (("import only", "0"), ("resume", "1")):
            p = subprocess.run([sys.executable, "-c", CHILD, args.module, str(out), resume], capture_output=True, text=True, check=True)
            result[name] = json.loads(p.stdout)
    print(f"foreign part: {args.rows:,} rows of int64 zeros, {size / 1e6:.2f} MB on disk, {8 * args.rows / 1e9:.2f} GB decoded")
    print(f"sweep module: {args.module or 'delaytrack.sweep'}")
    for name, r in result.items():
        print(f"{name:12s} peak RSS {r['peak_rss_mb']:8.1f} MB  {r['wall_s']:.2f} s")
    for w in result["resume"]["warnings"]:
        print(f"  warning: {w}")


if __name__ == "__main__":
    main()
