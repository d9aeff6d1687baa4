"""The capture thread: the source read into free slots of the pool, queued for compute.

:class:`CaptureLoop` owns the source while the run lasts. A live source drops its oldest
queued frame when compute falls behind (counted by the queue); a finite one (files, mcap,
the sim with ``realtime = false``) is pulled at the pipeline's pace and loses nothing. One
bad frame (FrameError) is skipped and counted; a live camera that fails is reopened after a
second, a finite source that fails ends the run (the error goes to ``on_error``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from edge.camera import EndOfStream, FrameError, SourceError, StereoSource
from edge.runtime.pool import SlotPool, SlotQueue


class CaptureReport(Protocol):
    """What the capture thread may tell the runtime (thread-safe, never waits)."""

    def fault(self, key: str, message: str | None) -> None: ...

    def set_state(self, key: str, value: Any) -> None: ...


class CaptureLoop:
    """The capture thread (:meth:`run`). ``seq``: the next frame's number (from 0);
    ``summary``: the run's (``frames_captured``, ``frames_skipped`` counted there);
    ``stamps["capture"]``: this loop's last unit of work (the watchdog's)."""

    def __init__(
        self,
        source: StereoSource,
        pool: SlotPool,
        queue: SlotQueue,
        *,
        report: CaptureReport,
        summary: Any,
        clock_ns: Callable[[], int],
        stamps: dict[str, float],
        on_error: Callable[[BaseException], None],
    ) -> None:
        self.source, self.pool, self.capture_q = source, pool, queue
        self.report, self.summary, self.clock_ns = report, summary, clock_ns
        self._stamps, self.on_error = stamps, on_error
        self.seq = 0

    def _reopen(self, stop: threading.Event, reason: str) -> None:
        """A live camera failed: say so, wait, close and open it again (counted)."""
        self.report.fault("camera", reason)
        stop.wait(1.0)
        if stop.is_set():
            return
        src = self.source
        try:
            src.close()
            src.open()
        except SourceError as exc:
            self.report.fault("camera", str(exc))

    def run(self, stop: threading.Event) -> None:
        src = self.source
        last_frame = time.monotonic()
        stall_s = src.stall_s
        try:
            while not stop.is_set():
                self._stamps["capture"] = time.monotonic()  # a read returned (frame or not)
                slot = self.pool.get(timeout_s=0.5)
                if slot is None:
                    continue
                try:
                    info = src.read(slot.left, slot.right, timeout_s=0.5, colour=slot.colour)
                except EndOfStream:
                    self.pool.put(slot)
                    return
                except FrameError as exc:  # one bad frame (an unreadable file): skip it
                    self.pool.put(slot)
                    self.summary.frames_skipped += 1
                    n = self.summary.frames_skipped
                    self.report.fault("frames", f"{n} skipped, the last: {exc.reason}")
                    continue
                except SourceError as exc:
                    self.pool.put(slot)
                    if not src.live:
                        self.report.fault("camera", str(exc))
                        raise
                    self._reopen(stop, str(exc))
                    last_frame = time.monotonic()
                    continue
                if info is None:
                    self.pool.put(slot)
                    idle = time.monotonic() - last_frame
                    self.report.set_state("camera_idle_s", round(idle, 1))
                    if idle > stall_s:
                        self.report.fault("camera", f"no frame for over {stall_s:.1f} s")
                    continue
                last_frame = time.monotonic()
                self.report.set_state("camera_idle_s", 0.0)
                self.report.fault("camera", None)
                slot.info = info
                # when it was captured (the recording switch and photos go by it): a live
                # camera's own stamp, never later than now (a frame can wait in a driver's
                # buffer after a photo was asked); a file or a replay is captured when read
                now = self.clock_ns()
                slot.captured_ns = min(info.stamp_ns, now) if src.live else now
                slot.seq = self.seq
                self.seq += 1
                self.summary.frames_captured += 1
                while not self.capture_q.put(slot, timeout_s=0.5):
                    self._stamps["capture"] = time.monotonic()  # waiting on compute
                    if stop.is_set():
                        self.pool.put(slot)
                        return
        except BaseException as exc:  # pragma: no cover - reported by the supervisor
            self.on_error(exc)
        finally:
            self._stamps["capture"] = math.inf  # ended: never stale
            self.capture_q.close()


__all__ = ["CaptureLoop", "CaptureReport"]
