"""Fixed frame buffers and the queues between the runtime's threads.

A :class:`FrameSlot` holds everything one frame needs from capture to the recorder: both
grey images (what stereo matches), the left image in colour (what points are coloured
from, and what is recorded when the source has colour), the disparity, the points. The
:class:`SlotPool` allocates all slots at start-up (their number from the queue sizes in
config); capture takes a free slot, compute fills it, the recorder gives it back.
:class:`SlotQueue` is a bounded FIFO of slots that, when full, either drops its oldest slot
(live sources: a camera does not wait; the dropped slot goes back to the pool and is
counted) or makes the producer wait (files and replays, which must lose nothing).
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.camera import FrameInfo
from edge.core.memory import commit

if TYPE_CHECKING:
    from edge.pipeline import FrameHint


@dataclass
class FrameSlot:
    """``left``/``right``: uint8 (H, W) grey; ``colour``: uint8 (H, W, 3) RGB left image (the
    grey in each channel from a mono source: ``info.colour`` says which); ``disparity``:
    float32 (H, W) NaN invalid; ``xyz`` float32 (N, 3) m and ``rgb`` uint8 (N, 3) of which
    the first ``n_points`` are this frame's points; ``restored``: see the field."""

    left: np.ndarray
    right: np.ndarray
    colour: np.ndarray
    disparity: np.ndarray
    xyz: np.ndarray
    rgb: np.ndarray
    n_points: int = 0
    seq: int = -1
    # when it was captured (the runtime's clock, Unix ns): a live source's own stamp (at the
    # latest when capture took it), a finite source's read time (edge.runtime.capture)
    captured_ns: int = 0
    info: FrameInfo | None = None
    stats: dict[str, Any] = field(default_factory=dict)  # timings, valid ratio, band, ...
    hint: FrameHint | None = None  # what compute took from the frames before (recorded)
    # [texture]: the restored left image (the recorded left's shape), allocated at the
    # slot's first restored frame and reused; valid for this frame only if has_restored
    restored: np.ndarray | None = None
    has_restored: bool = False
    # measure.live: the frame's targets (edge.measure FrameMeasurement, the largest first)
    measurements: tuple[Any, ...] = ()

    @property
    def nbytes(self) -> int:
        arrays = (self.left, self.right, self.colour, self.disparity, self.xyz, self.rgb)
        return sum(a.nbytes for a in arrays)


class SlotPool:
    """``count`` slots for frames of ``shape`` with room for ``max_points`` points each."""

    def __init__(self, count: int, shape: tuple[int, int], max_points: int) -> None:
        h, w = shape
        self.slots = [
            FrameSlot(
                left=np.zeros((h, w), np.uint8),
                right=np.zeros((h, w), np.uint8),
                colour=np.zeros((h, w, 3), np.uint8),
                disparity=np.full((h, w), np.nan, np.float32),
                xyz=np.zeros((max_points, 3), np.float32),
                rgb=np.zeros((max_points, 3), np.uint8),
            )
            for _ in range(count)
        ]
        # resident now, not as frames first fill them: a cloud fills the front of xyz and
        # rgb, so their pages would be backed one new largest cloud at a time (the RSS
        # creeping for the whole run; edge.core.memory). The disparity is written by full().
        for s in self.slots:
            commit(s.left, s.right, s.colour, s.xyz, s.rgb)
        self._free = deque(self.slots)
        self._cond = threading.Condition()

    @property
    def nbytes(self) -> int:
        return sum(s.nbytes for s in self.slots)

    def get(self, timeout_s: float) -> FrameSlot | None:
        with self._cond:
            if not self._free:
                self._cond.wait_for(lambda: bool(self._free), timeout_s)
            return self._free.popleft() if self._free else None

    def put(self, slot: FrameSlot) -> None:
        with self._cond:
            slot.info, slot.seq, slot.n_points, slot.captured_ns = None, -1, 0, 0
            slot.hint = None
            slot.stats = {}
            self._free.append(slot)
            self._cond.notify()


_END = object()


class SlotQueue:
    """Bounded FIFO of slots. ``put`` drops the oldest into ``pool`` when ``drop_oldest``,
    else waits for room (up to ``timeout_s``; False if it timed out). ``close()`` makes
    ``get`` return None once the queue is empty."""

    def __init__(self, capacity: int, pool: SlotPool, drop_oldest: bool) -> None:
        self.capacity = int(capacity)
        self.pool = pool
        self.drop_oldest = drop_oldest
        self.dropped = 0
        self._q: deque[Any] = deque()
        self._cond = threading.Condition()
        self._closed = False

    def __len__(self) -> int:
        return len(self._q)

    def put(self, slot: FrameSlot, timeout_s: float = 1.0) -> bool:
        with self._cond:
            if len(self._q) >= self.capacity:
                if self.drop_oldest:
                    old = self._q.popleft()
                    self.dropped += 1
                    self.pool.put(old)
                else:
                    self._cond.wait_for(lambda: len(self._q) < self.capacity, timeout_s)
                    if len(self._q) >= self.capacity:
                        return False
            self._q.append(slot)
            self._cond.notify_all()
            return True

    def get(self, timeout_s: float) -> FrameSlot | None:
        """The oldest slot; None after ``timeout_s`` or once closed and drained."""
        with self._cond:
            if not self._q and not self._closed:
                self._cond.wait_for(lambda: bool(self._q) or self._closed, timeout_s)
            if not self._q:
                return None
            slot = self._q.popleft()
            self._cond.notify_all()
            return slot

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed


__all__ = ["FrameSlot", "SlotPool", "SlotQueue"]
