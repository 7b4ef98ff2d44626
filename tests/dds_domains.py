"""The DDS domain each real-time test runs in: one of its own in each run.

A test's participants can outlive it: the pytest process keeps those it made
until they are collected, and a process it started may take a moment to go.
A later test in the same domain would discover them (their topics, their
writers) and fail on what it heard. So ``domain_for`` gives every new test
name the next domain not yet given in this process, from 1..200 or from the
range ``DELAYTRACK_TEST_DOMAINS`` names ("201-232" for the second real-time
lane of ``pytest -n 2``: tests/conftest.py), and the same name the same
domain again. The first is drawn from the process id, so two runs side by
side are unlikely to start in step. Only when a range is used up does a
name get the domain given longest ago.
"""

from __future__ import annotations

import os

# Domains a test names itself (in a network namespace of its own, or without
# DDS): never given here, so none of those tests shares one with a drawn one.
FIXED = frozenset({7, 12})


def domain_range() -> tuple[int, int]:
    """The inclusive range of domains this process draws from."""
    lo, hi = (int(b) for b in os.environ.get("DELAYTRACK_TEST_DOMAINS", "1-200").split("-"))
    return lo, hi


class DomainDealer:
    """Deals domains out of ranges, a new one for each new name."""

    def __init__(self, seed: int) -> None:
        self.seed = seed
        self.given: dict[tuple[str, int, int], int] = {}

    def domain(self, test: str, lo: int, hi: int) -> int:
        key = (test, lo, hi)
        if key in self.given:
            return self.given[key]
        free = [d for d in range(lo, hi + 1) if d not in FIXED]
        start = self.seed % len(free)
        order = free[start:] + free[:start]
        dealt = sum(1 for (_, a, b) in self.given if (a, b) == (lo, hi))
        # Dealt in ``order``, so past its end the next is the one dealt longest ago.
        domain = order[dealt % len(order)]
        self.given[key] = domain
        return domain


_DEALER = DomainDealer(seed=os.getpid())


def domain_for(test: str) -> int:
    """The domain of the test (or part of a test) named ``test`` in this run."""
    return _DEALER.domain(test, *domain_range())
