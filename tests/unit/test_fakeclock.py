"""tests/fakeclock.py: the suite's one settable clock reads the same instant in ns and in
seconds, and whole-ns steps do not drift as float seconds do."""

from __future__ import annotations

from fakeclock import FakeClock


def test_ns_and_seconds_are_one_time_base() -> None:
    clock = FakeClock.at(100.0)
    assert clock() == clock.t_ns == 100_000_000_000 and isinstance(clock(), int)
    clock.advance(0.25)
    assert clock() == 100_250_000_000 and clock.seconds() == 100.25
    clock.t_ns = 7  # set directly, in ns
    assert clock() == 7 and clock.seconds() == 7e-9
    clock.set(3.5)  # or in seconds, backwards too
    assert clock() == 3_500_000_000


def test_steps_do_not_drift() -> None:
    clock, t = FakeClock(), 0.0
    for _ in range(10):
        clock.advance(0.1)
        t += 0.1
    assert t != 1.0  # what a float-seconds clock would read
    assert clock.seconds() == 1.0 and clock() == 1_000_000_000
