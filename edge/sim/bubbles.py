"""Synthetic air bubbles over stereo pairs: the paper's bubble-database conditions.

Ichimaru, Furukawa & Kawasaki (WACV, "CNN based dense underwater 3D scene reconstruction by
transfer learning using bubble database") filmed a tank with a bubble generator in 2 bubble sizes
x 2 generating positions x 2 densities (+ one no-bubble scene). :data:`PAPER_CONDITIONS` holds
the 8 combinations; :func:`overlay_bubbles` synthesises one on a rectified uint8 pair.

Physical model (lengths in pixels of the given image, W = its width, d_ref = max(scene max
disparity, 1 px)):

* Geometry. A bubble is a sphere of air at its own depth in front of the scene, so it shows in
  both views: at (x, y) in the left image, at (x - d_b, y) in the right (project convention: left
  pixel (x, y) with disparity d matches right pixel (x - d, y)). "far" bubbles rise just in front
  of the scene, d_b in [1.03, 1.3] d_ref; "near" ones are close to the cameras, d_b in
  [1.35, 2.5] d_ref, look larger (apparent radius x sqrt(d_b / 1.15 d_ref)) and are out of focus
  (Gaussian, sigma = 0.25 + 0.003 W (d_b / d_ref - 1.35) / 1.15). Bubbles are composited far
  first, near last (painter's algorithm by disparity).
* Layout. Bubbles rise in columns: x clusters around 2-5 plumes per seed (each at its own depth,
  swaying, widening upwards) plus 20 % strays, drawn in the cyclopean frame so that both views
  are populated; bubbles partly outside a view are clipped there.
* Size and density. Radius log-uniform in 0.4-1.0 % W ("small") or 1.5-3.5 % W ("large"); large
  bubbles are oblate and wobble (aspect 0.75-1, tilt). Bubbles are added until their discs cover,
  averaged over both views, 3.5 % ("low") or 16 % ("high") of the image (about 2.5-3.5 % and
  12-15 % of pixels then have coverage >= 0.5; anti-aliased rims make up the difference).
* Appearance at normalised radius s = r / R. An air bubble in water (n = 1.333) is a diverging
  lens: a ray entering at s is bent outward by delta(s) = 2 (asin(n s) - asin(s)), so the
  background is seen minified: offset (dx, dy) from the centre samples the (bubble-free, lightly
  smoothed) view at centre + (dx, dy) (1 + lens sin(delta) / (2 (n - 1) s)), i.e. (1 + lens)
  times smaller at the centre, with lens = 0.5 + 4 (1 - d_ref / d_b) (the farther the scene
  behind, the stronger). Transmission falls (Fresnel) to 30 % at the critical radius s = 1 / n,
  leaving a dark ring; beyond it total internal reflection makes a bright rim, then a thin dark
  outline at the edge; a specular highlight sits toward the upper-left light. The layer is laid
  over the view with opacity alpha (0.7-0.95) x the anti-aliased sub-pixel footprint. Bubbles
  occlude each other but do not refract each other.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

Size = Literal["small", "large"]
Position = Literal["near", "far"]
Density = Literal["low", "high"]
View = Literal["left", "right"]

_SIZES: tuple[Size, ...] = ("small", "large")
_POSITIONS: tuple[Position, ...] = ("far", "near")
_DENSITIES: tuple[Density, ...] = ("low", "high")
_RADIUS = {"small": (0.004, 0.010), "large": (0.015, 0.035)}  # x image width
_WOBBLE = {"small": 0.08, "large": 0.25}  # largest 1 - aspect
_DISP = {"far": (1.03, 1.30), "near": (1.35, 2.50)}  # x d_ref
_COVER = {"low": 0.035, "high": 0.16}  # fraction of the image area
_N = 1.333  # refractive index of water over air


@dataclass(frozen=True, slots=True)
class BubbleCondition:
    """One capture condition of the paper: bubble size, generating position and density."""

    size: Size
    position: Position
    density: Density

    def __post_init__(self) -> None:
        for field, allowed in (("size", _SIZES), ("position", _POSITIONS), ("density", _DENSITIES)):
            if (value := getattr(self, field)) not in allowed:
                raise ValueError(f"BubbleCondition.{field} must be one of {allowed}, got {value!r}")

    @property
    def name(self) -> str:
        """E.g. ``"large-near-high"``."""
        return f"{self.size}-{self.position}-{self.density}"


PAPER_CONDITIONS: tuple[BubbleCondition, ...] = tuple(
    BubbleCondition(s, p, d) for s in _SIZES for p in _POSITIONS for d in _DENSITIES
)


@dataclass(frozen=True, slots=True)
class Bubble:
    """One bubble, in left-image pixel coordinates (the right view draws it at x - disparity).

    x, y: centre (px); radius: area-equivalent radius (px, > 0); disparity: px (>= 0); alpha:
    opacity of the bubble layer in (0, 1]. Optional: aspect: vertical / horizontal semi-axis
    ratio (0.2-5); tilt: rotation (rad, clockwise on screen); blur: defocus sigma (px, >= 0);
    lens: centre minification of the background minus 1 (>= 0).
    """

    x: float
    y: float
    radius: float
    disparity: float
    alpha: float
    aspect: float = 1.0
    tilt: float = 0.0
    blur: float = 0.0
    lens: float = 1.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.x + self.y + self.tilt + self.blur + self.lens + self.disparity):
            raise ValueError(f"Bubble: fields must be finite, got {self}")
        if not (self.radius > 0 and self.disparity >= 0 and 0 < self.alpha <= 1):
            raise ValueError(f"Bubble: need radius > 0, disparity >= 0, 0 < alpha <= 1: {self}")
        if not (0.2 <= self.aspect <= 5 and self.blur >= 0 and self.lens >= 0):
            raise ValueError(f"Bubble: need 0.2 <= aspect <= 5, blur >= 0, lens >= 0: {self}")


def _check_image(img: object, what: str) -> None:
    if not isinstance(img, np.ndarray):
        raise ValueError(f"{what}: expected a numpy array, got {type(img).__name__}")
    if img.dtype != np.uint8:
        raise ValueError(f"{what}: expected dtype uint8, got {img.dtype}")
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)) or 0 in img.shape:
        raise ValueError(f"{what}: expected (H, W) grey or (H, W, 3) RGB, got shape {img.shape}")


def _check_args(condition: object, scene_max_disp: float) -> float:
    """Validate; -> d_ref = max(scene_max_disp, 1) px."""
    if not isinstance(condition, BubbleCondition):
        raise ValueError(f"condition: expected a BubbleCondition, got {type(condition).__name__}")
    real = isinstance(scene_max_disp, numbers.Real) and not isinstance(scene_max_disp, bool)
    d = float(scene_max_disp) if real else math.nan
    if not (math.isfinite(d) and d >= 0):
        raise ValueError(f"scene_max_disp must be a finite number >= 0, got {scene_max_disp!r}")
    return max(d, 1.0)


def sample_bubbles(
    shape: tuple[int, int],
    condition: BubbleCondition,
    scene_max_disp: float,
    rng: np.random.Generator,
) -> list[Bubble]:
    """Draw the bubbles of ``condition`` for a pair of ``shape`` = (H, W) pixels.

    ``scene_max_disp``: the scene's largest disparity (px, >= 0). Returns bubbles in left-image
    coordinates sorted far to near (ascending disparity); deterministic for an ``rng`` state.
    """
    if len(shape) != 2 or not all(isinstance(n, (int, np.integer)) and n > 0 for n in shape):
        raise ValueError(f"shape must be (H, W) with positive ints, got {shape!r}")
    d_ref = _check_args(condition, scene_max_disp)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected numpy.random.Generator, got {type(rng).__name__}")
    h, w = int(shape[0]), int(shape[1])
    r_lo, r_hi = (f * w for f in _RADIUS[condition.size])
    d_lo, d_hi = (f * d_ref for f in _DISP[condition.position])
    n_pl = int(rng.integers(2, 6))
    pl_x, pl_d = rng.uniform(0.1, 0.9, n_pl) * w, rng.uniform(d_lo, d_hi, n_pl)
    pl_w, pl_sway = rng.uniform(0.02, 0.07, n_pl) * w, rng.uniform(0.0, 0.04, n_pl) * w
    pl_wave, pl_phase = rng.uniform(0.6, 2.0, n_pl) * h, rng.uniform(0, 2 * np.pi, n_pl)
    pl_p = rng.dirichlet(np.full(n_pl, 2.0))
    target = 2 * _COVER[condition.density] * h * w  # footprint pixels, both views together
    max_n = int(40 * target / (np.pi * r_lo * r_hi)) + 1000
    masks = np.zeros((2, h, w), np.uint8)  # footprints in the left and in the right view
    covered, deficit, raw, tried = 0, target, 0.0, 0
    bubbles: list[Bubble] = []
    while covered < target and tried < max_n:
        n = 256
        k = rng.choice(n_pl, n, p=pl_p)
        y = rng.uniform(-0.05, 1.05, n) * h
        xc = pl_x[k] + pl_sway[k] * np.sin(2 * np.pi * y / pl_wave[k] + pl_phase[k])
        xc += rng.normal(0.0, 1.0, n) * pl_w[k] * (1.4 - 0.8 * y / h)  # widens as it rises
        d = np.clip(pl_d[k] + rng.normal(0.0, 0.05 * (d_hi - d_lo), n), d_lo, d_hi)
        stray, d_stray = rng.random(n) < 0.2, rng.uniform(d_lo, d_hi, n)
        d = np.where(stray, d_stray, d)
        x = np.where(stray, rng.random(n) * (w + d), xc + d / 2)  # cyclopean -> left image
        rad = np.exp(rng.uniform(math.log(r_lo), math.log(r_hi), n)) * np.sqrt(d / (1.15 * d_ref))
        aspect = 1.0 - rng.uniform(0.0, _WOBBLE[condition.size], n)
        tilt, alpha = rng.normal(0.0, 0.2, n), rng.uniform(0.7, 0.95, n)
        blur = 0.25 + 0.003 * w * (d / d_ref - 1.35) / 1.15
        blur = blur if condition.position == "near" else np.zeros(n)
        lens = 0.5 + 4.0 * (1.0 - d_ref / d)
        cols = (x, y, np.maximum(rad, 0.5), d, alpha, aspect, tilt, blur, lens)
        for vals in zip(*(a.tolist() for a in cols), strict=True):
            tried += 1
            bx, by, br, bd, _, ba, bt = vals[:7]
            ax, ay = br / math.sqrt(ba), br * math.sqrt(ba)
            e = max(ax, ay) + 1.0
            off_l, off_r = abs(bx - w / 2) > w / 2 + e, abs(bx - bd - w / 2) > w / 2 + e
            if (off_l and off_r) or abs(by - h / 2) > h / 2 + e:
                continue  # visible in neither view
            for v, u in enumerate((bx, bx - bd)):
                centre, axes = (round(u * 16), round(by * 16)), (round(ax * 16), round(ay * 16))
                cv2.ellipse(masks[v], centre, axes, math.degrees(bt), 0, 360, 1, -1, cv2.LINE_8, 4)
            bubbles.append(Bubble(*vals))
            raw += 2 * np.pi * (ax + 1.5) * (ay + 1.5)  # bounds the pixels it can add
            if raw >= deficit:  # only now can the union have reached the target: count it
                covered = cv2.countNonZero(masks[0]) + cv2.countNonZero(masks[1])
                if covered >= target:
                    break
                deficit, raw = target - covered, 0.0
    bubbles.sort(key=lambda b: b.disparity)
    return bubbles


def _profile_luts(k: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """Over s in [0, 1.5): refraction gain term and attenuation of the refracted light."""
    s = np.maximum((np.arange(k) + 0.5) * (1.5 / k), 1e-3)
    delta = 2.0 * (np.arcsin(np.minimum(_N * s, 1.0)) - np.arcsin(np.minimum(s, 1.0)))
    trans = 0.92 * np.clip(1.0 - (s * _N) ** 6, 0.0, 1.0)
    gain = np.sin(delta) / (2.0 * (_N - 1.0) * s)  # -> 1 at the centre
    return gain.astype(np.float32), (trans + 0.3 * (1.0 - trans)).astype(np.float32)


_GAIN, _DIM = _profile_luts()


def _sprites(src: np.ndarray, p: np.ndarray, size: int) -> np.ndarray:
    """Sprites of n bubbles -> (n, size, size, C + 1) float32: premultiplied colour, opacity.

    ``src``: float32 (H, W) or (H, W, C) view to refract. ``p``: (n, 12) float32 rows x0, y0
    (sprite origin), cx, cy (centre), radius, aspect, cos, sin (tilt), alpha, lens, sigma,
    reach (only pixels closer than reach to the centre are shaded).
    """
    n, c = len(p), src.shape[2] if src.ndim == 3 else 1
    g = np.arange(size, dtype=np.float32)
    dx2, dy2 = (g - (p[:, 2:3] - p[:, 0:1])) ** 2, (g - (p[:, 3:4] - p[:, 1:2])) ** 2
    lin = np.flatnonzero(dx2[:, None, :] + dy2[:, :, None] < p[:, 11, None, None] ** 2)
    b, iy, ix = lin // (size * size), lin // size % size, lin % size
    x0, y0, cx, cy, r, asp, co, si, alpha, lens, _, _ = np.ascontiguousarray(p.T)[:, b]
    x, y = ix.astype(np.float32) + (x0 - cx), iy.astype(np.float32) + (y0 - cy)
    ra = np.sqrt(asp)
    s = np.hypot((x * co + y * si) * (ra / r), (y * co - x * si) / (r * ra))
    e = r * (1.0 - s)  # px inside the edge
    i = np.minimum(s * (len(_GAIN) / 1.5), len(_GAIN) - 1).astype(np.intp)
    gain = 1.0 + lens * _GAIN[i]
    mx, my, step = cx + x * gain, cy + y * gain, 30000  # remap maps must be < SHRT_MAX wide
    maps = ((mx[None, k : k + step], my[None, k : k + step]) for k in range(0, len(b), step))
    refr = [cv2.remap(src, *m, cv2.INTER_LINEAR, None, cv2.BORDER_REFLECT_101) for m in maps]
    col = np.concatenate([v.reshape(-1, c) for v in refr]) * _DIM[i][:, None]  # dark ring
    w_o, w_r = np.maximum(0.04 * r, 0.7), np.maximum(0.18 * r, 1.2)  # outline, rim widths
    rim = 0.75 * np.exp(-0.5 * ((e - w_o - 0.5 * w_r) / (0.5 * w_r)) ** 2)
    outline = 0.6 * np.exp(-0.5 * ((e - 0.5 * w_o) / np.maximum(0.5 * w_o, 0.45)) ** 2)
    sh = np.maximum(0.13 * r, 0.45)
    hl = 0.85 * np.exp(-0.5 * (((x + 0.35 * r) / sh) ** 2 + ((y + 0.4 * r) / sh) ** 2))
    col += rim[:, None] * (255.0 - col)
    col *= (1.0 - outline)[:, None]
    col += hl[:, None] * (255.0 - col)
    a = alpha * np.clip(e + 0.5, 0.0, 1.0)
    spr = np.zeros((n * size * size, c + 1), np.float32)
    spr[lin] = np.concatenate([col * a[:, None], a[:, None]], axis=1)
    return spr.reshape(n, size, size, c + 1)


def _render(
    image: np.ndarray,
    bubbles: Sequence[Bubble],
    view: View,
    disparity: np.ndarray | None = None,
    threshold: float = 0.5,
) -> tuple[np.ndarray, ...]:
    """Composite on one view -> (uint8 image like ``image``, float32 (H, W) opacity in [0, 1]).

    ``disparity``: optional float32 (H, W) filled with NaN by the caller; each bubble writes
    its disparity where its own (blurred, anti-aliased) opacity exceeds ``threshold``, in
    painter's order, so the nearest such bubble wins where they overlap. It only reads the
    sprites: the image and opacity are the same with or without it.
    """
    h, w = image.shape[:2]
    c = 1 if image.ndim == 2 else 3
    zero = np.zeros((h, w, 1), np.uint8)  # colour channels + bubble-layer opacity:
    buf = np.concatenate([image.reshape(h, w, c), zero], axis=2).astype(np.float32)
    src = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 0.8)  # it gets minified: pre-filter
    fields = ("x", "y", "radius", "disparity", "alpha", "aspect", "tilt", "blur", "lens")
    f = [[getattr(b, k) for k in fields] for b in bubbles]
    bb = np.asarray(f, np.float64).reshape(-1, 9)
    bb = bb[np.argsort(bb[:, 3], kind="stable")]  # painter's order: far first
    x, y, r, d, alpha, asp, tilt, blur, lens = bb.T
    cx = x - d if view == "right" else x
    reach = r * np.maximum(np.sqrt(asp), 1.0 / np.sqrt(asp)) + 1.0  # radius of shaded pixels
    half = np.ceil(reach + 1.0 + 2.0 * blur)  # sprite half-size; blur kernels reach 2 sigma
    keep = (np.abs(cx - w / 2) < w / 2 + half) & (np.abs(y - h / 2) < h / 2 + half)
    ladder = np.ceil(2.0 ** (np.ceil(4.0 * np.log2(half)) / 4.0))  # 4 sprite sizes an octave
    key = np.where(half <= 8, half, ladder).astype(np.int64)[keep]
    sigma = np.where(blur > 0.05, np.maximum(np.round(blur * 4.0) / 4.0, 0.25), 0.0)
    x0, y0 = np.floor(cx[keep]).astype(np.int64) - key, np.floor(y[keep]).astype(np.int64) - key
    cols = (cx, y, r, asp, np.cos(tilt), np.sin(tilt), alpha, lens, sigma, reach)
    p = np.ascontiguousarray(np.stack([x0, y0, *(v[keep] for v in cols)]).T, np.float32)
    slot, store = np.zeros(len(p), np.int64), {}
    for k in np.unique(key).tolist():
        sel, size = np.flatnonzero(key == k), 2 * k + 2
        sel = sel[np.argsort(p[sel, 10], kind="stable")]  # equal defocus sigmas side by side
        slot[sel] = np.arange(len(sel))
        pk, step = p[sel], max(1, 32768 // (size * size))  # chunks keep temporaries in cache
        parts = [_sprites(src, pk[i : i + step], size) for i in range(0, len(pk), step)]
        spr = np.concatenate(parts)
        qs, starts = np.unique(pk[:, 10], return_index=True)
        ends = [*starts[1:].tolist(), len(pk)]
        for q, i, j in zip(qs.tolist(), starts.tolist(), ends, strict=True):
            if q > 0:  # defocus: blur the layer of these sprites, stacked in one column
                kk, column = 2 * math.ceil(2 * q) + 1, spr[i:j].reshape((j - i) * size, size, c + 1)
                spr[i:j] = cv2.GaussianBlur(column, (kk, kk), q).reshape(spr[i:j].shape)
        store[k] = (1.0 - spr[..., c:], spr)
    lo_x, hi_x = np.clip(x0, 0, w), np.clip(x0 + 2 * key + 2, 0, w)
    lo_y, hi_y = np.clip(y0, 0, h), np.clip(y0 + 2 * key + 2, 0, h)
    rows = (key, slot, lo_x, hi_x, lo_y, hi_y, lo_x - x0, lo_y - y0, d[keep])
    for k, j, xa, xb, ya, yb, sx, sy, dk in zip(*(v.tolist() for v in rows), strict=True):
        if xa < xb and ya < yb:
            inv, spr = store[k]
            sp = (j, slice(sy, sy + yb - ya), slice(sx, sx + xb - xa))
            o = buf[ya:yb, xa:xb]
            o *= inv[sp]
            o += spr[sp]
            if disparity is not None:  # this bubble's own opacity, not the composite's
                disparity[ya:yb, xa:xb][spr[sp][..., c] > threshold] = dk
    out = np.ascontiguousarray(cv2.convertScaleAbs(buf)[..., :c]).reshape(image.shape)
    return out, np.clip(buf[..., c], 0.0, 1.0)  # convertScaleAbs: round and saturate


def render_bubbles(
    image: np.ndarray,
    bubbles: Sequence[Bubble],
    *,
    view: View,
    disparity: np.ndarray | None = None,
    threshold: float = 0.5,
) -> np.ndarray:
    """Draw ``bubbles`` on a uint8 (H, W) or (H, W, 3) image -> new image of the same shape/dtype.

    Bubble coordinates are left-image pixels; with ``view="right"`` each one is drawn at
    x - disparity. Drawn far to near (ascending disparity).

    ``disparity``: optional float32 (H, W) output, written in place where a bubble covers
    the view: the disparity (px) of the nearest bubble whose own opacity there exceeds
    ``threshold`` (in [0, 1)); other pixels keep their value (fill it with NaN first). The
    image is the same with or without it.
    """
    _check_image(image, "image")
    if view not in ("left", "right"):
        raise ValueError(f"view must be 'left' or 'right', got {view!r}")
    if not all(isinstance(b, Bubble) for b in bubbles):
        raise ValueError("bubbles must be a sequence of Bubble")
    _check_disparity_out(disparity, image.shape[:2], threshold)
    return _render(image, bubbles, view, disparity, float(threshold))[0]


def _check_disparity_out(out: object, shape: tuple[int, ...], threshold: object) -> None:
    if out is not None and not (
        isinstance(out, np.ndarray) and out.dtype == np.float32 and out.shape == shape
    ):
        what = f"{out.dtype} {out.shape}" if isinstance(out, np.ndarray) else type(out).__name__
        raise ValueError(f"disparity: expected a float32 array of shape {shape}, got {what}")
    real = isinstance(threshold, numbers.Real) and not isinstance(threshold, bool)
    if not (real and 0.0 <= float(threshold) < 1.0):  # type: ignore[arg-type]
        raise ValueError(f"threshold must be in [0, 1), got {threshold!r}")


def _pair_bubbles(
    left: np.ndarray, right: np.ndarray, condition: BubbleCondition, d_max: float, seed: int
) -> list[Bubble]:
    """Validate a pair and its arguments; -> the bubbles of ``condition`` drawn for ``seed``."""
    _check_image(left, "left")
    _check_image(right, "right")
    if left.shape != right.shape:
        raise ValueError(f"left and right shapes differ: {left.shape} vs {right.shape}")
    _check_args(condition, d_max)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    return sample_bubbles((left.shape[0], left.shape[1]), condition, d_max, rng)


def overlay_bubbles(
    left: np.ndarray,
    right: np.ndarray,
    condition: BubbleCondition,
    scene_max_disp: float,
    seed: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Synthesise ``condition`` on a rectified uint8 pair (both (H, W) or both (H, W, 3)).

    ``scene_max_disp``: the scene's largest disparity (px, >= 0). Returns (left_with_bubbles,
    right_with_bubbles, coverage_left): images of the input shape and dtype, and float32 (H, W)
    in [0, 1], the bubble layer's opacity over each left pixel. Deterministic for a ``seed``.
    """
    bubbles = _pair_bubbles(left, right, condition, scene_max_disp, seed)
    out_l, coverage = _render(left, bubbles, "left")
    return out_l, _render(right, bubbles, "right")[0], coverage


def overlay_bubbles_with_disparity(
    left: np.ndarray,
    right: np.ndarray,
    condition: BubbleCondition,
    scene_max_disp: float,
    seed: int,
    threshold: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`overlay_bubbles` (the same images and coverage, bit for bit) and the bubble
    layer's own disparity over the left view: float32 (H, W) px, the disparity of the nearest
    bubble whose own opacity there exceeds ``threshold`` (in [0, 1)), NaN where none does.

    The map is what a matcher that locks onto a bubble finds (left pixel (x, y) matched at
    the bubble's disparity); :func:`edge.eval.metrics.bubble_match_share` scores it.
    """
    bubbles = _pair_bubbles(left, right, condition, scene_max_disp, seed)
    disp = np.full(left.shape[:2], np.nan, np.float32)
    _check_disparity_out(disp, left.shape[:2], threshold)
    out_l, coverage = _render(left, bubbles, "left", disp, float(threshold))
    return out_l, _render(right, bubbles, "right")[0], coverage, disp
