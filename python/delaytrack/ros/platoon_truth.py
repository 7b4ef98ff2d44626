"""A platoon's errors from the truth: the simulated robots' true poses
(``sim-robot --robot ... --truth FILE.csv``, :mod:`delaytrack.ros.sim_fleet`)
and the followers' logs; nothing the nodes say of themselves but the
reference they acted on (docs/platoon.md, "Deployed against exact").

The exact semantics of follower i of robot f (gap τ, offset d), at the wall
time W: ξd_i(W) = the pose of f at W − τ, offset by d to the left of its
heading, f's true pose read between the truth's rows (:meth:`Truth.pose`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Truth:
    """One robot's true run: wall time (s), pose (m, m, rad, θ continuous)
    and the velocities it moved with over the step before each row."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    v: FloatArray
    omega: FloatArray

    def pose(self, when: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The true pose at wall times ``when`` (inside the run), linear
        between rows: 10 ms apart, that strays from the arc by at most
        κv²Δt²/8 = |ω|vΔt²/8 (1.2 µm on the lemniscate: |ω| ≤ 0.555 rad/s,
        v ≤ 0.167 m/s)."""
        return np.interp(when, self.t, self.x), np.interp(when, self.t, self.y), np.interp(when, self.t, self.theta)


def read_truth(path: str | Path) -> dict[str, Truth]:
    """Every robot's :class:`Truth` in a ``--truth`` CSV, by namespace."""
    rows: dict[str, list[list[float]]] = {}
    with Path(path).open(encoding="utf-8") as f:
        for row in csv.DictReader(f):
            rows.setdefault(row["robot"], []).append([float(row[k]) for k in ("t", "x", "y", "theta", "v", "omega")])
    out = {}
    for name, values in rows.items():
        a = np.array(values)
        out[name] = Truth(a[:, 0], a[:, 1], a[:, 2], np.unwrap(a[:, 3]), a[:, 4], a[:, 5])
    return out


def exact_reference(followed: Truth, when: FloatArray, time_gap: float, offset: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ξd_i at wall times ``when`` (x, y, θ): f's true pose at ``when − τ``
    offset by ``offset`` to the left of its heading (the module's docs)."""
    x, y, th = followed.pose(when - time_gap)
    return x - offset * np.sin(th), y + offset * np.cos(th), th


def follow_references(log: str | Path) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The references a follower's law acted on, from its log
    (``/delaytrack/follow_reference``): wall time each is for (s), x, y, θ."""
    from delaytrack.logs import bag
    from delaytrack.ros import msgs
    from delaytrack.ros.follow import FOLLOW_REFERENCE_TOPIC

    data = bag.read_bag(log, {FOLLOW_REFERENCE_TOPIC})
    rows = [
        (
            m.msg.header.stamp.sec + m.msg.header.stamp.nanosec * 1e-9,
            m.msg.pose.position.x,
            m.msg.pose.position.y,
            msgs.yaw_from_quaternion(m.msg.pose.orientation),
        )
        for m in data.messages
        if m.topic == FOLLOW_REFERENCE_TOPIC
    ]
    a = np.array(rows, dtype=float).reshape(-1, 4)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


@dataclass(frozen=True)
class Errors:
    """RMS and max of a distance over a window, m, and the samples counted."""

    rms: float
    max: float
    count: int

    def __str__(self) -> str:
        return f"RMS {self.rms * 1e3:.3f} mm, max {self.max * 1e3:.3f} mm over {self.count} samples"


def errors(distance: FloatArray) -> Errors:
    if len(distance) == 0:
        return Errors(math.nan, math.nan, 0)
    return Errors(float(np.sqrt(np.mean(distance**2))), float(np.max(distance)), len(distance))


def deployed_against_exact(
    log: str | Path, followed: Truth, time_gap: float, offset: float, since: float, until: float
) -> tuple[Errors, float]:
    """The follower's deployed reference (its log) against the exact one
    (``followed``'s truth) over the references for wall times in
    [``since``, ``until``]: the position errors, and the largest heading
    error (rad)."""
    t, x, y, th = follow_references(log)
    keep = (t >= since) & (t <= until) & (t - time_gap >= followed.t[0]) & (t - time_gap <= followed.t[-1])
    t, x, y, th = t[keep], x[keep], y[keep], th[keep]
    ex, ey, eth = exact_reference(followed, t, time_gap, offset)
    heading = np.abs(np.remainder(th - eth + math.pi, 2 * math.pi) - math.pi)
    return errors(np.hypot(x - ex, y - ey)), float(heading.max()) if len(heading) else math.nan


def tracking_against_exact(follower: Truth, followed: Truth, time_gap: float, offset: float, since: float, until: float) -> Errors:
    """The follower's true position against the exact reference over its
    truth rows in [``since``, ``until``] (wall times, s)."""
    keep = (follower.t >= since) & (follower.t <= until) & (follower.t - time_gap >= followed.t[0])
    t = follower.t[keep]
    ex, ey, _ = exact_reference(followed, t, time_gap, offset)
    return errors(np.hypot(follower.x[keep] - ex, follower.y[keep] - ey))


def spacing(follower: Truth, followed: Truth, since: float, until: float) -> float:
    """The least distance (m) between the two robots' true positions over
    the follower's rows in [``since``, ``until``]."""
    keep = (follower.t >= since) & (follower.t <= until)
    x, y, _ = followed.pose(follower.t[keep])
    return float(np.min(np.hypot(follower.x[keep] - x, follower.y[keep] - y)))
