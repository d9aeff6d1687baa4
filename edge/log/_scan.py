"""Sequential scan of an MCAP file that stops cleanly at the first incomplete record.

mcap's StreamReader trusts record lengths and hands a short read to the parser, so a file cut
by kill -9 or power loss ends in a confusing exception. This scanner checks every top-level
record's length against the bytes that remain before it parses it, validates chunk CRCs, and
reports where and why it stopped. Used by the reader's stream mode and by ``recover``.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema
from mcap.stream_reader import breakup_chunk

MAGIC = b"\x89MCAP0\r\n"
_VALID_OPCODES = frozenset(int(o) for o in Opcode)
_REC_HEAD = struct.Struct("<BQ")
# what parsing a damaged record raises: mcap's own errors and CRC mismatch (ValueError), short
# fields (struct.error), zstd (ZstdError) and lz4 (RuntimeError) decompression failures
CORRUPT = (McapError, ValueError, struct.error, zstandard.ZstdError, RuntimeError)


@dataclass(slots=True)
class ScanEnd:
    """Where a scan stopped: ``complete`` when the footer and closing magic were read."""

    complete: bool = False
    offset: int = 0  # first byte not consumed as a complete, valid record
    reason: str = ""
    header: Header | None = None


def has_magic(f: BinaryIO) -> bool:
    f.seek(0)
    return f.read(len(MAGIC)) == MAGIC


def is_complete(f: BinaryIO, size: int) -> bool:
    """True when the file ends with the closing magic (a finished, indexed file)."""
    if size < 2 * len(MAGIC):
        return False
    f.seek(size - len(MAGIC))
    return f.read(len(MAGIC)) == MAGIC


def iter_records(f: BinaryIO, size: int, end: ScanEnd) -> Iterator[Schema | Channel | Message]:
    """Schemas, channels and messages of every complete record, in file order.

    Fills ``end`` when it stops. Chunks whose CRC or compression is broken end the scan (a
    record after a broken one cannot be trusted either).
    """
    f.seek(0)
    if f.read(len(MAGIC)) != MAGIC:
        end.reason = "not an MCAP file (bad magic)"
        return
    pos = len(MAGIC)
    while True:
        end.offset = pos
        head = f.read(_REC_HEAD.size)
        if len(head) < _REC_HEAD.size:
            end.reason = (
                f"file ends at byte {size} inside a record header"
                if head
                else (f"file ends at byte {size} without a footer")
            )
            return
        opcode, length = _REC_HEAD.unpack(head)
        if opcode not in _VALID_OPCODES:
            end.reason = f"invalid record opcode 0x{opcode:02x} at byte {pos}"
            return
        if length > size - pos - _REC_HEAD.size:
            end.reason = (
                f"record 0x{opcode:02x} at byte {pos} needs {length} bytes, "
                f"only {size - pos - _REC_HEAD.size} remain"
            )
            return
        body = f.read(length)
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.CHUNK:
                records = breakup_chunk(Chunk.read(stream), validate_crc=True)
                yield from (r for r in records if isinstance(r, Schema | Channel | Message))
            elif opcode == Opcode.SCHEMA:
                yield Schema.read(stream)
            elif opcode == Opcode.CHANNEL:
                yield Channel.read(stream)
            elif opcode == Opcode.MESSAGE:
                yield Message.read(stream, length)
            elif opcode == Opcode.HEADER:
                end.header = Header.read(stream)
            elif opcode == Opcode.FOOTER:
                Footer.read(stream)
                pos += _REC_HEAD.size + length
                end.offset = pos
                end.complete = f.read(len(MAGIC)) == MAGIC
                end.reason = "" if end.complete else "footer without closing magic"
                return
        except CORRUPT as exc:
            end.reason = f"record 0x{opcode:02x} at byte {pos} is corrupt: {exc}"
            return
        pos += _REC_HEAD.size + length
