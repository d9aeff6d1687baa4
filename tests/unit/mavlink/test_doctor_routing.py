"""`auv-edge doctor`'s MAVLink check behind an autopilot that routes by learned addresses
(``RoutingAutopilot``: ArduPilot's MAVLink_routing.cpp rules), with a running camera on
one link, a ground station on another and doctor on a third."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from mavlink_kit import (
    DirBackend,
    LoopThread,
    RoutingAutopilot,
    connect,
    free_udp_port,
    wait_for,
)

from edge.commands.doctor import PROBE_COMPID, PROBE_SYSID, check_mavlink
from edge.control.vehicle_link import VehicleLinkLoop
from edge.core.config import Config, MavlinkConfig, with_overrides

CAM_CHAN, GCS_CHAN, DOCTOR_CHAN = 0, 1, 2
CAMERA = (1, 100)


def doctor(ap: RoutingAutopilot, url: str = "") -> dict[str, Any]:
    """check_mavlink's results by name (without the BlueOS note on ids 100-105)."""
    cfg = with_overrides(Config(), {"mavlink.url": url or ap.url(DOCTOR_CHAN)})
    return {c.check: c for c in check_mavlink(cfg) if "BlueOS" not in c.detail}


def camera_beats(gcs: Any, seconds: float) -> int:
    """The camera's heartbeats a GCS on its link receives in ``seconds`` (it beats too, at
    1 Hz, as a ground station does); what queued up before is dropped first."""
    while True:
        try:
            gcs.port.recv(65535)
        except BlockingIOError:
            break
    n = 0
    end = time.monotonic() + seconds
    next_hb = 0.0
    while time.monotonic() < end:
        if time.monotonic() >= next_hb:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            next_hb = time.monotonic() + 1.0
        m = wait_for(gcs, lambda m: m.get_type() == "HEARTBEAT", 0.1)
        if m is not None and (m.get_srcSystem(), m.get_srcComponent()) == CAMERA:
            n += 1
    return n


def test_doctor_sees_a_running_camera_and_leaves_its_routes_alone(tmp_path: Path) -> None:
    with RoutingAutopilot(channels=3) as ap:
        loop = VehicleLinkLoop(
            MavlinkConfig(url=ap.url(CAM_CHAN), index_file=str(tmp_path / "idx.json")),
            DirBackend(tmp_path / "rec"),
        )
        with LoopThread(loop):
            gcs = connect(ap.url(GCS_CHAN), 255, 190)
            try:
                assert camera_beats(gcs, 6.0) >= 2  # 1 Hz through the autopilot (3x slack)
                checks = doctor(ap)
                assert checks["mavlink"].status == "pass", checks["mavlink"]
                cid = checks["mavlink.component_id"]
                assert cid.status == "fail" and "already sends heartbeats" in cid.detail, cid
                assert camera_beats(gcs, 6.0) >= 2  # as they were
                # a client on doctor's port afterwards hears the camera too
                late = connect(ap.url(DOCTOR_CHAN), 253, 190)
                try:
                    assert camera_beats(late, 6.0) >= 2
                finally:
                    late.close()
            finally:
                gcs.close()
        # doctor spoke only as its own ground station id, never as the camera's
        doctor_routes = {(s, c) for s, c, ch in ap.routes if ch == DOCTOR_CHAN}
        assert (PROBE_SYSID, PROBE_COMPID) in doctor_routes and CAMERA not in doctor_routes


def test_doctor_says_free_when_no_camera_runs() -> None:
    with RoutingAutopilot(channels=3) as ap:
        checks = doctor(ap)
    assert checks["mavlink"].status == "pass", checks["mavlink"]
    cid = checks["mavlink.component_id"]
    assert cid.status == "pass" and "100 is free on system 1" in cid.detail, cid


def test_doctor_listens_first_where_traffic_comes_unasked(tmp_path: Path) -> None:
    """Where the autopilot's link speaks by itself (a serial line, a router's client
    endpoint: here doctor binds a port the autopilot's third link sends to), doctor hears
    the camera and never says a word."""
    port = free_udp_port()
    with RoutingAutopilot(channels=3) as ap:
        ap.peers[DOCTOR_CHAN] = ("127.0.0.1", port)
        loop = VehicleLinkLoop(
            MavlinkConfig(url=ap.url(CAM_CHAN), index_file=str(tmp_path / "idx.json")),
            DirBackend(tmp_path / "rec"),
        )
        with LoopThread(loop):
            checks = doctor(ap, f"udpin:127.0.0.1:{port}")
        routes = list(ap.routes)
    assert checks["mavlink"].status == "pass", checks["mavlink"]
    assert checks["mavlink.component_id"].status == "fail", checks["mavlink.component_id"]
    assert [r for r in routes if r[2] == DOCTOR_CHAN] == []  # it never spoke
