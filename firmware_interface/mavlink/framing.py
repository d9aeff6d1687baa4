"""A cheap MAVLink 2 pre-filter: frames packets by their header and keeps the ones wanted.

Decoding a packet in pymavlink costs ~20 µs of Python; a flood of traffic meant for other
components would cost the runtime a core. ``Framer.feed(data)`` looks only at the 10-byte
header (length, flags, sysid, compid, msgid), drops packets the ``keep`` predicate does not
want without checking their CRC, and returns the others whole for the real decoder, which
checks CRC and signature. Bytes that cannot start a MAVLink 2 packet (garbage, MAVLink 1)
are skipped and counted. Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

MAGIC_V2 = 0xFD
HEADER_LEN = 10
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
MAX_BUFFER = 8192


@dataclass(slots=True)
class FramerCounters:
    packets: int = 0  # complete MAVLink 2 packets seen
    kept: int = 0
    filtered: int = 0  # dropped by the predicate
    garbage_bytes: int = 0


COMMAND_IDS = (75, 76)  # COMMAND_INT, COMMAND_LONG: target_system / _component at payload 30 / 31


class Framer:
    """Stream framer; ``keep(sysid, compid, msgid) -> bool`` decides what is decoded.

    ``keep_command(target_system, target_component) -> bool`` (optional) also drops
    COMMAND_INT / COMMAND_LONG packets for other systems or components by their payload
    bytes (a truncated MAVLink 2 payload means 0 there: a broadcast).
    """

    def __init__(
        self,
        keep: Callable[[int, int, int], bool] = lambda s, c, m: True,
        keep_command: Callable[[int, int], bool] | None = None,
    ) -> None:
        self.keep = keep
        self.keep_command = keep_command
        self.counters = FramerCounters()
        self._buf = bytearray()

    def reset(self) -> None:
        """Drop a partial packet (datagram links: a packet never spans two datagrams)."""
        self.counters.garbage_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[bytes]:
        """Add bytes; return the complete packets to decode, in order."""
        buf = self._buf
        buf.extend(data)
        out: list[bytes] = []
        i = 0
        n = len(buf)
        c = self.counters
        while i < n:
            start = buf.find(MAGIC_V2, i)
            if start < 0:
                c.garbage_bytes += n - i
                i = n
                break
            c.garbage_bytes += start - i
            i = start
            if n - i < 3:
                break
            flags = buf[i + 2]
            if flags & ~IFLAG_SIGNED:
                c.garbage_bytes += 1  # not a packet start: unknown incompat flags
                i += 1
                continue
            total = (
                HEADER_LEN + buf[i + 1] + CRC_LEN + (SIGNATURE_LEN if flags & IFLAG_SIGNED else 0)
            )
            if n - i < total:
                break
            c.packets += 1
            msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            keep = self.keep(buf[i + 5], buf[i + 6], msgid)
            if keep and self.keep_command is not None and msgid in COMMAND_IDS:
                plen = buf[i + 1]
                ts = buf[i + HEADER_LEN + 30] if plen > 30 else 0
                tc = buf[i + HEADER_LEN + 31] if plen > 31 else 0
                keep = self.keep_command(ts, tc)
            if keep:
                c.kept += 1
                out.append(bytes(buf[i : i + total]))
            else:
                c.filtered += 1
            i += total
        del buf[:i]
        if len(buf) > MAX_BUFFER:  # cannot happen with a sane peer; bound the memory anyway
            self.reset()
        return out
