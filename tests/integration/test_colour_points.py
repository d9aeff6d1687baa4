"""Colour through the runtime: a colour files source gives points the left pixels' colours,
records the left image as rgb8, and its replay reproduces the disparity bit for bit; a
grey source stays mono8 with grey points."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.camera import PinholeRig, StereoSource
from edge.camera.mcap_source import McapSource
from edge.camera.sources import FilesSource
from edge.core.config import Config, with_overrides
from edge.log.reader import open_recording
from edge.runtime.compose import build_runtime
from edge.runtime.sink import open_sink

H, W = 120, 160
# a known rectified rig: points are metric only from a real calibration
RIG = PinholeRig(200.0, W / 2 - 0.5, H / 2 - 0.5, 0.1, (H, W))
SHIFT = 8  # px: right = left moved left by 8, so the disparity is 8 where it is found


def _pairs(folder: Path, colour: bool, n: int = 2) -> list[np.ndarray]:
    """Textured pairs; the left images are returned as read back (RGB or grey)."""
    (folder / "left").mkdir(parents=True)
    (folder / "right").mkdir()
    out = []
    for i in range(n):
        rng = np.random.default_rng(10 + i)
        rgb = rng.integers(0, 256, (H // 2, W // 2, 3), dtype=np.uint8).repeat(2, 0).repeat(2, 1)
        img = rgb if colour else cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        bgr = img[:, :, ::-1] if colour else img  # OpenCV writes BGR
        cv2.imwrite(str(folder / "left" / f"{i}.png"), bgr)
        cv2.imwrite(str(folder / "right" / f"{i}.png"), np.roll(bgr, -SHIFT, axis=1))
        out.append(img)
    return out


def _run(source: StereoSource, out: Path) -> list[str]:
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
         "camera.width": W, "camera.height": H, "projector.port": ""},
    )  # fmt: skip
    sink = open_sink(cfg, out)
    summary = build_runtime(cfg, source=source, sink=sink).run()
    assert summary.frames_recorded == summary.frames_processed > 0
    return summary.files


def _pixels(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(y, x) of each point's pixel: the pinhole projection that made it, inverted."""
    x = np.rint(points[:, 0] * K[0, 0] / points[:, 2] + K[0, 2]).astype(int)
    y = np.rint(points[:, 1] * K[1, 1] / points[:, 2] + K[1, 2]).astype(int)
    return y, x


def test_colour_files_give_coloured_points_rgb8_and_bit_exact_replay(tmp_path: Path) -> None:
    lefts = _pairs(tmp_path / "pairs", colour=True)
    (first,) = _run(FilesSource(tmp_path / "pairs", (H, W), rig=RIG), tmp_path / "run.mcap")
    frames = list(open_recording(first).frames())
    assert len(frames) == len(lefts)
    for f, rgb in zip(frames, lefts, strict=True):
        assert f.left is not None and f.left.shape == (H, W, 3)  # recorded rgb8
        np.testing.assert_array_equal(f.left, rgb)
        assert f.right is not None and f.right.ndim == 2  # the right stays grey
        assert f.points is not None and f.colours is not None and f.calibration is not None
        assert len(f.points) > 500
        y, x = _pixels(f.points, f.calibration.K)
        np.testing.assert_array_equal(f.colours, rgb[y, x])  # each point: its pixel's colour
        assert np.any(f.colours[:, 0] != f.colours[:, 1])  # colour, not grey three times
        assert f.disparity is not None
        assert np.nanmedian(f.disparity) == pytest.approx(SHIFT, abs=0.5)

    (again,) = _run(McapSource(first), tmp_path / "replay.mcap")
    replayed = list(open_recording(again).frames())
    assert len(replayed) == len(frames)
    for a, b in zip(frames, replayed, strict=True):
        assert a.disparity is not None and b.disparity is not None
        assert np.array_equal(a.disparity.view(np.uint32), b.disparity.view(np.uint32))
        assert b.left is not None and np.array_equal(b.left, a.left)  # still rgb8
        assert b.colours is not None and a.colours is not None
        np.testing.assert_array_equal(b.colours, a.colours)


def test_grey_files_stay_mono8_with_grey_points(tmp_path: Path) -> None:
    lefts = _pairs(tmp_path / "pairs", colour=False, n=1)
    (first,) = _run(FilesSource(tmp_path / "pairs", (H, W), rig=RIG), tmp_path / "run.mcap")
    (f,) = open_recording(first).frames()
    assert f.left is not None and f.left.ndim == 2  # mono8
    np.testing.assert_array_equal(f.left, lefts[0])
    assert f.points is not None and f.colours is not None and f.calibration is not None
    y, x = _pixels(f.points, f.calibration.K)
    for c in range(3):
        np.testing.assert_array_equal(f.colours[:, c], lefts[0][y, x])
