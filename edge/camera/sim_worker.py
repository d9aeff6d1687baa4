"""The simulated rig in a process of its own: the runtime's memory is the pipeline's.

A real camera renders nothing in the runtime's process; the simulator allocates tens of MB
of temporaries per 640x480 frame, and sharing a heap with the pipeline would make the
runtime's peak RSS wander with them. :class:`SimWorker` starts a ``spawn`` child that owns
the :class:`edge.sim.rig.SimRig`, renders frame ``i`` on request into a shared-memory pair
of images, and answers with the target's depth. One frame in flight; the parent copies out.

Signals. The child is the parent's device, not a process of its own: it ignores SIGINT and
SIGTERM (a Ctrl-C in a terminal and systemd's stop reach the whole process group) and ends
when the parent closes the pipe, or when the parent dies (the pipe's end closes with it).
The parent alone decides when the run ends, so it can close its recording and print its
summary. The signals are blocked in the parent while the child is spawned, so that the
child starts with them blocked (pending ones wait for the parent, not lost) and cannot be
interrupted before ``_main`` ignores them: the pattern of multiprocessing's resource
tracker.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import signal
from multiprocessing import shared_memory
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from edge.camera import SourceError
from edge.core.memory import pin_malloc, trim

# what a group signal sends; the child ignores them, the parent handles them
_GROUP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _ignore_group_signals() -> None:
    for sig in _GROUP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _GROUP_SIGNALS)


def shm_name_prefix(pid: int) -> str:
    """The start of the names of the shared-memory segments a runtime of process ``pid``
    makes (``/dev/shm/auv-edge-sim-PID-...``)."""
    return f"auv-edge-sim-{pid}-"


def _main(
    conn: Connection, shm_name: str, size: tuple[int, int], kwargs: dict[str, Any], clip: int
) -> None:
    _ignore_group_signals()
    # a frame's tens of MB of temporaries as mmaps that go back when freed, not heap arenas
    # that fragment and creep (edge.core.memory); the runtime's process does the same
    pin_malloc()
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        from edge.sim.clip import Clip
        from edge.sim.rig import SimRig

        h, w = size
        views = np.ndarray((2, h, w), np.uint8, buffer=shm.buf)
        try:
            rig = SimRig(size, **kwargs)
            played = Clip.open_or_render(rig, clip, kwargs) if clip else None
        except Exception as exc:  # reported to the parent as a SourceError
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            return
        conn.send(("ready", rig.focal_px))
        while True:
            try:
                i = conn.recv()
            except (EOFError, OSError):  # the parent closed the pipe or died
                return
            if i is None:
                return
            if played is not None:  # the clip, looped: frame i is clip frame i mod N
                k = int(i) % played.frames
                views[0], views[1] = played.pair(k)
                z = float(played.depth_m[k])
            else:
                f = rig.frame(int(i))
                views[0] = f.left
                views[1] = f.right
                z = rig.pose(int(i))[2]
            try:
                conn.send(("frame", z))
            except OSError:  # the parent went away while this frame rendered
                return
            if played is None:  # a rendered frame's small blocks strand heap pages: return them
                trim()
    finally:
        del views
        shm.close()


class SimWorker:
    """``render(i, left, right) -> target depth (m)``; ``close()`` ends the child.

    ``clip`` > 0: the child plays the rig's first ``clip`` frames in a loop, pre-rendered
    once (``edge.sim.clip``: cached on disk, so only the first run renders them; the start
    waits for that), instead of rendering every frame beside the pipeline."""

    def __init__(
        self,
        size: tuple[int, int],
        kwargs: dict[str, Any],
        start_timeout_s: float = 120.0,
        *,
        clip: int,
    ):
        h, w = size
        self.size = (h, w)
        # named after this process, so a leak check can tell its own segments from others'
        self._shm = shared_memory.SharedMemory(
            name=shm_name_prefix(os.getpid()) + secrets.token_hex(4), create=True, size=2 * h * w
        )
        self._views = np.ndarray((2, h, w), np.uint8, buffer=self._shm.buf)
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_main, args=(child, self._shm.name, self.size, kwargs, clip), daemon=True,
            name="auv-edge-sim",
        )  # fmt: skip
        # the child inherits the blocked mask across spawn's exec (see the module docstring);
        # the parent gets any signal that came meanwhile as soon as the mask is restored
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _GROUP_SIGNALS)
        try:
            self._proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        child.close()
        # a clip to render first: ~0.15 s a 640x480 frame on one core (a loaded one: more)
        start_timeout_s += 0.5 * clip * h * w / (480 * 640)
        try:
            kind, value = self._recv(start_timeout_s)
        except BaseException:
            self.close()
            raise
        if kind != "ready":
            self.close()
            raise SourceError("sim", str(value))
        self.focal_px = float(value)

    def _recv(self, timeout_s: float) -> tuple[str, Any]:
        if not self._conn.poll(timeout_s):
            raise SourceError("sim", f"the simulator process did not answer in {timeout_s:.0f} s")
        try:
            msg: tuple[str, Any] = self._conn.recv()
        except (EOFError, OSError):
            raise SourceError("sim", "the simulator process ended") from None
        return msg

    def render(
        self, index: int, left: np.ndarray, right: np.ndarray, timeout_s: float = 60.0
    ) -> float:
        try:
            self._conn.send(index)
        except OSError:  # killed (SIGKILL, OOM): a camera fault, not the run's end
            raise SourceError("sim", "the simulator process ended") from None
        kind, value = self._recv(timeout_s)
        if kind != "frame":
            raise SourceError("sim", str(value))
        left[...] = self._views[0]
        right[...] = self._views[1]
        return float(value)

    def close(self) -> None:
        try:
            if self._proc.is_alive():
                self._conn.send(None)
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=5.0)
        except (OSError, ValueError):
            pass
        finally:
            self._conn.close()
            del self._views
            self._shm.close()
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass


__all__ = ["SimWorker"]
