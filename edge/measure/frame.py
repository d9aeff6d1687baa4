"""One frame's measurement of each target: length, height, range and bearing, with sigmas.

    cam = MeasureCamera(focal_px, cx, cy, baseline_m, sigma_cal_px)
    found = measure_frame(disparity, mask, cam, cfg.measure)      # list[FrameMeasurement]

Inputs: ``disparity`` float32 (H, W), NaN invalid, left view reference, rectified;
``mask`` uint8 (H, W), nonzero = target (the segmenter's); ``cam`` the rectified pinhole.
Each connected component of the mask of at least ``min_area_px`` pixels is one target's
seed; with ``refine`` (the default) the target's silhouette is taken from the disparity
around it (:func:`refine_component`: the segmenter's mask is coarse), and a silhouette over
``max_area_share`` of the frame is the background, not a target.

Method (a stereo-video length, as a person clicks snout and tail):

1. Depth samples: the silhouette eroded by ``erode_px`` (its rim's disparities mix the
   background in), where the disparity is finite; outliers are removed against a robust
   plane of disparity (a 3-D plane is affine in disparity): a residual beyond 4 robust
   sigmas (1.4826 MAD, at least 1 px) is dropped. Those are the frame's points, in metres.
2. The axis: the principal axis of the points (PCA), through their centroid; its image is
   the line through the centroid's pixel along the axis's projection.
3. The end points: the component's pixels projected on that line; the extremes (+- half a
   pixel: the pixel's own extent) are the ends. Not percentiles of the points: a fish tapers
   to its snout and its tail's tips, so the 1st..99th percentile of the projections cuts
   a few per cent off every fish; the mask's outliers are gone already (the component is
   connected), and the depth's outliers (step 1) do not move the ends, only their depth.
4. The ends' depth: the plane of step 1 at the end pixel, plus the ``end_quantile`` (0.1)
   of the residuals of the points in the last ``end_zone`` of the extent at that end (a
   snout's or tail's own depth; the plane carries a tilted target's slope to the very end,
   where the zone alone would sit ``end_zone`` / 2 inside it). A low quantile, not the
   median: the occluding contour lies at the body's mid-plane, farther than the surface
   bulging towards the camera inside it (the median read 1.3 % short on the rig's GT).
   The 3-D ends are the end pixels back-projected at those depths; the length is their
   distance, the oblique angle the axis's angle to the image plane.
5. Height: the component's extent across the axis (in the image) at the points' median
   depth. Range: the distance of the points' centroid; bearing: its azimuth (right +) and
   elevation (up +).

5b. Cut: the silhouette within ``edge_margin_px`` of the border, or so far left that the
   right view misses it (x - d < 0): flag ``edge``. Fewer than ``min_points`` depth samples
   or ``min_end_points`` in an end zone: ``sparse``. The axis more than ``max_oblique_deg``
   off the image plane: ``oblique``. A flagged frame is measured, not averaged.

5c. Split (``refine`` only): bubbles in front of the target leave holes in its disparity
   that can cut the silhouette in two, so the component measured holds only part of the
   fish. When other parts of the seed on the target's disparity layer (the components of
   step 0's layer besides the silhouette) lie beyond the silhouette's ends along its axis,
   within its extent across it, and cover at least ``split_share`` of its area: ``split``.
   (On the rig with bubbles, 0.5-1.0 m: 11 of the 15 unflagged frames more than 7 % short
   had 0.05-0.18 there; the unflagged frames within 7 % at most 0.034; BENCHMARKS.md
   issue 28, helper sizes28.)

Uncertainty (one sigma). The disparity's precision ``sigma_d_px`` (a setting, estimated from
the data: the matcher's disparity on the rig against its ground truth, 0.12-0.21 px robust
sigma, BENCHMARKS.md issue 28) or the end zone's own scatter (1.4826 MAD) when larger, for a
median (the quantile's sigma taken as the median's) over the zone's n points of which one in
``corr_px`` is independent (SGM and the median filter smooth neighbours together):
sigma_d_end = 1.2533 s / sqrt(n / corr_px); then sigma_Z = Z^2 sigma_d / (f B) at each end.
The calibration's band error ``sigma_cal_px`` (its reprojection RMS) is a disparity offset
common to both ends (it scales the target, it does not average out). The silhouette's edge
(``mask_edge_px``, 3 px: the disparity's silhouette against the true one on the rig, 2 px,
and the thin tips' lost disparity, a bias the frames share; BENCHMARKS.md issue 28) moves
each end along the axis by Z / f x that. They are combined through
the length's derivatives (independent terms in quadrature). Range and height likewise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from edge.core.config import MeasureConfig

FLAG_EDGE = "edge"  # the mask touches the image border: the target is cut
FLAG_SPARSE = "sparse"  # too few valid points (or at an end)
FLAG_OBLIQUE = "oblique"  # the axis's angle to the image plane is beyond the limit
FLAG_SPLIT = "split"  # more of the target on its layer beyond the silhouette's ends: a part
FLAGS = (FLAG_EDGE, FLAG_SPARSE, FLAG_OBLIQUE, FLAG_SPLIT)


@dataclass(frozen=True, slots=True)
class MeasureCamera:
    """The rectified left camera: focal length and principal point (px), baseline (m), and
    the calibration band's stated error (px, its reprojection RMS; 0: an ideal pinhole)."""

    focal_px: float
    cx: float
    cy: float
    baseline_m: float
    sigma_cal_px: float = 0.0

    def __post_init__(self) -> None:
        if not (self.focal_px > 0 and self.baseline_m > 0 and self.sigma_cal_px >= 0):
            raise ValueError(
                f"need focal_px > 0, baseline_m > 0, sigma_cal_px >= 0; got {self.focal_px}, "
                f"{self.baseline_m}, {self.sigma_cal_px}"
            )

    def ray(self, x: float, y: float) -> np.ndarray:
        """The ray (Z = 1) through pixel (x, y): float64 (3,)."""
        return np.array([(x - self.cx) / self.focal_px, (y - self.cy) / self.focal_px, 1.0])


@dataclass(frozen=True, slots=True)
class FrameMeasurement:
    """One target in one frame. Lengths m, angles rad (``oblique_deg`` degrees), sigmas one
    standard deviation. ``ends_m``: float64 (2, 3) the axis's end points, ``centroid_m``
    (3,), both in the left camera frame (x right, y down, z forward); ``ends_px``: (2, 2)
    their pixels (x, y); ``n_points``: depth samples, ``n_end``: the fewer of the two ends';
    ``area_px``: the component's pixels; ``flags``: a subset of :data:`FLAGS` (empty: good)."""

    length_m: float
    sigma_length_m: float
    height_m: float
    sigma_height_m: float
    range_m: float
    sigma_range_m: float
    azimuth_rad: float
    elevation_rad: float
    sigma_bearing_rad: float
    oblique_deg: float
    ends_m: np.ndarray
    ends_px: np.ndarray
    centroid_m: np.ndarray
    n_points: int
    n_end: int
    area_px: int
    flags: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Unflagged: the frame counts in its target's estimate."""
        return not self.flags


def _check(disparity: np.ndarray, mask: np.ndarray) -> None:
    if disparity.ndim != 2 or disparity.dtype != np.float32:
        raise ValueError(
            f"disparity must be float32 (H, W), got {disparity.dtype} {disparity.shape}"
        )
    if mask.shape != disparity.shape or mask.dtype != np.uint8:
        raise ValueError(f"mask must be uint8 {disparity.shape}, got {mask.dtype} {mask.shape}")


def _robust_plane(x: np.ndarray, y: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(inliers bool, coefficients (a, b, c)) of d against a robust affine plane
    d ~ a x + b y + c (refitted three times on the points within 4 robust sigmas)."""
    keep = np.ones(d.size, bool)
    a = np.stack([x, y, np.ones_like(x)], 1)
    coef = np.array([0.0, 0.0, float(np.median(d))])
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(a[keep], d[keep], rcond=None)
        r = d - a @ coef
        mad = float(np.median(np.abs(r[keep] - np.median(r[keep]))))
        new = np.abs(r) <= max(4.0 * 1.4826 * mad, 1.0)
        if new.sum() < 3:
            break
        keep = new
    return keep, coef


def _zone_disparity(
    d: np.ndarray, cfg: MeasureConfig, sigma_d: float, q: float = 0.5
) -> tuple[float, float]:
    """The ``q`` quantile of a zone's disparities and its sigma (px), see the module
    docstring (the median's sigma: a quantile nearer 0.5 than 0.1 is about as precise)."""
    med = float(np.quantile(d, q))
    scatter = 1.4826 * float(np.median(np.abs(d - med)))
    s = max(sigma_d, scatter)
    n_eff = max(1.0, d.size / cfg.corr_px)
    return med, 1.2533 * s / math.sqrt(n_eff)


def refine_component(
    comp: np.ndarray, disparity: np.ndarray, cfg: MeasureConfig
) -> np.ndarray | None:
    """The target's silhouette (bool (H, W)) from a seed: :func:`refine_layer`'s chosen part."""
    found = refine_layer(comp, disparity, cfg)
    return None if found is None else found[0] == found[1]


def refine_layer(
    comp: np.ndarray, disparity: np.ndarray, cfg: MeasureConfig
) -> tuple[np.ndarray, int] | None:
    """The target's silhouette from the disparity, seeded by a mask component (bool (H, W)):
    the pixels whose disparity is within ``refine_tol`` (a share of the target's disparity)
    of the robust disparity plane of the seed's near layer (its disparities within twice
    that of their 75th percentile: a coarse seed spills onto the background), closed over
    small holes (3 px), the connected part that overlaps the seed most. None when the seed
    has fewer than 3 valid disparities. Returns (labels int32 (H, W): the layer's connected
    parts, 0 off it; the silhouette's label). The U-Net's mask is coarse (rendered frames' IoU
    about 0.4, BENCHMARKS.md issue 16); the disparity's silhouette follows the target's
    edge to a pixel or two, except thin fin tips beside the occluded band (4-8 px lost)."""
    ys, xs = np.nonzero(comp & (disparity > 0))
    if ys.size < 3:
        return None
    d = disparity[ys, xs].astype(np.float64)
    # the near layer: a coarse seed spills onto the background behind the target
    ref = float(np.quantile(d, 0.75))
    near_layer = np.abs(d - ref) <= 2.0 * cfg.refine_tol * ref
    if near_layer.sum() < 3:
        return None
    xs, ys, d = xs[near_layer], ys[near_layer], d[near_layer]
    keep, plane = _robust_plane(xs.astype(np.float64), ys.astype(np.float64), d)
    tol = cfg.refine_tol * float(np.median(d[keep]))
    h, w = disparity.shape
    # the plane over the frame, by broadcasting (no (H, W) grids of coordinates)
    expect = plane[0] * np.arange(w, dtype=np.float64)[None, :] + (
        plane[1] * np.arange(h, dtype=np.float64)[:, None]
    )
    expect += plane[2]
    with np.errstate(invalid="ignore"):
        near = (np.abs(disparity - expect) <= tol).astype(np.uint8)
    near = cv2.morphologyEx(
        near, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    )
    n, labels = cv2.connectedComponents(near, connectivity=8)
    if n < 2:
        return None
    overlap = np.bincount(labels[comp], minlength=n)
    overlap[0] = 0
    best = int(np.argmax(overlap))
    return None if overlap[best] == 0 else (labels, best)


def split_share(comp: np.ndarray, labels: np.ndarray, best: int, ends_px: np.ndarray) -> float:
    """The seed's (``comp``, bool (H, W)) pixels on its layer's other parts (``labels`` !=
    ``best``, nonzero) beyond the silhouette's ends along the axis through ``ends_px``
    ((2, 2) x, y) and within its extent across it, as a share of the silhouette's area
    (step 5c of the module docstring)."""
    sil = labels == best
    other = comp & (labels > 0) & ~sil
    area = int(sil.sum())
    if area == 0 or not other.any():
        return 0.0
    u = ends_px[1] - ends_px[0]
    nu = float(np.hypot(*u))
    u = np.array([1.0, 0.0]) if nu == 0 else u / nu
    c = ends_px.mean(axis=0)

    def along_across(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ys, xs = np.nonzero(mask)
        x, y = xs - c[0], ys - c[1]
        return x * u[0] + y * u[1], -x * u[1] + y * u[0]

    t, s = along_across(sil)
    to, so = along_across(other)
    band = (so >= s.min()) & (so <= s.max())
    beyond = band & ((to < t.min()) | (to > t.max()))
    return float(beyond.sum()) / area


def _measure_component(
    comp: np.ndarray,
    box: tuple[int, int, int, int],
    disparity: np.ndarray,
    cam: MeasureCamera,
    cfg: MeasureConfig,
    origin: tuple[int, int] = (0, 0),
    frame_shape: tuple[int, int] | None = None,
) -> FrameMeasurement | None:
    """One component (``box`` in the crop's pixels, the crop at ``origin`` of a frame of
    ``frame_shape``; ``cam`` the crop's) -> its measurement, ``ends_px`` in the frame's."""
    h, w = disparity.shape if frame_shape is None else frame_shape
    x0, y0, bw, bh = box
    ox, oy = origin
    flags: list[str] = []
    sub = comp[y0 : y0 + bh, x0 : x0 + bw].astype(np.uint8)
    if cfg.erode_px > 0:
        k = 2 * cfg.erode_px + 1
        inner = cv2.erode(np.pad(sub, 1), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))[
            1:-1, 1:-1
        ]
    else:
        inner = sub
    dsub = disparity[y0 : y0 + bh, x0 : x0 + bw]
    ys, xs = np.nonzero((inner > 0) & (dsub > 0))  # NaN compares False
    d = dsub[ys, xs].astype(np.float64)
    xs_f, ys_f = xs.astype(np.float64) + x0, ys.astype(np.float64) + y0
    if d.size < 3:
        return None
    # cut: at the border, or so far left that the right view misses it (x - d < 0)
    mg = cfg.edge_margin_px
    fx0, fy0 = x0 + ox, y0 + oy  # the box in the frame's pixels
    if fx0 - float(d.max()) < mg or fy0 < mg or fx0 + bw > w - mg or fy0 + bh > h - mg:
        flags.append(FLAG_EDGE)
    keep, plane = _robust_plane(xs_f, ys_f, d)
    xs_f, ys_f, d = xs_f[keep], ys_f[keep], d[keep]
    if d.size < 3:
        return None
    f, fb = cam.focal_px, cam.focal_px * cam.baseline_m
    z = fb / d
    pts = np.stack([(xs_f - cam.cx) * z / f, (ys_f - cam.cy) * z / f, z], 1)
    centroid = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centroid, full_matrices=False)
    axis3 = vt[0]
    # the axis's image direction at the centroid
    pc = np.array([cam.cx + f * centroid[0] / centroid[2], cam.cy + f * centroid[1] / centroid[2]])
    q = centroid + 0.05 * axis3
    pq = np.array([cam.cx + f * q[0] / q[2], cam.cy + f * q[1] / q[2]])
    u = pq - pc
    nu = float(np.hypot(*u))
    u = np.array([1.0, 0.0]) if nu == 0 else u / nu
    v = np.array([-u[1], u[0]])
    my, mx = np.nonzero(sub)
    mxf, myf = mx.astype(np.float64) + x0 - pc[0], my.astype(np.float64) + y0 - pc[1]
    t = mxf * u[0] + myf * u[1]
    s = mxf * v[0] + myf * v[1]
    t_lo, t_hi = float(t.min()) - 0.5, float(t.max()) + 0.5
    extent = t_hi - t_lo
    tp = (xs_f - pc[0]) * u[0] + (ys_f - pc[1]) * u[1]
    zone = cfg.end_zone * extent
    sigma_d = cfg.sigma_d_px
    ends_px = np.empty((2, 2))
    ends = np.empty((2, 3))
    rays = np.empty((2, 3))
    sig_z = np.empty(2)
    n_end = d.size
    for k, (sel, te) in enumerate(((tp <= t_lo + zone, t_lo), (tp >= t_hi - zone, t_hi))):
        n_k = int(sel.sum())
        n_end = min(n_end, n_k)
        if n_k == 0:
            return None
        ends_px[k] = pc + te * u
        # the zone's offset from the plane (its own bulge), the plane's tilt to the very end
        at_end = float(plane[0] * ends_px[k, 0] + plane[1] * ends_px[k, 1] + plane[2])
        res = d[sel] - (plane[0] * xs_f[sel] + plane[1] * ys_f[sel] + plane[2])
        dk, sdk = _zone_disparity(res, cfg, sigma_d, cfg.end_quantile)
        zk = fb / (dk + at_end)
        rays[k] = cam.ray(*ends_px[k])
        ends[k] = rays[k] * zk
        sig_z[k] = zk * zk * sdk / fb
    diff = ends[1] - ends[0]
    length = float(np.linalg.norm(diff))
    e = diff / length if length > 0 else np.zeros(3)
    # dL/dZ_k along each end's ray; the calibration's offset moves both ends together
    g = np.array([-(e @ rays[0]), e @ rays[1]])
    z_ends = ends[:, 2]
    cal = float(g @ (z_ends * z_ends / fb)) * cam.sigma_cal_px
    edge = z_ends / f * cfg.mask_edge_px
    var_l = float(np.sum((g * sig_z) ** 2) + cal * cal + np.sum(edge * edge))
    oblique = math.degrees(math.asin(min(1.0, abs(float(e[2]))))) if length > 0 else 0.0
    # height: the extent across the axis at the median depth
    d_med, sd_med = _zone_disparity(d, cfg, sigma_d)
    z_med = fb / d_med
    h_px = float(s.max() - s.min()) + 1.0
    height = h_px * z_med / f
    sz_med = z_med * z_med * math.hypot(sd_med, cam.sigma_cal_px) / fb
    sig_h = math.hypot(height * sz_med / z_med, math.sqrt(2.0) * z_med / f * cfg.mask_edge_px)
    rng = float(np.linalg.norm(centroid))
    az = math.atan2(float(centroid[0]), float(centroid[2]))
    el = math.atan2(-float(centroid[1]), math.hypot(float(centroid[0]), float(centroid[2])))
    sig_b = math.hypot(cam.sigma_cal_px, 0.5) / f
    if d.size < cfg.min_points or n_end < cfg.min_end_points:
        flags.append(FLAG_SPARSE)
    if oblique > cfg.max_oblique_deg:
        flags.append(FLAG_OBLIQUE)
    return FrameMeasurement(
        length_m=length,
        sigma_length_m=math.sqrt(var_l),
        height_m=height,
        sigma_height_m=sig_h,
        range_m=rng,
        sigma_range_m=sz_med * float(centroid[2]) / rng,
        azimuth_rad=az,
        elevation_rad=el,
        sigma_bearing_rad=sig_b,
        oblique_deg=oblique,
        ends_m=ends,
        ends_px=ends_px + np.array([ox, oy], np.float64),
        centroid_m=centroid,
        n_points=int(d.size),
        n_end=int(n_end),
        area_px=int(sub.sum()),
        flags=tuple(fl for fl in FLAGS if fl in flags),
    )


# a window is grown by this before cropping: the refined silhouette's closing (7 px) then
# sees the frame's NaN around the target, not the crop's border
_WINDOW_PAD_PX = 8


def measure_frame(
    disparity: np.ndarray,
    mask: np.ndarray,
    cam: MeasureCamera,
    cfg: MeasureConfig,
    *,
    window: tuple[int, int, int, int] | None = None,
) -> list[FrameMeasurement]:
    """Every target of one frame (see the module docstring), largest first; a component
    with fewer than 3 valid disparities gives none.

    ``window``: (y0, y1, x0, x1), the frame's part where the disparity may be finite (NaN
    outside it: the runtime's target window). With ``refine`` (the default) the result is
    the whole frame's, and only the mask's components are found over the whole frame: the
    silhouettes, the planes and their temporaries are the window's size."""
    _check(disparity, mask)
    H, W = disparity.shape
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        (mask > 0).astype(np.uint8), connectivity=8
    )
    y0, y1, x0, x1 = 0, H, 0, W
    if window is not None and cfg.refine:
        p = _WINDOW_PAD_PX
        y0, y1 = max(int(window[0]) - p, 0), min(int(window[1]) + p, H)
        x0, x1 = max(int(window[2]) - p, 0), min(int(window[3]) + p, W)
    crop = (y0, y1, x0, x1) != (0, H, 0, W)
    if crop:
        disparity, labels = disparity[y0:y1, x0:x1], labels[y0:y1, x0:x1]
        cam = MeasureCamera(cam.focal_px, cam.cx - x0, cam.cy - y0, cam.baseline_m,
                            cam.sigma_cal_px)  # fmt: skip
    order = sorted(range(1, n), key=lambda i: -int(stats[i, cv2.CC_STAT_AREA]))
    out = []
    taken = np.zeros(disparity.shape, bool)  # refined silhouettes already measured
    for i in order:
        if stats[i, cv2.CC_STAT_AREA] < cfg.min_area_px:
            break
        seed = comp = labels == i  # the window's part of it: its depth is all inside
        layer = None
        if cfg.refine:
            layer = refine_layer(comp, disparity, cfg)
            if layer is None or np.any((layer[0] == layer[1]) & taken):
                continue  # no depth, or the same target as a larger seed's
            comp = layer[0] == layer[1]
            taken |= comp
        ys, xs = np.nonzero(comp)
        if ys.size < cfg.min_area_px or ys.size > cfg.max_area_share * H * W:
            continue  # too small, or the background's layer (a seed on the background)
        box = (
            int(xs.min()),
            int(ys.min()),
            int(xs.max() - xs.min() + 1),
            int(ys.max() - ys.min() + 1),
        )
        found = _measure_component(comp, box, disparity, cam, cfg, (x0, y0), (H, W))
        if found is None:
            continue
        ends = found.ends_px - np.array([x0, y0], np.float64)  # on the window's pixels
        if layer is not None and split_share(seed, *layer, ends) >= cfg.split_share:
            flags = (*found.flags, FLAG_SPLIT)
            found = dataclasses.replace(found, flags=tuple(f for f in FLAGS if f in flags))
        out.append(found)
    return out


__all__ = ["FLAGS", "FLAG_EDGE", "FLAG_OBLIQUE", "FLAG_SPARSE", "FLAG_SPLIT",
           "FrameMeasurement", "MeasureCamera", "measure_frame", "refine_layer",
           "split_share"]  # fmt: skip
