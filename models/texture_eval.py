"""Scores and the classical baseline for texture recovery (numpy + OpenCV, no torch).

* :func:`psnr`: 10 log10(255^2 / MSE) over the whole uint8 image (dB; inf if identical).
* :func:`ssim`: Wang et al.'s SSIM, Gaussian window sigma 1.5, K1 0.01, K2 0.03, L 255,
  the mean of the map.
* :func:`classical_restore`: the baseline the issue names, OpenCV inpainting (Telea) over a
  detected mask: bright small structures (the projected dots, the bubbles' rims and glints)
  found by a white top-hat with a 5x5 ellipse, thresholded at mean + 2 std of the top-hat.
"""

from __future__ import annotations

import cv2
import numpy as np

_C1, _C2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2


def psnr(est: np.ndarray, ref: np.ndarray) -> float:
    if est.shape != ref.shape:
        raise ValueError(f"shapes differ: {est.shape} vs {ref.shape}")
    mse = float(np.mean((est.astype(np.float64) - ref.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * float(np.log10(255.0**2 / mse))


def ssim(est: np.ndarray, ref: np.ndarray) -> float:
    if est.shape != ref.shape or est.ndim != 2:
        raise ValueError(f"need two grey images of one shape, got {est.shape} and {ref.shape}")
    a, b = est.astype(np.float64), ref.astype(np.float64)

    def blur(x: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(x, (11, 11), 1.5)

    ma, mb = blur(a), blur(b)
    va, vb, cov = blur(a * a) - ma * ma, blur(b * b) - mb * mb, blur(a * b) - ma * mb
    num = (2 * ma * mb + _C1) * (2 * cov + _C2)
    den = (ma * ma + mb * mb + _C1) * (va + vb + _C2)
    return float(np.mean(num / den))


def detect_bright_mask(grey: np.ndarray, k: float = 2.0) -> np.ndarray:
    """uint8 (H, W) 0/255: pixels of small bright structures (white top-hat > mean + k std)."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    th = cv2.morphologyEx(grey, cv2.MORPH_TOPHAT, kernel).astype(np.float32)
    return ((th > th.mean() + k * th.std()) * 255).astype(np.uint8)


def classical_restore(grey: np.ndarray) -> np.ndarray:
    """uint8 (H, W) -> uint8 (H, W): Telea inpainting (radius 3) over detect_bright_mask."""
    return cv2.inpaint(grey, detect_bright_mask(grey), 3, cv2.INPAINT_TELEA)


__all__ = ["classical_restore", "detect_bright_mask", "psnr", "ssim"]
