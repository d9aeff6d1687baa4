"""edge.stereo.points: each point takes its left pixel's colour; the grey path is unchanged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edge.core.config import PointsConfig
from edge.stereo.points import PointCloudBuilder


def points_builder(shape: tuple[int, int], **kw: float) -> PointCloudBuilder:
    """A builder with the ``[points]`` settings, ``kw`` replacing some."""
    return PointCloudBuilder(shape, **dataclasses.asdict(dataclasses.replace(PointsConfig(), **kw)))


def _disp(h: int, w: int) -> np.ndarray:
    d = np.full((h, w), 10.0, np.float32)
    d[0, 0] = np.nan  # no point here
    return d


def test_points_take_the_rgb_pixel_colour() -> None:
    """Hand check on a 3x4 image whose pixel (y, x) is (10 y + x, 100 + x, 200 - y)."""
    h, w = 3, 4
    y, x = np.mgrid[0:h, 0:w]
    rgb = np.stack([10 * y + x, 100 + x, 200 - y], axis=2).astype(np.uint8)
    pc = points_builder((h, w), stride=1, min_neighbours=0, max_depth_m=5.0)
    n = pc.build(_disp(h, w), rgb, focal_px=100.0, cx=1.5, cy=1.0, baseline_m=0.1)
    assert n == h * w - 1
    # points in row-major order, pixel (0, 0) skipped: the first is (y=0, x=1)
    assert tuple(pc.rgb[0]) == (1, 101, 200)
    assert tuple(pc.rgb[n - 1]) == (23, 103, 198)  # (y=2, x=3)
    # every point's colour is the pixel it projects to
    px = np.rint(pc.xyz[:n, 0] * 100.0 / pc.xyz[:n, 2] + 1.5).astype(int)
    py = np.rint(pc.xyz[:n, 1] * 100.0 / pc.xyz[:n, 2] + 1.0).astype(int)
    np.testing.assert_array_equal(pc.rgb[:n], rgb[py, px])


def test_grey_path_is_unchanged_and_equals_the_mono_colour_image() -> None:
    h, w = 6, 8
    grey = np.arange(h * w, dtype=np.uint8).reshape(h, w)
    disp = _disp(h, w)
    pc = points_builder((h, w), stride=2, min_neighbours=2)
    n = pc.build(disp, grey, 100.0, 3.5, 2.5, 0.1)
    assert n > 0
    assert all(tuple(c) == (g, g, g) for c, g in zip(pc.rgb[:n], pc.rgb[:n, 0], strict=True))
    assert tuple(pc.rgb[0]) == (2, 2, 2)  # stride 2: the first point is (y=0, x=2)
    xyz, rgb = pc.xyz[:n].copy(), pc.rgb[:n].copy()
    mono = np.repeat(grey[:, :, None], 3, axis=2)  # what a mono source puts in ``colour``
    assert pc.build(disp, mono, 100.0, 3.5, 2.5, 0.1) == n
    np.testing.assert_array_equal(pc.xyz[:n], xyz)
    np.testing.assert_array_equal(pc.rgb[:n], rgb)


def test_bad_images_are_refused() -> None:
    pc = points_builder((3, 4), stride=1)
    disp = _disp(3, 4)
    with pytest.raises(ValueError, match="image"):
        pc.build(disp, np.zeros((3, 4, 4), np.uint8), 100.0, 1.5, 1.0, 0.1)
    with pytest.raises(ValueError, match="image"):
        pc.build(disp, np.zeros((3, 5, 3), np.uint8), 100.0, 1.5, 1.0, 0.1)
    with pytest.raises(ValueError, match="uint8"):
        pc.build(disp, np.zeros((3, 4, 3), np.float32), 100.0, 1.5, 1.0, 0.1)
