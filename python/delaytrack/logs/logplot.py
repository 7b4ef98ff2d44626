"""``delaytrack plot LOG --out DIR``: the simulator's figures from a run's
log (:func:`delaytrack.logs.logdata.load_run`: the node's rosbag2 MCAP, any
other rosbag2 MCAP with a pose and a command topic, an old JSON flight log).

Writes ``xy.png`` (desired against travelled path, cf. Fig. 12),
``tracking_errors.png`` (the errors e1, e2, e3 of eq. (34), cf. Fig. 6)
and ``commands.png`` (the commands published, cf. Fig. 8; stops shaded
when the log says why each command went out).

The node's logs hold their reference and tracking error. For another bag
the desired path and the errors come from a scenario (``--scenario``): its
reference from t = 0 at the first command (when the node would have
started it), the errors (34) of each pose against it; without one, the
path figure shows the travelled path alone and the error figure is empty.

A log cut short at its end (the writer was killed) is drawn up to its last
whole chunk. A corrupt log is drawn up to the record where reading stopped
(:class:`delaytrack.logs.logdata.RunCorrupt` carries what was read), and
the figures' titles say where it was cut.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from delaytrack.logs.logdata import Run, load_run
from delaytrack.plots import path_figure, plt, save
from delaytrack.scenario import Scenario

MAX_DRAWN = 100_000
"""The most points a curve of the figures is drawn with (a figure is
700 pixels wide): longer ones are thinned first (:func:`thin_path`,
:func:`envelope`), so a run of millions of samples draws in the memory of
a short one."""


def thin_path(xy: np.ndarray, limit: int = MAX_DRAWN) -> np.ndarray:
    """An (N, 2) path with at most ``limit`` (+ 1) of its points: every k-th,
    and the last."""
    if len(xy) <= limit:
        return xy
    k = -(-len(xy) // limit)
    return np.concatenate([xy[::k], xy[-1:]])


def envelope(t: np.ndarray, y: np.ndarray, limit: int = MAX_DRAWN) -> tuple[np.ndarray, np.ndarray]:
    """A time series drawn with at most ``limit`` points: split into
    ``limit // 2`` runs of equal length, each drawn as its lowest and its
    highest value at its first time (the curve's envelope at the figure's
    resolution: no spike lost)."""
    if len(t) <= limit:
        return t, y
    starts = np.arange(0, len(t), -(-len(t) // (limit // 2)))
    lo, hi = np.minimum.reduceat(y, starts), np.maximum.reduceat(y, starts)
    return np.repeat(t[starts], 2), np.column_stack([lo, hi]).ravel()


def scenario_errors(run: Run, scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scenario's reference and the tracking errors (34) of the run's
    accepted poses against it, the reference timed from the first command
    (from the first pose when there is none): (pose times on that clock
    (s), reference (n, 3): x, y, θ, errors (n, 3): e1, e2, e3)."""
    from delaytrack import Tracker

    ok = run.pose_valid
    t0 = float(run.cmd_t[0]) if len(run.cmd_t) else run.t0
    t = run.pose_t[ok] - t0
    keep = t >= 0.0
    t = t[keep]
    poses = np.column_stack([run.x[ok], run.y[ok], run.theta[ok]])[keep]
    tracker = Tracker(scenario, 0.02, timeout=0.5)
    ref = np.array([tracker.reference(float(s)) for s in t], dtype=float).reshape(-1, 3)
    err = np.array([tracker.tracking_error(float(s), (float(p[0]), float(p[1]), float(p[2]))) for s, p in zip(t, poses, strict=True)])
    return t, ref, err.reshape(-1, 3)


def plot_log(
    log: str | Path | Run,
    out: str | Path,
    cut_at: int | None = None,
    scenario: Scenario | None = None,
) -> list[Path]:
    """Draws the figures of ``log`` (a file, or what
    :func:`delaytrack.logs.logdata.load_run` read from one) into ``out``;
    returns their paths. ``cut_at``: the byte offset where a corrupt log
    stopped reading, for the titles; ``scenario``: the reference of a bag
    without the node's own (see the module's docstring).

    Raises :class:`delaytrack.logs.logdata.RunError` (before writing
    anything) when ``log`` is a file that cannot be read whole."""
    run = log if isinstance(log, Run) else load_run(log)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ok = run.pose_valid
    measured = np.column_stack([run.x[ok], run.y[ok]])
    title = f"{run.path.name}: {len(measured)} poses ({run.pose_topic or 'none'}), {len(run.cmd_t)} commands ({run.cmd_topic or 'none'})"
    if cut_at is not None:
        title += f"\n(corrupt: read up to byte {cut_at})"
    elif run.cut is not None:
        title += "\n(cut short: the writer did not close it)"
    t0 = run.t0

    # The reference and errors: the node's own, else the scenario's.
    err_t, err = run.error_t - t0, run.error
    ref_xy = np.column_stack([run.reference.x, run.reference.y])
    source = "logged by the node"
    if scenario is not None and (run.kind == "bag" or not len(run.error_t)):
        t_ref, ref, err = scenario_errors(run, scenario)
        start = float(run.cmd_t[0]) if len(run.cmd_t) else t0
        err_t = t_ref + start - t0
        ref_xy = ref[:, :2]
        source = f"against scenario {scenario.name!r}"
    elif not len(run.error_t):
        source = "none in the log: give --scenario"

    paths = {"robot (measured)": thin_path(measured)}
    if len(run.predicted):
        paths["predicted (t + h)"] = thin_path(np.column_stack([run.predicted.x, run.predicted.y]))
    fig = path_figure(thin_path(ref_xy), paths, title, start=measured[0] if len(measured) else None)
    written = [save(fig, out / "xy.png")]

    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.4), sharex=True)
    for k, (ax, label) in enumerate(zip(axes, ("e_s1 [m]", "e_s2 [m]", "e_s3 [rad]"), strict=True)):
        if len(err_t):
            ax.plot(*envelope(err_t, err[:, k]), "b-", lw=1.0)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"tracking errors (34), {source}\n{title}", fontsize=9)
    written.append(save(fig, out / "tracking_errors.png"))

    fig, axes = plt.subplots(2, 1, figsize=(7.0, 4.8), sharex=True)
    if len(run.cmd_t):
        t = run.cmd_t - t0
        axes[0].step(*envelope(t, run.v), "b-", where="post", lw=1.0)
        axes[1].step(*envelope(t, run.omega), "r-", where="post", lw=1.0)
        if run.reason is not None:
            # A safety stop is any reason but tracking, the wait for the first pose and the shutdown's zero.
            stopped = np.array([r not in ("track", "waiting for the first pose", "shutdown") for r in run.reason], dtype=bool)
            if len(t) > MAX_DRAWN:  # a run is shaded where any of its commands was a stop
                starts = np.arange(0, len(t), -(-len(t) // MAX_DRAWN))
                t, stopped = t[starts], np.logical_or.reduceat(stopped, starts)
            for ax in axes:
                lo, hi = ax.get_ylim()
                ax.fill_between(t, lo, hi, where=stopped, step="post", color="0.85", lw=0, label="safety stop")
                ax.set_ylim(lo, hi)
            if stopped.any():
                axes[0].legend(loc="best", fontsize=8)
    axes[0].set_ylabel("v [m/s]")
    axes[1].set_ylabel("ω [rad/s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"commands published\n{title}", fontsize=9)
    written.append(save(fig, out / "commands.png"))
    return written
