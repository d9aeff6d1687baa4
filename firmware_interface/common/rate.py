"""The token bucket: ``rate`` tokens a second, at most ``capacity`` saved up. Pure: time is
passed in (seconds, any monotonic origin); a time earlier than the last one seen adds nothing.

Two ways to pay, for the two kinds of caller:

- :meth:`TokenBucket.take` ``(now_s, n)``: take ``n`` tokens if there are that many, else take
  nothing and say False (a command rate limit: one token per command, refused when short).
- :meth:`TokenBucket.ready` ``(now_s)`` then :meth:`TokenBucket.spend` ``(n)``: send while the
  bucket is not in debt and debit the cost afterwards, when it is known (a byte budget whose
  message sizes are known only after encoding); the balance may go below zero, so over any
  span T what is spent is at most the balance at its start plus ``rate * T`` plus one message.
"""

from __future__ import annotations


class TokenBucket:
    """``rate`` tokens a second up to ``capacity``; ``tokens``: the balance at the start
    (default: full)."""

    def __init__(self, rate: float, capacity: float, tokens: float | None = None) -> None:
        if not rate > 0 or not capacity > 0:
            raise ValueError(f"rate and capacity must be > 0, got {rate}, {capacity}")
        self.rate = float(rate)
        self.capacity = float(capacity)
        self.tokens = self.capacity if tokens is None else float(tokens)
        self._t: float | None = None

    def refill(self, now_s: float) -> None:
        """Add what ``rate`` gave since the last time seen (nothing the first time)."""
        if self._t is not None and now_s > self._t:
            self.tokens = min(self.capacity, self.tokens + (now_s - self._t) * self.rate)
        if self._t is None or now_s > self._t:
            self._t = now_s

    def take(self, now_s: float, n: float = 1.0) -> bool:
        """Refill, then take ``n`` tokens if the balance holds them (True), else none (False)."""
        self.refill(now_s)
        if self.tokens >= n:
            self.tokens -= n
            return True
        return False

    def ready(self, now_s: float) -> bool:
        """Refill, then True unless the balance is below zero (in debt)."""
        self.refill(now_s)
        return self.tokens >= 0.0

    def spend(self, n: float) -> None:
        """Debit ``n`` tokens, into debt if need be (the cost of what was sent after ready)."""
        self.tokens -= n


__all__ = ["TokenBucket"]
