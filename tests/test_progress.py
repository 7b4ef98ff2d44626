"""The progress bar of stability-map and sweep (delaytrack.progress)."""

from __future__ import annotations

import io
import sys

import pytest

from delaytrack.progress import bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bar_is_quiet_when_stderr_is_not_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    show = bar("sweep")
    for done in (0, 64, 128, 130):
        show(done, 130)
    assert err.getvalue() == ""


def test_bar_on_a_terminal_counts_chunks_to_the_total(monkeypatch: pytest.MonkeyPatch) -> None:
    err = _Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    show = bar("stability map")
    for done in (0, 50, 100):
        show(done, 100)
    text = err.getvalue()
    assert "stability map" in text
    # The last frame shows the whole grid done, and the closed bar ends its line.
    assert "100/100" in text.rsplit("\r", 1)[-1]
    assert text.endswith("\n")


def test_bar_callback_starts_afresh_after_a_finished_run(monkeypatch: pytest.MonkeyPatch) -> None:
    err = _Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    show = bar("sweep")
    show(0, 3)
    show(3, 3)
    show(0, 5)
    show(5, 5)
    assert "5/5" in err.getvalue().rsplit("\r", 1)[-1]
