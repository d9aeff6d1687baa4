"""PFM disparity files in the Middlebury convention.

Contract: float32, rows stored bottom-to-top, a negative scale means little-endian,
``inf`` where no disparity is known. In memory auv-edge uses NaN for "invalid"; the
writer maps NaN to ``inf`` and the reader maps non-finite values to NaN unless asked not to.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from edge.core.errors import FormatError

_HEADER = re.compile(rb"^(Pf|PF)\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s", re.ASCII)


def read_pfm(path: str | os.PathLike[str], *, nan_invalid: bool = True) -> np.ndarray:
    """Read a PFM file -> float32 (H, W) (or (H, W, 3) for colour ``PF``), top row first.

    Non-finite values become NaN when ``nan_invalid`` (the in-memory convention).
    The magnitude of the scale is ignored (Middlebury 2014 stores 1/255 there); its sign
    gives the byte order.
    """
    p = Path(path)
    try:
        blob = p.read_bytes()
    except OSError as exc:
        raise FormatError(str(p), f"cannot be read ({exc.strerror})") from exc
    m = _HEADER.match(blob[:256])
    if m is None:
        raise FormatError(str(p), "not a PFM file (expected 'Pf'/'PF', width, height, scale)")
    channels = 1 if m.group(1) == b"Pf" else 3
    w, h = int(m.group(2)), int(m.group(3))
    try:
        scale = float(m.group(4))
    except ValueError as exc:
        raise FormatError(str(p), f"bad PFM scale {m.group(4)!r}") from exc
    if w <= 0 or h <= 0:
        raise FormatError(str(p), f"bad PFM size {w}x{h}")
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    n = w * h * channels
    start = m.end()
    if len(blob) - start < n * 4:
        raise FormatError(
            str(p), f"truncated PFM: {len(blob) - start} bytes of data, {n * 4} needed"
        )
    data = np.frombuffer(blob, dtype=dtype, count=n, offset=start).astype(np.float32)
    shape = (h, w) if channels == 1 else (h, w, 3)
    img = np.ascontiguousarray(data.reshape(shape)[::-1])
    if nan_invalid:
        img[~np.isfinite(img)] = np.nan
    return img


def write_pfm(path: str | os.PathLike[str], disp: np.ndarray) -> None:
    """Write float32 (H, W) as a little-endian PFM, rows bottom-to-top, NaN -> inf."""
    a = np.asarray(disp, dtype=np.float32)
    if a.ndim != 2:
        raise ValueError(f"write_pfm expects a (H, W) array, got shape {a.shape}")
    out = np.where(np.isnan(a), np.float32(np.inf), a).astype("<f4")
    h, w = out.shape
    with open(path, "wb") as f:
        f.write(f"Pf\n{w} {h}\n-1.0\n".encode("ascii"))
        f.write(np.ascontiguousarray(out[::-1]).tobytes())
