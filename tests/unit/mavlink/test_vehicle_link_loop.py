"""VehicleLinkLoop on real loopback UDP: heartbeat, health, policy, index, config, flood."""

from __future__ import annotations

import dataclasses
import gc
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from fakeclock import FakeClock
from mavlink_kit import (
    DirBackend,
    FakeAutopilot,
    LoopThread,
    command_long,
    connect,
    free_udp_port,
    poll,
    wait_for,
)

from edge.control.policy import CapturePolicyConfig
from edge.control.vehicle_link import ImageIndexStore, VehicleLinkLoop
from edge.core.config import MavlinkConfig
from edge.core.errors import ConfigError, FormatError, LinkError
from firmware_interface.mavlink import messages as M

REPO = Path(__file__).resolve().parents[3]


def cfg(port: int, tmp: Path, **kw: object) -> MavlinkConfig:
    return MavlinkConfig(url=f"udpin:127.0.0.1:{port}", index_file=str(tmp / "idx.json"), **kw)  # type: ignore[arg-type]


def _seconds(text: str) -> float:
    """The "N s" of "... heartbeat for N s"."""
    return float(text.rsplit(" for ", 1)[1].removesuffix(" s"))


def of_type(t: str, compid: int = 100):
    return lambda m: m.get_type() == t and m.get_srcComponent() == compid


@pytest.mark.realtime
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
            assert wait_for(gcs, of_type("NAMED_VALUE_FLOAT"), 3.0) is not None  # health goes on
        finally:
            gcs.close()


@pytest.mark.realtime
def test_auto_policy_records_and_stops_on_link_lost(tmp_path: Path) -> None:
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec")
    policy = CapturePolicyConfig(mode="auto", min_depth_m=1.0, max_depth_m=20.0)
    loop = VehicleLinkLoop(cfg(port, tmp_path, heartbeat_timeout_s=1.0, capture=policy), be)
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
                assert txt is not None and "stopped: no autopilot heartbeat for " in txt.text
                assert _seconds(txt.text) >= 1.0  # past the 1 s limit, and says by how much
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


def _photo_then_heartbeats(loop: VehicleLinkLoop, port: int) -> tuple[object, list[object], int]:
    """A photo through a pymavlink GCS: its CAMERA_IMAGE_CAPTURED, the STATUSTEXTs and the
    camera heartbeats counted over the 6 s after it (2 beats at 1 Hz take up to 2 s: 3x)."""
    with LoopThread(loop):
        gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            assert wait_for(gcs, of_type("HEARTBEAT"), 5) is not None
            command_long(gcs, 2000, 0, 0, 1, 1)
            texts: list[object] = []

            def captured_or_text(m: object) -> bool:
                if m.get_type() == "STATUSTEXT":  # type: ignore[attr-defined]
                    texts.append(m)
                return of_type("CAMERA_IMAGE_CAPTURED")(m)

            cap = wait_for(gcs, captured_or_text, 5)
            beats = 0
            end = time.monotonic() + 6.0
            while time.monotonic() < end:
                m = wait_for(gcs, lambda m: m.get_type() in ("HEARTBEAT", "STATUSTEXT"), 0.2)
                if m is None or m.get_srcComponent() != 100:
                    continue
                if m.get_type() == "STATUSTEXT":
                    texts.append(m)
                else:
                    beats += 1
        finally:
            gcs.close()
    return cap, texts, beats


@pytest.mark.realtime
def test_index_folder_is_made_and_the_link_beats_on(tmp_path: Path) -> None:
    """``run -o ELSEWHERE`` with the default ``recordings/.image_index.json``: its folder did
    not exist, the save raised in every round after the first photo and no heartbeat or
    answer went out again (MAVSDK: "Heartbeats from system 1 timed out")."""
    port = free_udp_port()
    idx = tmp_path / "not" / "yet" / ".image_index.json"
    loop = VehicleLinkLoop(MavlinkConfig(url=f"udpin:127.0.0.1:{port}", index_file=str(idx)),
                           DirBackend(tmp_path / "rec"))  # fmt: skip
    cap, _, beats = _photo_then_heartbeats(loop, port)
    assert cap is not None and cap.image_index == 0 and cap.capture_result == 1  # type: ignore[attr-defined]
    assert beats >= 2  # 1 Hz
    assert json.loads(idx.read_text()) == {"next_image_index": 1}
    assert loop.counters.index_errors == 0


@pytest.mark.realtime
def test_an_index_that_cannot_be_saved_is_a_warning_not_a_dead_link(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="edge.control")
    port = free_udp_port()
    (tmp_path / "a_file").write_text("not a folder")
    idx = tmp_path / "a_file" / ".image_index.json"
    loop = VehicleLinkLoop(MavlinkConfig(url=f"udpin:127.0.0.1:{port}", index_file=str(idx)),
                           DirBackend(tmp_path / "rec"))  # fmt: skip
    cap, texts, beats = _photo_then_heartbeats(loop, port)
    assert cap is not None and cap.capture_result == 1  # type: ignore[attr-defined]  # in the file
    assert beats >= 2
    warnings = [t.text for t in texts if "image index not saved" in t.text]  # type: ignore[attr-defined]
    assert len(warnings) == 1, [t.text for t in texts]  # type: ignore[attr-defined]  # once, not per retry
    assert loop.counters.index_errors >= 2  # retried while it lasted
    logged = [r for r in caplog.records if "image index" in r.getMessage()]
    assert len(logged) == 1 and logged[0].levelno == logging.WARNING
    assert loop.camera.next_index == 1


def test_config_errors(tmp_path: Path) -> None:
    """The loop takes ``[mavlink]`` as it is: what it cannot use is a ConfigError naming a
    key that a TOML file can hold."""
    be = DirBackend(tmp_path / "rec")
    for url in ("udpin:nowhere", "http://x:1"):
        with pytest.raises(ConfigError, match=r"^mavlink\.url: "):
            VehicleLinkLoop(MavlinkConfig(url=url, index_file=""), be)
    # the camera's component id and the allowed senders are the section's
    m = MavlinkConfig(url="udpout:127.0.0.1:14550", index_file="", component_id=101,
                      allowed_system_ids=(255,), command_rate_hz=7.0)  # fmt: skip
    loop = VehicleLinkLoop(m, be)
    assert loop.camera.config.component_id == 101 and loop.link.component_id == 101
    assert loop.guard.allowed == {255} and loop.guard.rate_hz == 7.0
    loop.close()


def test_port_in_use_is_a_link_error(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        loop = VehicleLinkLoop(cfg(port, tmp_path), DirBackend(tmp_path / "rec"))
        with pytest.raises(LinkError, match=str(port)):
            loop.open()


@pytest.mark.realtime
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


# --- issue 14: link lost, chatter, status only on change, true health ----------------------


def _child_autopilot(url: str, hb_log: Path) -> subprocess.Popen[bytes]:
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import mavlink_kit; "
        f"mavlink_kit.autopilot_main({url!r}, {str(hb_log)!r})"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-c", code], env=env)


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.realtime
@pytest.mark.parametrize(
    "transport,how",
    [
        ("tcp", signal.SIGKILL),
        ("tcp", signal.SIGSTOP),
        ("udp", signal.SIGKILL),
        ("udp", signal.SIGSTOP),
    ],
    ids=["tcp-kill", "tcp-stop", "udp-kill", "udp-stop"],
)
def test_recording_stops_within_3s_of_the_last_heartbeat(
    tmp_path: Path, transport: str, how: signal.Signals
) -> None:
    """An autopilot in another process (pymavlink ``tcpin:`` / ``udpout:``) is killed
    (the socket closes) or stopped (silent, the socket stays open) mid-recording:
    set_recording(False, "no autopilot heartbeat for 2.5 s") comes within 3 s of its last
    heartbeat, and over UDP a ground station still there hears it as a STATUSTEXT."""
    hb_log = tmp_path / "hb.txt"
    if transport == "tcp":
        port = _free_tcp_port()
        child = _child_autopilot(f"tcpin:127.0.0.1:{port}", hb_log)
        url = f"tcp:127.0.0.1:{port}"
    else:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
    be = DirBackend(tmp_path / "rec")
    policy = CapturePolicyConfig(mode="auto", min_depth_m=1.0, max_depth_m=20.0)
    loop = VehicleLinkLoop(
        MavlinkConfig(url=url, index_file=str(tmp_path / "idx.json"), capture=policy), be
    )
    gcs = None
    try:
        if transport == "tcp":
            poll(lambda: loop.link.open() is None, 10, "the autopilot's tcpin port")
        else:
            loop.open()
            child = _child_autopilot(f"udpout:127.0.0.1:{port}", hb_log)
            gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        with LoopThread(loop, open_first=False):
            poll(lambda: be.recording(), 15, "recording while armed at 5 m")
            time.sleep(1.5)  # a heartbeat or two more
            os.kill(child.pid, how)
            off = poll(lambda: [c for c in be.set_calls if not c[1]], 10, "recording off")
            last_hb = float(hb_log.read_text().split()[-1])
            took = off[0][0] - last_hb
            print(f"{transport} {how.name}: set_recording(False) {took:.3f} s after the last HB")
            assert off[0][2].startswith("no autopilot heartbeat for ")
            assert _seconds(off[0][2]) >= 2.5  # the limit, and by how much past it
            # the 2.5 s limit (exact: tests/unit/mavlink/test_mav_vehicle.py) and the link's
            # noticing, which the README's "within 3 s" gives 0.5 s: 3x that
            assert took < 2.5 + 3 * 0.5, took
            if gcs is not None:
                txt = wait_for(
                    gcs,
                    lambda m: m.get_type() == "STATUSTEXT" and "autopilot heartbeat" in m.text,
                    5,
                )
                assert txt is not None and txt.text == f"auv-edge stopped: {off[0][2]}"
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
        if gcs is not None:
            gcs.close()
        loop.close()


@pytest.mark.realtime
def test_tcp_reconnect_chatter_stays_off_stdout(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """A tcp: link to a closed port, stepped for a while: nothing on stdout (pymavlink
    print()s its reconnect chatter), no step blocks, and the outage is logged once."""
    port = _free_tcp_port()
    be = DirBackend(tmp_path / "rec")
    loop = VehicleLinkLoop(MavlinkConfig(url=f"tcp:127.0.0.1:{port}", index_file=""), be)
    caplog.set_level(logging.DEBUG, logger="firmware_interface.mavlink")
    loop.step()  # the first step imports pymavlink
    worst = 0.0
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:
        t0 = time.monotonic()
        loop.step()
        worst = max(worst, time.monotonic() - t0)
        time.sleep(0.01)
    loop.close()
    out, _err = capfd.readouterr()
    assert out == ""
    assert loop.counters.errors >= 2  # it did retry
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "refused" in warnings[0].getMessage().lower()
    assert worst < 1.0  # one refused connect; pymavlink's own retries sleep 1 s each


@pytest.mark.parametrize("scheme", ["udpin", "tcp"])
def test_a_failed_open_closes_its_socket_at_once(
    scheme: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """pymavlink's half-made connection sits in a reference cycle: its socket must be closed
    when the open fails, not by a collector pass (a full gc.collect() took 0.7 s on a large
    heap, in the thread that answers the ground station)."""
    from firmware_interface.mavlink.errors import MavlinkIOError
    from firmware_interface.mavlink.link import MavlinkLink

    # udpin: an address no interface has (bind fails); tcp: a closed loopback port
    device = "192.0.2.1:14550" if scheme == "udpin" else f"127.0.0.1:{_free_tcp_port()}"
    link = MavlinkLink(f"{scheme}:{device}", source_system=1, source_component=100)
    collections: list[object] = []
    monkeypatch.setattr(gc, "collect", lambda *a: collections.append(a) or 0)
    fds = set(os.listdir("/proc/self/fd"))
    with pytest.raises(MavlinkIOError):
        link.open(log_failure=False)
    assert set(os.listdir("/proc/self/fd")) == fds  # nothing left for the collector
    assert collections == []


def test_status_text_only_when_recording_really_changes(tmp_path: Path) -> None:
    """At the surface and idle: no "stopped: surfaced". A commanded start is news, the stop
    on surfacing is news, and then a change of reason while stopped is not."""
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec")
    loop = VehicleLinkLoop(cfg(port, tmp_path), be)
    with LoopThread(loop):
        gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        texts: list[str] = []

        def collect(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                m = wait_for(gcs, of_type("STATUSTEXT"), 0.1)
                if m is not None:
                    texts.append(m.text)

        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            with FakeAutopilot(f"udpout:127.0.0.1:{port}", armed=False, depth_m=0.2) as ap:
                collect(2.0)
                assert texts == []  # surfaced while nothing records: not news
                ap.depth_m = 5.0
                collect(0.5)
                command_long(gcs, 2500)  # VIDEO_START_CAPTURE
                collect(1.0)
                assert texts == ["auv-edge recording: commanded"]
                ap.depth_m = 0.2
                collect(1.5)
                assert texts[1:] == ["auv-edge stopped: surfaced: depth 0.20 m < 0.5 m"]
                ap.heartbeats = False  # the reason becomes "autopilot link lost"
                collect(4.0)
                assert loop.decision is not None
                assert loop.decision.reason == "autopilot link lost"
            assert texts[2:] == []
            assert [c[1:] for c in be.set_calls] == [
                (True, "commanded"),
                (False, "surfaced: depth 0.20 m < 0.5 m"),
            ]
        finally:
            gcs.close()


def test_a_refused_video_start_says_why(tmp_path: Path) -> None:
    """VIDEO_START_CAPTURE on a disk below the limit: DENIED, and a STATUSTEXT with the
    limit and the value (not a bare refusal the operator has to guess at)."""
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec")
    be.health_values["disk_free_mb"] = 500.0
    loop = VehicleLinkLoop(cfg(port, tmp_path), be)
    with LoopThread(loop):
        gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            poll(lambda: loop.counters.health_sent, 5, "the first health figures")
            command_long(gcs, 2500)  # VIDEO_START_CAPTURE
            got: dict[str, Any] = {}  # the STATUSTEXT goes out just before the ACK

            def keep(m: Any) -> bool:
                if of_type("COMMAND_ACK")(m) or (of_type("STATUSTEXT")(m) and "refused" in m.text):
                    got[m.get_type()] = m
                return len(got) == 2

            assert wait_for(gcs, keep, 5) is not None, got
            ack, txt = got["COMMAND_ACK"], got["STATUSTEXT"]
            assert (ack.command, ack.result) == (2500, 2)  # DENIED
            assert txt.text == "auv-edge refused: low disk: 500 MiB < 1024 MiB"
            assert not be.recording()
        finally:
            gcs.close()


@pytest.mark.realtime
def test_health_leaves_out_unknowns_and_onboard_status_is_true(tmp_path: Path) -> None:
    """No temperature sensor: no cpu_temp NAMED_VALUE_FLOAT (not NaN) and board temperature
    INT8_MAX ("unused"); CPU load, RAM and storage are the backend's real figures."""
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec")
    be.health_values = {"fps": 9.5, "cpu_load_pct": 37.4, "ram_used_mib": 1500.0,
                        "ram_total_mib": 3900.0, "calibrated": 1.0}  # fmt: skip
    loop = VehicleLinkLoop(cfg(port, tmp_path), be)
    with LoopThread(loop):
        gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            names: dict[str, float] = {}
            end = time.monotonic() + 3.5
            while time.monotonic() < end:
                m = wait_for(gcs, of_type("NAMED_VALUE_FLOAT"), 0.2)
                if m is not None:
                    names[m.name] = m.value
            assert set(names) == {"fps", "disk_mb", "cpu_pct", "ram_mib", "calibrated"}
            assert names["cpu_pct"] == pytest.approx(37.4, abs=1e-4)
            ocs = wait_for(gcs, of_type("ONBOARD_COMPUTER_STATUS"), 3)
            assert ocs is not None
            assert ocs.cpu_combined[0] == 37 and ocs.cpu_combined[1] in (37, 255)
            assert list(ocs.cpu_cores) == [255] * 8
            assert (ocs.ram_usage, ocs.ram_total) == (1500, 3900)
            assert ocs.temperature_board == 127
            real = be.storage()
            assert ocs.storage_total[0] == int(real.total_mib) and ocs.storage_usage[0] > 0
        finally:
            gcs.close()


def test_config_water_key(tmp_path: Path) -> None:
    m = MavlinkConfig(url="udpin:127.0.0.1:14550", water="fresh")
    assert m.water_density_kg_m3 == 997.0 and MavlinkConfig().water_density_kg_m3 == 1025.0
    with pytest.raises(ConfigError, match=r"mavlink\.water"):
        MavlinkConfig(water="brackish")
    loop = VehicleLinkLoop(
        dataclasses.replace(m, index_file=""),
        DirBackend(tmp_path / "rec"),
        resolution_px=(640, 480),
    )
    assert loop.tracker.water_density_kg_m3 == 997.0 and loop.camera.config.resolution_h_px == 640
    assert loop.tracker.heartbeat_timeout_s == m.heartbeat_timeout_s
    loop.close()


def test_autopilot_time_maps_onto_the_recording_clock(tmp_path: Path) -> None:
    """``clock_offset_ns`` of the states the runtime records (/vehicle/state) is against the
    recording's clock (the runtime's Unix ns, every MCAP log time), not the loop's monotonic
    one: ``time_boot_ms * 1e6 - clock_offset_ns`` is the recording's stamp of that autopilot
    moment, within half the TIMESYNC round trip, and still after the wall clock steps.

    Every clock is injected: the loop's (monotonic), the recording's (a Unix clock days off
    the real one) and the autopilot's boot clock; a real pymavlink autopilot on loopback UDP
    answers TIMESYNC as ArduPilot does (tc1 = its boot time in ns)."""
    S, MS = 1_000_000_000, 1_000_000
    port = free_udp_port()
    mono = FakeClock(7_000 * S)  # the loop's clock
    rec = [1_900_000_000 * S - mono()]  # recording clock = mono + rec[0]
    boot = 6_500 * S  # the autopilot booted at this loop time: its clock = mono - boot
    be = DirBackend(tmp_path / "rec")
    loop = VehicleLinkLoop(
        cfg(port, tmp_path), be,
        clock_ns=mono, wall_clock=lambda: (mono() + rec[0]) / 1e9,
    )  # fmt: skip
    loop.open()
    ap = connect(f"udpout:127.0.0.1:{port}", 1, 1)

    def step_until(what: str, cond: Any) -> None:
        end = time.monotonic() + 10  # real time only for the sockets
        while not cond():
            assert time.monotonic() < end, what
            loop.step()
            time.sleep(0.01)

    try:
        ap.mav.heartbeat_send(12, 3, 0, 19, 4)  # ArduSub's HEARTBEAT: the loop learns it
        step_until("autopilot learned", lambda: loop.tracker.autopilot_sysid == 1)
        req = wait_for(ap, lambda m: m.get_type() == "TIMESYNC" and m.tc1 == 0, 5)
        assert req is not None and req.ts1 == mono()  # asked at once, on the loop's clock
        mono.t_ns += 3 * MS  # 3 ms out, 7 ms back: an asymmetric 10 ms round trip
        ap.mav.timesync_send(mono() - boot, req.ts1)
        mono.t_ns += 7 * MS
        step_until("TIMESYNC reply", lambda: loop.tracker.state(mono()).clock_offset_ns)
        for jump in (0, 3_600 * S):  # then NTP steps the wall clock by an hour
            rec[0] += jump
            mono.t_ns += 50 * MS
            t_ap = mono() - boot - 2 * MS  # a sample the autopilot took 2 ms ago
            n = len(be.states)
            ap.mav.attitude_send(t_ap // MS, 0.01, -0.02, 0.5, 0, 0, 0)
            step_until("a vehicle state", lambda n=n: len(be.states) > n)
            st = be.states[-1]
            assert st.clock_offset_ns is not None
            truth = t_ap + boot + rec[0]  # the recording's stamp of that autopilot moment
            mapped = (t_ap // MS) * MS - st.clock_offset_ns
            assert abs(mapped - truth) <= 5 * MS, (mapped - truth) / MS  # half the round trip
            # the state's own stamp is the recording's (to the float seconds of wall_clock)
            assert abs(st.stamp_ns - (mono() + rec[0])) < 1_000
            pose = st.pose.stamp_ns
            assert abs(pose - truth) <= 5 * MS  # the pose's time too
    finally:
        ap.close()
        loop.close()


def test_news_from_a_fresh_udpin_socket_waits_for_a_peer(tmp_path: Path) -> None:
    """A listening link (``udpin``) opened afresh (a reopen after an I/O error) has heard
    no one: a STATUSTEXT then waits in the backlog and reaches the first peer to speak,
    instead of going to an empty set of addresses."""
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec")
    loop = VehicleLinkLoop(cfg(port, tmp_path), be)
    loop.open()
    gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
    try:
        assert not loop.link.has_peer  # listening, nobody heard yet
        be.pending_notices.append((M.SEVERITY_INFO, "news before anyone spoke"))
        loop.step()
        assert loop.counters.dropped_while_down >= 1  # the heartbeat, stale by then: dropped
        gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        got = wait_for_step(loop, gcs, of_type("STATUSTEXT"))
        assert got is not None and got.text == "auv-edge news before anyone spoke"
        loop.link.reopen()  # a fresh socket on the same port: no one heard again
        assert not loop.link.has_peer
        be.pending_notices.append((M.SEVERITY_INFO, "news after a reopen"))
        loop.step()
        gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        got = wait_for_step(loop, gcs, of_type("STATUSTEXT"))
        assert got is not None and got.text == "auv-edge news after a reopen"
    finally:
        gcs.close()
        loop.close()


def wait_for_step(loop: VehicleLinkLoop, conn: Any, pred: Any, timeout_s: float = 5.0) -> Any:
    """Step ``loop`` until ``conn`` receives a message ``pred`` accepts (None after 5 s)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        loop.step()
        m = conn.recv_match(blocking=True, timeout=0.02)
        if m is not None and m.get_type() != "BAD_DATA" and pred(m):
            return m
    return None
