"""``recover``: rewrite a truncated (or damaged) recording as a complete, indexed MCAP file.

Reads every complete record of the input in stream mode, stops at the first broken one, and
writes schemas, channels and messages (log time, publish time, sequence and bytes unchanged)
into a new file with chunk and message indexes. The input is only read. The output is written
atomically (``firmware_interface.common.files``): a temporary file beside it, fsynced, renamed over
it, the
folder fsynced, so a power cut during a recovery leaves the old output or the complete new one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer

from edge.core.errors import ConfigError, FormatError
from edge.log import _scan
from edge.log.schemas import LIBRARY, PROFILE
from firmware_interface.common.files import atomic_binary

_CHUNK_BYTES = 4_000_000


@dataclass(frozen=True, slots=True)
class RecoverReport:
    """What recover did: messages and channels kept, bytes of the input used, why it stopped."""

    in_path: Path
    out_path: Path
    messages: int
    channels: int
    bytes_used: int
    bytes_total: int
    was_complete: bool
    stopped: str  # "" when the input was complete
    first_ns: int
    last_ns: int

    def summary(self) -> str:
        state = "complete" if self.was_complete else f"truncated ({self.stopped})"
        return (
            f"{self.in_path}: {state}; kept {self.messages} messages on {self.channels} channels "
            f"({self.bytes_used} of {self.bytes_total} bytes, "
            f"{(self.last_ns - self.first_ns) / 1e9:.2f} s) -> {self.out_path}"
        )


def recover(in_path: Path | str, out_path: Path | str) -> RecoverReport:
    """Rewrite ``in_path`` into ``out_path`` (created or replaced), indexed. See module doc.

    Raises FormatError if the input is not a file or not MCAP, ConfigError if ``out_path``
    is the input. The output is written to a temporary file and renamed when complete.
    """
    src, dst = Path(in_path), Path(out_path)
    if not src.is_file():
        raise FormatError(str(src), "no such file" if not src.exists() else "not a file")
    if dst.exists() and os.path.samefile(src, dst):
        raise ConfigError("-o", f"{dst} is the input file; choose another output")
    size = src.stat().st_size
    with open(src, "rb") as f:
        if not _scan.has_magic(f):
            raise FormatError(str(src), "not an MCAP file (bad magic)")
        with atomic_binary(dst) as out:
            return _rewrite(f, size, out, src, dst)


def _rewrite(f: BinaryIO, size: int, out: BinaryIO, src: Path, dst: Path) -> RecoverReport:
    end = _scan.ScanEnd()
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    pending: dict[int, Channel] = {}  # channels are registered when their first message comes
    n = first = last = 0
    w = Writer(out, chunk_size=_CHUNK_BYTES, compression=CompressionType.ZSTD)
    w.start(profile=PROFILE, library=LIBRARY)
    for rec in _scan.iter_records(f, size, end):
        if isinstance(rec, Schema):
            if rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
        elif isinstance(rec, Channel):
            if rec.id not in channel_ids:
                pending[rec.id] = rec
        else:
            cid = channel_ids.get(rec.channel_id)
            if cid is None:
                ch = pending.pop(rec.channel_id, None)
                if ch is None:
                    continue  # a message without its channel record cannot be decoded
                cid = w.register_channel(
                    ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0),
                    dict(ch.metadata),
                )  # fmt: skip
                channel_ids[rec.channel_id] = cid
            w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
            first = rec.log_time if n == 0 else min(first, rec.log_time)
            last = max(last, rec.log_time)
            n += 1
    w.finish()
    return RecoverReport(
        src, dst, n, len(channel_ids), end.offset, size, end.complete, end.reason, first, last
    )
