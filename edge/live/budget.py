"""The live view's bandwidth budget: a pure function of the topics' rates, sizes and time.

Each topic has a rate (Hz; 0 = never): it is *due* one period after it was last due. A due
topic with fresh data is *admitted* when the shared token bucket is not in debt, else it is
*dropped* (counted) and waits a period again, so a budget too small for the rates loses
whole messages at a steady pace instead of queueing them. The bucket fills at ``max_kbps``
(kilobits of message data per second) up to one second's worth; it starts empty and a sent
message's bytes are debited after encoding (the size is known only then), so over any span T
the bytes sent are at most ``rate * T`` plus one message. Time is passed in (seconds, any
monotonic origin).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_interface.common.rate import TokenBucket


@dataclass
class TopicStats:
    sent: int = 0
    bytes: int = 0
    dropped: int = 0  # due, with data, but the budget was spent


@dataclass
class Budget:
    """Per-topic rates (Hz) under one bucket of ``max_kbps``."""

    max_kbps: float
    rates_hz: dict[str, float]
    topics: dict[str, TopicStats] = field(init=False)
    _next: dict[str, float] = field(init=False)
    _bucket: TokenBucket = field(init=False)

    def __post_init__(self) -> None:
        for topic, hz in self.rates_hz.items():
            if not hz >= 0:
                raise ValueError(f"{topic}: rate must be >= 0 Hz, got {hz}")
        rate_Bps = self.max_kbps * 1000.0 / 8.0
        self._bucket = TokenBucket(rate_Bps, capacity=rate_Bps, tokens=0.0)  # 1 s, empty
        self.topics = {t: TopicStats() for t in self.rates_hz}
        self._next = dict.fromkeys(self.rates_hz, float("-inf"))

    def due(self, topic: str, now_s: float) -> bool:
        """The topic's period has passed since it was last served (admitted or dropped)."""
        return self.rates_hz.get(topic, 0.0) > 0 and now_s >= self._next[topic]

    def admit(self, topic: str, now_s: float) -> bool:
        """A due topic has data: True to send it (then :meth:`spent`), False if dropped."""
        period = 1.0 / self.rates_hz[topic]
        nxt = self._next[topic] + period  # keeps the phase: late ticks do not slow the rate
        self._next[topic] = nxt if nxt > now_s else now_s + period
        if self._bucket.ready(now_s):
            return True
        self.topics[topic].dropped += 1
        return False

    def spent(self, topic: str, nbytes: int) -> None:
        st = self.topics[topic]
        st.sent += 1
        st.bytes += nbytes
        self._bucket.spend(nbytes)

    @property
    def dropped(self) -> int:
        return sum(t.dropped for t in self.topics.values())

    @property
    def bytes(self) -> int:
        return sum(t.bytes for t in self.topics.values())


__all__ = ["Budget", "TopicStats"]
