"""sd_notify on a real NOTIFY_SOCKET: READY=1 after the first frame, STATUS with the frame
rate, WATCHDOG=1 at half of WATCHDOG_USEC while every loop makes progress; a compute stage
stalled on purpose (an ``on_frame`` callback that blocks, in the compute thread) stops the
pings within the interval, and a live camera that goes silent does not.

The runtime runs in this process on the simulated rig (census cost, 64x64) with the
environment systemd would give it; the test is the service manager's end of the socket.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from edge.camera import FrameInfo, PinholeRig, SourceDefaults
from edge.camera.sources import SimSource
from edge.core.config import Config, with_overrides
from edge.runtime.app import Runtime
from edge.runtime.compose import build_runtime
from edge.runtime.pool import FrameSlot

WATCHDOG_S = 3.0


def _cfg(tmp_path: Path) -> Config:
    over = {
        "stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 16,
        "stereo.median": 0, "camera.width": 64, "camera.height": 64, "camera.fps": 10.0,
        "camera.sim.bubbles": False, "projector.port": "",
        "recorder.directory": str(tmp_path), "runtime.health_period_s": 0.2,
    }  # fmt: skip
    return with_overrides(Config(), over)


class Manager:
    """The service manager's end: a bound AF_UNIX datagram socket, each message stamped."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            with self._lock:
                self.messages.append((time.monotonic(), data.decode()))

    def times(self, field: str) -> list[float]:
        """Arrival times of the messages holding ``field`` (a line: "WATCHDOG=1")."""
        with self._lock:
            return [t for t, m in self.messages if field in m.split("\n")]

    def lines(self, prefix: str) -> list[str]:
        with self._lock:
            return [ln for _, m in self.messages for ln in m.split("\n") if ln.startswith(prefix)]

    def wait(self, what: str, cond: Any, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if cond():
                return
            time.sleep(0.05)
        pytest.fail(f"{what}: not within {timeout_s} s; got {self.messages[-5:]}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()


@pytest.fixture
def manager(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    path = tmp_path / "notify"
    m = Manager(path)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    monkeypatch.setenv("WATCHDOG_USEC", str(int(WATCHDOG_S * 1e6)))
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    yield m
    m.close()


def _start(rt: Runtime) -> tuple[threading.Event, threading.Thread, list[BaseException]]:
    stop = threading.Event()
    errors: list[BaseException] = []

    def run() -> None:
        try:
            rt.run(stop)
        except BaseException as exc:
            errors.append(exc)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return stop, t, errors


@pytest.mark.realtime
def test_ready_after_first_frame_status_pings_and_a_stalled_compute_stops_them(
    tmp_path: Path, manager: Manager
) -> None:
    rt = build_runtime(_cfg(tmp_path))
    first_done: list[float] = []
    stall, stalled_at, release = threading.Event(), [], threading.Event()

    def on_frame(slot: FrameSlot) -> None:  # runs in the compute thread
        if not first_done:
            time.sleep(1.0)  # a slow first frame: READY must wait for it
            first_done.append(time.monotonic())
        if stall.is_set():
            stalled_at.append(time.monotonic())
            release.wait(60)  # the compute stage hangs here

    rt.on_frame.append(on_frame)
    stop, thread, errors = _start(rt)
    try:
        manager.wait("READY=1", lambda: manager.times("READY=1"), 120)
        ready_t = manager.times("READY=1")[0]
        assert first_done and ready_t > first_done[0]
        assert not [t for t in manager.times("WATCHDOG=1") if t < first_done[0]]
        manager.wait("3 pings", lambda: len(manager.times("WATCHDOG=1")) >= 3, 60)
        status = manager.lines("STATUS=running")
        assert status and " frames/s" in status[-1], status
        float(status[-1].split("STATUS=running: ")[1].split(" ")[0])  # the rate is a number

        stall.set()
        manager.wait("the stall", lambda: bool(stalled_at), 30)
        t_stall = stalled_at[0]
        time.sleep(3 * WATCHDOG_S)  # systemd would have restarted the service by now
        pings = manager.times("WATCHDOG=1")
        after = [t for t in pings if t > t_stall]
        # the last ping is at most one interval after compute's last progress (+ generous
        # scheduling slack on a loaded machine), and none come after it
        assert all(t <= t_stall + WATCHDOG_S + 1.0 for t in after), (t_stall, after)
        assert pings[-1] < time.monotonic() - WATCHDOG_S
        # the other loops were not the ones stuck: STATUS goes on, without WATCHDOG=1
        assert [t for t, m in manager.messages if t > t_stall + WATCHDOG_S + 1.0]
    finally:
        stop.set()
        release.set()
        thread.join(timeout=60)
    assert not thread.is_alive() and errors == []
    assert manager.lines("STOPPING=1")


class GoesSilent(SourceDefaults):
    """A live camera (wrapping the sim rig's frames) that stops delivering once ``silent``
    is set: ``read`` then waits out its timeout and returns None, as OpenCVSource does."""

    name, live, calibrated = "silent", True, True

    def __init__(self, size: tuple[int, int]) -> None:
        self.inner = SimSource(size, fps=10.0, bubbles=False, realtime=True)
        self.size = size
        self.calibration: PinholeRig = self.inner.calibration
        self.stall_s = self.inner.stall_s  # camera.opencv.timeout_s's default
        self.silent = threading.Event()

    def open(self) -> None:
        self.inner.open()

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None:
        if self.silent.is_set():
            time.sleep(timeout_s)
            return None
        return self.inner.read(left, right, timeout_s, colour=colour)

    def close(self) -> None:
        self.inner.close()


@pytest.mark.realtime
def test_a_camera_that_goes_silent_does_not_stop_the_pings(
    tmp_path: Path, manager: Manager
) -> None:
    src = GoesSilent((64, 64))
    rt = build_runtime(_cfg(tmp_path), source=src)
    stop, thread, errors = _start(rt)
    try:
        manager.wait("READY=1", lambda: manager.times("READY=1"), 120)
        src.silent.set()
        t0 = time.monotonic()
        time.sleep(3 * WATCHDOG_S)
        # no frames for three intervals: a camera fault in health, not a hung process
        assert len([t for t in manager.times("WATCHDOG=1") if t > t0 + WATCHDOG_S]) >= 2
        assert "camera" in rt.health_snapshot()["faults"]
    finally:
        stop.set()
        thread.join(timeout=60)
        src.close()
    assert errors == []


def test_no_notify_socket_no_messages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    cfg = with_overrides(_cfg(tmp_path), {"camera.sim.realtime": False})
    summary = build_runtime(cfg, frames=3).run()
    assert summary.frames_processed == 3  # and no socket was opened (filterwarnings = error)
