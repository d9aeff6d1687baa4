"""edge.log.recorder: round trip, chunk timing, rotation, low disk, write errors, memory."""

from __future__ import annotations

import errno
import os
import stat
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory

from edge.core.config import RecorderConfig
from edge.core.errors import TruncatedRecordingError
from edge.log import schemas
from edge.log.reader import open_recording
from edge.log.recorder import Recorder
from edge.log.recover import recover


def _rec(tmp_path: Path, clock: FakeClock, **kw: Any) -> Recorder:
    """A Recorder into tmp_path/rec, files t.mcap, t-0001.mcap, ...; no fsync unless asked."""
    seams = {k: kw.pop(k) for k in ("open_file", "free_space", "fsync_fn") if k in kw}
    cfg = RecorderConfig(**{"min_free_mb": 0, "fsync": "off", **kw})
    return Recorder(cfg, tmp_path / "rec", "t", clock, **seams)


def test_round_trip_is_bit_exact(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    frames = [make_frame(i, 10**9 * (i + 1), colour=i % 2 == 1) for i in range(4)]
    with _rec(tmp_path, clock) as rec:
        rec.write_json(schemas.RUN_CONFIG, 1, {"stereo": {"max_disp": 64}})
        for f in frames:
            assert rec.write_frame(f)
            rec.write_json(schemas.HEALTH, f.stamp_ns, {"fps": 5.0, "valid_ratio": float("nan")})
        assert rec.state == "recording"
    assert rec.state == "closed" and rec.reason == ""
    assert rec.stats.bytes == sum(p.stat().st_size for p in rec.files)
    r = open_recording(rec.files[0])
    assert r.indexed and r.config == {"stereo": {"max_disp": 64}}
    got = list(r.frames())
    assert [g.seq for g in got] == [0, 1, 2, 3]
    for f, g in zip(frames, got, strict=True):
        assert g.stamp_ns == f.stamp_ns
        assert g.left is not None and g.left.tobytes() == f.left.tobytes()
        assert g.left.shape == f.left.shape
        assert g.right is not None and g.right.tobytes() == f.right.tobytes()
        assert g.disparity is not None and f.disparity is not None
        assert g.disparity.tobytes() == f.disparity.tobytes()  # NaN bit patterns too
        assert g.calibration is not None and g.calibration.baseline_m == pytest.approx(0.12)
        np.testing.assert_array_equal(g.points, f.points)
        np.testing.assert_array_equal(g.colours, f.colours)
    health = list(r.json(schemas.HEALTH))
    assert len(health) == 4 and health[0][1] == {"fps": 5.0, "valid_ratio": None}
    counts = r.message_counts()
    assert counts[schemas.TF] == 4 and counts[schemas.POINTS] == 4


def test_png_images_decode_to_the_same_pixels(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    pytest.importorskip("cv2")
    f = make_frame(0, 5, colour=True)
    with _rec(tmp_path, clock, image_encoding="png") as rec:
        rec.write_frame(f)
    r = open_recording(rec.files[0])
    assert r.schema_names()[schemas.LEFT_IMAGE] == "foxglove.CompressedImage"
    assert r.schema_names()[schemas.DISPARITY] == "foxglove.RawImage"
    (g,) = r.frames()
    assert g.left is not None and g.left.tobytes() == f.left.tobytes()


def test_chunk_is_closed_after_flush_interval(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    rec = _rec(tmp_path, clock, chunk_flush_s=1.0, chunk_mb=100)
    path = rec.files[0]
    rec.write_frame(make_frame(0, 1))
    size0 = path.stat().st_size
    clock.advance(0.5)
    rec.write_frame(make_frame(1, 2))
    assert path.stat().st_size == size0  # still in the open chunk
    clock.advance(0.6)
    rec.write_frame(make_frame(2, 3))  # the chunk's first message is now 1.1 s old
    assert path.stat().st_size > size0 + 3 * 48 * 64
    assert rec.stats.chunks == 1
    # the file is still open and unindexed, yet readable in stream mode up to here
    with pytest.raises(TruncatedRecordingError, match="auv-edge recover"):
        open_recording(path)
    live = open_recording(path, stream=True)
    assert [f.seq for f in live.frames()] == [0, 1, 2]
    rec.write_frame(make_frame(3, 4))
    clock.advance(1.0)
    rec.poll()  # no new frame, but the interval passed: the chunk is written
    assert [f.seq for f in open_recording(path, stream=True).frames()] == [0, 1, 2, 3]
    rec.close()
    assert open_recording(path).indexed


class FsyncCounter:
    """The ``fsync`` seam: calls the real os.fsync and notes what it was called on."""

    def __init__(self) -> None:
        self.files = 0
        self.dirs = 0

    def __call__(self, fd: int) -> None:
        os.fsync(fd)
        if stat.S_ISDIR(os.fstat(fd).st_mode):
            self.dirs += 1
        else:
            self.files += 1


@pytest.mark.parametrize("mode", ["chunk", "off"])
def test_fsync_is_called_per_ended_chunk(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock, mode: str
) -> None:
    count = FsyncCounter()
    with _rec(tmp_path, clock, fsync_fn=count, fsync=mode, chunk_mb=100) as rec:
        for i in range(6):
            assert rec.write_frame(make_frame(i, i + 1))
            clock.advance(0.6)  # every second write ends the chunk by age
        seen = (count.files, count.dirs)
        assert rec.stats.chunks == 2  # frames 0-2 and 3-4; frame 5 is in the open chunk
        rec.poll()  # not old enough yet
        assert rec.write_frame(make_frame(6, 7), durable=True)  # ends the chunk at once
        durable = count.files
    assert rec.stats.chunks == 3
    if mode == "chunk":
        assert seen == (2, 1) and durable == 3  # one per chunk; the folder once, at creation
        assert count.files == 4  # ... and once more when the file is finished
    else:
        assert count.files == count.dirs == 0
    assert [f.seq for f in open_recording(rec.files[0]).frames()] == list(range(7))


def test_fsync_chunk_syncs_the_folder_of_each_new_file(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    count = FsyncCounter()
    rec = Recorder(
        RecorderConfig(min_free_mb=0, max_file_s=2.0, fsync="chunk"), tmp_path, "d", clock,
        fsync_fn=count,
    )  # fmt: skip
    assert count.dirs == 1
    for i in range(3):
        rec.write_frame(make_frame(i, i))
        clock.advance(1.5)
    rec.close()
    assert len(rec.files) == 2 and count.dirs == 2


def test_rotation_by_size_gives_complete_files(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    with _rec(tmp_path, clock, max_file_mb=0.05, chunk_mb=0.01) as rec:
        rec.write_json(schemas.RUN_CONFIG, 0, {"k": 1})
        for i in range(12):
            rec.write_frame(make_frame(i, 10**6 * (i + 1)))
    assert len(rec.files) >= 3
    assert [p.name for p in rec.files[:3]] == ["t.mcap", "t-0001.mcap", "t-0002.mcap"]
    seqs = []
    for p in rec.files:
        r = open_recording(p)  # each one indexed on its own
        assert r.indexed and r.config == {"k": 1}  # the run config is in every file
        assert p.stat().st_size < 0.05e6 + 30_000  # at most one frame over the limit
        seqs += [f.seq for f in r.frames()]
    assert seqs == list(range(12))
    whole = open_recording(tmp_path / "rec")  # the folder reads as one recording
    assert [f.seq for f in whole.frames()] == list(range(12))


def test_rotation_by_duration(tmp_path: Path, make_frame: FrameFactory, clock: FakeClock) -> None:
    with _rec(tmp_path, clock, max_file_s=2.0) as rec:
        for i in range(5):
            rec.write_frame(make_frame(i, i))
            clock.advance(1.0)
    assert [len(list(open_recording(p).frames())) for p in rec.files] == [2, 2, 1]


def test_never_overwrites_an_existing_file(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    (tmp_path / "rec").mkdir()
    old = tmp_path / "rec" / "t.mcap"
    old.write_bytes(b"earlier run")
    with _rec(tmp_path, clock) as rec:
        assert not rec.write_frame(make_frame(0, 0))
    assert rec.state == "stopped_error" and rec.files == []
    assert "t.mcap: exists; recordings are never overwritten" in rec.reason
    assert old.read_bytes() == b"earlier run"


def test_a_taken_rotation_name_is_skipped(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    (tmp_path / "rec").mkdir()
    other = tmp_path / "rec" / "t-0001.mcap"
    other.write_bytes(b"someone else's")
    with _rec(tmp_path, clock, max_file_s=2.0) as rec:
        for i in range(3):
            assert rec.write_frame(make_frame(i, i))
            clock.advance(1.5)
    assert [p.name for p in rec.files] == ["t.mcap", "t-0002.mcap"]
    assert other.read_bytes() == b"someone else's"


def test_folder_reads_rotations_in_order_after_the_first_file(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    # name order alone puts "t-0001.mcap" before "t.mcap" ('-' < '.'); and two runs
    # (stems "a" and "t") keep their own order
    with Recorder(RecorderConfig(min_free_mb=0, fsync="off"), tmp_path / "rec", "a", clock) as a:
        a.write_frame(make_frame(100, 1))
    with _rec(tmp_path, clock, max_file_s=2.0) as rec:
        for i in range(5):
            rec.write_frame(make_frame(i, 10 + i))
            clock.advance(1.0)
    assert [p.name for p in rec.files] == ["t.mcap", "t-0001.mcap", "t-0002.mcap"]
    whole = open_recording(tmp_path / "rec")
    assert [p.name for p in whole.paths] == ["a.mcap", "t.mcap", "t-0001.mcap", "t-0002.mcap"]
    assert [f.seq for f in whole.frames()] == [100, 0, 1, 2, 3, 4]


def test_low_disk_stops_cleanly(tmp_path: Path, make_frame: FrameFactory, clock: FakeClock) -> None:
    free = [10**9]
    cfg = RecorderConfig(min_free_mb=50, fsync="off")
    rec = Recorder(cfg, tmp_path, "t", clock, free_space=lambda _d: free[0])
    for i in range(3):
        assert rec.write_frame(make_frame(i, i))
    free[0] = 49 * 10**6
    assert not rec.write_frame(make_frame(3, 3))
    assert rec.state == "stopped_low_disk"
    assert "49.0 MB free" in rec.reason and "min_free_mb 50" in rec.reason
    assert not rec.write_json(schemas.HEALTH, 4, {"fps": 1})
    assert rec.stats.dropped == 2
    rec.close()
    assert rec.state == "stopped_low_disk"  # close keeps the reason visible
    r = open_recording(rec.files[0])  # closed cleanly: indexed
    assert [f.seq for f in r.frames()] == [0, 1, 2]


def test_low_disk_at_start_creates_nothing(tmp_path: Path, clock: FakeClock) -> None:
    rec = Recorder(RecorderConfig(min_free_mb=10), tmp_path, "t", clock, free_space=lambda _d: 0)
    assert rec.state == "stopped_low_disk" and rec.files == []
    assert list(tmp_path.iterdir()) == []


def test_unusable_directory_is_a_state_not_an_exception(tmp_path: Path, clock: FakeClock) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rec = Recorder(RecorderConfig(min_free_mb=0), blocker / "sub", "t", clock)
    assert rec.state == "stopped_error" and "recording stopped" in rec.reason


class FillingSink:
    """A file that takes ``limit`` bytes and then fails like a full disk (ENOSPC)."""

    def __init__(self, path: Path, limit: int) -> None:
        self.f = open(path, "xb")
        self.limit = limit
        self.n = 0

    def write(self, data: bytes) -> int:
        room = self.limit - self.n
        if len(data) > room:
            self.f.write(data[: max(room, 0)])
            self.n = self.limit
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.n += len(data)
        return self.f.write(data)

    def tell(self) -> int:
        return self.n

    def fileno(self) -> int:
        return self.f.fileno()

    def flush(self) -> None:
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def _fill_until_error(rec: Recorder, make_frame: FrameFactory, limit: int = 500) -> int:
    n = 0
    while rec.state == "recording" and n < limit:
        rec.write_frame(make_frame(n, 10**6 * (n + 1)))
        n += 1
    return n


def test_enospc_through_the_sink_seam(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    rec = _rec(tmp_path, clock, chunk_mb=0.05, open_file=lambda p: FillingSink(p, 300_000))
    n = _fill_until_error(rec, make_frame)
    assert rec.state == "stopped_error" and "No space left" in rec.reason
    assert not rec.write_frame(make_frame(n, 0))  # later writes are dropped, not raised
    rec.close()
    st = rec.stats
    assert st.frames_lost > 0  # the open chunk could not be written: counted, not hidden
    _check_salvage(rec.files[0], tmp_path / "out.mcap", at_least=st.frames - st.frames_lost)


def _check_salvage(path: Path, out: Path, at_least: int) -> None:
    with pytest.raises(TruncatedRecordingError):
        open_recording(path)
    live = open_recording(path, stream=True)
    seqs = [f.seq for f in live.frames()]
    assert len(seqs) >= at_least and seqs == list(range(len(seqs)))
    report = recover(path, out)
    assert not report.was_complete
    fixed = open_recording(out)
    assert fixed.indexed and [f.seq for f in fixed.frames()] == seqs


def test_bad_arguments_raise_before_writing(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    rec = _rec(tmp_path, clock)
    f = make_frame(0, 0)
    bad = make_frame(1, 1, h=10)
    with pytest.raises(ValueError, match="differ"):
        rec.write_frame(type(f)(1, 1, f.left, bad.right))
    with pytest.raises(ValueError, match="disparity"):
        rec.write_frame(type(f)(1, 1, f.left, f.right, bad.disparity))
    with pytest.raises(ValueError, match="not a JSON topic"):
        rec.write_json(schemas.LEFT_IMAGE, 0, {})
    assert rec.state == "recording" and rec.stats.messages == 0
    rec.close()


@pytest.mark.parametrize("stem", ["", "a/b", "run.mcap", "..", "a\\b"])
def test_stem_must_be_a_plain_name(tmp_path: Path, stem: str) -> None:
    with pytest.raises(ValueError, match="plain file name"):
        Recorder(RecorderConfig(), tmp_path, stem)
    assert list(tmp_path.iterdir()) == []


def test_memory_stays_flat(tmp_path: Path, make_frame: FrameFactory, clock: FakeClock) -> None:
    frames = [make_frame(i, i, h=120, w=160, colour=True, n_points=5000) for i in range(4)]
    rec = _rec(tmp_path, clock, chunk_flush_s=0.5, chunk_mb=100)
    tracemalloc.start()
    try:
        samples = []
        for i in range(40):
            clock.advance(0.6)  # every write ends the chunk: a steady state
            rec.write_frame(frames[i % 4])
            if i in (9, 39):
                samples.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
        rec.close()
    # 30 frames of ~190 KB each went through; what stays is the per-chunk index (~0.2 KB)
    assert samples[1] - samples[0] < 100_000


def test_remove_if_empty_removes_only_a_recording_without_frames(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock
) -> None:
    """A run that failed before its first frame: its config and health go, the name is free
    again; one frame (even in rotated files) and every file stays."""
    empty = _rec(tmp_path, clock)
    empty.write_json(schemas.RUN_CONFIG, 1, {"stereo": {"max_disp": 64}})
    empty.write_json(schemas.HEALTH, 2, {"fps": 0.0})
    (path,) = empty.files
    assert empty.remove_if_empty() == [path] and not path.exists()
    assert empty.files == [] and empty.state == "closed"
    again = _rec(tmp_path, clock, max_file_s=10.0)  # the same stem: not "exists"
    assert again.write_frame(make_frame(0, 10**9))
    clock.advance(11.0)
    again.write_json(schemas.HEALTH, 3, {"fps": 1.0})  # rotated into t-0001.mcap
    assert again.remove_if_empty() == []
    assert [p.name for p in again.files] == ["t.mcap", "t-0001.mcap"]
    assert all(p.exists() for p in again.files)
    assert open_recording(again.files[0]).message_counts()[schemas.LEFT_IMAGE] == 1
