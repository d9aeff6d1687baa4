"""VehicleLinkLoop on real loopback UDP: heartbeat, health, policy, index, config, flood."""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import pytest
from mavlink_kit import (
    DirBackend,
    FakeAutopilot,
    LoopThread,
    command_long,
    connect,
    free_udp_port,
    wait_for,
)

from edge.control.policy import CapturePolicyConfig
from edge.control.vehicle_link import ImageIndexStore, VehicleLinkConfig, VehicleLinkLoop
from edge.core.errors import ConfigError, FormatError, LinkError

REPO = Path(__file__).resolve().parents[3]


def cfg(port: int, tmp: Path, **kw: object) -> VehicleLinkConfig:
    return VehicleLinkConfig(url=f"udpin:127.0.0.1:{port}", index_path=str(tmp / "idx.json"), **kw)  # type: ignore[arg-type]


def of_type(t: str, compid: int = 100):
    return lambda m: m.get_type() == t and m.get_srcComponent() == compid


def test_heartbeat_only_while_healthy_and_health_values(tmp_path: Path) -> None:
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec")
    loop = VehicleLinkLoop(cfg(port, tmp_path), be)
    with LoopThread(loop):
        gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            hb = wait_for(gcs, of_type("HEARTBEAT"), 5)
            assert hb is not None and (hb.type, hb.autopilot) == (30, 8)
            names = set()
            deadline = time.monotonic() + 5
            while len(names) < 6 and time.monotonic() < deadline:
                m = wait_for(gcs, of_type("NAMED_VALUE_FLOAT"), 2)
                if m is not None:
                    names.add(m.name)
                    if m.name == "fps":
                        assert m.value == pytest.approx(9.5)
            assert names == {"fps", "latency_ms", "valid", "range_m", "cpu_temp", "disk_mb"}
            assert wait_for(gcs, of_type("ONBOARD_COMPUTER_STATUS"), 3) is not None
            be.is_healthy = False
            time.sleep(1.2)  # a heartbeat may have been on its way
            while gcs.recv_msg() is not None:
                pass
            assert wait_for(gcs, of_type("HEARTBEAT"), 2.5) is None
            assert wait_for(gcs, of_type("NAMED_VALUE_FLOAT"), 2.5) is not None  # health goes on
        finally:
            gcs.close()


def test_auto_policy_records_and_stops_on_link_lost(tmp_path: Path) -> None:
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec")
    policy = CapturePolicyConfig(mode="auto", min_depth_m=1.0, max_depth_m=20.0)
    loop = VehicleLinkLoop(cfg(port, tmp_path, heartbeat_timeout_s=1.0, policy=policy), be)
    with LoopThread(loop):
        gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            with FakeAutopilot(f"udpout:127.0.0.1:{port}", armed=True, depth_m=5.0) as ap:
                txt = wait_for(gcs, of_type("STATUSTEXT"), 5)
                assert txt is not None and "recording: armed in depth window" in txt.text
                assert be.recording() and loop.link.system_id == 1
                assert be.states and abs(be.states[-1].pose.depth_m - 5.0) < 0.01
                ap.heartbeats = False  # the autopilot goes quiet, telemetry too after exit
                txt = wait_for(gcs, of_type("STATUSTEXT"), 5)
                assert txt is not None and "autopilot link lost" in txt.text
                assert txt.severity == 4 and not be.recording()
        finally:
            gcs.close()


def test_image_index_survives_a_restart(tmp_path: Path) -> None:
    port = free_udp_port()
    for expected in (0, 1):
        be = DirBackend(tmp_path / f"rec{expected}")
        loop = VehicleLinkLoop(cfg(port, tmp_path), be)
        with LoopThread(loop):
            gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
            try:
                command_long(gcs, 2000, 0, 0, 1, 1)
                m = wait_for(gcs, of_type("CAMERA_IMAGE_CAPTURED"), 5)
                assert m is not None and m.image_index == expected
            finally:
                gcs.close()
    assert json.loads((tmp_path / "idx.json").read_text()) == {"next_image_index": 2}
    (tmp_path / "idx.json").write_text("{broken")
    with pytest.raises(FormatError):
        ImageIndexStore(tmp_path / "idx.json").load()


def test_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"mavlink\.url"):
        VehicleLinkConfig(url="udpin:nowhere")
    with pytest.raises(ConfigError, match=r"mavlink\.url"):
        VehicleLinkConfig(url="http://x:1")
    # the camera's component id follows the link's
    c = VehicleLinkConfig(url="udpout:127.0.0.1:14550", component_id=101, allowed_sysids=(255,))
    assert c.camera.component_id == 101 and c.allowed_sysids == (255,)


def test_port_in_use_is_a_link_error(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        loop = VehicleLinkLoop(cfg(port, tmp_path), DirBackend(tmp_path / "rec"))
        with pytest.raises(LinkError, match=str(port)):
            loop.open()


def test_step_keeps_up_with_a_flood_and_counts_drops(tmp_path: Path) -> None:
    """5,000 messages/s + garbage for 2 s: a command mid-flood is still answered."""
    sys.path.insert(0, str(REPO / "bench"))
    import mavlink_flood

    r = mavlink_flood.self_test(5000, 2.0, tmp_path / "rec")
    assert r["sent"]["messages"] > 8000
    assert r["photo_command_acked"] and r["photos"] == 1
    assert r["loop_errors"] == 0
    assert r["framed_packets"] >= 0.95 * r["sent"]["messages"]  # nearly all read and framed
    d = r["dropped"]
    assert d["filtered"] > 0.5 * r["sent"]["messages"] and d["garbage_bytes"] > 10_000
    # commands for other components go with the framer's payload filter, never decoded
    assert d["commands_not_for_us"] == 0 and d["filtered"] > 0.6 * r["sent"]["messages"]
