"""The static projector pattern and its projection onto scene surfaces.

The rig carries a projector that throws a fixed random-dot (speckle) pattern onto the scene,
giving texture to otherwise uniform targets (the paper's "projected static pattern").

* Pattern. :func:`make_pattern` draws a deterministic dot field from a seed: dots of about
  ``dot_px`` pixels on a dark ground, covering ``density`` of the image, lightly blurred
  (a projector is not perfectly sharp). float32 (H, W) in [0, 1]; the same seed always gives
  the same pattern, at any frame, because the projector does not change.
* Projection (kept simple). The projector is modelled as a pinhole with the cameras' focal
  length and orientation, mounted ``proj_baseline_m`` to the right of the left camera on the
  baseline. A surface point seen at left pixel (x, y) at depth Z then receives the projector
  pixel (x - d_p, y) with d_p = focal_px * proj_baseline_m / Z: the pattern on a target
  shifts with its depth exactly as a third, rectified view would. :func:`project_pattern`
  turns that into a multiplicative modulation of the surface albedo, fading with the
  inverse square of the distance (relative to ``ref_depth_m``). Because the modulation is
  attached to the surface (it is part of the texture the cameras see), both stereo views
  see it at corresponding points.
"""

from __future__ import annotations

import cv2
import numpy as np

# the pattern's albedo modulation at close range (``contrast`` of project_pattern): dots at
# 1 + 0.6 (1 - mean), ground at 1 - 0.6 mean; a brighter projector (or darker water) is more
CONTRAST = 0.6


def make_pattern(
    shape: tuple[int, int], seed: int = 0, *, dot_px: float = 2.0, density: float = 0.3
) -> np.ndarray:
    """Random-dot pattern of ``shape`` = (H, W) -> float32 (H, W) in [0, 1].

    ``dot_px``: dot diameter (px, >= 1); ``density``: fraction of bright area in (0, 1).
    Deterministic for ``seed`` (int >= 0).
    """
    if len(shape) != 2 or not all(isinstance(n, (int, np.integer)) and n > 0 for n in shape):
        raise ValueError(f"shape must be (H, W) with positive ints, got {shape!r}")
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if not (dot_px >= 1.0 and 0.0 < density < 1.0):
        raise ValueError(f"need dot_px >= 1 and 0 < density < 1, got {dot_px}, {density}")
    h, w = int(shape[0]), int(shape[1])
    rng = np.random.default_rng(int(seed))
    # white noise on a grid of dot cells, thresholded at the density quantile, then enlarged
    gh, gw = max(1, round(h / dot_px)), max(1, round(w / dot_px))
    cells = rng.random((gh, gw)).astype(np.float32)
    on = (cells < density).astype(np.float32)
    dots = cv2.resize(on, (w, h), interpolation=cv2.INTER_NEAREST)
    return np.clip(cv2.GaussianBlur(dots, (0, 0), 0.35 * dot_px), 0.0, 1.0)


def project_pattern(
    pattern: np.ndarray,
    depth_m: np.ndarray,
    *,
    focal_px: float,
    proj_baseline_m: float,
    contrast: float = CONTRAST,
    ref_depth_m: float = 1.5,
    x0: int = 0,
) -> np.ndarray:
    """Albedo modulation of surfaces at ``depth_m`` lit by ``pattern`` -> float32, same shape.

    ``pattern``: float32 (Hp, Wp) from :func:`make_pattern`, indexed by projector pixel;
    ``depth_m``: float32 (H, W) depth (m, > 0) of the surface seen at each pixel of a
    left-view canvas whose column 0 is left-image column ``x0`` (the canvas may be wider
    than the image). The modulation is ``1 + c (pattern(x - d_p, y) - mean)`` with
    c = ``contrast`` x min(1, (ref_depth_m / Z)^2) and d_p = focal_px * proj_baseline_m / Z;
    pixels outside the projector's field get no pattern (modulation 1).
    """
    if pattern.ndim != 2 or depth_m.ndim != 2:
        raise ValueError(f"pattern and depth_m must be 2-D, got {pattern.shape}, {depth_m.shape}")
    if not (focal_px > 0 and proj_baseline_m >= 0 and contrast >= 0 and ref_depth_m > 0):
        raise ValueError("need focal_px > 0, proj_baseline_m >= 0, contrast >= 0, ref_depth_m > 0")
    z = np.maximum(depth_m.astype(np.float32), 1e-3)
    h, w = z.shape
    xs = np.arange(w, dtype=np.float32)[None, :] + np.float32(x0)
    map_x = xs - np.float32(focal_px * proj_baseline_m) / z
    map_y = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
    pat = pattern.astype(np.float32, copy=False)
    mean = np.float32(pat.mean())
    seen = cv2.remap(
        pat,
        map_x,
        np.ascontiguousarray(map_y),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float(mean),
    )
    gain = np.float32(contrast) * np.minimum(1.0, (np.float32(ref_depth_m) / z) ** 2)
    return (1.0 + gain * (seen - mean)).astype(np.float32)
