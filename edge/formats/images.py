"""Reading and writing images (PNG, JPG, PPM, PGM) and colour-mapping disparity.

OpenCV does the decoding; everything returned is a plain ndarray. Errors name the file.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from edge.core.errors import ImageReadError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".pnm", ".bmp", ".tif", ".tiff")


def read_image(path: str | os.PathLike[str], *, grey: bool = False) -> np.ndarray:
    """Read an image -> uint8 (H, W) grey or (H, W, 3) RGB.

    16-bit files are scaled to 8 bit. Raises ImageReadError naming the file when it is
    missing, empty or not decodable.
    """
    p = Path(path)
    if not p.is_file():
        raise ImageReadError(str(p), "no such file")
    buf = np.fromfile(str(p), dtype=np.uint8)
    if buf.size == 0:
        raise ImageReadError(str(p), "file is empty")
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ImageReadError(str(p), "not a readable image (PNG, JPG, PPM or PGM expected)")
    if img.dtype == np.uint16:
        img = (img.astype(np.uint16) >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ImageReadError(str(p), f"unsupported pixel type {img.dtype}")
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
        elif img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        else:
            img = img[:, :, 0].copy()
    if grey:
        img = to_grey(img)
    return np.ascontiguousarray(img)


def to_grey(img: np.ndarray) -> np.ndarray:
    """uint8 (H, W) or RGB (H, W, 3) -> uint8 (H, W) (ITU-R 601 luma)."""
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    raise ValueError(f"expected (H, W) or (H, W, 3) image, got shape {img.shape}")


def write_image(path: str | os.PathLike[str], img: np.ndarray) -> None:
    """Write uint8 grey (H, W) or RGB (H, W, 3); the format follows the suffix."""
    p = Path(path)
    arr = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, enc = cv2.imencode(p.suffix or ".png", arr)
    if not ok:
        raise ImageReadError(str(p), "cannot encode image for this suffix")
    p.write_bytes(enc.tobytes())


def colorize_disparity(disp: np.ndarray, max_disp: float | None = None) -> np.ndarray:
    """float32 (H, W) disparity (NaN invalid) -> uint8 RGB (H, W, 3), invalid pixels black."""
    d = np.asarray(disp, dtype=np.float32)
    valid = np.isfinite(d)
    top = float(max_disp) if max_disp else (float(np.nanmax(d)) if valid.any() else 1.0)
    top = max(top, 1e-6)
    norm = np.zeros(d.shape, np.uint8)
    norm[valid] = np.clip(d[valid] / top * 255.0, 0, 255).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(norm, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    rgb[~valid] = 0
    return rgb
