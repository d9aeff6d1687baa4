"""Disparity error metrics in the style of Middlebury's evaldisp ("total" / all pixels).

Only GT-valid pixels (finite GT) are scored. An estimate that is invalid (NaN or inf) at a
GT-valid pixel counts as bad; otherwise a pixel is bad when ``|est - gt| > threshold``
(strictly greater). Fractions are of the GT-valid pixels, in 0..1.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from edge.core.errors import ShapeMismatchError


@dataclass(frozen=True)
class Scores:
    """Scores of one disparity map against its GT.

    Attributes:
        bad_1, bad_2: fraction of GT-valid pixels with an invalid estimate or an error > 1 / 2 px.
        density: fraction of GT-valid pixels with a valid (finite) estimate.
        mean_abs_err: mean |est - gt| in px over pixels valid in both; NaN if there are none.
        n_gt: number of GT-valid pixels.
        bad_2_nonocc: ``bad_2`` restricted to GT-valid non-occluded pixels, None without a mask.
    """

    bad_1: float
    bad_2: float
    density: float
    mean_abs_err: float
    n_gt: int
    bad_2_nonocc: float | None = None

    def to_json(self) -> dict[str, float | int | None]:
        """Plain dict (NaN stays a float NaN)."""
        return asdict(self)


def bad_fraction(
    est: np.ndarray, gt: np.ndarray, threshold: float, mask: np.ndarray | None = None
) -> float:
    """Fraction of GT-valid (and ``mask``) pixels that are invalid in ``est`` or off by more
    than ``threshold`` px. NaN when no pixel is scored. Arrays are (H, W), float, NaN invalid."""
    e, g = _check(est, gt)
    sel = np.isfinite(g)
    if mask is not None:
        sel &= _check_mask(mask, g.shape)
    n = int(np.count_nonzero(sel))
    if n == 0:
        return float("nan")
    return _count_bad(e[sel], g[sel], threshold) / n


def bubble_match_share(
    est: np.ndarray,
    gt: np.ndarray,
    bubble_disp: np.ndarray,
    tol_px: float = 1.0,
    off_gt_px: float = 2.0,
) -> float:
    """Share of the GT-valid pixels covered by a bubble that are matched at the bubble's own
    disparity: ``|est - bubble| <= tol_px`` and ``|est - gt| > off_gt_px`` (an estimate that
    is right because the bubble sits near the surface is not counted). In 0..1; NaN when no
    GT-valid pixel is covered.

    Args:
        est: (H, W) float disparity in px, NaN/inf invalid (an invalid estimate is not
            matched at the bubble).
        gt: (H, W) float GT disparity in px, NaN/inf where unknown.
        bubble_disp: (H, W) float, the bubble layer's disparity in px, NaN where no bubble
            covers the pixel (``edge.sim.bubbles.overlay_bubbles_with_disparity``).
    """
    e, g = _check(est, gt)
    b = np.asarray(bubble_disp, dtype=np.float64)
    if b.shape != g.shape:
        raise ShapeMismatchError("bubble disparity vs GT", b.shape, g.shape)
    sel = np.isfinite(g) & np.isfinite(b)
    n = int(np.count_nonzero(sel))
    if n == 0:
        return float("nan")
    e, g, b = e[sel], g[sel], b[sel]
    valid = np.isfinite(e)
    e = np.where(valid, e, np.inf)  # inf: never within tol of a bubble
    hit = valid & (np.abs(e - b) <= tol_px) & (np.abs(e - g) > off_gt_px)
    return int(np.count_nonzero(hit)) / n


def score(est: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> Scores:
    """Score ``est`` against ``gt``.

    Args:
        est: (H, W) float disparity in px, NaN/inf where the method gives no estimate.
        gt: (H, W) float GT disparity in px, NaN/inf where unknown.
        mask: optional bool (H, W), True at non-occluded pixels; adds ``bad_2_nonocc``.
    """
    e, g = _check(est, gt)
    gv = np.isfinite(g)
    n_gt = int(np.count_nonzero(gv))
    m = None if mask is None else _check_mask(mask, g.shape)
    if n_gt == 0:
        nan = float("nan")
        return Scores(nan, nan, nan, nan, 0, None if m is None else nan)
    e_v, g_v = e[gv], g[gv]
    both = np.isfinite(e_v)
    n_both = int(np.count_nonzero(both))
    mae = float(np.abs(e_v[both] - g_v[both]).mean()) if n_both else float("nan")
    nonocc = None
    if m is not None:
        sel = m[gv]
        n_sel = int(np.count_nonzero(sel))
        nonocc = _count_bad(e_v[sel], g_v[sel], 2.0) / n_sel if n_sel else float("nan")
    return Scores(
        bad_1=_count_bad(e_v, g_v, 1.0) / n_gt,
        bad_2=_count_bad(e_v, g_v, 2.0) / n_gt,
        density=n_both / n_gt,
        mean_abs_err=mae,
        n_gt=n_gt,
        bad_2_nonocc=nonocc,
    )


def _count_bad(e: np.ndarray, g: np.ndarray, threshold: float) -> int:
    """Count of bad pixels among 1-D ``e``/``g`` (``g`` all finite)."""
    valid = np.isfinite(e)
    err = np.abs(np.where(valid, e, 0.0) - g)
    return int(np.count_nonzero(~valid | (err > threshold)))


def _check(est: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.asarray(est, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if g.ndim != 2:
        raise ValueError(f"gt must be (H, W), got shape {g.shape}")
    if e.shape != g.shape:
        raise ShapeMismatchError("estimate vs GT", e.shape, g.shape)
    return e, g


def _check_mask(mask: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    m = np.asarray(mask, dtype=bool)
    if m.shape != shape:
        raise ShapeMismatchError("mask vs GT", m.shape, shape)
    return m
