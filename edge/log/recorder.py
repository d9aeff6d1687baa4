"""The Recorder: frames and JSON messages into rotating, zstd-chunked, indexed MCAP files.

Synchronous: the runtime owns the thread that calls it. It never raises ``OSError`` into the
caller: a full disk or a failing write stops recording (``state`` and ``reason`` say why)
while the caller keeps running. Bad arguments (wrong dtype or shape, an unknown topic, a
file stem that is not a plain name) raise ``ValueError`` before anything is written. Every
knob is :class:`edge.core.config.RecorderConfig` (``[recorder]``); where to write is
``directory`` and ``stem``: the first file is exactly ``STEM.mcap``, rotations are
``STEM-0001.mcap``, ``STEM-0002.mcap``, ... An existing file is never overwritten.

What ``write_frame`` returning True means: the frame's messages are in the file's open
chunk, and the disk had room for that chunk, the frame and the file's summary when it was
checked (free space is checked before every write; below ``min_free_mb`` plus that room,
the open chunk is ended, the file finished and recording stops). With ``durable=True`` the
chunk is also ended before True is returned: its bytes are out of the process (and fsynced
when ``fsync = "chunk"``). False: nothing of the frame is in the file.

Crash safety: the Recorder decides itself when a chunk ends (the mcap Writer's own size
trigger is disabled with an unreachable ``chunk_size``) and ends it with the public
``mcap.writer.Writer.flush()`` (mcap >= 1.6): when the open chunk holds ``chunk_mb`` of
message data, or its first message is ``chunk_flush_s`` old (checked on every write and in
:meth:`Recorder.poll`). ``flush()`` hands the bytes to the OS, so a kill -9 loses at most
the open chunk; ``fsync = "chunk"`` adds fsync(2) per chunk against power loss. If another
process fills the disk between two checks, the write of the open chunk can fail (ENOSPC):
its frames count in ``stats.frames_lost``; every ended chunk stays readable
(``auv-edge recover`` indexes the file).

Memory stays flat: one open chunk (<= ``chunk_mb`` plus one frame), a reused point packing
buffer, and the mcap Writer's per-chunk index (about 100 bytes a chunk; rotation bounds it).
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
from mcap.writer import CompressionType, Writer

from edge.core.config import RecorderConfig
from edge.log import codec
from edge.log.records import FrameRecord
from edge.log.schemas import (
    COMPRESSED_IMAGE_SPECS,
    DISPARITY,
    JSON_TOPICS,
    LEFT_CALIBRATION,
    LEFT_FRAME_ID,
    LEFT_IMAGE,
    LEFT_RESTORED,
    LIBRARY,
    MEASUREMENT,
    POINTS,
    PROFILE,
    RIGHT_CALIBRATION,
    RIGHT_FRAME_ID,
    RIGHT_IMAGE,
    RUN_CONFIG,
    STEREO_HINT,
    TF,
    TOPICS,
    TopicSpec,
)
from firmware_interface.common.files import fsync_dir

RecorderState = Literal["recording", "stopped_low_disk", "stopped_error", "closed"]
_MB = 1_000_000
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
_NO_SIZE_TRIGGER = 1 << 62  # the Recorder ends chunks itself

if not hasattr(Writer, "flush"):  # pragma: no cover - guarded by the mcap>=1.6 pin
    raise ImportError("edge.log needs mcap >= 1.6 (mcap.writer.Writer.flush)")


_SUMMARY_BYTES = 64_000  # a file's summary: schemas, channels, statistics, offsets, footer
_CHUNK_INDEX_BYTES = 400  # per chunk: its index record in the summary, message-index headers
_MESSAGE_INDEX_BYTES = 16  # per message: its entry in the chunk's message index
_MESSAGE_OVERHEAD = 40  # per message: the record header in the chunk


class OutputFile(Protocol):
    """The byte sink a recording file is written through (a binary file opened for writing);
    ``fileno`` is the descriptor fsync(2) is called on."""

    def write(self, data: bytes, /) -> int: ...
    def tell(self) -> int: ...
    def flush(self) -> None: ...
    def fileno(self) -> int: ...
    def close(self) -> None: ...


def open_exclusive(path: Path) -> OutputFile:
    """Open a new file for writing; never overwrites (FileExistsError if it exists)."""
    return open(path, "xb")


def free_bytes(directory: Path) -> int:
    """Free bytes on the file system holding ``directory``."""
    return shutil.disk_usage(directory).free


def file_name(stem: str, index: int) -> str:
    """The ``index``-th file of a recording: ``STEM.mcap``, then ``STEM-0001.mcap``, ..."""
    return f"{stem}.mcap" if index == 0 else f"{stem}-{index:04d}.mcap"


@dataclass(frozen=True, slots=True)
class RecorderStats:
    """Totals since construction: messages written, bytes in files, chunks ended, write calls
    dropped (frames or JSON messages offered while not recording), files opened, frames
    accepted (``write_frame`` returned True) and, of those, frames lost because their chunk
    could not be written (ENOSPC or an I/O error after the room check passed)."""

    messages: int
    bytes: int
    chunks: int
    dropped: int
    files: int
    frames: int = 0
    frames_lost: int = 0


class Recorder:
    """Writes :class:`FrameRecord` s and JSON messages; see the module docstring for guarantees.

    ``config``: the ``[recorder]`` section (``enabled`` and ``directory`` are the caller's);
    files go to ``directory`` named from ``stem`` (a plain name, no folder, no ``.mcap``).
    ``clock`` returns nanoseconds (monotonic) and paces chunk ends and rotation; message stamps
    come from the records. ``open_file``, ``free_space`` and ``fsync_fn`` are seams for tests (a
    sink that fails, a file system that fills up, counting fsync calls); production uses the
    defaults.
    """

    def __init__(
        self,
        config: RecorderConfig,
        directory: Path | str,
        stem: str,
        clock: Callable[[], int] = time.monotonic_ns,
        *,
        open_file: Callable[[Path], OutputFile] = open_exclusive,
        free_space: Callable[[Path], int] = free_bytes,
        fsync_fn: Callable[[int], None] = os.fsync,
    ) -> None:
        plain = bool(stem) and stem == Path(stem).name and "\\" not in stem
        if not plain or stem.startswith(".") or stem.endswith(".mcap"):
            raise ValueError(f"stem must be a plain file name without .mcap, got {stem!r}")
        self.config = config
        self.stem = stem
        self._clock = clock
        self._open_file = open_file
        self._free_space = free_space
        self._fsync_fn = fsync_fn
        self._dir = Path(directory)
        self._state: RecorderState = "recording"
        self._reason = ""
        self._files: list[Path] = []
        self._writer: Writer | None = None
        self._stream: OutputFile | None = None
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[tuple[str, bytes], int] = {}
        self._next_index = 0
        self._file_start_ns = 0
        self._chunk_start_ns: int | None = None  # clock time of the open chunk's first message
        self._chunk_bytes = 0  # message data in the open chunk
        self._chunk_messages = 0
        self._file_chunks = 0
        self._open_frames = 0  # accepted frames whose chunk is not written yet
        self._closed_bytes = 0
        self._messages = self._chunks = self._dropped = 0
        self._frames = self._lost = 0
        self._run_config: tuple[int, bytes] | None = None
        self._packer = codec.PointPacker()
        self._specs = dict(TOPICS)
        if config.image_encoding == "png":
            self._specs.update(COMPRESSED_IMAGE_SPECS)
        try:
            self._dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            self._fail(exc)
            return
        self._guard(self._start)

    # --- public state ----------------------------------------------------------------------
    @property
    def state(self) -> RecorderState:
        return self._state

    @property
    def reason(self) -> str:
        """Why recording stopped ("" while recording or after a plain close)."""
        return self._reason

    @property
    def files(self) -> list[Path]:
        """Every file this Recorder opened, in order (the last may still be open)."""
        return list(self._files)

    @property
    def current_path(self) -> Path | None:
        return self._files[-1] if self._writer is not None else None

    @property
    def stats(self) -> RecorderStats:
        cur = 0
        if self._stream is not None:
            try:
                cur = self._stream.tell()
            except OSError:
                cur = 0
        return RecorderStats(
            self._messages, self._closed_bytes + cur, self._chunks, self._dropped,
            len(self._files), self._frames, self._lost,
        )  # fmt: skip

    # --- writing ---------------------------------------------------------------------------
    def write_frame(self, frame: FrameRecord, *, durable: bool = False) -> bool:
        """Record one frame (images, disparity, points, calibration, tf); see the module
        docstring for what True means. ``durable``: end the chunk before returning True.

        Everything is encoded before anything is written, so a ValueError (bad array) leaves
        the file untouched.
        """
        if self._state != "recording":
            self._dropped += 1
            return False
        msgs = self._encode_frame(frame)
        ok = self._write(msgs, frame.seq, frame=True, durable=durable)
        self._frames += ok
        return ok

    def write_json(self, topic: str, stamp_ns: int, obj: Any) -> bool:
        """Record ``obj`` (JSON-serializable; numpy values allowed, NaN/inf become null) on one
        of :data:`edge.log.schemas.JSON_TOPICS`. /run/config is repeated in every rotated file."""
        if topic not in JSON_TOPICS:
            raise ValueError(f"{topic!r} is not a JSON topic (one of {', '.join(JSON_TOPICS)})")
        data = _json_bytes(obj)
        if topic == RUN_CONFIG:
            self._run_config = (stamp_ns, data)
        if self._state != "recording":
            self._dropped += 1
            return False
        return self._write([(topic, stamp_ns, data)], 0, frame=False, durable=False)

    def poll(self) -> None:
        """End the open chunk if it is ``chunk_flush_s`` old; call this when no frames arrive."""
        if self._state == "recording" and self._writer is not None:
            self._guard(self._maybe_end_chunk)

    def close(self) -> None:
        """Finish the current file (index, summary); idempotent. A stopped state is kept."""
        if self._state == "recording":
            if self._guard(self._finish_file):
                self._state = "closed"

    def remove_if_empty(self) -> list[Path]:
        """Close, then delete this Recorder's files if they hold no frame: what a run that
        failed before its first frame leaves (its config and health), so the retry can take
        the name. Returns the paths removed; a recording that accepted any frame (written or
        lost) keeps every file, always."""
        self.close()
        if self._frames or self._lost or self._open_frames:
            return []
        removed = []
        for path in self._files:
            try:
                path.unlink()
            except FileNotFoundError:
                continue
            removed.append(path)
        self._files = []
        return removed

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- internals -------------------------------------------------------------------------
    def _encode_frame(self, f: FrameRecord) -> list[tuple[str, int, bytes]]:
        t = f.stamp_ns
        if f.left.shape[:2] != f.right.shape[:2]:  # a colour left (rgb8) beside a grey right
            raise ValueError(f"left {f.left.shape} and right {f.right.shape} differ")
        png = self.config.image_encoding == "png"
        enc = codec.encode_png_image if png else codec.encode_raw_image
        cal = f.calibration
        lid = cal.frame_id if cal else LEFT_FRAME_ID
        rid = cal.right_frame_id if cal else RIGHT_FRAME_ID
        out = [(LEFT_IMAGE, t, enc(f.left, t, lid)), (RIGHT_IMAGE, t, enc(f.right, t, rid))]
        if cal is not None:
            out.append((LEFT_CALIBRATION, t, codec.encode_calibration(cal, t, right=False)))
            out.append((RIGHT_CALIBRATION, t, codec.encode_calibration(cal, t, right=True)))
        if f.disparity is not None:
            d = f.disparity
            if d.dtype != np.float32 or d.shape != f.left.shape[:2]:
                raise ValueError(
                    f"disparity must be float32 {f.left.shape[:2]}, got {d.dtype} {d.shape}"
                )
            out.append((DISPARITY, t, codec.encode_raw_image(d, t, lid)))
        if f.restored is not None:
            r = f.restored
            if r.dtype != np.uint8 or r.shape != f.left.shape:
                raise ValueError(f"restored must be uint8 {f.left.shape}, got {r.dtype} {r.shape}")
            out.append((LEFT_RESTORED, t, codec.encode_raw_image(r, t, lid)))
        if f.points is not None:
            if f.points.dtype != np.float32:
                raise ValueError(f"points must be float32, got {f.points.dtype}")
            out.append((POINTS, t, self._packer.encode(f.points, f.colours, t, lid)))
        if f.hint is not None:
            out.append((STEREO_HINT, t, _json_bytes(f.hint)))
        if f.measurement is not None:
            out.append((MEASUREMENT, t, f.measurement))
        out.extend((TF, t, codec.encode_transform(tf, t)) for tf in f.tf)
        return out

    def _write(
        self, msgs: list[tuple[str, int, bytes]], seq: int, *, frame: bool, durable: bool
    ) -> bool:
        if not self._guard(lambda: self._before_write(msgs)):
            return False
        if self._state != "recording":
            self._dropped += 1
            return False
        return self._guard(lambda: self._add_all(msgs, seq, frame=frame, durable=durable))

    def _start(self) -> None:
        if not self._disk_low(0, 0):
            self._open_next()

    def _before_write(self, msgs: list[tuple[str, int, bytes]]) -> None:
        nbytes = sum(len(m[2]) for m in msgs)
        if self._disk_low(nbytes, len(msgs)):
            return
        assert self._stream is not None
        now = self._clock()
        too_big = self._stream.tell() + self._chunk_bytes >= self.config.max_file_mb * _MB
        too_old = now - self._file_start_ns >= self.config.max_file_s * 1e9
        if too_big or too_old:
            self._finish_file()
            self._open_next()

    def _add_all(
        self, msgs: list[tuple[str, int, bytes]], seq: int, *, frame: bool, durable: bool
    ) -> None:
        w = self._writer
        assert w is not None
        for topic, t, data in msgs:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._register(self._specs[topic])
            w.add_message(ch, log_time=t, data=data, publish_time=t, sequence=seq & 0xFFFFFFFF)
            self._messages += 1
            self._chunk_messages += 1
            self._chunk_bytes += len(data)
            if self._chunk_start_ns is None:
                self._chunk_start_ns = self._clock()
        if durable or self._chunk_bytes >= self.config.chunk_mb * _MB:
            self._end_chunk()
        else:
            self._maybe_end_chunk()
        # counted only now: a failure above is this frame's False, not a lost frame
        if frame and self._chunk_start_ns is not None:
            self._open_frames += 1

    def _register(self, spec: TopicSpec) -> int:
        assert self._writer is not None
        key = (spec.schema_name, spec.schema_data)
        sid = self._schema_ids.get(key)
        if sid is None:  # topics of one type share one schema record
            sid = self._writer.register_schema(
                spec.schema_name, spec.schema_encoding, spec.schema_data
            )
            self._schema_ids[key] = sid
        ch = self._writer.register_channel(spec.topic, spec.message_encoding, sid)
        self._channels[spec.topic] = ch
        return ch

    def _maybe_end_chunk(self) -> None:
        start = self._chunk_start_ns
        if start is not None and self._clock() - start >= self.config.chunk_flush_s * 1e9:
            self._end_chunk()

    def _end_chunk(self) -> None:
        assert self._writer is not None and self._stream is not None
        if self._chunk_start_ns is None:
            return
        self._writer.flush()  # ends the chunk, writes it and its message index, flushes to the OS
        if self.config.fsync == "chunk":
            self._fsync_fn(self._stream.fileno())
        self._chunks += 1
        self._file_chunks += 1
        self._chunk_bytes = self._chunk_messages = self._open_frames = 0
        self._chunk_start_ns = None

    def _open_next(self) -> None:
        while True:
            path = self._dir / file_name(self.stem, self._next_index)
            self._next_index += 1
            try:
                stream = self._open_file(path)
            except FileExistsError as exc:
                if self._next_index == 1:  # the name the caller asked for
                    raise FileExistsError(
                        errno.EEXIST, "exists; recordings are never overwritten", str(path)
                    ) from exc
                continue  # a rotation's name taken by some other run: skip it, keep recording
            break
        self._files.append(path)
        self._stream = stream
        self._channels = {}
        self._schema_ids = {}
        self._file_chunks = 0
        self._writer = Writer(
            stream,  # type: ignore[arg-type]
            chunk_size=_NO_SIZE_TRIGGER,
            compression=_COMPRESSION[self.config.compression],
        )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._file_start_ns = self._clock()
        self._chunk_start_ns, self._chunk_bytes, self._chunk_messages = None, 0, 0
        if self.config.fsync == "chunk":
            self._fsync_dir()  # the new name survives a power cut with the file's data
        if self._run_config is not None:  # every file replays on its own
            t, data = self._run_config
            self._add_all([(RUN_CONFIG, t, data)], 0, frame=False, durable=False)

    def _fsync_dir(self) -> None:
        fsync_dir(self._dir, self._fsync_fn)

    def _finish_file(self) -> None:
        w, s = self._writer, self._stream
        if w is None or s is None:
            return
        self._end_chunk()  # first, so that a failing summary costs no frames
        w.finish()
        s.flush()
        if self.config.fsync == "chunk":
            self._fsync_fn(s.fileno())
        self._closed_bytes += s.tell()
        self._writer = self._stream = None
        s.close()

    def _room_needed(self, nbytes: int, nmsgs: int) -> int:
        """Bytes the open chunk, ``nbytes`` of new message data and the file's summary can
        take on disk (uncompressed: zstd on noise can grow a little, so a margin too)."""
        data = self._chunk_bytes + nbytes
        msgs = self._chunk_messages + nmsgs
        per_msg = _MESSAGE_OVERHEAD + _MESSAGE_INDEX_BYTES
        chunks = self._file_chunks + 1
        return data + data // 64 + per_msg * msgs + _CHUNK_INDEX_BYTES * chunks + _SUMMARY_BYTES

    def _disk_low(self, nbytes: int, nmsgs: int) -> bool:
        """Check free space for what the next write commits to (see :meth:`_room_needed`);
        without room for it above ``min_free_mb``, finish the file cleanly and stop."""
        free = self._free_space(self._dir)
        floor = self.config.min_free_mb * _MB
        need = self._room_needed(nbytes, nmsgs)
        if free >= floor + need:
            return False
        self._finish_file()
        self._state = "stopped_low_disk"
        why = (
            f"below min_free_mb {self.config.min_free_mb:g}"
            if free < floor
            else f"no room for the next write ({need / _MB:.1f} MB) above min_free_mb "
            f"{self.config.min_free_mb:g}"
        )
        self._reason = f"{self._dir}: {free / _MB:.1f} MB free, {why}; recording stopped"
        return True

    def _guard(self, fn: Callable[[], None]) -> bool:
        """Run ``fn``; an OSError stops recording instead of propagating. True if it ran."""
        try:
            fn()
        except OSError as exc:
            self._fail(exc)
            return False
        return True

    def _fail(self, exc: OSError) -> None:
        # Write nothing more: after a failed write the file ends in a partial record, and the
        # complete records before it stay readable in stream mode (`auv-edge recover` indexes).
        self._state = "stopped_error"
        where = exc.filename or (self._files[-1] if self._files else self._dir)
        self._reason = f"{where}: {exc.strerror or exc}; recording stopped"
        self._lost += self._open_frames
        self._open_frames = 0
        s, self._writer, self._stream = self._stream, None, None
        if s is not None:
            try:
                self._closed_bytes += s.tell()
            except OSError:
                pass
            try:
                s.close()  # a buffered file flushes what it holds; that may fail again
            except OSError:
                pass


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray | np.generic):
        return _clean(obj.tolist())
    return obj


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, set | frozenset):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def _json_bytes(obj: Any) -> bytes:
    try:
        return json.dumps(obj, default=_default, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:  # NaN or inf somewhere: JSON has no such numbers
        return json.dumps(
            _clean(obj), default=_default, allow_nan=False, separators=(",", ":")
        ).encode()
