"""The suite's one settable clock: ``from fakeclock import FakeClock`` in any test folder
(pytest's default "prepend" import mode puts tests/, the folder of the root conftest.py,
on ``sys.path``).

One time base, integer nanoseconds (``t_ns``), read in the unit the code under test takes:
call the clock itself where it wants ns (``clock_ns=clock``: the runtime, the recorder, the
side channels), pass ``clock.seconds`` where it wants float seconds (the projector firmware
and emulator, the service notifier). Steps are whole nanoseconds, so ten ``advance(0.1)``
are exactly one second (float seconds would drift: 0.1 * 10 != 1.0). Reads and writes are
single attribute accesses: another thread (an emulator's server loop) may read it while the
test moves it.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


class FakeClock:
    """A clock that only moves when told to."""

    def __init__(self, t_ns: int = 0) -> None:
        self.t_ns = int(t_ns)

    @classmethod
    def at(cls, seconds: float) -> FakeClock:
        """A clock reading ``seconds`` (float seconds, as a monotonic clock would)."""
        return cls(round(seconds * NS_PER_S))

    def __call__(self) -> int:
        """Now, in ns."""
        return self.t_ns

    def seconds(self) -> float:
        """Now, in float seconds: pass ``clock.seconds`` as a seconds clock."""
        return self.t_ns / NS_PER_S

    def set(self, seconds: float) -> None:
        """Jump to ``seconds`` (either direction: a wall clock can step back)."""
        self.t_ns = round(seconds * NS_PER_S)

    def advance(self, seconds: float) -> None:
        """Move on by ``seconds``, rounded to whole ns."""
        self.t_ns += round(seconds * NS_PER_S)
