"""``delaytrack plot FILE.mcap --out DIR``: the simulator's figures from a
node's flight log (:mod:`delaytrack.ros.log`).

Writes ``xy.png`` (desired against travelled path, cf. Fig. 12),
``tracking_errors.png`` (cf. Fig. 6) and ``commands.png`` (the commands
published, cf. Fig. 8).

A log cut short at its end (the node was killed) is drawn up to its last
whole chunk. A corrupt log is drawn up to the record where reading stopped
(:class:`delaytrack.ros.log.LogCut` carries what was read before it), and
the figures' titles say where it was cut.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from delaytrack.plots import path_figure, plt, save
from delaytrack.ros.log import FlightLogData, read_log


def _column(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([r[key] for r in rows], dtype=float)


def plot_log(log: str | Path | FlightLogData, out: str | Path, cut_at: int | None = None) -> list[Path]:
    """Draws the figures of ``log`` (a file, or what
    :func:`delaytrack.ros.log.read_log` read from one) into ``out``; returns
    their paths. ``cut_at``: the byte offset where a corrupt log stopped
    reading, for the titles.

    Raises :class:`delaytrack.ros.log.LogError` (before writing anything)
    when ``log`` is a file that cannot be read whole (a corrupt record, a
    message without a field, not MCAP at all)."""
    if not isinstance(log, FlightLogData):
        log = read_log(log)
    path, out = log.path, Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    poses = [p for p in log["/pose"] if p["valid"]]
    errors, commands = log["/tracking_error"], log["/cmd_vel"]
    title = f"{path.name}: {len(poses)} poses, {len(commands)} commands"
    if cut_at is not None:
        title += f" (corrupt: read up to byte {cut_at})"
    elif log.cut is not None:
        title += " (cut short: the writer did not close it)"

    ref = np.column_stack([_column(errors, "x_ref"), _column(errors, "y_ref")]) if errors else np.zeros((0, 2))
    measured = np.column_stack([_column(poses, "x"), _column(poses, "y")]) if poses else np.zeros((0, 2))
    fig = path_figure(ref, {"robot (measured)": measured}, title, start=measured[0] if len(measured) else None)
    written.append(save(fig, out / "xy.png"))

    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.4), sharex=True)
    for ax, key, label in zip(axes, ("e1", "e2", "e3"), ("e_s1 [m]", "e_s2 [m]", "e_s3 [rad]"), strict=True):
        if errors:
            ax.plot(_column(errors, "t"), _column(errors, key), "b-", lw=1.0)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"tracking errors (34)\n{title}", fontsize=9)
    written.append(save(fig, out / "tracking_errors.png"))

    fig, axes = plt.subplots(2, 1, figsize=(7.0, 4.8), sharex=True)
    if commands:
        t = _column(commands, "t")
        axes[0].step(t, _column(commands, "v"), "b-", where="post", lw=1.0)
        axes[1].step(t, _column(commands, "omega"), "r-", where="post", lw=1.0)
    axes[0].set_ylabel("v [m/s]")
    axes[1].set_ylabel("ω [rad/s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"commands published\n{title}", fontsize=9)
    written.append(save(fig, out / "commands.png"))
    return written
