"""auv-edge sim boards + auv-edge calibrate: render, calibrate, read back, bad inputs."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.formats.images import read_image, write_image
from edge.geometry.calibration import read_calibration
from edge.geometry.rectify import BandRectifier

MODULE = ("edge.commands.calibration",)


@pytest.fixture(scope="module")
def boards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """5 pairs at each of 0.5, 0.6, 0.7 m, 320x240, 2x2 rays (rendered once)."""
    out = tmp_path_factory.mktemp("boards")
    mp = pytest.MonkeyPatch()
    mp.setattr("edge.cli.COMMAND_MODULES", MODULE)
    try:
        rc = main(["sim", "boards", "-o", str(out), "--size", "320x240", "--poses", "5",
                   "--rays", "2"])  # fmt: skip
    finally:
        mp.undo()
    assert rc == 0
    return out


@pytest.fixture(autouse=True)
def _register(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("edge.cli.COMMAND_MODULES", MODULE)


def test_calibrate_writes_bands_report_and_round_trips(boards, tmp_path, capsys) -> None:
    out, rep = tmp_path / "calib.toml", tmp_path / "report"
    assert main(["calibrate", str(boards), "-o", str(out), "--report", str(rep)]) == 0
    text = capsys.readouterr().out
    assert "d0.50: 5/5 pairs" in text and "wrote" in text
    cal = read_calibration(out)
    assert [b.distance_m for b in cal.bands] == [0.5, 0.6, 0.7]
    assert [b.max_depth_m for b in cal.bands[:2]] == [0.55, 0.65]
    for b in cal.bands:
        assert 0 < b.reprojection_error_px < 0.5 and b.n_pairs == 5
        # refraction: focal ~ 200 px * 1.333; baseline 0.1 m
        assert b.K1[0, 0] == pytest.approx(266.6, rel=0.03)
        assert b.baseline_m == pytest.approx(0.1, rel=0.03)
        # default model (calibrate.DEFAULT_FLAGS): radial k1, k2 only (port is axis-symmetric)
        assert np.all(b.D1[2:] == 0) and np.all(b.D2[2:] == 0) and b.D1[0] != 0
    # the file is exactly what a second write gives (round trip)
    from edge.geometry.calibration import dumps_calibration

    assert dumps_calibration(cal) == out.read_text()
    page = (rep / "report.html").read_text()
    assert page.count("<svg") == 2 and "d0.70" in page and "<script" not in page
    # rectified boards: rows agree (the point of the calibration)
    rect = BandRectifier(cal)
    left = read_image(boards / "d0.60" / "left_002.png", grey=True)
    right = read_image(boards / "d0.60" / "right_002.png", grey=True)
    ol, orr = np.empty_like(left), np.empty_like(right)
    rect.rectify(left, right, 1, ol, orr)
    from edge.geometry.calibrate import Board, detect_corners

    a, b = detect_corners(ol, Board(9, 6, 0.03)), detect_corners(orr, Board(9, 6, 0.03))
    assert a is not None and b is not None
    # strongly tilted 320x240 boards: corner noise ~0.1-0.2 px, no vertical offset
    dy = a[:, 1] - b[:, 1]
    assert np.sqrt(np.mean(dy**2)) < 0.3 and abs(dy.mean()) < 0.1 and np.abs(dy).max() < 1.0


def _copy(boards: Path, dst: Path, bands: tuple[str, ...] = ("d0.50", "d0.60")) -> Path:
    dst.mkdir()
    shutil.copy(boards / "boards.json", dst)
    for b in bands:
        shutil.copytree(boards / b, dst / b)
    return dst


def test_too_few_detections(boards, tmp_path, capsys) -> None:
    d = _copy(boards, tmp_path / "few")
    blank = np.full((240, 320), 90, np.uint8)
    for i in range(3):
        write_image(d / "d0.60" / f"left_{i:03d}.png", blank)
    rc = main(["calibrate", str(d), "-o", str(tmp_path / "c.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "band d0.60" in err and "only 2 of 5 pairs" in err
    assert not (tmp_path / "c.toml").exists()


def test_mismatched_sizes(boards, tmp_path, capsys) -> None:
    d = _copy(boards, tmp_path / "sizes")
    img = read_image(d / "d0.60" / "right_001.png")
    write_image(d / "d0.60" / "right_001.png", img[:200])
    assert main(["calibrate", str(d), "-o", str(tmp_path / "c.toml")]) == 2
    assert "sizes differ (320x240 vs 320x200)" in capsys.readouterr().err


def test_band_without_images_and_unpaired(boards, tmp_path, capsys) -> None:
    d = _copy(boards, tmp_path / "empty")
    (d / "d0.80").mkdir()
    assert main(["calibrate", str(d), "-o", str(tmp_path / "c.toml")]) == 2
    assert "band d0.80: no image pairs" in capsys.readouterr().err
    (d / "d0.80").rmdir()
    (d / "d0.50" / "right_004.png").unlink()
    assert main(["calibrate", str(d), "-o", str(tmp_path / "c.toml")]) == 2
    assert "pair 004 has no right image" in capsys.readouterr().err


def test_missing_or_bad_boards_json(boards, tmp_path, capsys) -> None:
    d = _copy(boards, tmp_path / "nojson")
    (d / "boards.json").unlink()
    assert main(["calibrate", str(d), "-o", str(tmp_path / "c.toml")]) == 2
    assert "boards.json: no such file" in capsys.readouterr().err
    (d / "boards.json").write_text('{"board": {"type": "chessboard", "inner_corners": [9]}}')
    assert main(["calibrate", str(d), "-o", str(tmp_path / "c.toml")]) == 2
    assert "board.inner_corners" in capsys.readouterr().err
    empty = tmp_path / "nothing"
    empty.mkdir()
    shutil.copy(boards / "boards.json", empty)
    assert main(["calibrate", str(empty), "-o", str(tmp_path / "c.toml")]) == 2
    assert "no distance folders" in capsys.readouterr().err


def test_sim_boards_bad_options(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["sim", "boards", "-o", str(tmp_path), "--distances", "0.5,x"])
    assert exc.value.code == 2
    assert main(["sim", "boards", "-o", str(tmp_path), "--distances", "0.12"]) == 2
    assert "--distances" in capsys.readouterr().err


def test_charuco_boards_calibrate(tmp_path, capsys) -> None:
    """sim boards --board charuco, then calibrate: every band from identified corners."""
    out = tmp_path / "charuco"
    assert main(["sim", "boards", "-o", str(out), "--board", "charuco", "--poses", "5",
                 "--rays", "2", "--distances", "0.5,0.7"]) == 0  # fmt: skip
    assert "ChArUco 10x7 squares" in capsys.readouterr().out
    assert main(["calibrate", str(out), "-o", str(tmp_path / "c.toml")]) == 0
    text = capsys.readouterr().out
    assert "d0.50: 5/5 pairs" in text and "d0.70: 5/5 pairs" in text
    cal = read_calibration(tmp_path / "c.toml")
    assert len(cal.bands) == 2
    assert all(b.reprojection_error_px < 0.5 for b in cal.bands)  # 0.15 / 0.30 measured
    assert "ChArUco" in cal.board
    # a marker side that does not fit the square: a clear error naming the key
    doc = (out / "boards.json").read_text().replace('"marker_m": 0.022', '"marker_m": 0.05')
    (out / "boards.json").write_text(doc)
    assert main(["calibrate", str(out), "-o", str(tmp_path / "c2.toml")]) == 2
    assert "board.marker_m" in capsys.readouterr().err
