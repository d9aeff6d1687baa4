"""Who may command the camera: a sender allow-list, signing, and a command rate limit
(per sender: ``rate_hz`` commands a second, bursts of ``burst``).

Pure: ``CommandGuard.check(cmd, now_s, own_sysid) -> reason | None``. A refused command is
dropped without an ACK (an ACK per flooded command would double the flood) and counted by
reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_interface.common.rate import TokenBucket
from firmware_interface.mavlink.messages import CommandLong

REFUSED_SENDER = "sender"
REFUSED_UNSIGNED = "unsigned"
REFUSED_RATE = "rate"
MAX_SENDERS = 64


@dataclass(slots=True)
class GuardCounters:
    accepted: int = 0
    refused: dict[str, int] = field(default_factory=dict)

    def total_refused(self) -> int:
        return sum(self.refused.values())


class CommandGuard:
    """``allowed_sysids`` empty: any sender. ``allow_own_system``: the vehicle's own system
    (the autopilot running a mission) may command too."""

    def __init__(
        self,
        *,
        allowed_sysids: tuple[int, ...],
        rate_hz: float,
        burst: int,
        allow_own_system: bool = True,
        require_signed: bool = False,
    ) -> None:
        self.allowed = frozenset(allowed_sysids)
        self.allow_own_system = allow_own_system
        self.require_signed = require_signed
        self.rate_hz = rate_hz
        self.burst = burst
        if rate_hz <= 0 or burst < 1:
            raise ValueError(f"rate_hz must be > 0 and burst >= 1, got {rate_hz}, {burst}")
        # one bucket per sender, so a flood from one cannot starve another; bounded
        self._buckets: dict[tuple[int, int], TokenBucket] = {}
        self.counters = GuardCounters()

    def _bucket(self, sysid: int, compid: int) -> TokenBucket:
        key = (sysid, compid)
        b = self._buckets.get(key)
        if b is None:
            if len(self._buckets) >= MAX_SENDERS:
                self._buckets.clear()  # forget them all rather than grow without bound
            b = self._buckets[key] = TokenBucket(self.rate_hz, self.burst)  # starts full
        return b

    def check(self, cmd: CommandLong, now_s: float, own_sysid: int) -> str | None:
        """None when ``cmd`` may be handled, else the reason it is refused."""
        reason: str | None = None
        own = self.allow_own_system and cmd.sysid == own_sysid
        if self.allowed and cmd.sysid not in self.allowed and not own:
            reason = REFUSED_SENDER
        elif self.require_signed and not cmd.signed:
            reason = REFUSED_UNSIGNED
        elif not self._bucket(cmd.sysid, cmd.compid).take(now_s):
            reason = REFUSED_RATE
        if reason is None:
            self.counters.accepted += 1
        else:
            self.counters.refused[reason] = self.counters.refused.get(reason, 0) + 1
        return reason
