"""edge.log.reader: validation errors, stream mode, folders, corrupt data."""

from __future__ import annotations

from pathlib import Path

import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory
from mcap.writer import Writer

from edge.core.config import RecorderConfig
from edge.core.errors import FormatError, TruncatedRecordingError
from edge.log import schemas
from edge.log.reader import open_recording
from edge.log.recorder import Recorder


def _record(directory: Path, make_frame: FrameFactory, n: int = 4, **kw: object) -> Path:
    cfg = RecorderConfig(min_free_mb=0, fsync="off", **kw)
    with Recorder(cfg, directory, "r", FakeClock()) as rec:
        rec.write_json(schemas.RUN_CONFIG, 0, {"run": 1})
        for i in range(n):
            rec.write_frame(make_frame(i, 10**6 * (i + 1)))
    return rec.files[0]


def test_missing_file_and_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="no such file"):
        open_recording(tmp_path / "nope.mcap")
    with pytest.raises(FormatError, match=r"no \.mcap files"):
        open_recording(tmp_path)


def test_not_mcap(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(b"P6\n2 2\n255\n" + bytes(12))
    with pytest.raises(FormatError, match="not an MCAP file"):
        open_recording(p)
    with pytest.raises(FormatError, match="not an MCAP file"):
        open_recording(p, stream=True)


def test_foreign_mcap_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "foreign.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("Imu", "jsonschema", b"{}")
        ch = w.register_channel("/imu", "json", sid)
        w.add_message(ch, 1, b"{}", 1)
        w.finish()
    with pytest.raises(FormatError, match=r"not an auv-edge recording.*topics: /imu"):
        open_recording(p)


def test_our_topic_with_a_foreign_schema_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "odd.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("sensor_msgs/Image", "ros2msg", b"uint32 height")
        ch = w.register_channel(schemas.LEFT_IMAGE, "cdr", sid)
        w.add_message(ch, 1, b"\0" * 8, 1)
        w.finish()
    with pytest.raises(FormatError, match="has schema 'sensor_msgs/Image'"):
        open_recording(p)


def test_truncated_file_needs_stream_mode(tmp_path: Path, make_frame: FrameFactory) -> None:
    full = _record(tmp_path, make_frame, chunk_mb=0.01)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(TruncatedRecordingError, match=r"auv-edge recover .*cut.mcap -o OUT"):
        open_recording(cut)
    r = open_recording(cut, stream=True)
    assert not r.indexed and "only" in r.stopped
    seqs = [f.seq for f in r.frames()]
    assert 0 < len(seqs) < 4 and seqs == list(range(len(seqs)))
    assert r.config == {"run": 1}


def test_stream_mode_reads_a_complete_file_too(tmp_path: Path, make_frame: FrameFactory) -> None:
    p = _record(tmp_path, make_frame)
    r = open_recording(p, stream=True)
    assert r.indexed and r.stopped == ""
    assert r.message_counts() == open_recording(p).message_counts()


def test_corrupt_chunk_is_a_format_error(tmp_path: Path, make_frame: FrameFactory) -> None:
    p = _record(tmp_path, make_frame, chunk_mb=0.01)
    data = bytearray(p.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(64)  # zeroes inside a chunk (a bad sector)
    p.write_bytes(bytes(data))
    r = open_recording(p)  # the index is intact
    with pytest.raises(FormatError, match="corrupt"):
        list(r.frames())
    s = open_recording(p, stream=True)  # stream mode stops before the damage
    assert "corrupt" in s.stopped or "opcode" in s.stopped or "remain" in s.stopped
    assert 0 < len(list(s.frames())) < 4


def test_topic_filter_decodes_only_what_is_asked(tmp_path: Path, make_frame: FrameFactory) -> None:
    r = open_recording(_record(tmp_path, make_frame))
    (f, *_) = r.frames(topics={schemas.DISPARITY})
    assert f.disparity is not None and f.left is None and f.points is None
    assert r.duration_s == pytest.approx(0.004)  # /run/config at 0 to frame 4 at 4 ms
    with pytest.raises(ValueError, match="not a JSON topic"):
        list(r.json(schemas.POINTS))
