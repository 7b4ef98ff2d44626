"""A sampled column against its exact semantics (docs/platoon.md, "Sampled
platoons").

The docs' column (scenarios/platoon-column.toml: a leader and four
followers, delays 0.12, 0.2, 0.1, 0.2 and 0.15 s, each 3 s behind the robot
ahead), 40 s, with the Waffle Pi's speed limits, run three ways: on the
continuous loop (the exact semantics), sampled at 100 Hz with exact poses,
and sampled with motion capture's imperfections (1 mm and 5 mrad of noise,
10 ms of latency, 10 % of poses lost, on every robot). Printed, per
follower: its RMS error to its exact reference over the last 10 s, its
least spacing, and (sampled) its deployed reference against the exact one
after 10 s; drawn: each follower's error over time, and its deployed
reference's distance from the exact one.

    .venv/bin/python bench/platoon_sampled.py      # writes docs/platoon_sampled.png
"""

from __future__ import annotations

import argparse
import copy
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np

from delaytrack.platoon import Platoon, PlatoonResult, simulate_platoon
from delaytrack.simulate import FeasibilityWarning

ROOT = Path(__file__).resolve().parent.parent
COLUMN = ROOT / "scenarios" / "platoon-column.toml"


def documents(duration: float) -> dict[str, dict]:
    doc = tomllib.loads(COLUMN.read_text())
    doc["simulation"]["duration"] = duration
    doc["robot"].update(max_linear_speed=0.26, max_angular_speed=1.82)
    sampled = copy.deepcopy(doc)
    sampled["simulation"].update(mode="sampled", control_period=0.01)
    noisy = copy.deepcopy(sampled)
    noisy["noise"] = {"position": 0.001, "heading": 0.005, "seed": 3}
    noisy["delay"]["jitter"] = 0.01
    noisy["plant"] = {"drop_rate": 0.1, "drop_seed": 4}
    return {"continuous (exact)": doc, "sampled, exact poses": sampled, "sampled, noisy poses": noisy}


def deployed_gap(run: PlatoonResult, name: str) -> np.ndarray:
    """The follower's reference as it built it, against the exact one, m."""
    assert run.deployed is not None
    d, e = run.deployed[name], run.runs[name].reference
    return np.asarray(np.hypot(d[:, 0] - e[:, 0], d[:, 1] - e[:, 1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=40.0)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "platoon_sampled.png")
    args = parser.parse_args()
    runs: dict[str, PlatoonResult] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FeasibilityWarning)
        for label, doc in documents(args.duration).items():
            start = time.perf_counter()
            runs[label] = simulate_platoon(Platoon(doc))
            print(f"{label}: {time.perf_counter() - start:.1f} s")
    print("| follower | " + " | ".join(runs) + " | deployed against exact, RMS / max (exact poses; noisy) |")
    print("|---|" + "---|" * (len(runs) + 1))
    names = [m.name for m in next(iter(runs.values())).metrics()]
    for i, name in enumerate(names):
        cells = []
        for run in runs.values():
            m = run.metrics()[i]
            cells.append(f"{m.rms_error * 1e3:.2f} mm, {m.min_spacing:.3f} m")
        gaps = []
        for run in list(runs.values())[1:]:
            g = deployed_gap(run, name)[run.t >= 10.0]
            gaps.append(f"{np.sqrt(np.mean(g**2)) * 1e3:.3f} / {g.max() * 1e3:.3f} mm")
        print(f"| {name} | " + " | ".join(cells) + " | " + "; ".join(gaps) + " |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    styles = {"continuous (exact)": "-", "sampled, exact poses": "--", "sampled, noisy poses": ":"}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for label, run in runs.items():
        for i, name in enumerate(names):
            e = run.runs[name].position_error()
            shown = label == "continuous (exact)" or i == 0
            axes[0].semilogy(run.t, np.maximum(e, 1e-6), styles[label], color=colors[i], lw=1, label=f"{name}, {label}" if shown else None)
            if run.deployed is not None:
                held = run.t >= 0.5  # before its first reference a follower holds the file's, unused
                gap = np.maximum(deployed_gap(run, name)[held], 1e-9)
                axes[1].semilogy(run.t[held], gap, styles[label], color=colors[i], lw=1)
    axes[0].set_ylabel("error to the exact reference (m)")
    axes[0].legend(fontsize=7, ncol=2)
    axes[1].set_ylabel("deployed reference − exact (m)")
    axes[1].set_xlabel("t (s)")
    axes[0].set_title("A sampled column against its exact semantics (colours: followers; dashed: exact poses; dotted: noisy)", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
