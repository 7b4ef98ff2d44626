"""The node's console: lines written off the control thread, never waiting.

A control tick must not wait for a terminal, a pipe that nobody drains or a
slow log collector. :class:`Console` puts each line into a bounded queue that
a writer thread drains onto the file descriptor; when the queue is full the
line is dropped and counted (:attr:`Console.dropped`), and the count is
written as soon as there is room again. Lines of the same kind are rate
limited (:meth:`Console.limited`): one a second per kind, the next one saying
how many were held back. Text that came from the network (a frame id, a
writer's name) goes through :func:`clip` first, so no message can carry more
than :data:`MAX_FOREIGN` of its characters or a control character.
"""

from __future__ import annotations

import os
import queue
import sys
import threading
import time
from typing import IO

#: Lines the queue holds before new ones are dropped.
CAPACITY = 256
#: Characters of text from the network kept in a message.
MAX_FOREIGN = 80
#: Seconds between two lines of one kind (:meth:`Console.limited`).
LIMIT_PERIOD = 1.0
#: Kinds of rate-limited lines remembered (a flood of new kinds is counted as one).
MAX_KINDS = 64


def clip(text: object, limit: int = MAX_FOREIGN) -> str:
    """``text`` as at most ``limit`` characters, control characters escaped,
    quoted; an ellipsis and the full length when cut."""
    s = str(text)
    cut = s[:limit]
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in cut)[: limit * 4]
    if len(s) > limit:
        return f"'{shown}…' ({len(s)} characters)"
    return f"'{shown}'"


class Console:
    """Lines for a stream (stderr by default), written by a thread of their own.

    ``prefix`` begins every line. :meth:`say` never blocks: a full queue
    drops the line and counts it. :meth:`close` waits at most ``timeout``
    seconds for the queue to drain (a stream nobody reads never ends it).
    """

    def __init__(self, prefix: str = "", stream: IO[str] | None = None, capacity: int = CAPACITY):
        self.prefix = prefix
        self._stream = stream or sys.stderr
        try:
            self._fd: int | None = self._stream.fileno()
        except (OSError, ValueError, AttributeError):
            self._fd = None  # a stream in memory (a test's): written as text
        #: On a terminal a status line is redrawn in place; elsewhere it is a line of its own.
        self.tty = self._fd is not None and os.isatty(self._fd)
        self._queue: queue.Queue[tuple[str, bool] | None] = queue.Queue(maxsize=capacity)
        #: Lines dropped because the queue was full.
        self.dropped = 0
        self._dropped_said = 0
        #: Lines held back by the rate limit, in all.
        self.held_back = 0
        self._closing = threading.Event()
        self._kinds: dict[str, tuple[float, int]] = {}  # kind -> (when its last line went out, lines held since)
        self._thread = threading.Thread(target=self._drain, name="delaytrack-console", daemon=True)
        self._thread.start()

    def say(self, line: str) -> None:
        """Queues ``line`` (without its newline); drops it when the queue is full."""
        if self.dropped > self._dropped_said and self._offer(f"{self.dropped - self._dropped_said} console lines dropped (stderr full)"):
            self._dropped_said = self.dropped
        if not self._offer(line):
            self.dropped += 1

    def status(self, line: str) -> None:
        """The status line: redrawn in place on a terminal (the next line
        said replaces it), a line of its own elsewhere; dropped when full."""
        if not self._offer(line, status=True):
            self.dropped += 1

    def limited(self, kind: str, line: str, now: float | None = None) -> bool:
        """Queues ``line`` unless a line of ``kind`` went out less than
        :data:`LIMIT_PERIOD` ago (then it is counted, and the next line of
        that kind says how many were held back); whether it was queued."""
        now = time.monotonic() if now is None else now
        if kind not in self._kinds and len(self._kinds) >= MAX_KINDS:
            kind = "(other kinds)"
        last, held = self._kinds.get(kind, (-float("inf"), 0))
        if now - last < LIMIT_PERIOD:
            self._kinds[kind] = (last, held + 1)
            self.held_back += 1
            return False
        self._kinds[kind] = (now, 0)
        self.say(line if held == 0 else f"{line} (and {held} more like it in the last {now - last:.1f} s)")
        return True

    def close(self, timeout: float = 1.0) -> None:
        """Lets the writer finish what is queued, for at most ``timeout`` s."""
        if self.dropped > self._dropped_said:
            self._offer(f"{self.dropped - self._dropped_said} console lines dropped (stderr full)")
            self._dropped_said = self.dropped
        self._closing.set()  # the writer ends once the queue is empty
        self._thread.join(timeout)

    def _offer(self, line: str, status: bool = False) -> bool:
        try:
            self._queue.put_nowait((line, status))
        except queue.Full:
            return False
        return True

    def _drain(self) -> None:
        while True:
            try:
                line = self._queue.get(timeout=0.05)
            except queue.Empty:
                if self._closing.is_set():
                    return
                continue
            if line is None:
                return
            said, status = line
            if self.tty:
                # Over the status line in place: cleared first; a status line ends without a newline.
                text = f"\r\x1b[K{self.prefix}{said}" + ("" if status else "\n")
            else:
                text = f"{self.prefix}{said}\n"
            try:
                if self._fd is None:
                    self._stream.write(text)
                    self._stream.flush()
                    continue
                data = text.encode("utf-8", "backslashreplace")
                while data:
                    data = data[os.write(self._fd, data) :]
            except (OSError, ValueError):
                pass  # a closed stream: the line is lost, the node goes on
