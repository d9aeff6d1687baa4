"""What the runtime shares with its side loops: small thread-safe objects, each with one lock.

The vehicle link and the projector never see the :class:`~edge.runtime.app.Runtime`. They
get these, and every method here returns at once (a lock held for a few list operations,
never across I/O, compute or another peer):

- :class:`RecordingSwitch`: continuous recording on or off, with the times it changed, so
  the recorder decides each frame by the time it was *captured* (a depth window opened at
  T keeps the frames captured after T and none before, however long compute took).
- :class:`PhotoDesk`: photo requests in, results out (the MAVLink camera component's
  ``PhotoService``: it asks the desk directly). A request is served by the first frame
  captured at or after it that reaches the recorder and is durably written; it waits until
  then or until the camera cancels it (the camera owns the one timeout of a photo request,
  ``photo_timeout_s``: the desk has none of its own).
- :class:`NoticeBoard`: short texts the runtime wants the ground station to see
  (STATUSTEXT), bounded: the oldest go first.
- :class:`HealthBoard`: the latest ``/health`` snapshot (replaced whole, never mutated).

Clock: every stamp here is the runtime's ``clock_ns`` (Unix ns), the one clock of the
recording's log times.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from edge.control.backend import PhotoResult

# notice severities: RFC 5424's, which MAVLink's MAV_SEVERITY (STATUSTEXT) uses as they are
CRITICAL, WARNING, NOTICE, INFO = 2, 4, 5, 6


def utc_text(stamp_ns: int) -> str:
    """A Unix-ns stamp as people read it in a message: ``2026-12-23T23:41:02.345Z``."""
    s, ns = divmod(int(stamp_ns), 10**9)
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(s)) + f".{ns // 10**6:03d}Z"


class RecordingSwitch:
    """Continuous recording on/off; ``at(stamp_ns)``: was it on at that time?

    ``history`` transitions are kept (older frames than that are long recorded), with their
    reasons (``changes``: for the run summary); ``reason`` is the last one (for health).
    ``on_change`` is called with the new state after each change, outside the lock (it must
    not block).
    """

    def __init__(
        self,
        on: bool,
        clock_ns: Callable[[], int],
        *,
        history: int = 64,
        on_change: Callable[[bool], None] | None = None,
    ) -> None:
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self._on = bool(on)
        # (stamp_ns, new state, reason)
        self._since: deque[tuple[int, bool, str]] = deque(maxlen=history)
        self._initial = bool(on)
        self.reason = "start"
        self.on_change = on_change

    def is_set(self) -> bool:
        return self._on

    def set(self, on: bool, reason: str, stamp_ns: int | None = None) -> bool:
        """Switch; True if the state changed. ``stamp_ns`` defaults to now."""
        on = bool(on)
        with self._lock:
            if on == self._on:
                return False
            t = self._clock_ns() if stamp_ns is None else stamp_ns
            if len(self._since) == self._since.maxlen:
                self._initial = self._since[0][1]  # the oldest change becomes the start state
            self._since.append((t, on, str(reason)))
            self._on = on
            self.reason = reason
        cb = self.on_change
        if cb is not None:
            cb(on)
        return True

    def at(self, stamp_ns: int) -> bool:
        """The state at ``stamp_ns`` (the last change at or before it)."""
        with self._lock:
            state = self._initial
            for t, on, _ in self._since:
                if t > stamp_ns:
                    break
                state = on
            return state

    def changes(self) -> list[str]:
        """The kept changes, oldest first, as people read them:
        ``"off at 2026-12-23T23:41:02.345Z: depth 0.42 m above window 0.5 m"``."""
        with self._lock:
            kept = list(self._since)
        return [f"{'on' if on else 'off'} at {utc_text(t)}: {why}" for t, on, why in kept]


@dataclass(slots=True)
class PhotoRequest:
    token: int
    stamp_ns: int  # when it was asked (runtime clock)


class PhotoDesk:
    """Photo requests and their results (the link's camera asks, the record thread answers):
    a ``firmware_interface.mavlink.camera.PhotoService``."""

    def __init__(self, clock_ns: Callable[[], int], *, capacity: int = 64) -> None:
        self._clock_ns = clock_ns
        self.capacity = int(capacity)
        self._lock = threading.Lock()
        self._pending: deque[PhotoRequest] = deque()
        self._done: deque[PhotoResult] = deque(maxlen=4 * capacity)  # the link polls often

    def request_photo(self, token: int) -> None:
        """Ask for a photo; beyond ``capacity`` pending it fails at once ("busy"), never
        silently."""
        with self._lock:
            if len(self._pending) >= self.capacity:
                self._done.append(PhotoResult(int(token), False, reason="busy"))
                return
            self._pending.append(PhotoRequest(int(token), self._clock_ns()))

    def pending(self) -> int:
        return len(self._pending)

    def take(self, captured_ns: int) -> list[PhotoRequest]:
        """The requests a frame captured at ``captured_ns`` serves (asked at or before it).
        ``captured_ns`` is when the camera captured it, not when it reached the runtime: a
        frame taken before the command and delivered after it is not the photo asked for."""
        if not self._pending:  # the common case: no lock, no allocation
            return []
        with self._lock:
            out = [r for r in self._pending if r.stamp_ns <= captured_ns]
            for r in out:
                self._pending.remove(r)
            return out

    def finish(self, results: list[PhotoResult]) -> None:
        with self._lock:
            self._done.extend(results)

    def cancel_photo(self, token: int) -> None:
        """The camera gave up on ``token`` (its timeout, which reports the failure): no frame
        serves it from now on, and nothing more is reported of it. One already taken by a
        frame (being written) still reports its result: what is in the file is announced."""
        with self._lock:
            for r in self._pending:
                if r.token == token:
                    self._pending.remove(r)
                    return

    def fail_all(self, reason: str) -> None:
        with self._lock:
            while self._pending:
                r = self._pending.popleft()
                self._done.append(PhotoResult(r.token, False, reason=reason))

    def poll_photos(self) -> list[PhotoResult]:
        with self._lock:
            out = list(self._done)
            self._done.clear()
            return out


class NoticeBoard:
    """(severity, text) for the ground station, oldest dropped beyond ``capacity``."""

    def __init__(self, capacity: int = 32) -> None:
        self._q: deque[tuple[int, str]] = deque(maxlen=capacity)

    def post(self, severity: int, text: str) -> None:
        self._q.append((int(severity), str(text)))

    def drain(self) -> list[tuple[int, str]]:
        out = []
        while True:
            try:
                out.append(self._q.popleft())
            except IndexError:
                return out


class HealthBoard:
    """The latest health snapshot; ``set`` replaces it whole, readers get that dict (read-only)."""

    def __init__(self) -> None:
        self._latest: dict[str, Any] = {}

    def set(self, snapshot: dict[str, Any]) -> None:
        self._latest = snapshot

    def get(self) -> dict[str, Any]:
        return self._latest


__all__ = [
    "CRITICAL",
    "INFO",
    "NOTICE",
    "WARNING",
    "HealthBoard",
    "NoticeBoard",
    "PhotoDesk",
    "PhotoRequest",
    "RecordingSwitch",
    "utc_text",
]
