"""edge.runtime.side: the side loops see narrow interfaces and never make a peer wait."""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from edge.runtime.channels import HealthBoard, NoticeBoard, PhotoDesk, RecordingSwitch
from edge.runtime.side import ProjectorLoop, RuntimeBackend, link_health


class Report:
    """A SideReport that keeps what it is told (thread-safe enough: list.append)."""

    def __init__(self) -> None:
        self.published: list[tuple[str, dict[str, Any], int | None]] = []
        self.faults: dict[str, str | None] = {}

    def publish(self, topic: str, obj: dict[str, Any], stamp_ns: int | None = None) -> None:
        self.published.append((topic, obj, stamp_ns))

    def fault(self, key: str, message: str | None) -> None:
        self.faults[key] = message


def _wait(cond: Any, timeout_s: float = 30.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError("timed out")


def test_follow_returns_at_once_when_the_projector_line_is_dead() -> None:
    master, slave = os.openpty()  # a real pty nobody answers on: a dead projector
    report = Report()
    loop = ProjectorLoop(os.ttyname(slave), 80.0, 0, 2.0, report=report)
    try:
        loop.open()
        worst = 0.0
        for on in (True, False, True, False, True):
            t0 = time.perf_counter()
            loop.follow(on)
            worst = max(worst, time.perf_counter() - t0)
        assert worst < 1.0, worst  # the driver's retries (2 s timeouts) run elsewhere
        _wait(lambda: report.faults.get("projector"))  # the apply thread tried and said why
        assert loop._thread is not None and loop._thread.is_alive()
    finally:
        t0 = time.monotonic()
        loop.close()
        assert time.monotonic() - t0 < 20.0
        os.close(master)
        os.close(slave)
    assert loop._thread is not None and not loop._thread.is_alive()


def test_projector_status_is_stamped_with_the_runtime_clock() -> None:
    from firmware_interface.projector.emulator import serve_emulator

    report = Report()
    with serve_emulator() as emu:
        loop = ProjectorLoop(emu.port_path, 50.0, 0, 2.0, report=report)
        try:
            loop.open()
            loop.follow(True)
            _wait(lambda: loop.driver.status().output_on)
            _wait(lambda: loop.driver.status().stamp_ns)
            before = time.time_ns()
            summary = loop.publish()
            after = time.time_ns()
        finally:
            loop.close()
    assert summary["connected"] and summary["output_on"]
    topic, st, stamp = report.published[-1]
    assert topic == "/projector/status"
    assert stamp is not None and before <= stamp <= after  # log time: Unix ns
    # the driver's monotonic read time became Unix time, a little before now
    assert before - 5_000_000_000 < st["stamp_ns"] <= after


def _backend(tmp_path: Path, health: HealthBoard | None = None) -> tuple[RuntimeBackend, Any]:
    parts = {
        "switch": RecordingSwitch(False, time.time_ns),
        "photos": PhotoDesk(time.time_ns),
        "notices": NoticeBoard(),
        "health": health or HealthBoard(),
        "report": Report(),
    }
    be = RuntimeBackend(**parts, healthy=lambda: True, recording_dir=tmp_path)
    return be, parts


def test_backend_switches_and_asks_without_waiting(tmp_path: Path) -> None:
    be, parts = _backend(tmp_path)
    assert not be.recording()
    be.set_recording(True, "video start")
    assert be.recording() and parts["switch"].reason == "video start"
    be.request_photo(3)
    assert parts["photos"].pending() == 1 and be.poll_photos() == []
    parts["notices"].post(4, "uncalibrated")
    assert be.notices() == [(4, "uncalibrated")] and be.notices() == []
    st = be.storage()
    assert st.total_mib > 0 and 0 <= st.available_mib <= st.total_mib


def test_backend_health_has_no_nan_and_only_real_values(tmp_path: Path) -> None:
    board = HealthBoard()
    be, _ = _backend(tmp_path, board)
    assert be.health() == {}  # before the first snapshot: nothing, not NaN
    board.set({"fps": 1.5, "cpu_temp_c": None, "latency_ms": {"total": 640.0},
               "valid_ratio": float("nan"), "ram_used_mib": 900.0, "ram_total_mib": 4096.0,
               "cpu_load_pct": 73.5, "calibrated": False, "disk_free_mb": 1000.0})  # fmt: skip
    h = be.health()
    assert all(math.isfinite(v) for v in h.values())
    assert h == {"fps": 1.5, "latency_ms": 640.0, "ram_used_mib": 900.0,
                 "ram_total_mib": 4096.0, "cpu_load_pct": 73.5, "calibrated": 0.0,
                 "disk_free_mb": 1000.0}  # fmt: skip


def test_link_health_ignores_booleans_and_strings() -> None:
    assert link_health({"fps": True, "valid_ratio": "x", "target_range_m": 0.8}) == {
        "target_range_m": 0.8
    }


@pytest.mark.parametrize("n", [200])
def test_backend_calls_are_safe_from_many_threads(tmp_path: Path, n: int) -> None:
    be, parts = _backend(tmp_path)
    errors: list[BaseException] = []

    def use(k: int) -> None:
        try:
            for i in range(n):
                be.set_recording(i % 2 == 0, f"t{k}")
                be.request_photo(k * n + i)
                be.poll_photos()
                be.notices()
        except BaseException as exc:  # pragma: no cover
            errors.append(exc)

    ts = [threading.Thread(target=use, args=(k,)) for k in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert errors == []
    assert parts["photos"].pending() == parts["photos"].capacity  # the rest failed as "busy"
