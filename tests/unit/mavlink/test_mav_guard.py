"""Sender allow-list, signing requirement, command rate limit."""

from __future__ import annotations

import pytest

from firmware_interface.mavlink import messages as M
from firmware_interface.mavlink.guard import CommandGuard


def c(sysid: int, signed: bool = False) -> M.CommandLong:
    return M.CommandLong(sysid, 190, 1, 100, 2000, (0.0,) * 7, signed=signed)  # type: ignore[arg-type]


def test_allow_list_and_own_system() -> None:
    g = CommandGuard(allowed_sysids=(255,), rate_hz=1000, burst=100)
    assert g.check(c(255), 0.0, own_sysid=1) is None
    assert g.check(c(1), 0.0, own_sysid=1) is None  # the autopilot running a mission
    assert g.check(c(77), 0.0, own_sysid=1) == "sender"
    g2 = CommandGuard(allowed_sysids=(255,), allow_own_system=False, rate_hz=1000, burst=100)
    assert g2.check(c(1), 0.0, own_sysid=1) == "sender"
    assert (
        CommandGuard(allowed_sysids=(), rate_hz=1000, burst=100).check(c(77), 0.0, 1) is None
    )  # empty: anyone
    assert g.counters.refused == {"sender": 1} and g.counters.accepted == 2


def test_signing_required() -> None:
    g = CommandGuard(allowed_sysids=(255,), rate_hz=1000, burst=100, require_signed=True)
    assert g.check(c(255), 0.0, 1) == "unsigned"
    assert g.check(c(255, signed=True), 0.0, 1) is None


def test_rate_limit_refills() -> None:
    g = CommandGuard(allowed_sysids=(255,), rate_hz=10, burst=5)
    got = [g.check(c(255), 0.0, 1) for _ in range(8)]
    assert got.count(None) == 5 and got.count("rate") == 3
    assert g.check(c(255), 0.05, 1) == "rate"  # half a token
    assert g.check(c(255), 0.11, 1) is None
    with pytest.raises(ValueError, match="rate_hz must be > 0 and burst >= 1"):
        CommandGuard(allowed_sysids=(255,), rate_hz=0, burst=1)
    with pytest.raises(ValueError, match="rate_hz must be > 0 and burst >= 1"):
        CommandGuard(allowed_sysids=(255,), rate_hz=1, burst=0)
