"""The runtime's tap into the live view: the latest frame and JSON messages, never waiting.

The producer (the runtime's record thread) copies a frame into its own write buffer, then
swaps it with the *ready* buffer under one lock (a pointer swap); the consumer (the live
thread) swaps *ready* with its *read* buffer under the same lock. Three buffer sets,
allocated here from the frame size and ``max_points``: the producer never waits on the
consumer, and a frame overwritten before it was taken is a counted drop. Clouds are
decimated while copied (every k-th point, at most ``max_points``). JSON messages keep the
latest per topic (an overwritten one is a drop too), as do encoded messages (``put_message``:
bytes as recorded, e.g. /stereo/measurement's SceneUpdate).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class LiveFrame:
    """``colour``: uint8 (H, W, 3) RGB left image; ``disparity``: float32 (H, W) px, NaN
    invalid; ``xyz`` float32 (P, 3) m and ``rgb`` uint8 (P, 3), the first ``n_points`` valid."""

    colour: np.ndarray
    disparity: np.ndarray
    xyz: np.ndarray
    rgb: np.ndarray
    n_points: int = 0
    seq: int = -1
    stamp_ns: int = 0


def _frame(shape: tuple[int, int], max_points: int) -> LiveFrame:
    h, w = shape
    return LiveFrame(
        colour=np.zeros((h, w, 3), np.uint8),
        disparity=np.full((h, w), np.nan, np.float32),
        xyz=np.zeros((max_points, 3), np.float32),
        rgb=np.zeros((max_points, 3), np.uint8),
    )


class Mailbox:
    """Latest-only hand-over of frames (``shape`` (H, W)) and JSON messages (per topic)."""

    def __init__(
        self,
        shape: tuple[int, int],
        max_points: int,
        json_topics: tuple[str, ...],
        message_topics: tuple[str, ...] = (),
    ):
        if max_points < 1:
            raise ValueError(f"max_points must be >= 1, got {max_points}")
        self.shape = shape
        self.max_points = max_points
        self.json_topics = frozenset(json_topics)
        self.message_topics = frozenset(message_topics)
        self._messages: dict[str, tuple[int, bytes]] = {}
        self._lock = threading.Lock()
        self._write, self._ready, self._read = (_frame(shape, max_points) for _ in range(3))
        self._fresh = False
        self._json: dict[str, tuple[int, dict[str, Any]]] = {}
        self.dropped = 0  # frames and JSON messages overwritten before the live thread took them

    def put_frame(
        self,
        colour: np.ndarray,
        disparity: np.ndarray,
        xyz: np.ndarray,
        rgb: np.ndarray,
        seq: int,
        stamp_ns: int,
    ) -> None:
        """Copy one frame in (any thread but the consumer's; one producer at a time).
        ``xyz`` / ``rgb``: (N, 3) this frame's points."""
        f = self._write
        np.copyto(f.colour, colour)
        np.copyto(f.disparity, disparity)
        n = int(xyz.shape[0])
        step = -(-n // self.max_points) if n else 1
        k = len(range(0, n, step))
        np.copyto(f.xyz[:k], xyz[::step])
        np.copyto(f.rgb[:k], rgb[::step])
        f.n_points, f.seq, f.stamp_ns = k, seq, stamp_ns
        with self._lock:
            self._write, self._ready = self._ready, f
            if self._fresh:
                self.dropped += 1
            self._fresh = True

    def put_json(self, topic: str, stamp_ns: int, obj: dict[str, Any]) -> None:
        """Keep the latest message of a live topic (others are ignored). ``obj`` is not
        copied: the runtime's JSON messages are built once and never changed."""
        if topic not in self.json_topics:
            return
        with self._lock:
            if topic in self._json:
                self.dropped += 1
            self._json[topic] = (stamp_ns, obj)

    def put_message(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """Keep the latest encoded message of a live topic (others are ignored); ``data`` is
        sent as it is (bytes: immutable, not copied)."""
        if topic not in self.message_topics:
            return
        with self._lock:
            if topic in self._messages:
                self.dropped += 1
            self._messages[topic] = (stamp_ns, data)

    def take_messages(self) -> list[tuple[str, int, bytes]]:
        with self._lock:
            out = [(t, s, d) for t, (s, d) in self._messages.items()]
            self._messages.clear()
        return out

    def take_frame(self) -> LiveFrame | None:
        """The newest frame not taken yet (valid until the next call), or None."""
        with self._lock:
            if not self._fresh:
                return None
            self._read, self._ready = self._ready, self._read
            self._fresh = False
            return self._read

    def take_json(self) -> list[tuple[str, int, dict[str, Any]]]:
        with self._lock:
            out = [(t, s, o) for t, (s, o) in self._json.items()]
            self._json.clear()
        return out

    @property
    def nbytes(self) -> int:
        f = self._read
        one = f.colour.nbytes + f.disparity.nbytes + f.xyz.nbytes + f.rgb.nbytes
        return 3 * one


__all__ = ["LiveFrame", "Mailbox"]
