"""The test domains: a new one for each new name until a range runs out."""

from __future__ import annotations

from dds_domains import FIXED, DomainDealer


def test_every_name_gets_its_own_domain_until_the_range_is_used_up():
    dealer = DomainDealer(seed=4321)
    free = 200 - len(FIXED & set(range(1, 201)))
    domains = [dealer.domain(f"t{i}", 1, 200) for i in range(free)]
    assert len(set(domains)) == free
    assert not FIXED & set(domains)
    assert all(1 <= d <= 200 for d in domains)
    assert dealer.domain("t5", 1, 200) == domains[5]  # the same name, the same domain
    # Past the end: the domain dealt longest ago, then the next.
    assert [dealer.domain("late", 1, 200), dealer.domain("later", 1, 200)] == domains[:2]


def test_ranges_are_dealt_apart():
    dealer = DomainDealer(seed=0)
    lane_2 = [dealer.domain(f"t{i}", 201, 232) for i in range(32)]
    assert sorted(lane_2) == list(range(201, 233))
    assert dealer.domain("t0", 1, 200) in range(1, 201)
