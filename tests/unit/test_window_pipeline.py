"""The pipeline's target window with the shipped CNN: windowed == whole frame inside the
target on rendered frames, the unsure-mask fallback, the config key."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.core.config import Config, StereoConfig, with_overrides
from edge.infer.segment import range_from_mask
from edge.pipeline import StereoPipeline
from edge.sim.rig import SimRig
from edge.stereo.window import plan_window

SHAPE = (240, 320)


@pytest.fixture(scope="module")
def cnn() -> StereoPipeline:
    # 12 MB: several strips (seams to check) with one Numba thread or more (1: 3, 2: 8)
    return StereoPipeline(SHAPE, 64, cost="cnn", median=5, workspace_mb=12, threads=1, levels=1)


@pytest.mark.parametrize("penalties", ["uniform", "guided"])
def test_windowed_cnn_equals_the_whole_frame_inside_the_target(
    cnn: StereoPipeline, penalties: str
) -> None:
    """The shipped net's features of the window's tile and the matcher's packed views give
    the whole frame's disparities where both are valid (and the same pixels valid)."""
    from dataclasses import replace

    from edge.pipeline import default_params

    cnn.matcher.set_params(replace(default_params("cnn", penalties), median=5))
    rig = SimRig(SHAPE, seed=3)
    assert len(cnn.matcher.strips) >= 2
    for i in (0, 4):
        f = rig.frame(i)
        mask = cv2.dilate(f.mask, np.ones((9, 9), np.uint8))
        d = f.disparity[f.mask > 0]
        band = (max(int(d.min()) - 4, 0), min(int(d.max()) + 4, 63))
        gl = cnn.matcher.as_grey(f.left, 0).copy()
        gr = cnn.matcher.as_grey(f.right, 1).copy()
        rng = range_from_mask(mask, *band)
        assert cnn.extractor is not None
        whole = cnn.matcher.compute(gl, gr, disp_range=rng, features=cnn.extractor(gl, gr))
        whole = whole.copy()
        win = plan_window(mask, band, halo=cnn.halo, margin=8)
        assert win is not None
        feats = cnn.extractor.crop(gl, gr, win.y0, win.y1, win.x0, win.x1)
        part = cnn.matcher.compute(gl, gr, disp_range=rng, features=feats, window=win)
        both = np.isfinite(whole) & np.isfinite(part)
        assert both.sum() > 1000
        np.testing.assert_array_equal(np.isfinite(whole), np.isfinite(part))
        np.testing.assert_allclose(part[both], whole[both], atol=1e-5, rtol=0)


def test_the_pipeline_windows_a_target_and_falls_back_on_an_empty_mask() -> None:
    """A rendered fish: a window over a band learnt from the frame before, NaN outside; a
    blank frame (no target found): the whole frame at the full range."""
    pipe = StereoPipeline(SHAPE, 64, cost="census", segment=True, median=5, levels=1)
    rig = SimRig(SHAPE, seed=1)
    for i in range(3):
        f = rig.frame(i)
        disp = pipe.process(f.left, f.right)
    win = pipe.last_window
    assert win is not None and win.rows * win.cols < SHAPE[0] * SHAPE[1]
    assert pipe.band.band is not None and win.n_disp < 64  # the band of the frames before
    outside = np.ones(SHAPE, bool)
    outside[win.y0 : win.y1, win.x0 : win.x1] = False
    assert np.isnan(disp[outside]).all() and np.isfinite(disp).sum() > 500
    flat = np.full(SHAPE, 128, np.uint8)
    pipe.process(flat, flat)
    assert pipe.last_window is None and pipe.band.band is None
    off = StereoPipeline(SHAPE, 64, cost="census", segment=True, window=False, levels=1)
    off.process(f.left, f.right)
    assert off.last_window is None


def test_window_is_one_config_key_default_on() -> None:
    assert StereoConfig().window is True
    cfg = with_overrides(Config(), {"stereo.window": False})
    assert cfg.stereo.window is False


def test_a_frame_with_its_hint_computes_alone_as_in_the_sequence() -> None:
    """The target band is the window's only feedback: a frame given the hint it had in a
    sequence (its band before it) gives that disparity bit for bit on a new pipeline, though
    the frames before it never ran there; without the hint it does not."""
    from edge.pipeline import FrameHint

    rig = SimRig(SHAPE, seed=1)
    seq = StereoPipeline(SHAPE, 64, cost="census", segment=True, median=5)
    hints, disps = [], []
    for i in range(4):
        f = rig.frame(i)
        hints.append(FrameHint(seq.feedback()))
        disps.append(seq.process(f.left, f.right).copy())
    assert hints[0] == FrameHint() and hints[3].target_band is not None
    assert hints[3].target_band != (0, 63)  # a measured band, narrower than the range
    alone = StereoPipeline(SHAPE, 64, cost="census", segment=True, median=5)
    f3 = rig.frame(3)
    got = alone.process(f3.left, f3.right, hint=hints[3])
    assert np.array_equal(got.view(np.uint32), disps[3].view(np.uint32))
    alone.reset_feedback()
    plain = alone.process(f3.left, f3.right)  # no band: the full range
    assert not np.array_equal(plain.view(np.uint32), disps[3].view(np.uint32))
    # the recorded form, and a hint that does not fit the range
    assert FrameHint.from_json(hints[3].as_json()) == hints[3]
    with pytest.raises(ValueError, match=r"outside the range 0\.\.63"):
        alone.process(f3.left, f3.right, hint=FrameHint((10, 70)))
    for bad in ({"target_band": [5]}, {"target_band": [9, 3]}, {"depth_band": -1},
                {"target_band": [1.5, 3]}, {"depth_band": True}):  # fmt: skip
        with pytest.raises(ValueError, match="not a frame hint"):
            FrameHint.from_json(bad)
