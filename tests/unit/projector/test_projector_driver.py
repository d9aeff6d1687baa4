"""Driver against the reference firmware on a real pty (and a loopback socket)."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from firmware_interface.projector import (
    ProjectorDriver,
    ProjectorLinkDown,
    ProjectorNack,
    ProjectorTimeout,
    ProjectorVersionError,
    codec,
)
from firmware_interface.projector.driver import parse_url
from firmware_interface.projector.emulator import serve_emulator
from firmware_interface.projector.firmware import Firmware, FirmwareConfig


def wait_for(cond: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.fixture
def emu() -> Iterator:
    with serve_emulator() as e:
        yield e


@pytest.fixture
def drv(emu) -> Iterator[ProjectorDriver]:
    d = ProjectorDriver(emu.port_path)
    d.open()
    yield d
    d.close()


def test_open_set_output_and_status_cache(emu, drv) -> None:
    st = drv.status()
    assert st.connected and st.fw_version == "1.0.0" and st.keepalive_s == 2.0
    drv.set_output(True, 42.5, 3)
    fw = emu.state
    assert fw.output_on and fw.intensity_pct == 42.5 and fw.pattern_id == 3 and fw.ready
    st = drv.refresh_status()
    assert (
        st.output_on
        and st.intensity_pct == 42.5
        and st.current_a == pytest.approx(0.6375, abs=1e-3)
    )
    assert st.stamp_ns > 0 and st.led_temp_c is not None and st.faults == ()
    d = json.loads(json.dumps(st.as_dict()))
    assert d["counters"]["requests"] >= 4 and d["faults"] == []
    drv.set_output(False)
    assert not emu.state.output_on


def test_nack_carries_code(drv) -> None:
    with pytest.raises(ProjectorNack) as err:
        drv.set_output(True, 50.0, pattern_id=7)  # the emulator has 4 patterns
    assert err.value.code == codec.NackCode.OUT_OF_RANGE and err.value.name == "OUT_OF_RANGE"
    assert "OUT_OF_RANGE" in str(err.value) and drv.status().counters.nacks == 1


def test_trigger_and_unsupported_trigger(emu, drv) -> None:
    drv.set_output(True, 100.0)
    drv.trigger(pulse_width_us=1000, period_us=20_000, count=5)
    assert wait_for(lambda: emu.state.triggers_fired == 5, 3.0)
    with serve_emulator(config=FirmwareConfig(capabilities=0)) as bare:
        with ProjectorDriver(bare.port_path) as d2:
            with pytest.raises(ProjectorNack, match="UNSUPPORTED"):
                d2.trigger(1000, 20_000, 1)


def test_version_mismatch_raises() -> None:
    with serve_emulator(config=FirmwareConfig(protocols=(2, 2))) as e:
        d = ProjectorDriver(e.port_path)
        with pytest.raises(
            ProjectorVersionError, match=r"host speaks 1\.\.1, firmware speaks 2\.\.2"
        ):
            d.open()
        d.close()
        assert not d.status().connected


def test_absent_port_is_link_down(tmp_path) -> None:
    d = ProjectorDriver(str(tmp_path / "nothing"))
    with pytest.raises(ProjectorLinkDown, match="nothing"):
        d.open()
    d.close()


def test_keepalive_thread_keeps_output_on_past_the_timeout(emu) -> None:
    with ProjectorDriver(emu.port_path, keepalive_s=0.4) as d:
        d.set_output(True, 100.0)
        time.sleep(1.5)  # > 3 keepalive times with no caller traffic
        fw = emu.state
        assert fw.output_on and fw.watchdog_trips == 0 and fw.keepalive_s == 0.4
        assert d.status().connected
    assert not emu.state.output_on  # close() turns it off


def test_firmware_reboot_is_survived(emu, drv) -> None:
    drv.set_output(True, 70.0, 1)
    boot = emu.state.boot_id
    emu.reboot()
    assert not emu.state.output_on
    # the next poll gets NOT_READY: the driver says HELLO again and re-applies the output
    assert wait_for(lambda: emu.state.output_on and emu.state.ready, 4.0)
    fw = emu.state
    assert fw.boot_id != boot and fw.intensity_pct == 70.0 and fw.pattern_id == 1
    assert wait_for(lambda: drv.status().counters.reboots == 1, 3.0)


def test_cutoff_is_reported_and_not_reasserted(emu, drv) -> None:
    drv.set_output(True, 100.0)
    emu.set_environment(led_temp_c=85.0)
    assert wait_for(lambda: "OVER_TEMP_CUTOFF" in drv.status().faults, 3.0)
    assert not drv.status().output_on
    with pytest.raises(ProjectorNack, match="FAULT_ACTIVE"):
        drv.set_output(True, 100.0)
    emu.set_environment(led_temp_c=30.0)
    assert wait_for(lambda: "OVER_TEMP_CUTOFF" not in drv.status().faults, 3.0)
    time.sleep(1.2)  # one more poll: the driver must not switch a cut-off output back on
    assert not emu.state.output_on and drv.status().counters.reasserts == 0
    drv.set_output(True, 100.0)  # a deliberate new ON works
    assert emu.state.output_on


@pytest.mark.realtime
def test_loop_url_times_out_after_retries() -> None:
    d = ProjectorDriver("loop://", timeout_s=0.05, max_timeout_s=0.05, retries=2)
    t0 = time.monotonic()
    with pytest.raises(ProjectorTimeout, match="HELLO after 3 attempts"):
        d.open()  # loop:// echoes our own request: never a reply
    assert time.monotonic() - t0 < 2.0
    d.close()


def test_parse_url_and_bad_arguments() -> None:
    assert parse_url("serial:///dev/ttyUSB0?baud=57600") == ("/dev/ttyUSB0", 57600)
    assert parse_url("socket://127.0.0.1:5000") == ("socket://127.0.0.1:5000", 115200)
    with pytest.raises(ProjectorLinkDown):
        parse_url("serial:///dev/ttyUSB0?baud=fast")
    with pytest.raises(ValueError):
        ProjectorDriver("loop://", keepalive_s=0.01)
    with pytest.raises(ValueError):
        ProjectorDriver("loop://", timeout_s=1.0, max_timeout_s=0.5)


def test_socket_url_against_a_loopback_peer() -> None:
    """pyserial's socket:// transport to the firmware served on a real TCP loopback socket."""
    fw = Firmware(clock=time.monotonic, seed=5)
    srv = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def serve() -> None:
        conn, _ = srv.accept()
        with conn:
            conn.settimeout(0.02)
            while not stop.is_set():
                try:
                    data = conn.recv(4096)
                except TimeoutError:
                    data = b""
                out = fw.receive(data) if data else b""
                fw.tick()
                if out:
                    conn.sendall(out)

    t = threading.Thread(target=serve)
    t.start()
    try:
        with ProjectorDriver(f"socket://127.0.0.1:{srv.getsockname()[1]}") as d:
            d.set_output(True, 12.5, 2)
            assert d.refresh_status().intensity_pct == 12.5
            assert fw.snapshot().output_on
    finally:
        stop.set()
        t.join(5)
        srv.close()
    assert not fw.snapshot().output_on
