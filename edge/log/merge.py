"""``merge_parts``: the range outputs of one recording into one indexed MCAP file.

Each part is a finished recording (one or more rotated files) whose frames were numbered from
0; in the merged file its frame messages (images, calibration, disparity, points, /tf) are
renumbered from the part's first frame in the whole recording, so the result reads as one
run (seq 0 .. N-1, the numbering of a sequential replay). Messages are copied as they are
(no decode, no re-encode: bit for bit); ``/run/config`` is kept once, from the first part.

Atomic (``firmware_interface.common.files``): written to a hidden temporary name in the target's
folder,
fsynced, then renamed over ``out`` and the folder fsynced, so ``out`` is either the old file or
the complete new one.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from mcap.reader import SeekingReader
from mcap.writer import CompressionType, Writer

from edge.core.errors import FormatError
from edge.log import _scan
from edge.log.reader import recording_paths
from edge.log.schemas import FRAME_TOPICS, LIBRARY, PROFILE, RUN_CONFIG, TF
from firmware_interface.common.files import atomic_binary

_RENUMBERED = frozenset((*FRAME_TOPICS, TF))
_CHUNK_BYTES = 4_000_000  # as the Recorder's default chunk_mb


def merge_parts(parts: Sequence[tuple[Path, int]], out: Path) -> int:
    """Write ``out`` from ``parts`` (a part's folder or file, and its first frame's number in
    the recording), in order. Returns the number of frames (left images) written.
    FormatError when a part is not a finished recording."""
    frames = 0
    with atomic_binary(out) as f:
        w = Writer(f, chunk_size=_CHUNK_BYTES, compression=CompressionType.ZSTD)
        w.start(profile=PROFILE, library=LIBRARY)
        schemas: dict[tuple[str, str, bytes], int] = {}
        channels: dict[tuple[str, str, int], int] = {}
        seen = {"config": False}
        for part, first in parts:
            for path in recording_paths(Path(part)):
                frames += _copy(w, path, first, schemas, channels, seen)
        w.finish()
    return frames


def _copy(
    w: Writer,
    path: Path,
    first: int,
    schemas: dict[tuple[str, str, bytes], int],
    channels: dict[tuple[str, str, int], int],
    seen: dict[str, bool],
) -> int:
    frames = 0
    with open(path, "rb") as f:
        try:
            reader = SeekingReader(f, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise FormatError(str(path), "MCAP file without a summary: not a finished part")
            ids: dict[int, int] = {}
            for cid, ch in summary.channels.items():
                sch = summary.schemas.get(ch.schema_id)
                sid = 0
                if sch is not None:
                    key = (sch.name, sch.encoding, sch.data)
                    if key not in schemas:
                        schemas[key] = w.register_schema(sch.name, sch.encoding, sch.data)
                    sid = schemas[key]
                ckey = (ch.topic, ch.message_encoding, sid)
                if ckey not in channels:
                    channels[ckey] = w.register_channel(
                        ch.topic, ch.message_encoding, sid, dict(ch.metadata)
                    )
                ids[cid] = channels[ckey]
            for _, ch, msg in reader.iter_messages(log_time_order=False):
                if ch.topic == RUN_CONFIG:
                    if seen["config"]:
                        continue  # one /run/config: the first part's (rotated files repeat it)
                    seen["config"] = True
                seq = msg.sequence
                if ch.topic in _RENUMBERED:
                    seq = (seq + first) & 0xFFFFFFFF
                if ch.topic == FRAME_TOPICS[0]:
                    frames += 1
                w.add_message(
                    ids[ch.id], log_time=msg.log_time, data=msg.data,
                    publish_time=msg.publish_time, sequence=seq,
                )  # fmt: skip
        except _scan.CORRUPT as exc:
            raise FormatError(str(path), f"corrupt part ({exc})") from exc
    return frames


__all__ = ["merge_parts"]
