"""The systemd side of a run: READY=1, STATUS= and watchdog pings (sd_notify), or nothing.

    notifier = ServiceNotifier.from_env(rt.progress)   # None without NOTIFY_SOCKET
    if notifier is not None:
        notifier.start(); ...; notifier.close()          # STOPPING=1, socket closed

It sees only a ``progress()`` callable returning a :class:`Progress` (the runtime's
per-loop stamps and its frame count), never the Runtime. Every ``period_s`` it decides:

- ``READY=1`` once a frame has been computed (the models are loaded before the loops start,
  so a first frame means set-up is over and the pipeline works);
- ``STATUS=`` with the frame rate over the last few seconds (``systemctl status`` shows it);
- ``WATCHDOG=1`` only while *every* loop's stamp is younger than the watchdog interval
  (``WATCHDOG_USEC``). A loop stamps ``time.monotonic()`` at each unit of work, including
  an idle wait on an empty (or full) queue: waiting on a neighbour is not a hang, and the
  neighbour's own stamp tells whether it is the one stuck. A loop that ended (a finite
  source at its end) stamps ``inf``: never stale. So a stage stuck inside a call (a camera
  read, the matcher, a write to a hung disk) stops the pings within one interval, and
  systemd restarts the service ``WatchdogSec`` after the last one.

Pings go at half the interval (sd_watchdog_enabled(3)'s advice). ``WATCHDOG_PID``, when
set, must be this process. sdnotify is imported only here; without ``NOTIFY_SOCKET`` no
socket is made.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

log = logging.getLogger("edge.runtime")

LOOPS = ("capture", "compute", "record")
RATE_WINDOW_S = 5.0  # STATUS's frame rate: frames over about this long


@dataclass(frozen=True, slots=True)
class Progress:
    """A snapshot of the runtime's loops. ``stamps``: loop name -> ``time.monotonic()`` s
    of its last unit of work (``inf`` once it ended); ``frames``: frames computed so far."""

    stamps: Mapping[str, float]
    frames: int


@dataclass(slots=True)
class Decision:
    """What one tick sends (in this order, one datagram)."""

    ready: bool = False
    status: str | None = None
    ping: bool = False
    stale: list[str] = field(default_factory=list)  # loops older than the interval

    def message(self) -> str:
        parts = (["READY=1"] if self.ready else []) + (
            [f"STATUS={self.status}"] if self.status else []
        )
        return "\n".join([*parts, *(["WATCHDOG=1"] if self.ping else [])])


class ServiceNotifier:
    """Decides and sends; ``send(text)`` is the socket (sdnotify in :meth:`from_env`).

    ``watchdog_s``: the interval from ``WATCHDOG_USEC`` (None: no pings, READY and STATUS
    only). ``clock``: monotonic seconds, the clock of the stamps.
    """

    def __init__(
        self,
        progress: Callable[[], Progress],
        send: Callable[[str], None],
        *,
        watchdog_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        close: Callable[[], None] | None = None,
    ) -> None:
        if watchdog_s is not None and not watchdog_s > 0:
            raise ValueError(f"watchdog_s must be > 0, got {watchdog_s}")
        self.progress = progress
        self.send = send
        self.watchdog_s = watchdog_s
        self.clock = clock
        # half the interval (sd_watchdog_enabled(3)); STATUS once a second without one
        self.period_s = max(0.05, watchdog_s / 2) if watchdog_s else 1.0
        self._close = close
        self._ready = False
        self._frames: deque[tuple[float, int]] = deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stale_logged: tuple[str, ...] = ()

    @classmethod
    def from_env(cls, progress: Callable[[], Progress]) -> ServiceNotifier | None:
        """A notifier on ``NOTIFY_SOCKET`` (None when unset: not run by systemd). The
        environment is the process's: sdnotify reads NOTIFY_SOCKET from it itself."""
        env = os.environ
        if not env.get("NOTIFY_SOCKET"):
            return None
        watchdog_s = None
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            watchdog_s = int(usec) / 1e6
        import sdnotify

        # sdnotify reads NOTIFY_SOCKET itself; debug=True: a bad socket raises here
        # instead of every message vanishing. Its half-made socket is closed by the GC,
        # which must not warn.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ResourceWarning)
            try:
                notifier = sdnotify.SystemdNotifier(debug=True)
            except OSError as exc:
                log.warning("NOTIFY_SOCKET %s: %s; no sd_notify", env["NOTIFY_SOCKET"], exc)
                notifier = None
            if notifier is None:
                gc.collect()
                return None
        sock = notifier.socket

        def send(text: str) -> None:
            try:
                notifier.notify(text)
            except OSError as exc:  # systemd went away; the run goes on
                log.debug("sd_notify failed: %s", exc)

        return cls(progress, send, watchdog_s=watchdog_s, close=sock.close)

    # -- one tick ------------------------------------------------------------------------

    def decide(self, p: Progress, now: float) -> Decision:
        """What to send now for snapshot ``p`` (updates the READY and rate state)."""
        d = Decision()
        self._frames.append((now, p.frames))
        while len(self._frames) > 2 and now - self._frames[1][0] >= RATE_WINDOW_S:
            self._frames.popleft()
        if not self._ready and p.frames >= 1:
            self._ready = d.ready = True
        (t0, n0), (t1, n1) = self._frames[0], self._frames[-1]
        fps = (n1 - n0) / (t1 - t0) if t1 > t0 else 0.0
        d.status = (
            f"running: {fps:.2f} frames/s, {p.frames} frames"
            if self._ready
            else "starting: waiting for the first frame"
        )
        if self.watchdog_s is not None and self._ready:
            d.stale = [k for k in LOOPS if now - p.stamps.get(k, -math.inf) > self.watchdog_s]
            d.ping = not d.stale
        return d

    def step(self) -> Decision:
        d = self.decide(self.progress(), self.clock())
        if d.stale and tuple(d.stale) != self.stale_logged:
            log.error("no progress in %s for over %.1f s: watchdog pings stop",
                      ", ".join(d.stale), self.watchdog_s)  # fmt: skip
        self.stale_logged = tuple(d.stale)
        self.send(d.message())
        return d

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                self.step()
            except Exception as exc:  # a notifier fault must not end the run
                log.warning("sd_notify tick failed: %s", exc)
            stop.wait(self.period_s)

    # -- lifecycle -----------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(
            target=self.run, args=(self._stop,), name="sd-notify", daemon=True
        )
        self._thread.start()

    def close(self) -> None:
        """Stop the thread, say STOPPING=1, close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.send("STOPPING=1")
        if self._close is not None:
            self._close()
            self._close = None


__all__ = ["LOOPS", "Decision", "Progress", "ServiceNotifier"]
