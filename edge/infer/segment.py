"""Target segmentation with the 5-level U-Net, and the disparity range it implies.

The U-Net runs at one fixed input size (the card's ``input_hw``, a multiple of 16, or
``input_hw=`` to override it): the frame is shrunk to it (area interpolation), standardised
as in training (the card's ``input_spec``), and the mask is scaled back (nearest) and dilated
by ``dilate_px`` so the target's rim is still searched. A pixel is target where its logit
margin (logit1 - logit0) exceeds the card's ``target_margin`` (default 0: the argmax; a
card sets another only where it was chosen on the model's training data).

After each call two figures say how far to trust the mask (for the target window's
fall-back to the whole frame): ``confidence``, the mean over the target's pixels (at the net's
size, before dilation) of the target's softmax probability, in [0.5, 1] for a margin >= 0
(0.0 when no pixel is target); and ``area``, the target's share of the frame in [0, 1]
(same pixels).

``range_from_mask`` turns a mask into the (lo, hi) maps of ``StereoMatcher.compute``:
inside the mask the target's disparity band, outside an empty range (no disparity: the
search, and its cost, stay on the target).
"""

from __future__ import annotations

import cv2
import numpy as np
import onnxruntime as ort

from edge.core.errors import ModelError, ShapeMismatchError
from edge.infer.session import ModelFile, SessionConfig, make_session


class Segmenter:
    """Mask (uint8 0/1, (H, W)) of the target in grey uint8 frames of ``shape``."""

    def __init__(
        self,
        model: ModelFile,
        shape: tuple[int, int],
        config: SessionConfig | None = None,
        dilate_px: int = 8,
        input_hw: tuple[int, int] | None = None,
    ) -> None:
        try:
            ih, iw = (int(v) for v in (input_hw or model.card["input_hw"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(str(model.path), "card lacks input_hw") from exc
        if ih % 16 or iw % 16:
            raise ModelError(str(model.path), f"input_hw {ih}x{iw} is not a multiple of 16")
        try:
            self.margin = float(model.card.get("target_margin", 0.0))
        except (TypeError, ValueError) as exc:
            raise ModelError(str(model.path), "card's target_margin is not a number") from exc
        self.shape = (int(shape[0]), int(shape[1]))
        self.input_hw = (ih, iw)
        self.session = make_session(model, config)
        self._small = np.empty((ih, iw), np.uint8)
        self._in = np.empty((1, 1, ih, iw), np.float32)
        self._out = np.empty((1, 2, ih, iw), np.float32)
        self._mask_small = np.empty((ih, iw), np.uint8)
        self._margin = np.empty((ih, iw), np.float32)
        self.mask = np.zeros(self.shape, np.uint8)
        self.confidence = 0.0  # of the last call's mask (module docstring)
        self.area = 0.0
        self._kernel = (
            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1))
            if dilate_px > 0
            else None
        )
        self._io = self.session.io_binding()
        self._io.bind_ortvalue_input(
            self.session.get_inputs()[0].name, ort.OrtValue.ortvalue_from_numpy(self._in)
        )
        self._io.bind_ortvalue_output(
            self.session.get_outputs()[0].name, ort.OrtValue.ortvalue_from_numpy(self._out)
        )

    def __call__(self, grey: np.ndarray) -> np.ndarray:
        """grey uint8 (H, W) -> the mask buffer uint8 (H, W), 1 = target."""
        if grey.shape != self.shape or grey.dtype != np.uint8:
            raise ShapeMismatchError(
                f"frame ({grey.dtype}) vs the segmenter's", grey.shape, self.shape
            )
        ih, iw = self.input_hw
        cv2.resize(grey, (iw, ih), dst=self._small, interpolation=cv2.INTER_AREA)
        x = self._in[0, 0]
        np.copyto(x, self._small, casting="unsafe")
        m, s = float(x.mean()), float(x.std())
        x -= m
        x *= 1.0 / max(s, 1.0)
        self.session.run_with_iobinding(self._io)
        np.subtract(self._out[0, 1], self._out[0, 0], out=self._margin)
        np.greater(self._margin, self.margin, out=self._mask_small, casting="unsafe")
        self._score(ih * iw)
        H, W = self.shape
        cv2.resize(self._mask_small, (W, H), dst=self.mask, interpolation=cv2.INTER_NEAREST)
        if self._kernel is not None:
            cv2.dilate(self.mask, self._kernel, dst=self.mask)
        return self.mask

    def _score(self, pixels: int) -> None:
        """confidence and area of the small mask: on target pixels the target's probability
        is sigmoid(logit1 - logit0) (the margin buffer holds logit1 - logit0)."""
        on = self._mask_small.view(bool)
        n = int(np.count_nonzero(on))
        self.area = n / pixels
        if n == 0:
            self.confidence = 0.0
            return
        m = self._margin
        np.negative(m, out=m)  # -(logit1 - logit0)
        np.minimum(m, 60.0, out=m)  # off-target pixels: no overflow in exp (not summed)
        np.exp(m, out=m)
        m += 1.0
        np.reciprocal(m, out=m)
        self.confidence = float(m.sum(where=on)) / n


def range_from_mask(
    mask: np.ndarray,
    d_lo: int,
    d_hi: int,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) int32 maps: [d_lo, d_hi] where ``mask`` is set, the empty range
    (d_hi + 1, d_hi) elsewhere. Written into ``out`` when given (no allocation)."""
    if d_hi < d_lo:
        raise ValueError(f"d_hi ({d_hi}) must be >= d_lo ({d_lo})")
    if out is None:
        out = (np.empty(mask.shape, np.int32), np.empty(mask.shape, np.int32))
    lo, hi = out
    on = mask.view(bool) if mask.dtype == np.uint8 else mask.astype(bool)
    np.copyto(lo, np.int32(d_hi + 1))  # lo > hi outside the mask: an empty range
    np.copyto(hi, np.int32(d_hi))
    np.copyto(lo, np.int32(d_lo), where=on)
    return lo, hi
