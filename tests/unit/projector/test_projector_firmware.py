"""Reference firmware (no pty): handshake, NACK codes, duplicates, watchdog, thermal, battery."""

from __future__ import annotations

import pytest
from fakeclock import FakeClock

from firmware_interface.projector import codec
from firmware_interface.projector.firmware import Firmware, FirmwareConfig


def _ask(fw: Firmware, msg: codec.Message, seq: int) -> list[codec.Message]:
    return [f.msg for f in codec.Decoder().feed(fw.receive(codec.encode(msg, seq)))]


@pytest.fixture
def fw() -> tuple[Firmware, FakeClock]:
    clock = FakeClock.at(100.0)
    f = Firmware(clock=clock.seconds, seed=3)
    assert isinstance(_ask(f, codec.Hello(1, 1, 1000), 1)[0], codec.Version)
    return f, clock


def test_not_ready_before_hello_and_version_mismatch() -> None:
    f = Firmware(FirmwareConfig(protocols=(2, 3)), clock=FakeClock.at(100.0).seconds, seed=1)
    assert _ask(f, codec.GetStatus(), 1) == [codec.Nack(0x03, codec.NackCode.NOT_READY, 0)]
    assert _ask(f, codec.Hello(1, 1), 2) == [codec.Nack(0x01, codec.NackCode.BAD_VERSION, 0x0203)]
    v = _ask(f, codec.Hello(1, 5), 3)[0]
    assert isinstance(v, codec.Version) and v.proto == 3


def test_set_output_status_and_out_of_range(fw) -> None:
    f, _ = fw
    assert _ask(f, codec.SetOutput(True, 40.0, 2), 2) == [codec.Ack(0x02)]
    st = _ask(f, codec.GetStatus(), 3)[0]
    assert isinstance(st, codec.Status)
    assert st.output_on and st.intensity_pct == 40.0 and st.pattern_id == 2
    assert st.current_a == pytest.approx(0.6) and st.battery_v == pytest.approx(14.8 - 0.12)
    assert st.keepalive_ms == 1000
    assert _ask(f, codec.SetOutput(True, 40.0, 9), 4) == [
        codec.Nack(0x02, codec.NackCode.OUT_OF_RANGE, 9)
    ]
    assert _ask(f, codec.Trigger(2000, 1000, 5), 5)[0].code == codec.NackCode.OUT_OF_RANGE


def test_duplicate_is_answered_from_cache_not_executed(fw) -> None:
    f, _ = fw
    first = _ask(f, codec.SetOutput(True, 10.0, 0), 7)
    before = f.snapshot().executed
    assert _ask(f, codec.SetOutput(True, 10.0, 0), 7) == first
    snap = f.snapshot()
    assert snap.executed == before and snap.duplicates == 1


def test_bad_frame_gets_rx_error(fw) -> None:
    f, _ = fw
    wire = bytearray(codec.encode(codec.Keepalive(), 8))
    wire[3] ^= 0x40
    out = codec.Decoder().feed(f.receive(bytes(wire)))
    assert len(out) == 1 and out[0].seq == 0 and isinstance(out[0].msg, codec.RxError)


def test_watchdog_turns_output_off_after_keepalive_time(fw) -> None:
    f, clock = fw
    _ask(f, codec.SetOutput(True, 100.0, 0), 2)
    clock.advance(0.9)
    f.tick()
    assert f.snapshot().output_on
    _ask(f, codec.Keepalive(), 3)  # feeds the watchdog
    clock.advance(0.9)
    f.tick()
    assert f.snapshot().output_on
    clock.advance(0.2)  # 1.1 s of silence > 1.0 s keepalive
    f.tick()
    snap = f.snapshot()
    assert not snap.output_on and "WATCHDOG" in snap.faults and snap.watchdog_trips == 1
    assert snap.last_off_s == pytest.approx(clock.seconds())


def test_over_temperature_derates_then_cuts_off_and_latches(fw) -> None:
    f, _ = fw
    _ask(f, codec.SetOutput(True, 100.0, 0), 2)
    f.set_environment(led_temp_c=70.0)  # halfway 60..80: cap 65 %
    st = _ask(f, codec.GetStatus(), 3)[0]
    assert st.output_on and st.effective_pct == pytest.approx(65.0)
    assert st.fault_names == ("OVER_TEMP_DERATE",)
    f.set_environment(led_temp_c=81.0)
    st = _ask(f, codec.GetStatus(), 4)[0]
    assert not st.output_on and "OVER_TEMP_CUTOFF" in st.fault_names
    nack = _ask(f, codec.SetOutput(True, 100.0, 0), 5)[0]
    assert isinstance(nack, codec.Nack) and nack.code == codec.NackCode.FAULT_ACTIVE
    f.set_environment(led_temp_c=65.0)  # below 70: latch clears, output stays off
    st = _ask(f, codec.GetStatus(), 6)[0]
    assert not st.output_on and "OVER_TEMP_CUTOFF" not in st.fault_names
    assert _ask(f, codec.SetOutput(True, 100.0, 0), 7) == [codec.Ack(2)]


def test_low_battery_cuts_off_with_hysteresis(fw) -> None:
    f, _ = fw
    _ask(f, codec.SetOutput(True, 100.0, 0), 2)
    f.set_environment(battery_v=11.9)
    assert "LOW_BATTERY" in f.snapshot().faults and not f.snapshot().output_on
    f.set_environment(battery_v=12.5)  # above cut-off, below clear: still latched
    assert _ask(f, codec.SetOutput(True, 100.0, 0), 3)[0].code == codec.NackCode.FAULT_ACTIVE
    f.set_environment(battery_v=13.0)
    assert _ask(f, codec.SetOutput(True, 100.0, 0), 4) == [codec.Ack(2)]


def test_thermal_model_heats_toward_steady_state(fw) -> None:
    f, clock = fw
    _ask(f, codec.SetOutput(True, 100.0, 0), 2)
    for _ in range(30):  # 30 s at full power, keepalives every 0.5 s
        clock.advance(0.5)
        _ask(f, codec.Keepalive(), 3 + _)
        clock.advance(0.5)
        _ask(f, codec.Keepalive(), 100 + _)
    t = f.snapshot().led_temp_c
    assert 20.0 + 45.0 * 0.5 < t < 65.0  # one time constant: ~63 % of the 45 degC rise


def test_reboot_needs_hello_and_changes_boot_id(fw) -> None:
    f, _ = fw
    _ask(f, codec.SetOutput(True, 100.0, 0), 2)
    boot = f.snapshot().boot_id
    f.reboot()
    snap = f.snapshot()
    assert not snap.output_on and not snap.ready and snap.boots == 2 and snap.boot_id != boot
    assert _ask(f, codec.Keepalive(), 3)[0].code == codec.NackCode.NOT_READY
