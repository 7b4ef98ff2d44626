"""Do the poses move as the commands say the robot should?

A pose stream can freeze (a motion-capture PC that hangs, a replayed or
forged sample with fresh stamps) while the robot drives on under commands
computed from it, blind. A robot can also not obey (its wheels off, another
publisher on ``cmd_vel``). Both look the same from the node: the commands
that acted on the robot over the last :data:`WINDOW` seconds, those published
from ``WINDOW + h`` to ``h`` ago (h the loop's delay, (3)), should have moved
it by a path length ``L = ∫|v| dt`` or turned it by ``A = ∫|ω| dt``, and the
poses received over the same window moved it by much less.

:meth:`MotionCheck.frozen` says so when the commands' motion is at least
:data:`MIN_DISTANCE` or :data:`MIN_ANGLE` and the poses' displacement is
below :data:`RATIO` of each of them that is (a kinematic robot, or a
Waffle Pi with its acceleration limits, moves at least half of it). The node
then stops with the reason ``poses do not move`` (:data:`REASON`) and waits
for a pose that moved (:meth:`MotionCheck.moved_from`).
"""

from __future__ import annotations

import collections
import math

#: The window over which commands and poses are compared, s.
WINDOW = 0.6
#: The least path length (m) and turn (rad) of the commands for the check to judge.
MIN_DISTANCE, MIN_ANGLE = 0.03, 0.1
#: The poses must show at least this share of the commands' motion.
RATIO = 0.25
#: The stop reason.
REASON = "poses do not move"
#: A pose this far (m) or this much turned (rad) from the frozen one has moved.
MOVED_DISTANCE, MOVED_ANGLE = 0.5 * MIN_DISTANCE, 0.5 * MIN_ANGLE


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


class MotionCheck:
    """The commands published and the poses accepted, over the last few
    seconds (monotonic clock, s; m, rad; m/s, rad/s)."""

    def __init__(self, delay: float, window: float = WINDOW):
        self.delay = delay
        self.window = window
        self._commands: collections.deque[tuple[float, float, float]] = collections.deque()
        self._poses: collections.deque[tuple[float, float, float, float]] = collections.deque()

    def command(self, t: float, v: float, omega: float) -> None:
        """A command published at ``t``."""
        self._commands.append((t, v, omega))
        self._trim(t)

    def pose(self, t: float, x: float, y: float, theta: float) -> None:
        """A pose accepted at ``t`` (its receipt)."""
        self._poses.append((t, x, y, theta))
        self._trim(t)

    def clear(self) -> None:
        self._commands.clear()
        self._poses.clear()

    def _trim(self, now: float) -> None:
        keep = now - 2.0 * (self.window + self.delay) - 1.0
        while len(self._commands) > 1 and self._commands[1][0] < keep:
            self._commands.popleft()
        while len(self._poses) > 1 and self._poses[1][0] < keep:
            self._poses.popleft()

    def expected(self, now: float) -> tuple[float, float]:
        """The path length (m) and turn (rad) the commands acting over
        ``[now - window, now]`` ask for (each held until the next)."""
        lo, hi = now - self.window - self.delay, now - self.delay
        length = turn = 0.0
        commands = list(self._commands)
        for k, (t, v, w) in enumerate(commands):
            end = commands[k + 1][0] if k + 1 < len(commands) else hi
            a, b = max(t, lo), min(end, hi)
            if b > a:
                length += abs(v) * (b - a)
                turn += abs(w) * (b - a)
        return length, turn

    def frozen(self, now: float) -> str | None:
        """The stop reason when the poses did not move as the commands ask, or None."""
        if not self._commands or self._commands[0][0] > now - self.window - self.delay:
            return None  # not yet a whole window of commands
        length, turn = self.expected(now)
        if length < MIN_DISTANCE and turn < MIN_ANGLE:
            return None
        then = [p for p in self._poses if p[0] <= now - self.window]
        if not then or not self._poses:
            return None
        _, x0, y0, th0 = then[-1]
        _, x1, y1, th1 = self._poses[-1]
        moved, turned = math.hypot(x1 - x0, y1 - y0), abs(_wrap(th1 - th0))
        still = (length < MIN_DISTANCE or moved < RATIO * length) and (turn < MIN_ANGLE or turned < RATIO * turn)
        if not still:
            return None
        return (
            f"{REASON} (the commands of the last {self.window:g} s ask for {length * 1e3:.0f} mm and {turn:.2f} rad; "
            f"the poses moved {moved * 1e3:.1f} mm and {turned:.3f} rad)"
        )

    @staticmethod
    def moved_from(frozen: tuple[float, float, float], pose: tuple[float, float, float]) -> bool:
        """Whether ``pose`` has moved from the ``frozen`` one (x, y, θ)."""
        return math.hypot(pose[0] - frozen[0], pose[1] - frozen[1]) > MOVED_DISTANCE or abs(_wrap(pose[2] - frozen[2])) > MOVED_ANGLE
