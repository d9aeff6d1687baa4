"""The header pre-filter: framing across reads, garbage, filtering; never raises."""

from __future__ import annotations

import os
import random

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as apm

from firmware_interface.mavlink.framing import Framer


class _Sink:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += b


def packets(sysid: int, n: int) -> list[bytes]:
    mav = apm.MAVLink(_Sink(), sysid, 1)
    out = []
    for k in range(n):
        mav.file.data = b""
        mav.attitude_send(k, 0.1, 0.2, 0.3, 0, 0, 0)
        out.append(mav.file.data)
    return out


def test_frames_split_reads_and_skips_garbage() -> None:
    pk = packets(1, 3)
    stream = b"\x00\x01junk" + pk[0] + b"\xfe\x09" + pk[1] + pk[2]
    f = Framer()
    got: list[bytes] = []
    for i in range(0, len(stream), 7):  # 7-byte reads: packets span reads
        got += f.feed(stream[i : i + 7])
    assert got == pk
    assert f.counters.garbage_bytes == 8 and f.counters.packets == 3


def test_filter_by_header() -> None:
    f = Framer(keep=lambda s, c, m: s == 1)
    got = f.feed(b"".join(packets(1, 2) + packets(77, 5)))
    assert len(got) == 2 and f.counters.filtered == 5 and f.counters.kept == 2


def test_random_garbage_never_raises_and_real_packets_survive() -> None:
    rng = random.Random(7)
    f = Framer()
    mav = apm.MAVLink(None, 2, 2)
    mav.robust_parsing = True
    good = 0
    for _ in range(300):
        garbage = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 64)))
        f.reset()  # datagram-like: a packet never spans two
        for pkt in f.feed(garbage + packets(1, 1)[0]):
            m = mav.parse_char(pkt)
            good += m is not None and m.get_type() == "ATTITUDE"
    # a 0xFD inside the garbage can swallow the packet after it; rarely
    assert good >= 280


def test_command_payload_filter_drops_other_targets() -> None:
    """COMMAND_LONG for another component is dropped by its payload bytes, before decoding;
    a truncated payload (MAVLink 2 trims trailing zeros) counts as a broadcast."""
    from firmware_interface.mavlink.framing import Framer

    def packet(msgid: int, payload: bytes) -> bytes:
        hdr = bytes([0xFD, len(payload), 0, 0, 0, 7, 1]) + msgid.to_bytes(3, "little")
        return hdr + payload + b"\x00\x00"

    ours = bytes(28) + b"\x00\x02" + bytes([1, 100, 0])  # target 1/100
    other = bytes(28) + b"\x00\x02" + bytes([1, 154, 0])  # target 1/154 (a gimbal)
    broadcast = bytes(28) + b"\x00\x02"  # trimmed: target 0/0
    f = Framer(keep_command=lambda ts, tc: ts in (0, 1) and tc in (0, 100))
    out = f.feed(packet(76, ours) + packet(76, other) + packet(76, broadcast) + packet(0, bytes(9)))
    assert len(out) == 3 and f.counters.filtered == 1
