"""Codec: COBS and CRC hand cases, round trips, resynchronisation, bad input, idle flush."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_interface.projector import codec
from firmware_interface.projector.codec import Decoder, ProjectorProtocolError, encode


def test_crc16_check_value_and_cobs_hand_case() -> None:
    assert codec.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value
    assert codec.cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert codec.cobs_encode(b"") == b"\x01"
    assert codec.cobs_decode(b"\x03\x11\x22\x02\x33") == b"\x11\x22\x00\x33"


def _crc16_as_specified(data: bytes) -> int:
    """SPEC.md section 1, bit by bit: poly 0x1021, init 0xFFFF, MSB first, no final xor."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


@pytest.mark.parametrize(
    ("data", "crc"),
    [(b"123456789", 0x29B1), (b"", 0xFFFF), (b"A", 0xB915), (bytes(4), 0x84C0)],
)  # catalogue check value of CRC-16/CCITT-FALSE, the empty input (init), two hand cases
def test_crc16_known_vectors(data: bytes, crc: int) -> None:
    assert codec.crc16(data) == crc
    assert codec.crc16(bytearray(data)) == crc  # a Decoder buffer is a bytearray


@settings(max_examples=300, deadline=None, database=None)
@given(st.binary(max_size=80))
def test_crc16_is_the_spec_definition(data: bytes) -> None:
    assert codec.crc16(data) == _crc16_as_specified(data)


@pytest.mark.parametrize("n", [0, 1, 253, 254, 255, 508, 600])
def test_cobs_round_trip_long_runs(n: int) -> None:
    for data in (bytes([7]) * n, bytes(n), bytes(range(1, 256)) * (n // 255) + b"\x01" * (n % 255)):
        enc = codec.cobs_encode(data)
        assert 0 not in enc and codec.cobs_decode(enc) == data


def test_hand_computed_set_output_frame() -> None:
    wire = encode(codec.SetOutput(True, 50.0, 2), seq=0x0102)
    payload = bytes([1, 0x02, 0x02, 0x01, 1, 0xF4, 0x01, 2])  # env, type, seq LE, on, 500 LE, pat
    payload += codec.crc16(payload).to_bytes(2, "big")
    assert wire == b"\x00" + codec.cobs_encode(payload) + b"\x00"
    assert Decoder().feed(wire) == [codec.Frame(0x0102, codec.SetOutput(True, 50.0, 2))]


def test_every_message_round_trips_and_fits() -> None:
    msgs = [
        codec.Hello(1, 3, 2000), codec.SetOutput(False, 0.1, 255), codec.GetStatus(),
        codec.Keepalive(), codec.Trigger(500, 33_333, 0xFFFF), codec.Ack(3),
        codec.Nack(2, 6, 0x0A), codec.Version(1, 2, 3, 4, 1, 1500),
        codec.Status(True, 80.0, 55.5, 3, -4.25, 14.8, 1.2, 0b1011, 1234.567, 4242, 2000),
        codec.RxError(9),
    ]  # fmt: skip
    wire = b"".join(encode(m, i + 1) for i, m in enumerate(msgs))
    dec = Decoder()
    assert [f.msg for f in dec.feed(wire)] == msgs
    assert dec.stats.frames == len(msgs) and dec.stats.errors == 0
    assert max(len(encode(m)) for m in msgs) - 2 <= codec.MAX_ENCODED_LEN


def test_resync_after_garbage_and_byte_by_byte() -> None:
    good = encode(codec.Ack(2), 7)
    dec = Decoder()
    frames = []
    for b in b"\x13\x37\xff" + good[:5] + good + b"\x00\x00" + good:
        frames += dec.feed(bytes([b]))
    assert frames == [codec.Frame(7, codec.Ack(2))] * 2
    # the garbage (cut by the half frame's leading 0x00) and the half frame (cut by the good
    # frame's leading 0x00) are two rejects; the empty frames between 0x00s are none
    assert dec.stats.errors == 2


def test_rejections_are_counted_by_kind() -> None:
    dec = Decoder()
    good = bytearray(encode(codec.Keepalive(), 5))
    bad_crc = bytes(good[:-2]) + bytes([good[-2] ^ 1]) + b"\x00"
    env = bytes([1, 0x04, 5, 0]) + b"\x09"  # body where none belongs
    env += codec.crc16(env).to_bytes(2, "big")
    dec.feed(bad_crc + b"\x00" + codec.cobs_encode(env) + b"\x00")
    dec.feed(b"\x00" + b"\x41" * 200 + b"\x00")  # oversize, bounded memory
    unknown = bytes([1, 0x42, 1, 0])
    dec.feed(b"\x00" + codec.cobs_encode(unknown + codec.crc16(unknown).to_bytes(2, "big")))
    dec.feed(b"\x00")
    assert dec.stats.rejected == {"crc": 1, "length": 1, "oversize": 1, "type": 1}
    assert dec.last_error is not None and dec.last_error.kind == "type"


def test_idle_flush_recovers_a_frame_missing_its_delimiter() -> None:
    dec = Decoder()
    assert dec.feed(encode(codec.Ack(4), 9)[:-1]) == []
    assert dec.pending > 0
    assert dec.flush() == [codec.Frame(9, codec.Ack(4))]
    assert dec.pending == 0 and dec.flush() == []


@pytest.mark.parametrize(
    "make",
    [
        lambda: codec.SetOutput(True, 100.5, 0),
        lambda: codec.SetOutput(True, 50.0, 256),
        lambda: codec.SetOutput(1, 50.0, 0),  # type: ignore[arg-type]
        lambda: codec.Hello(2, 1, 2000),
        lambda: codec.Hello(1, 1, 50),
        lambda: codec.Status(led_temp_c=float("nan")),
        lambda: encode(codec.Ack(1), seq=70000),
        lambda: encode("not a message"),  # type: ignore[arg-type]
        lambda: Decoder().feed("text"),  # type: ignore[arg-type]
        lambda: codec.decode_payload(b"\x01\x02"),
        lambda: codec.cobs_decode(b"\x05\x01"),
    ],
)
def test_bad_input_raises_only_protocol_error(make) -> None:
    with pytest.raises(ProjectorProtocolError):
        make()


def test_fault_names() -> None:
    assert codec.fault_names(0) == ()
    assert codec.fault_names(0b1010) == ("OVER_TEMP_CUTOFF", "WATCHDOG")
    assert codec.fault_names(1 << 9) == ("BIT9",)
