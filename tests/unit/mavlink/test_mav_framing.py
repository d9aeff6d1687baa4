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
