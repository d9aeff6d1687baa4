"""Rectification with the depth band in use, in fixed memory.

    cal = read_calibration("calib.toml")
    rect = BandRectifier(cal)                          # every band's maps, built once
    sel = BandSelector(cal, window=5, margin_m=0.01)
    band = sel.update(target_depth_m)                  # per frame; None when no target
    rect.rectify(left, right, band, out_left, out_right)   # writes into your buffers

Maps are int16 fixed point (cv2.convertMaps to CV_16SC2 + CV_16UC1: 6 bytes per pixel per
view, 12 per band) -- a third of float32 maps, and cv2.remap's fastest path. Rectified
images have the raw image size (stereoRectify's new size = old size).
"""

from __future__ import annotations

import math
from collections import deque

import cv2
import numpy as np

from edge.core.errors import ShapeMismatchError
from edge.geometry.calibration import Band, CalibrationSet

Maps = tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def band_maps(band: Band, size: tuple[int, int], *, fixed_point: bool = True) -> Maps:
    """((map1_l, map2_l), (map1_r, map2_r)) rectification maps of ``band`` for raw images of
    ``size`` = (W, H). fixed_point: CV_16SC2 + CV_16UC1 (int16 xy, uint16 interpolation
    table index); else float32 x and y maps (for exact sub-pixel look-ups in tests/benches)."""
    out = []
    for K, D, R, P in ((band.K1, band.D1, band.R1, band.P1), (band.K2, band.D2, band.R2, band.P2)):
        mx, my = cv2.initUndistortRectifyMap(K, D, R, P, size, cv2.CV_32FC1)
        if fixed_point:
            m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
            out.append((m1, m2))
        else:
            out.append((mx, my))
    return out[0], out[1]


class BandRectifier:
    """Precomputed rectification maps for every band of a calibration set.

    ``rectify(left, right, band, out_left, out_right)``: raw uint8 (H, W) grey or (H, W, 3)
    images of the set's image size -> rectified images written into ``out_left`` and
    ``out_right`` (same shape and dtype as the inputs; allocated by the caller once).
    Bilinear interpolation; pixels mapping outside the raw image get 0.
    """

    def __init__(self, calibration: CalibrationSet) -> None:
        self.calibration = calibration
        self.image_size = calibration.image_size  # (W, H)
        self._maps = [band_maps(b, self.image_size) for b in calibration.bands]

    @property
    def n_bands(self) -> int:
        """Number of bands."""
        return len(self._maps)

    @property
    def memory_bytes(self) -> int:
        """Bytes held by all maps (fixed after construction)."""
        return sum(m.nbytes for pair in self._maps for view in pair for m in view)

    def rectify(
        self,
        left: np.ndarray,
        right: np.ndarray,
        band: int,
        out_left: np.ndarray,
        out_right: np.ndarray,
    ) -> None:
        """Rectify one raw pair with band ``band``'s maps into the caller's buffers.

        Raises IndexError for a band out of range, ShapeMismatchError when an image or a
        buffer does not have the calibration's size (or the buffers' shape/dtype differ from
        the inputs').
        """
        if not 0 <= band < len(self._maps):
            raise IndexError(f"band {band} out of range (0..{len(self._maps) - 1})")
        w, h = self.image_size
        for name, img in (("left", left), ("right", right)):
            if img.shape[:2] != (h, w):
                raise ShapeMismatchError(f"{name} image vs calibration", img.shape, (h, w))
        for name, src, dst in (("out_left", left, out_left), ("out_right", right, out_right)):
            if dst.shape != src.shape or dst.dtype != src.dtype:
                raise ShapeMismatchError(f"{name} buffer vs input", dst.shape, src.shape)
        (l1, l2), (r1, r2) = self._maps[band]
        cv2.remap(left, l1, l2, cv2.INTER_LINEAR, dst=out_left, borderMode=cv2.BORDER_CONSTANT)
        cv2.remap(right, r1, r2, cv2.INTER_LINEAR, dst=out_right, borderMode=cv2.BORDER_CONSTANT)

    def rectify_left(self, image: np.ndarray, band: int, out: np.ndarray) -> None:
        """The left view alone, grey (H, W) or colour (H, W, 3), with band ``band``'s maps
        (the colour the points take: the same pixels the grey pair was matched on)."""
        if not 0 <= band < len(self._maps):
            raise IndexError(f"band {band} out of range (0..{len(self._maps) - 1})")
        w, h = self.image_size
        if image.shape[:2] != (h, w) or out.shape != image.shape or out.dtype != image.dtype:
            raise ShapeMismatchError("left image / buffer vs calibration", image.shape, (h, w))
        l1, l2 = self._maps[band][0]
        cv2.remap(image, l1, l2, cv2.INTER_LINEAR, dst=out, borderMode=cv2.BORDER_CONSTANT)


class BandSelector:
    """Which band to rectify with, from the target's depth, with hysteresis.

    ``update(target_depth_m)`` takes the median depth (m) of the target region of the last
    frame (None, NaN or <= 0 when there is none: the window is left unchanged) and returns the
    band index to use. The decision uses the median of the last ``window`` depths; the band
    changes only when that median lies more than ``margin_m`` beyond the current band's
    range, and then to the band containing the median. Before any depth arrives the band is
    ``initial`` (default: the middle band). No clock, no I/O: one call per frame.
    """

    def __init__(
        self,
        calibration: CalibrationSet,
        *,
        window: int = 5,
        margin_m: float = 0.01,
        initial: int | None = None,
    ) -> None:
        n = len(calibration.bands)
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if not (math.isfinite(margin_m) and margin_m >= 0):
            raise ValueError(f"margin_m must be >= 0, got {margin_m}")
        start = (n - 1) // 2 if initial is None else int(initial)
        if not 0 <= start < n:
            raise ValueError(f"initial band {initial} out of range (0..{n - 1})")
        self.calibration = calibration
        self.margin_m = float(margin_m)
        self._depths: deque[float] = deque(maxlen=int(window))
        self._band = start

    @property
    def band(self) -> int:
        """The band in use."""
        return self._band

    @property
    def median_depth_m(self) -> float | None:
        """Median of the depths in the window (m), None when empty."""
        return float(np.median(self._depths)) if self._depths else None

    def update(self, target_depth_m: float | None) -> int:
        """Feed one frame's target depth (m, or None) -> the band index to use now."""
        if target_depth_m is not None and math.isfinite(target_depth_m) and target_depth_m > 0:
            self._depths.append(float(target_depth_m))
        med = self.median_depth_m
        if med is None:
            return self._band
        cur = self.calibration.bands[self._band]
        if not (cur.min_depth_m - self.margin_m <= med < cur.max_depth_m + self.margin_m):
            self._band = self.calibration.band_for_depth(med)
        return self._band
