"""firmware_interface.common.rate.TokenBucket: the one token bucket (the command guard's, the live
budget's)."""

from __future__ import annotations

import pytest

from edge.live.budget import Budget
from firmware_interface.common.rate import TokenBucket
from firmware_interface.mavlink.guard import CommandGuard


def test_take_starts_full_refuses_when_short_and_refills_at_rate() -> None:
    b = TokenBucket(10.0, 5)  # 10 a second, 5 saved up
    assert [b.take(0.0) for _ in range(7)] == [True] * 5 + [False] * 2
    assert not b.take(0.05)  # half a token
    assert b.take(0.11) and b.tokens == pytest.approx(0.1)
    assert not b.take(0.11, n=0.5)  # a refused take takes nothing
    assert b.tokens == pytest.approx(0.1)
    b.refill(100.0)
    assert b.tokens == 5.0  # never more than the capacity


def test_ready_then_spend_goes_into_debt_and_pays_it_back() -> None:
    b = TokenBucket(1000.0, 1000.0, tokens=0.0)  # a byte budget: one second, empty
    assert b.ready(0.0)  # not in debt
    b.spend(1500)
    assert b.tokens == -1500.0
    assert not b.ready(0.5)  # -1000 after 0.5 s
    assert b.ready(1.5)
    b.refill(100.0)
    assert b.tokens == 1000.0


def test_an_earlier_time_adds_nothing() -> None:
    b = TokenBucket(2.0, 10.0, tokens=0.0)
    b.refill(10.0)  # the first time seen: nothing yet
    b.refill(5.0)  # a step back adds (and takes) nothing
    assert b.tokens == 0.0
    b.refill(11.0)  # counted from 10 s, the latest time seen
    assert b.tokens == 2.0


@pytest.mark.parametrize(("rate", "capacity"), [(0.0, 1.0), (-1.0, 1.0), (1.0, 0.0)])
def test_bad_rate_or_capacity_is_refused(rate: float, capacity: float) -> None:
    with pytest.raises(ValueError, match="rate and capacity must be > 0"):
        TokenBucket(rate, capacity)


def test_both_callers_use_it() -> None:
    g = CommandGuard(allowed_sysids=(255,), rate_hz=10, burst=5)
    assert type(g._bucket(255, 190)) is TokenBucket
    bucket = Budget(max_kbps=8.0, rates_hz={"x": 1.0})._bucket
    assert type(bucket) is TokenBucket
    assert (bucket.rate, bucket.capacity, bucket.tokens) == (1000.0, 1000.0, 0.0)
