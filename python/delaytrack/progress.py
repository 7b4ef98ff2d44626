"""The progress bar of ``delaytrack stability-map`` and ``delaytrack sweep``.

:func:`stability_map <delaytrack.design.stability_map>` and
:func:`run_sweep <delaytrack.sweep.run_sweep>` report progress through a
callback ``progress(done, total)`` (runs finished, runs in all), called
once before the first chunk and after each one. :func:`bar` gives such a
callback, drawing a tqdm bar on stderr; it draws nothing when stderr is not
a terminal (a log file or a pipe keeps no carriage-return frames).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from tqdm import tqdm

Progress = Callable[[int, int], None]
"""``progress(done, total)``: runs finished so far, runs in all."""


def bar(label: str) -> Progress:
    """A ``progress(done, total)`` callback that draws a bar on stderr.

    The bar is made on the first call (when ``total`` is known) and closed
    once ``done`` reaches ``total``; ``done`` may jump by a whole chunk.
    """
    state: dict[str, Any] = {}

    def show(done: int, total: int) -> None:
        if "bar" not in state:
            state["bar"] = tqdm(total=total, desc=label, unit="run", file=sys.stderr, disable=not sys.stderr.isatty(), leave=True)
        b = state["bar"]
        b.update(done - b.n)
        if done >= total:
            # Closed and forgotten: a later run through the same callback
            # starts a fresh bar.
            b.close()
            del state["bar"]

    return show


__all__ = ["Progress", "bar"]
