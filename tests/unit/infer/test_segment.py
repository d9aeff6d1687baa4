"""Mask -> disparity range, and the range's effect on the matcher."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import onnxruntime as ort
import pytest

from edge.core.errors import ModelError
from edge.infer.segment import Segmenter, range_from_mask
from edge.infer.session import MODELS_DIR, SessionConfig, load_model
from edge.stereo import StereoMatcher


def test_range_from_mask_inside_band_outside_empty() -> None:
    mask = np.zeros((6, 8), np.uint8)
    mask[2:4, 3:6] = 1
    lo, hi = range_from_mask(mask, 5, 20)
    assert lo.dtype == np.int32 and hi.dtype == np.int32
    assert (lo[mask == 1] == 5).all() and (hi[mask == 1] == 20).all()
    assert (lo[mask == 0] > hi[mask == 0]).all()
    buf = (np.empty((6, 8), np.int32), np.empty((6, 8), np.int32))
    out = range_from_mask(mask, 0, 3, out=buf)
    assert out[0] is buf[0] and out[1] is buf[1]
    with pytest.raises(ValueError, match="d_hi"):
        range_from_mask(mask, 4, 3)


def test_matcher_leaves_pixels_outside_the_mask_invalid() -> None:
    rng = np.random.default_rng(0)
    right = rng.integers(0, 256, (60, 120), dtype=np.uint8)
    left = np.roll(right, 6, axis=1)
    mask = np.zeros((60, 120), np.uint8)
    mask[10:50, 40:100] = 1
    lo, hi = range_from_mask(mask, 0, 15)
    disp = StereoMatcher((60, 120), 32).compute(left, right, disp_range=(lo, hi))
    assert np.isnan(disp[mask == 0]).all()
    inner = disp[15:45, 50:90]
    assert np.isfinite(inner).mean() > 0.95 and np.nanmax(np.abs(inner - 6)) <= 1.0


def _frame() -> np.ndarray:
    """A bright blob on a darker textured ground, 120x160 grey."""
    rng = np.random.default_rng(2)
    grey = cv2.GaussianBlur(rng.integers(30, 90, (120, 160)).astype(np.uint8), (0, 0), 1.5)
    cv2.ellipse(grey, (80, 60), (35, 18), 20, 0, 360, 200, -1)
    return grey


@pytest.mark.skipif(not (MODELS_DIR / "unet.onnx").is_file(), reason="models/unet.onnx absent")
def test_segmenter_reports_confidence_and_area_of_its_mask() -> None:
    model = load_model("unet")
    seg = Segmenter(model, (120, 160), SessionConfig(threads=1), dilate_px=0, input_hw=(48, 64))
    assert seg.input_hw == (48, 64) and seg.confidence == 0.0 and seg.area == 0.0
    grey = _frame()
    mask = seg(grey)
    assert mask.shape == (120, 160) and mask.dtype == np.uint8
    # the same figures computed apart: a plain session on the same input
    small = cv2.resize(grey, (64, 48), interpolation=cv2.INTER_AREA).astype(np.float32)
    x = ((small - small.mean()) / max(float(small.std()), 1.0))[None, None]
    sess = ort.InferenceSession(str(model.path), providers=["CPUExecutionProvider"])
    (logits,) = sess.run(None, {sess.get_inputs()[0].name: x.astype(np.float32)})
    d = logits[0, 1].astype(np.float64) - logits[0, 0]
    on = d > 0
    assert seg.area == pytest.approx(on.mean(), abs=1.0 / on.size)
    if on.any():
        want = float(np.mean(1.0 / (1.0 + np.exp(-d[on]))))
        assert seg.confidence == pytest.approx(want, abs=1e-3) and 0.5 <= seg.confidence <= 1.0
    else:
        assert seg.confidence == 0.0
    seg(np.zeros((120, 160), np.uint8))  # a flat frame: figures of that frame, no warning
    assert 0.0 <= seg.area <= 1.0 and (seg.confidence == 0.0 or seg.confidence >= 0.5)


@pytest.mark.skipif(not (MODELS_DIR / "unet.onnx").is_file(), reason="models/unet.onnx absent")
def test_the_cards_target_margin_sets_where_the_mask_starts() -> None:
    model = load_model("unet")
    grey = _frame()

    def mask_at(margin: object) -> np.ndarray:
        card = {**model.card, "target_margin": margin}
        seg = Segmenter(
            replace(model, card=card), (120, 160), SessionConfig(threads=1), dilate_px=0,
            input_hw=(48, 64),
        )  # fmt: skip
        return seg(grey).copy()

    argmax = Segmenter(model, (120, 160), SessionConfig(threads=1), dilate_px=0, input_hw=(48, 64))
    np.testing.assert_array_equal(mask_at(0.0), argmax(grey))  # 0 is the argmax
    loose, strict = mask_at(-3.0), mask_at(3.0)
    assert np.all(strict <= mask_at(0.0)) and np.all(mask_at(0.0) <= loose)
    assert loose.sum() > strict.sum()  # the margin moves the boundary
    assert not mask_at(1e9).any() and mask_at(-1e9).all()
    with pytest.raises(ModelError, match="target_margin"):
        mask_at("wide")
