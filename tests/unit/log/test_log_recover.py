"""edge.log.recover: truncated and damaged files become complete, indexed files."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory

from edge.core.config import RecorderConfig
from edge.core.errors import ConfigError, FormatError
from edge.log import schemas
from edge.log.reader import open_recording
from edge.log.recorder import Recorder
from edge.log.recover import recover


@pytest.fixture
def recording(tmp_path: Path, make_frame: FrameFactory) -> Path:
    cfg = RecorderConfig(min_free_mb=0, chunk_mb=0.01, fsync="off")
    with Recorder(cfg, tmp_path / "rec", "r", FakeClock()) as rec:
        rec.write_json(schemas.RUN_CONFIG, 0, {"run": 1})
        for i in range(6):
            rec.write_frame(make_frame(i, 10**6 * (i + 1)))
            rec.write_json(schemas.HEALTH, 10**6 * (i + 1), {"fps": 1.0})
    return rec.files[0]


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.9, 0.999])
def test_recover_a_cut_file(tmp_path: Path, recording: Path, fraction: float) -> None:
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    streamed = sum(open_recording(cut, stream=True).message_counts().values())
    rep = recover(cut, tmp_path / "fixed.mcap")
    assert not rep.was_complete and rep.stopped
    assert rep.messages == streamed and rep.bytes_total == len(data) * fraction // 1
    fixed = open_recording(tmp_path / "fixed.mcap")
    assert fixed.indexed and sum(fixed.message_counts().values()) == streamed
    assert cut.read_bytes() == data[: int(len(data) * fraction)]  # input untouched
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # no litter


def test_recover_fsyncs_the_output_and_its_folder(
    tmp_path: Path, recording: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the tool run after a power cut must not lose its own output to the next one
    synced: list[tuple[bool, int, int]] = []
    real = os.fsync

    def spy(fd: int) -> None:
        st = os.fstat(fd)
        synced.append((stat.S_ISDIR(st.st_mode), st.st_dev, st.st_ino))
        real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    out = tmp_path / "out" / "fixed.mcap"
    out.parent.mkdir()
    recover(recording, out)
    f, d = out.stat(), out.parent.stat()
    assert synced == [(False, f.st_dev, f.st_ino), (True, d.st_dev, d.st_ino)]


def test_recover_keeps_every_message_of_a_complete_file(tmp_path: Path, recording: Path) -> None:
    rep = recover(recording, tmp_path / "copy.mcap")
    assert rep.was_complete and rep.stopped == ""
    a, b = open_recording(recording), open_recording(tmp_path / "copy.mcap")
    assert a.message_counts() == b.message_counts()
    for fa, fb in zip(a.frames(), b.frames(), strict=True):
        assert fa.seq == fb.seq and fa.stamp_ns == fb.stamp_ns
        assert fa.disparity is not None and fb.disparity is not None
        assert fa.disparity.tobytes() == fb.disparity.tobytes()
    assert "complete; kept" in rep.summary()


def test_recover_zero_filled_tail(tmp_path: Path, recording: Path) -> None:
    # power loss: the file has its length but the last blocks never reached the disk
    data = bytearray(recording.read_bytes())
    data[len(data) // 2 :] = bytes(len(data) - len(data) // 2)
    bad = tmp_path / "zeros.mcap"
    bad.write_bytes(bytes(data))
    rep = recover(bad, tmp_path / "fixed.mcap")
    assert "opcode 0x00" in rep.stopped or "corrupt" in rep.stopped
    assert 0 < rep.messages < 6 * 9 + 1  # 6 frames of 8 messages + health, + config
    assert open_recording(tmp_path / "fixed.mcap").indexed


def test_recover_refuses_bad_input(tmp_path: Path, recording: Path) -> None:
    with pytest.raises(ConfigError, match="is the input file"):
        recover(recording, recording)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not mcap")
    with pytest.raises(FormatError, match="bad magic"):
        recover(junk, tmp_path / "o.mcap")
    with pytest.raises(FormatError, match="no such file"):
        recover(tmp_path / "missing.mcap", tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()
