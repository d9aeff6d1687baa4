"""The live view's budget: per-topic rates, a token bucket that bounds bytes, drops counted."""

from __future__ import annotations

import pytest

from edge.live.budget import Budget


def test_bytes_sent_stay_within_rate_times_time_plus_one_message() -> None:
    b = Budget(max_kbps=80.0, rates_hz={"img": 50.0})  # 10 000 B/s; asks for 50 x 2 000 B/s
    sent = 0
    t = 0.0
    while t < 60.0:
        if b.due("img", t) and b.admit("img", t):
            b.spent("img", 2000)
            sent += 2000
        t += 0.001
    assert sent <= 10_000 * 60 + 2000
    assert sent >= 0.95 * 10_000 * 60  # and the budget is used, not wasted
    st = b.topics["img"]
    assert st.dropped > 0 and st.dropped == b.dropped  # the rest were dropped, counted
    assert st.sent + st.dropped == pytest.approx(50 * 60, rel=0.02)  # every due slot decided


def test_each_topic_at_its_own_rate_when_the_budget_allows() -> None:
    b = Budget(max_kbps=1e5, rates_hz={"a": 2.0, "b": 0.5, "off": 0.0})
    sent = {"a": 0, "b": 0, "off": 0}
    for i in range(10_000):  # 10 s in 1 ms steps
        t = i / 1000
        for k in sent:
            if b.due(k, t) and b.admit(k, t):
                b.spent(k, 100)
                sent[k] += 1
    # the bucket starts empty: at t = 0 only the first topic's message goes (then debt)
    assert sent == {"a": 20, "b": 4, "off": 0}
    assert b.topics["b"].dropped == 1 and b.dropped == 1 and b.bytes == 2400


def test_bad_rates_are_refused() -> None:
    with pytest.raises(ValueError, match="rate"):
        Budget(max_kbps=10, rates_hz={"x": -1.0})
    with pytest.raises(ValueError, match="rate"):
        Budget(max_kbps=0.0, rates_hz={"x": 1.0})  # the bucket: tests/unit/common
