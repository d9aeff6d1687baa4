"""edge.log.recorder on a REAL small file system that fills up (a tmpfs this test mounts).

What must hold (issue 14, item 2, the recorder's side): every ``write_frame`` that returned
True is in the file the reader (and ``auv-edge info``) reads; every write after the stop
returns False; nothing raises; the file is either finished (indexed) or truncated and
readable in stream mode / by ``auv-edge recover``. Skipped where mounting is not permitted.
"""

from __future__ import annotations

import errno
from pathlib import Path

import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory, small_tmpfs

from edge import cli
from edge.core.config import RecorderConfig
from edge.log.reader import open_recording
from edge.log.recorder import Recorder
from edge.log.recover import recover


def _write_until_stopped(
    rec: Recorder, make_frame: FrameFactory, durable_every: int = 0, limit: int = 2000
) -> tuple[list[int], list[int]]:
    """Frames until the recorder stops, then 5 more: (seqs that returned True, durable ones).
    Every write after the stop must return False."""
    ok: list[int] = []
    durable: list[int] = []
    seq = 0
    while rec.state == "recording" and seq < limit:
        d = durable_every > 0 and seq % durable_every == 0
        if rec.write_frame(make_frame(seq, 10**6 * (seq + 1), h=120, w=160, n_points=2000),
                           durable=d):  # fmt: skip
            ok.append(seq)
            if d:
                durable.append(seq)
        seq += 1
    assert rec.state != "recording", "the disk never filled"
    for k in range(5):
        assert not rec.write_frame(make_frame(seq + k, 0, h=120, w=160))
    return ok, durable


def _info_frames(path: Path, capsys: pytest.CaptureFixture[str]) -> int:
    """Left images in the file as `auv-edge info` counts them (it scans a truncated file)."""
    capsys.readouterr()
    assert cli.main(["info", str(path)]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if "/stereo/left/image" in ln]
    return int(line.split()[-1])


@pytest.mark.parametrize(("min_free_mb", "durable_every"), [(0, 0), (0, 3), (4, 0)])
def test_a_disk_that_fills_keeps_every_frame_reported(
    tmp_path: Path,
    make_frame: FrameFactory,
    clock: FakeClock,
    capsys: pytest.CaptureFixture[str],
    min_free_mb: float,
    durable_every: int,
) -> None:
    with small_tmpfs(tmp_path / "small", 20) as mnt:
        cfg = RecorderConfig(min_free_mb=min_free_mb, chunk_mb=0.5, fsync="chunk")
        rec = Recorder(cfg, mnt, "run", clock)
        ok, _ = _write_until_stopped(rec, make_frame, durable_every)
        rec.close()
        assert rec.state == "stopped_low_disk", rec.reason
        assert rec.stats.frames == len(ok) and rec.stats.frames_lost == 0
        assert len(ok) > 20  # a 20 MiB disk holds dozens of these ~150 kB frames
        (path,) = rec.files
        assert path.name == "run.mcap"
        r = open_recording(path)  # finished cleanly: indexed
        assert [f.seq for f in r.frames(())] == ok
        assert _info_frames(path, capsys) == len(ok)


def test_a_disk_filled_by_someone_else_loses_only_what_it_reports(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock, capsys: pytest.CaptureFixture[str]
) -> None:
    """Another process takes the last free bytes between two checks: the write of the open
    chunk fails with a real ENOSPC. Durable frames are all in the file; the others that
    returned True are in it unless counted in ``frames_lost``."""
    with small_tmpfs(tmp_path / "small", 20) as mnt:
        cfg = RecorderConfig(min_free_mb=0, chunk_mb=100, fsync="chunk")
        rec = Recorder(cfg, mnt, "run", clock)
        ok: list[int] = []
        durable: list[int] = []
        for seq in range(30):
            d = seq % 4 == 3
            assert rec.write_frame(make_frame(seq, seq + 1, h=120, w=160), durable=d)
            ok.append(seq)
            durable += [seq] if d else []
        with open(mnt / "filler", "wb") as filler:  # the other process
            block = bytes(64 * 1024)
            try:
                while True:
                    filler.write(block)
                    filler.flush()
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
        more, _ = _write_until_stopped(rec, make_frame)
        assert more == []
        rec.close()
        assert rec.state == "stopped_error" and "No space left" in rec.reason
        assert rec.stats.frames == 30 and rec.stats.frames_lost == 2  # seqs 28, 29: open chunk
        (path,) = rec.files
        seqs = [f.seq for f in open_recording(path, stream=True).frames(())]
        assert set(durable) <= set(seqs)
        assert seqs == ok[: len(ok) - rec.stats.frames_lost]
        assert _info_frames(path, capsys) == len(seqs)
        fixed = recover(path, tmp_path / "fixed.mcap")
        assert not fixed.was_complete
        assert [f.seq for f in open_recording(tmp_path / "fixed.mcap").frames(())] == seqs
