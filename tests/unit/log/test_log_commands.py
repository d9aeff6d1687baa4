"""auv-edge recover | export | report | info, through edge.cli.main."""

from __future__ import annotations

from pathlib import Path

import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory

from edge import cli
from edge.core.config import RecorderConfig
from edge.log import schemas
from edge.log.recorder import Recorder


@pytest.fixture(autouse=True)
def _register(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("edge.cli.COMMAND_MODULES", ("edge.commands.log",))


@pytest.fixture
def recording(tmp_path: Path, make_frame: FrameFactory) -> Path:
    cfg = RecorderConfig(min_free_mb=0, chunk_mb=0.01, fsync="off")
    with Recorder(cfg, tmp_path / "rec", "r", FakeClock()) as rec:
        for i in range(3):
            rec.write_frame(make_frame(i, 10**8 * (i + 1)))
            rec.write_json(schemas.HEALTH, 10**8 * (i + 1), {"fps": 10.0})
    return rec.files[0]


def test_info(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["info", str(recording.parent)]) == 0
    out = capsys.readouterr().out
    assert "indexed" in out and "/stereo/points" in out and "foxglove.PointCloud" in out
    assert "0.20 s" in out and "total 24 messages" in out


def test_truncated_file_through_the_cli(
    tmp_path: Path, recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = tmp_path / "cut.mcap"
    data = recording.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert cli.main(["info", str(cut)]) == 0
    assert "TRUNCATED" in capsys.readouterr().out
    assert cli.main(["report", str(cut), "-o", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "auv-edge recover" in err
    assert cli.main(["recover", str(cut), "-o", str(tmp_path / "fixed.mcap")]) == 0
    assert "truncated" in capsys.readouterr().out
    assert cli.main(["export", str(tmp_path / "fixed.mcap"), "--ply", str(tmp_path / "p")]) == 0
    assert "PLY files" in capsys.readouterr().out


def test_export_and_report(
    tmp_path: Path, recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("cv2")
    assert cli.main(["export", str(recording), "--ply", str(tmp_path / "ply")]) == 0
    assert len(list((tmp_path / "ply").glob("*.ply"))) == 3
    assert cli.main(["report", str(recording), "-o", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "report.html").is_file()


def test_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    for argv in (["info", str(junk)], ["recover", str(junk), "-o", str(tmp_path / "o.mcap")],
                 ["export", str(tmp_path / "missing.mcap"), "--ply", str(tmp_path)]):  # fmt: skip
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err
