"""edge.runtime.side: the side loops see narrow interfaces and never make a peer wait."""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from edge.control.projector import ProjectorLoop
from edge.runtime.channels import HealthBoard, NoticeBoard, PhotoDesk, RecordingSwitch
from edge.runtime.side import RuntimeBackend, link_health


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


@pytest.mark.realtime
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


@pytest.mark.realtime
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
    assert be.photo_desk is parts["photos"]  # the camera component asks the desk itself
    be.photo_desk.request_photo(3)
    assert parts["photos"].pending() == 1 and be.photo_desk.poll_photos() == []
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
                be.photo_desk.request_photo(k * n + i)
                be.photo_desk.poll_photos()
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


# --- issue 25 item 6: a lost link says what, since when and where ------------------------

S = 1_000_000_000


def _rec_clock() -> int:
    """The recording's clock in these tests: Unix ns three days off the wall clock (the link's
    faults must be stamped with it, not with time.time)."""
    return time.time_ns() + 3 * 86_400 * S


def _utc_ns(text: str) -> int:
    """The stamp of a "2026-12-23T23:41:02.345Z" in a message (edge.runtime.channels.utc_text)."""
    import datetime as dt

    when = dt.datetime.strptime(text, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=dt.timezone.utc)
    return round(when.timestamp() * 1000) * 1_000_000


def _vehicle_link(tmp_path: Path, url: str) -> tuple[Any, Report]:
    from edge.core.config import MavlinkConfig
    from edge.runtime.side import VehicleLink

    be, parts = _backend(tmp_path)
    m = MavlinkConfig(url=url, index_file=str(tmp_path / "index.json"))
    return VehicleLink(m, (120, 160), be, clock_ns=_rec_clock), parts["report"]


def _supervised(link: Any, report: Report, cond: Any, timeout_s: float = 30.0) -> Any:
    """Run the supervisor's 1 Hz look (faster here) until ``cond(report)`` holds."""

    def look() -> Any:
        link.supervise()
        return cond(report)

    return _wait(look, timeout_s)


@pytest.mark.realtime
def test_silent_autopilot_is_a_fault_saying_whose_since_when_and_where(tmp_path: Path) -> None:
    """The autopilot's heartbeats stop (its telemetry goes on): an ``autopilot`` fault names
    its system id, the time of its last heartbeat on the recording's clock and the address;
    when the heartbeats come back the fault clears and health's link status says when."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mavlink"))
    from mavlink_kit import FakeAutopilot, free_udp_port

    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    link, report = _vehicle_link(tmp_path, url)
    link.start(report)
    try:
        with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=3.0) as ap:
            _wait(lambda: link.supervise()["link_ok"])
            assert report.faults == {"link": None, "autopilot": None}
            ap.heartbeats = False
            msg = _supervised(link, report, lambda r: r.faults.get("autopilot"))
            assert ap.last_heartbeat_ns is not None  # just before the last one went out
            last_sent = ap.last_heartbeat_ns[1] + 3 * 86_400 * S  # on the recording's clock
            head, _, tail = msg.partition(" since ")
            assert head == "no heartbeat from autopilot 1"
            stamp, _, where = tail.partition(" on ")
            assert where == url
            # the last heartbeat's arrival, to the ms of the text: a few ms after it was sent,
            # 1 s allowed (the link thread runs niced)
            assert last_sent - 0.01 * S <= _utc_ns(stamp) <= last_sent + 1.0 * S
            assert report.faults["link"] is None  # the socket is fine: only the autopilot
            ap.heartbeats = True
            _supervised(link, report, lambda r: r.faults.get("autopilot") is None)
            st = link.supervise()
            assert st["link_ok"] and st["outages"] == 1
            lost, _, back = st["last_outage"].partition("; back at ")
            assert lost == msg
            back_at, _, took = back.partition(" after ")
            assert _utc_ns(back_at) > _utc_ns(stamp)
            assert float(took.removesuffix(" s")) >= 2.5  # the heartbeat timeout, at least
    finally:
        link.close()


def test_failed_transport_is_a_fault_until_it_reconnects(tmp_path: Path) -> None:
    """``tcp:`` to an autopilot whose server is not up: a ``link`` fault at start (the
    address, since when, the error); the server comes up: cleared; it goes away again (the
    socket fails mid-run): a new fault, with a later "since"."""
    import socket

    from pymavlink import mavutil

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    url = f"tcp:127.0.0.1:{port}"
    link, report = _vehicle_link(tmp_path, url)
    t0 = _rec_clock()
    link.start(report)  # connecting out: a peer not there is a fault, not a failed start
    try:
        msg = report.faults.get("link")
        assert msg is not None and msg.startswith(f"{url} down since "), msg
        assert "refused" in msg.lower()
        first = _utc_ns(msg.split(" since ", 1)[1].split(": ", 1)[0])
        assert t0 - 1_000_000 <= first <= _rec_clock()
        server = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=1)
        try:
            _supervised(link, report, lambda r: r.faults.get("link") is None)
            assert "back at" in link.supervise()["last_outage"]
        finally:
            server.close()  # the autopilot goes away: the open socket fails
        again = _supervised(link, report, lambda r: r.faults.get("link"))
        assert again.startswith(f"{url} down since ")
        assert _utc_ns(again.split(" since ", 1)[1].split(": ", 1)[0]) > first
        assert link.supervise()["outages"] == 2
    finally:
        link.close()
