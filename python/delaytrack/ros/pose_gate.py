"""Screening the node's pose samples: one source, plausible values, stamps
the node can believe (:class:`PoseGate`).

A pose is what the tracker acts on; a wrong one steers the robot. The gate
sits between the DDS reader and the tracker and lets a sample through only
when its writer is the locked source, its values are finite, its quaternion
is a rotation, it lies inside the workspace, its stamp is neither ahead of
the node's clock nor behind the last accepted one, and it implies a speed
the robot can have. A source whose clock steps back, or whose stamps come
to lag the node's clock by more than the pose timeout, is followed again
after :data:`RESYNC_SAMPLES` consistent samples, its stamps corrected.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

#: Consecutive consistent samples after which a pose source whose clock
#: stepped back (or whose stamps lag) is followed again.
RESYNC_SAMPLES = 10
#: How far (s) the source's clock may drift against the node's within those
#: samples for them to count as consistent (latency jitter, not a new step).
RESYNC_TOLERANCE = 0.1
#: The speed check allows this much more distance (m): measurement noise
#: and stamp jitter between samples close in time.
POSITION_TOLERANCE = 0.01
#: A quaternion whose norm is off 1 by more than this is refused.
QUATERNION_TOLERANCE = 0.01
#: The gate locks onto a writer once it has been the only one sending
#: poses for this long, s.
LOCK_WINDOW = 0.5
#: Foreign writers named one by one in the log; after that, only counted.
FOREIGN_NAMED = 64


@dataclass(frozen=True)
class Screened:
    """A pose the :class:`PoseGate` let through."""

    #: The source's stamp, corrected for a step of its clock (s, wall clock).
    stamp: float
    x: float
    y: float
    theta: float
    #: How long before its receipt the pose was taken, ≥ 0 (s): a stamp
    #: ahead of the node's clock (within the skew allowed) counts as age 0.
    age: float


class PoseGate:
    """Screens pose samples before they reach the tracker.

    One pose source (``any_source`` off): the first writer that has been
    the only one sending for :data:`LOCK_WINDOW` (two writers at the start,
    and the gate trusts neither: it refuses both until one has been alone
    that long; ``source`` names one to trust from the start); from then on
    samples of every other writer are refused unread and each new one is
    named once in :attr:`events`. Before the lock every sample is refused.
    A sample of the source is refused

    - if a value is not finite, the quaternion's norm is off 1 by more than
      :data:`QUATERNION_TOLERANCE` (an all-zero quaternion has no yaw), or the
      position is further than ``workspace`` (m) from the origin;
    - if it is stamped more than ``max_clock_skew`` (s) ahead of the node's
      wall clock: such a stamp never becomes the last one, so a forged or
      far-future stamp cannot lock out the poses after it;
    - if it is stamped before the last accepted one. When
      :data:`RESYNC_SAMPLES` such samples come in a row, in order and each
      as far behind the node's clock as the first (within
      :data:`RESYNC_TOLERANCE`), the source's clock stepped back: the gate
      corrects its stamps by the step from then on (an event says so) and
      accepts the last of them;
    - if it is stamped more than ``max_age`` (s, the chain's horizon H:
      the tracker uses no older pose) behind the node's wall clock, once the
      source has sent a pose younger than that (a source whose poses were
      never fresh is left to the tracker's own rule, ``too_old``). When
      :data:`RESYNC_SAMPLES` such samples come in a row, in order and each
      as far behind as the first (within :data:`RESYNC_TOLERANCE`), while
      they keep arriving, it is the source's clock that lags (or its stamps
      that lie): the gate corrects its stamps to the smallest lag it has
      seen from the source (an event says so) and accepts the last of them;
    - if it implies a speed above ``max_pose_speed`` (m/s) from the last
      accepted pose: its distance from it, less :data:`POSITION_TOLERANCE`,
      over the difference of their stamps (not while :attr:`check_speed` is
      off: the node turns it off while it waits for a frozen stream to
      move, whose first fresh pose may be far from the last frozen one).

    A refused sample changes nothing but :attr:`refused` (counts by reason)
    and :attr:`reason` (the last refusal's message). Times are seconds, the
    wall clock (``time.time()``) as the stamps are.
    """

    NON_FINITE = "non-finite"
    QUATERNION = "quaternion norm"
    WORKSPACE = "outside the workspace"
    AHEAD = "stamped ahead of the node's clock"
    OLDER = "stamped before the last accepted pose"
    STALE = "stamped older than the chain's horizon"
    SPEED = "implied speed"
    FOREIGN = "foreign writer"
    SEVERAL = "several writers"
    CHOOSING = "choosing the source"

    def __init__(
        self,
        max_clock_skew: float = 0.5,
        workspace: float = 100.0,
        max_pose_speed: float = 5.0,
        any_source: bool = False,
        source: int | None = None,
        max_age: float = math.inf,
    ):
        self.max_clock_skew = max_clock_skew
        self.workspace = workspace
        self.max_pose_speed = max_pose_speed
        self.any_source = any_source
        self.max_age = max_age
        #: Whether the speed check applies (see the class's docs).
        self.check_speed = True
        self.refused: collections.Counter[str] = collections.Counter()
        self.accepted = 0
        self.resyncs = 0
        #: Messages for the log and stderr (source locked, foreign writers, resyncs); the node drains it.
        self.events: list[str] = []
        #: The last refusal: its message and its kind (one of the class's names).
        self.reason = ""
        self.kind = ""
        self.source = source
        self._foreign: set[int] = set()
        self._seen: dict[int, float] = {}  # writer → wall clock of its last sample, before the lock
        self._alone_since: tuple[int, float] | None = None  # the writer alone since (wall clock)
        self._several_named = False
        self._correction = 0.0
        self._last: tuple[float, float, float] | None = None  # corrected stamp, x, y
        self._last_lag = 0.0  # its receipt less its stamp
        self._behind: list[tuple[float, float]] = []  # (stamp, wall − stamp) of consecutive samples stamped before the last
        self._stale: list[tuple[float, float]] = []  # (stamp, wall − stamp) of consecutive samples older than max_age
        self._min_lag = math.inf  # the smallest receipt less stamp of an accepted sample

    def is_foreign(self, source: int | None) -> bool:
        """Whether a sample of writer ``source`` is refused unread (counted)."""
        if self.any_source or self.source is None or source is None or source == self.source:
            return False
        self.refused[self.FOREIGN] += 1
        if source not in self._foreign and len(self._foreign) < FOREIGN_NAMED:
            self._foreign.add(source)
            self.events.append(f"pose refused: foreign writer {source:#018x} (the source is {self.source:#018x})")
            if len(self._foreign) == FOREIGN_NAMED:
                self.events.append(f"{FOREIGN_NAMED} foreign pose writers named; further ones are only counted")
        self.reason = self.kind = self.FOREIGN
        return True

    @property
    def foreign_writers(self) -> int:
        return len(self._foreign)

    def _refuse(self, kind: str, detail: str) -> None:
        self.refused[kind] += 1
        self.kind = kind
        self.reason = f"pose refused: {kind} ({detail})"

    def screen(
        self, stamp: float, x: float, y: float, q: tuple[float, float, float, float], wall: float, source: int | None = None
    ) -> Screened | None:
        """The sample stamped ``stamp`` at position (``x``, ``y``) (m) with
        orientation ``q`` (x, y, z, w), received at ``wall``, from writer
        ``source``; None when refused (:attr:`reason` says why)."""
        if self.is_foreign(source):
            return None
        if self.source is None and not self.any_source and source is not None and not self._lock(source, wall):
            return None
        if not all(math.isfinite(c) for c in (stamp, x, y, *q)):
            self._refuse(self.NON_FINITE, f"stamp {stamp!r}, x {x!r}, y {y!r}, q {q!r}")
            return None
        norm = math.sqrt(sum(c * c for c in q))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            self._refuse(self.QUATERNION, f"|q| = {norm:.6g}")
            return None
        if math.hypot(x, y) > self.workspace:
            self._refuse(self.WORKSPACE, f"{math.hypot(x, y):.6g} m from the origin, radius {self.workspace:g} m")
            return None
        stamp += self._correction
        if stamp - wall > self.max_clock_skew:
            self._refuse(self.AHEAD, f"by {stamp - wall:.6g} s, skew allowed {self.max_clock_skew:g} s")
            return None
        theta = math.atan2(2.0 * (q[3] * q[2] + q[0] * q[1]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
        if self._last is not None and stamp < self._last[0]:
            return self._behind_last(stamp, x, y, theta, wall)
        self._behind.clear()
        if wall - stamp > self.max_age and self._min_lag <= self.max_age:
            return self._lagging(stamp, x, y, theta, wall)
        self._stale.clear()
        if self._last is not None and self.check_speed:
            dt, dist = stamp - self._last[0], math.hypot(x - self._last[1], y - self._last[2])
            if dist > self.max_pose_speed * max(dt, 0.0) + POSITION_TOLERANCE:
                speed = f"{dist / dt:.6g} m/s" if dt > 0 else f"{dist:.6g} m at the same stamp"
                self._refuse(self.SPEED, f"{speed} from the last accepted pose, limit {self.max_pose_speed:g} m/s")
                return None
        return self._accept(stamp, x, y, theta, wall)

    def _lock(self, source: int, wall: float) -> bool:
        """Before the lock: whether writer ``source`` has been the only one
        sending for :data:`LOCK_WINDOW` at ``wall`` (it becomes the source)."""
        self._seen = {w: seen for w, seen in self._seen.items() if wall - seen <= LOCK_WINDOW}
        if len(self._seen) < FOREIGN_NAMED or source in self._seen:
            self._seen[source] = wall
        if len(self._seen) > 1:
            self._alone_since = None
            self._refuse(self.SEVERAL, f"{len(self._seen)} writers within {LOCK_WINDOW:g} s; none is trusted, --any-pose-source takes all")
            if not self._several_named:
                self._several_named = True
                self.events.append(f"{self.reason}: waiting until one writer is left")
            return False
        if self._alone_since is None or self._alone_since[0] != source:
            self._alone_since = (source, wall)
        if wall - self._alone_since[1] < LOCK_WINDOW:
            self._refuse(self.CHOOSING, f"writer {source:#018x} alone for {wall - self._alone_since[1]:.3f} s of {LOCK_WINDOW:g} s")
            return False
        self.source = source
        self.events.append(f"pose source: writer {source:#018x}, alone for {LOCK_WINDOW:g} s")
        return True

    def _accept(self, stamp: float, x: float, y: float, theta: float, wall: float) -> Screened:
        self.accepted += 1
        self._last = (stamp, x, y)
        self._last_lag = wall - stamp
        self._min_lag = min(self._min_lag, max(0.0, wall - stamp))
        return Screened(stamp, x, y, theta, max(0.0, wall - stamp))

    @staticmethod
    def _run_complete(run: list[tuple[float, float]], stamp: float, lag: float) -> bool:
        """Adds the sample (``stamp``, ``lag`` = receipt less stamp) to
        ``run``, which it restarts unless the sample is after the run's last
        and as far behind the node's clock as its first (within
        :data:`RESYNC_TOLERANCE`); whether the run now has
        :data:`RESYNC_SAMPLES` samples."""
        if run and not (stamp > run[-1][0] and abs(lag - run[0][1]) <= RESYNC_TOLERANCE):
            run.clear()
        run.append((stamp, lag))
        return len(run) >= RESYNC_SAMPLES

    def _resync(self, run: list[tuple[float, float]], delta: float, what: str) -> float:
        """The source's stamps corrected by ``delta`` more (s) from now on; the
        run cleared, counted and said (``what``, then the correction)."""
        self._correction += delta
        run.clear()
        self.resyncs += 1
        self.events.append(
            f"{what}: resynchronised after {RESYNC_SAMPLES} consistent samples, its stamps corrected by {self._correction:+.6g} s"
        )
        return delta

    def _behind_last(self, stamp: float, x: float, y: float, theta: float, wall: float) -> Screened | None:
        """A sample stamped before the last accepted one: refused, unless it
        completes a run that shows the source's clock stepped back."""
        assert self._last is not None
        lag = wall - stamp
        if not self._run_complete(self._behind, stamp, lag):
            self._refuse(self.OLDER, f"{self._last[0] - stamp:.6g} s before it")
            return None
        # From now on the source's stamps read as the node's clock, less the
        # smallest lag of the run (the pose's transport delay).
        delta = min(lag for _, lag in self._behind)
        self._resync(self._behind, delta, f"pose source clock stepped back {delta - self._last_lag:.6g} s")
        return self._accept(stamp + delta, x, y, theta, wall)

    def _lagging(self, stamp: float, x: float, y: float, theta: float, wall: float) -> Screened | None:
        """A sample stamped more than ``max_age`` behind the node's clock:
        refused, unless it completes a run that shows the source's clock
        lags (it is then corrected to the smallest lag seen)."""
        lag = wall - stamp
        if not self._run_complete(self._stale, stamp, lag):
            self._refuse(self.STALE, f"{lag:.6g} s old by its stamp, the chain's horizon is {self.max_age:g} s")
            return None
        delta = min(lag for _, lag in self._stale) - self._min_lag
        horizon = f"more than the chain's horizon of {self.max_age:g} s"
        self._resync(self._stale, delta, f"pose stamps lag the node's clock by {lag:.6g} s, {horizon}, while poses keep arriving")
        return self._accept(stamp + delta, x, y, theta, wall)
