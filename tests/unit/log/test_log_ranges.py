"""Ranges of a recording (edge.log.reader.frame_chunks, Recording.frames(window=...)) and
the merge of range outputs (edge.log.merge): chunks found from the index, windows that read
exactly their frames, a merge that copies bytes and renumbers frames."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import pytest
from log_fixtures import synthetic_frame

from edge.core.config import RecorderConfig
from edge.core.errors import FormatError
from edge.log.merge import merge_parts
from edge.log.reader import frame_chunks, open_recording, run_groups
from edge.log.recorder import Recorder
from edge.log.schemas import LEFT_IMAGE, RUN_CONFIG

CFG = RecorderConfig(fsync="off", chunk_mb=100.0)


def _record(path: Path, n: int, per_chunk: int, t0: int = 1_000_000_000, seq0: int = 0) -> None:
    """``n`` frames, a chunk ended after every ``per_chunk`` (durable writes end it); the
    content of frames ``seq0`` .., numbered from 0 as a range's output is."""
    with Recorder(CFG, path.parent, path.stem) as rec:
        rec.write_json(RUN_CONFIG, t0, {"stereo": {"cost": "census"}})
        for i in range(n):
            f = dataclasses.replace(synthetic_frame(seq0 + i, t0 + i * 100_000_000), seq=i)
            assert rec.write_frame(f, durable=(i + 1) % per_chunk == 0)


def test_frame_chunks_from_the_index(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    _record(p, 7, 2)
    chunks = frame_chunks(p)
    assert [len(c.stamps) for c in chunks] == [2, 2, 2, 1]
    stamps = [t for c in chunks for t in c.stamps]
    assert stamps == [1_000_000_000 + i * 100_000_000 for i in range(7)]
    assert all(a.offset + a.length <= b.offset for a, b in itertools.pairwise(chunks))


def test_window_reads_exactly_its_frames(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    _record(p, 7, 2)
    c = frame_chunks(p)[1]
    rec = open_recording(p)
    got = [(f.seq, f.stamp_ns) for f in rec.frames((), window=(c.stamps[0], c.stamps[-1]))]
    assert got == [(2, c.stamps[0]), (3, c.stamps[1])]
    assert [f.seq for f in rec.frames(())] == list(range(7))


def test_truncated_file_has_no_chunk_index(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    _record(p, 3, 1)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError):
        frame_chunks(p)


def test_run_groups_split_a_folder_by_run(tmp_path: Path) -> None:
    for name in ("b.mcap", "a.mcap", "a-0001.mcap", "b-0001.mcap", "b-0002.mcap"):
        (tmp_path / name).write_bytes(b"")
    groups = [[p.name for p in g] for g in run_groups(tmp_path)]
    assert groups == [["a.mcap", "a-0001.mcap"], ["b.mcap", "b-0001.mcap", "b-0002.mcap"]]


def test_merge_copies_bytes_and_renumbers(tmp_path: Path) -> None:
    whole = tmp_path / "whole.mcap"
    _record(whole, 5, 5)
    (tmp_path / "p0").mkdir()
    (tmp_path / "p1").mkdir()
    _record(tmp_path / "p0" / "part.mcap", 3, 3)  # frames 0-2, numbered 0..2
    _record(tmp_path / "p1" / "part.mcap", 2, 2, t0=1_300_000_000, seq0=3)  # frames 3-4 as 0..1
    out = tmp_path / "merged.mcap"
    assert merge_parts([(tmp_path / "p0", 0), (tmp_path / "p1", 3)], out) == 5
    got, want = open_recording(out), open_recording(whole)
    frame_msgs = [
        [(t, m.sequence, m.log_time, bytes(m.data)) for t, _, m in r.messages() if t != RUN_CONFIG]
        for r in (got, want)
    ]
    assert frame_msgs[0] == frame_msgs[1]
    assert got.message_counts()[RUN_CONFIG] == 1
    assert [m.sequence for _, _, m in got.messages((LEFT_IMAGE,))] == [0, 1, 2, 3, 4]
    assert not list(tmp_path.glob(".*tmp*"))


def test_merge_refuses_an_unfinished_part(tmp_path: Path) -> None:
    (tmp_path / "p0").mkdir()
    part = tmp_path / "p0" / "part.mcap"
    _record(part, 2, 1)
    part.write_bytes(part.read_bytes()[:-200])
    out = tmp_path / "merged.mcap"
    with pytest.raises(FormatError):
        merge_parts([(tmp_path / "p0", 0)], out)
    assert not out.exists() and not list(tmp_path.glob(".*tmp*"))
