"""Frame sources fill caller buffers; sim is deterministic; files and video files are real."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.camera import EndOfStream, SourceError
from edge.camera.sources import FilesSource, OpenCVSource, SimSource
from edge.core.errors import ImageReadError, ShapeMismatchError
from edge.sim.rig import ProceduralBackgrounds, SimRig

SIZE = (96, 128)


def _bufs(size: tuple[int, int] = SIZE) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(size, np.uint8), np.zeros(size, np.uint8)


def test_sim_rig_is_deterministic_and_moves() -> None:
    bg = ProceduralBackgrounds()
    a, b = SimRig(SIZE, seed=3, backgrounds=bg), SimRig(SIZE, seed=3, backgrounds=bg)
    f0, g0 = a.frame(5), b.frame(5)
    assert np.array_equal(f0.left, g0.left) and np.array_equal(f0.right, g0.right)
    f1 = a.frame(6)
    assert not np.array_equal(f0.mask, f1.mask)  # the target moved
    lo, hi = a.depth_range_m
    z = [a.pose(i)[2] for i in range(0, 200, 7)]
    assert lo - 1e-9 <= min(z) and max(z) <= hi + 1e-9 and max(z) - min(z) > 0.2
    # GT disparity on the target matches the pose depth (body bulge within 15 cm)
    on = f0.mask > 0
    depth = f0.focal_px * f0.baseline_m / f0.disparity[on]
    assert abs(float(np.median(depth)) - a.pose(5)[2]) < 0.15


def test_sim_source_finite_and_buffers() -> None:
    src = SimSource(SIZE, realtime=False, frames=3, backgrounds=None)
    src.open()
    left, right = _bufs()
    infos = [src.read(left, right, 1.0) for _ in range(3)]
    assert [i.index for i in infos if i] == [0, 1, 2]
    assert left.any() and not np.array_equal(left, right)
    with pytest.raises(EndOfStream):
        src.read(left, right, 1.0)
    with pytest.raises(ValueError, match="buffers"):
        src.read(np.zeros((10, 10), np.uint8), right, 1.0)


def test_sim_source_realtime_paces_and_skips() -> None:
    src = SimSource(SIZE, fps=20.0, realtime=True)
    src.open()
    left, right = _bufs()
    first = src.read(left, right, 1.0)
    time.sleep(0.3)  # a slow consumer: the camera does not wait
    second = src.read(left, right, 1.0)
    assert first is not None and second is not None
    assert second.index - first.index >= 4
    assert second.stamp_ns - first.stamp_ns == pytest.approx(
        (second.index - first.index) / 20 * 1e9
    )


def _write_pairs(folder: Path, n: int, size: tuple[int, int] = SIZE) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    (folder / "left").mkdir(parents=True)
    (folder / "right").mkdir()
    lefts = []
    for i in range(n):
        img = rng.integers(0, 255, size, dtype=np.uint8)
        cv2.imwrite(str(folder / "left" / f"{i:03d}.png"), img)
        cv2.imwrite(str(folder / "right" / f"{i:03d}.png"), np.roll(img, -4, axis=1))
        lefts.append(img)
    return lefts


def test_files_source_reads_in_order_and_ends(tmp_path: Path) -> None:
    lefts = _write_pairs(tmp_path / "pairs", 3)
    src = FilesSource(tmp_path / "pairs", SIZE)
    src.open()
    left, right = _bufs()
    for i in range(3):
        info = src.read(left, right, 1.0)
        assert info is not None and info.index == i
        assert np.array_equal(left, lefts[i])
    with pytest.raises(EndOfStream):
        src.read(left, right, 1.0)


def test_files_source_bad_input(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no such folder"):
        FilesSource(tmp_path / "missing", SIZE)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match="no stereo pairs"):
        FilesSource(tmp_path / "empty", SIZE)
    _write_pairs(tmp_path / "big", 1, (100, 128))
    src = FilesSource(tmp_path / "big", SIZE)
    src.open()
    with pytest.raises(ShapeMismatchError, match=r"000\.png"):
        src.read(*_bufs(), 1.0)
    _write_pairs(tmp_path / "bad", 1)
    (tmp_path / "bad" / "left" / "000.png").write_bytes(b"not a png")
    src = FilesSource(tmp_path / "bad", SIZE)
    src.open()
    with pytest.raises(ImageReadError, match=r"000\.png"):
        src.read(*_bufs(), 1.0)


def test_opencv_source_side_by_side_video(tmp_path: Path) -> None:
    """A real cv2.VideoCapture on a side-by-side MJPG file: halves split, end reported."""
    path = tmp_path / "sbs.avi"
    h, w = SIZE
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (2 * w, h))
    assert vw.isOpened()
    for i in range(5):
        frame = np.zeros((h, 2 * w, 3), np.uint8)
        frame[:, :w] = 40 + 20 * i  # left half
        frame[:, w:] = 200
        vw.write(frame)
    vw.release()
    src = OpenCVSource(str(path), "", SIZE, fps=30.0)
    src.open()
    try:
        left, right = _bufs()
        got = []
        while True:
            try:
                info = src.read(left, right, 2.0)
            except EndOfStream:
                break
            if info is not None:
                got.append((int(np.median(left)), int(np.median(right))))
        assert 3 <= len(got) <= 5
        assert all(abs(r - 200) <= 3 for _, r in got)
        assert got[0][0] < got[-1][0]  # frames in order
    finally:
        src.close()


def test_opencv_source_missing_device() -> None:
    src = OpenCVSource("/dev/video-nonexistent", "", SIZE)
    with pytest.raises(SourceError, match="cannot open"):
        src.open()
