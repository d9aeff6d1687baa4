"""Synthetic underwater stereo frames with target masks and GT disparity.

:func:`render_frame` composes, far to near, in a rectified stereo rig (left view is the
reference; a left pixel (x, y) with disparity d matches the right pixel (x - d, y)):

1. Background: a real underwater photo (from a :class:`BackgroundLibrary`), randomly cropped,
   mirrored and blurred, placed far away as a fronto-parallel plane at 4-12 m (a small
   constant disparity ``d_bg``), with a little extra attenuation (the photo already shows
   water) and faint caustics and pattern.
2. Targets (:mod:`edge.sim.targets`): 0-3 fish- and diver-like bodies in front, each with a
   smooth depth map, lit by the static projector pattern (:mod:`edge.sim.pattern`) and by
   caustics, seen through the water (attenuation and backscatter, :mod:`edge.sim.water`).
3. Flicker (global and vertical gain, the same in both views), quantisation to uint8.
4. Bubbles (:mod:`edge.sim.bubbles`) in front of everything, in both views, for one of the
   paper's conditions (or none).
5. Sensor noise (Gaussian, independent per view).

Stereo consistency. Every layer is drawn once on a left-view canvas of W + pad columns (pad
covers the largest disparity); the left view reads the canvas at x, the right view at
x + d(x) where d = focal_px * baseline_m / Z of that layer (for the curved targets, solved
by fixed-point iteration; |dd/dx| << 1 so 4 steps converge to << 0.01 px). Patterns,
caustics and shading are textures of the surfaces, the veil and flicker depend on the row
only, so away from bubbles, noise and occlusion boundaries right(x - d, y) = left(x, y) up to
interpolation and quantisation.

Conventions of :class:`SimFrame`: images uint8, grey (H, W) by default (ITU-R 601 luma of the
rendered RGB) or RGB (H, W, 3) with ``rgb=True``; ``mask`` uint8 0/1, 1 where a target covers
at least half of the left pixel; ``disparity`` float32 (H, W) left GT in px of the scene
without bubbles: the nearest target's disparity on target pixels, the background plane's
``d_bg`` elsewhere (finite everywhere; pixels whose match leaves the right image, x - d < 0,
keep their value: use ``mask`` to select targets, ``np.where(mask, disparity, np.nan)`` for a
targets-only map); ``bubble_mask`` uint8 0/1, 1 where a bubble may alter the left pixel.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from edge.core.errors import InputError
from edge.formats.images import IMAGE_SUFFIXES, read_image
from edge.sim.bubbles import PAPER_CONDITIONS, Bubble, BubbleCondition, render_bubbles
from edge.sim.bubbles import sample_bubbles as _sample_bubbles
from edge.sim.pattern import CONTRAST as PATTERN_CONTRAST
from edge.sim.pattern import make_pattern, project_pattern
from edge.sim.targets import (
    TARGET_KINDS,
    Cutout,
    TargetKind,
    TargetLayer,
    cutout_target,
    sample_target,
)
from edge.sim.water import attenuate, caustic_light, caustics, flicker_gain, random_water

REPO = Path(__file__).resolve().parents[2]
DEFAULT_BACKGROUNDS = REPO.parent / "shared" / "data" / "underwater"
# folder names skipped when scanning a background folder: SUIM test samples are the real
# evaluation set, GTr_A holds enhanced copies of A, im1 is 51 consecutive frames of one pool
DEFAULT_EXCLUDE: tuple[str, ...] = ("suim_test_samples", "GTr_A", "im1")
BubbleChoice = BubbleCondition | None | Literal["random"]


class BackgroundLibrary:
    """Underwater photos to use as far backgrounds, decoded once and cached.

    ``folder``: searched recursively for images (suffixes of edge.formats.images), skipping
    any path with a folder named in ``exclude``; or ``files``: an explicit list (then
    ``folder`` is only for the error message). Images are kept as uint8 RGB with the longer
    side at most ``max_side`` px. Raises InputError if the folder is absent or holds no image.
    """

    def __init__(
        self,
        folder: str | Path | None = None,
        *,
        files: Sequence[str | Path] | None = None,
        exclude: Sequence[str] = DEFAULT_EXCLUDE,
        max_side: int = 640,
    ) -> None:
        root = Path(folder) if folder is not None else DEFAULT_BACKGROUNDS
        if files is None:
            if not root.is_dir():
                raise InputError(
                    f"{root}: background folder not found (pass backgrounds=<folder of "
                    "underwater photos>; the default is ../shared/data/underwater)"
                )
            found = sorted(
                p
                for p in root.rglob("*")
                if p.suffix.lower() in IMAGE_SUFFIXES
                and p.is_file()
                and not set(p.relative_to(root).parts[:-1]) & set(exclude)
            )
        else:
            found = [Path(f) for f in files]
        if not found:
            raise InputError(f"{root}: no background images found")
        self.root = root
        self.paths: tuple[Path, ...] = tuple(found)
        self.max_side = int(max_side)
        self._cache: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.paths)

    def image(self, index: int) -> np.ndarray:
        """uint8 (h, w, 3) RGB of photo ``index`` (cached)."""
        if index not in self._cache:
            img = read_image(self.paths[index])
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB) if img.ndim == 2 else img
            s = self.max_side / max(img.shape[:2])
            if s < 1:
                size = (round(img.shape[1] * s), round(img.shape[0] * s))
                img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
            self._cache[index] = img
        return self._cache[index]


@lru_cache(maxsize=8)
def _library(folder: str) -> BackgroundLibrary:
    return BackgroundLibrary(folder)


@lru_cache(maxsize=8)
def _static_pattern(h: int, w: int) -> np.ndarray:
    return make_pattern((h, w), seed=0)


@dataclass(frozen=True, slots=True)
class SimFrame:
    """One rendered stereo frame (see the module docstring for the conventions).

    left, right: uint8 (H, W) grey or (H, W, 3) RGB; mask: uint8 (H, W) 0/1 target pixels of
    the left view; disparity: float32 (H, W) left GT (px); bubble_mask: uint8 (H, W) 0/1;
    focal_px: focal length (px); baseline_m: camera baseline (m); background_disp: d_bg (px);
    background: the photo used; kinds: the targets drawn, far to near; bubbles: the bubble
    condition or None.
    """

    left: np.ndarray
    right: np.ndarray
    mask: np.ndarray
    disparity: np.ndarray
    bubble_mask: np.ndarray
    focal_px: float
    baseline_m: float
    background_disp: float
    background: str
    kinds: tuple[TargetKind, ...]
    bubbles: BubbleCondition | None

    @property
    def depth_m(self) -> np.ndarray:
        """float32 (H, W) depth (m) of the left view's scene: focal_px * baseline_m / d."""
        return (self.focal_px * self.baseline_m / self.disparity).astype(np.float32)


def _check_size(size: object) -> tuple[int, int]:
    ok = (
        isinstance(size, Sequence)
        and len(size) == 2
        and all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in size)
    )
    if not ok or not (32 <= int(size[0]) <= 4096 and 32 <= int(size[1]) <= 4096):  # type: ignore[index]
        raise ValueError(f"size must be (H, W) with ints in 32..4096, got {size!r}")
    return int(size[0]), int(size[1])  # type: ignore[index]


def _positive(name: str, value: object, *, zero: bool = False) -> float:
    real = isinstance(value, numbers.Real) and not isinstance(value, bool)
    v = float(value) if real else math.nan  # type: ignore[arg-type]
    if not (math.isfinite(v) and (v >= 0 if zero else v > 0)):
        raise ValueError(f"{name} must be a finite number {'>=' if zero else '>'} 0, got {value!r}")
    return v


def _background(
    lib: BackgroundLibrary, rng: np.random.Generator, h: int, wc: int
) -> tuple[np.ndarray, str]:
    """Random crop of a random photo -> float32 (h, wc, 3) in [0, 1] and its path."""
    i = int(rng.integers(len(lib)))
    img = lib.image(i)
    ih, iw = img.shape[:2]
    aspect = wc / h
    ch = min(ih, iw / aspect) * rng.uniform(0.55, 1.0)
    cw = ch * aspect
    x0, y0 = rng.uniform(0, iw - cw), rng.uniform(0, ih - ch)
    # affine crop + resize in one warp (sub-pixel origin, area-like via pre-blur when shrinking)
    s = wc / cw
    src = img if s >= 0.8 else cv2.GaussianBlur(img, (0, 0), 0.4 / s)
    m = np.array([[s, 0.0, -x0 * s], [0.0, s, -y0 * s]])
    if rng.random() < 0.5:  # mirror
        m = np.array([[-1.0, 0.0, wc - 1.0], [0.0, 1.0, 0.0]]) @ np.vstack([m, [0, 0, 1]])
    out = cv2.warpAffine(src, m, (wc, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    out = cv2.GaussianBlur(out, (0, 0), rng.uniform(0.4, 1.8))
    return out.astype(np.float32) * np.float32(1.0 / 255.0), str(lib.paths[i])


def _right_maps(disp: np.ndarray, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Canvas disparity (H, Wc) -> remap maps of the right view (H, W): x_l = x_r + d(x_l)."""
    h = disp.shape[0]
    xr = np.broadcast_to(np.arange(w, dtype=np.float32)[None, :], (h, w))
    ys = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    xl = xr + disp[:, :w]
    for _ in range(4):
        xl = xr + cv2.remap(disp, xl, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return xl, ys


def _bubble_footprint(shape: tuple[int, int], bubbles: Sequence[Bubble]) -> np.ndarray:
    """uint8 0/1 (H, W): left pixels a bubble may touch (ellipse + 1 px + 2 blur sigma)."""
    out = np.zeros(shape, np.uint8)
    for b in bubbles:
        pad = 1.5 + 2.0 * b.blur
        ax, ay = b.radius / math.sqrt(b.aspect) + pad, b.radius * math.sqrt(b.aspect) + pad
        centre, axes = (round(b.x * 16), round(b.y * 16)), (round(ax * 16), round(ay * 16))
        cv2.ellipse(out, centre, axes, math.degrees(b.tilt), 0, 360, 1, -1, cv2.LINE_8, 4)
    return out


def _targets_choice(
    rng: np.random.Generator, n_targets: int | None, kinds: Sequence[TargetKind]
) -> list[TargetKind]:
    n = int(rng.choice(4, p=[0.08, 0.55, 0.27, 0.10])) if n_targets is None else n_targets
    return [kinds[int(rng.integers(len(kinds)))] for _ in range(n)]


def compose_views(
    bg: np.ndarray,
    d_bg: float,
    layers: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    gain: np.ndarray,
    w: int,
    *,
    rgb: bool = False,
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Compose a far background plane and target layers into both views.

    ``bg``: float32 (H, Wc, 3) background canvas at the constant disparity ``d_bg`` (px);
    ``layers``: far to near, each (seen colour (H, Wc, 3), alpha (H, Wc), disparity (H, Wc));
    ``gain``: flicker (H, 1, 1). Returns ([left, right] uint8 grey or RGB (H, w[, 3])),
    the left GT disparity float32 (H, w), and the target mask bool (H, w).
    """
    h = bg.shape[0]
    left = bg[:, :w].copy()
    disparity = np.full((h, w), d_bg, np.float32)
    mask = np.zeros((h, w), bool)
    xs = np.arange(w, dtype=np.float32)
    ys = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    right = cv2.remap(
        bg,
        np.ascontiguousarray(np.broadcast_to(xs + np.float32(d_bg), (h, w))),
        ys,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT,
    )
    for seen, alpha, disp in layers:
        a = alpha[:, :w, None]
        left = left * (1.0 - a) + seen[:, :w] * a
        on = alpha[:, :w] >= 0.5
        disparity[on] = disp[:, :w][on]
        mask |= on
        mx, my = _right_maps(disp, w)
        rgba = np.concatenate([seen, alpha[..., None]], axis=2)
        r = cv2.remap(rgba, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        right = right * (1.0 - r[..., 3:]) + r[..., :3] * r[..., 3:]

    views = [cv2.convertScaleAbs(np.clip(v * gain, 0.0, 1.0), alpha=255.0) for v in (left, right)]
    if not rgb:
        views = [cv2.cvtColor(v, cv2.COLOR_RGB2GRAY) for v in views]
    return views, disparity, mask


def bubbles_and_noise(
    views: list[np.ndarray],
    cond: BubbleCondition | None,
    scene_max_disp: float,
    rng: np.random.Generator,
    sigma: float,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Steps 4 and 5: bubbles of ``cond`` (None: none) in front of both views, then sensor
    noise of ``sigma`` grey levels -> (views, bubble footprint uint8 0/1 of the left view)."""
    h, w = views[0].shape[:2]
    bubble_mask = np.zeros((h, w), np.uint8)
    if cond is not None:
        bl = _sample_bubbles((h, w), cond, scene_max_disp, rng)
        views = [
            render_bubbles(views[0], bl, view="left"),
            render_bubbles(views[1], bl, view="right"),
        ]
        bubble_mask = _bubble_footprint((h, w), bl)
    if sigma > 0:
        views = [
            np.clip(np.rint(v + rng.normal(0.0, sigma, v.shape)), 0, 255).astype(np.uint8)
            for v in views
        ]
    return views, bubble_mask


def render_frame(
    seed: int | np.random.Generator,
    size: tuple[int, int] = (240, 320),
    *,
    backgrounds: BackgroundLibrary | str | Path | None = None,
    n_targets: int | None = None,
    kinds: Sequence[TargetKind] = TARGET_KINDS,
    bubbles: BubbleChoice = "random",
    rgb: bool = False,
    focal_px: float | None = None,
    baseline_m: float = 0.1,
    proj_baseline_m: float = 0.05,
    depth_range_m: tuple[float, float] = (0.6, 6.0),
    t_s: float | None = None,
    noise_sigma: float = 1.0,
    projector: bool = True,
    projector_contrast: float = PATTERN_CONTRAST,
    cutouts: Sequence[Cutout] = (),
    cutout_p: float = 0.5,
) -> SimFrame:
    """Render one synthetic stereo frame of ``size`` = (H, W) pixels.

    ``seed``: int >= 0 or a numpy Generator (drawn from; same state -> same frame).
    ``backgrounds``: a BackgroundLibrary or a folder of photos (default
    ../shared/data/underwater next to the repository; InputError if absent).
    ``n_targets``: 0..3 or None (random: 0 8 %, 1 55 %, 2 27 %, 3 10 %); ``kinds``: the target
    kinds to draw from. ``bubbles``: a BubbleCondition, None (no bubbles) or "random" (none
    with 25 %, else one of the paper's 8 conditions). ``rgb``: RGB instead of grey images.
    ``focal_px`` (default 0.9 W, about 58 deg horizontal field), ``baseline_m`` (m),
    ``proj_baseline_m``: projector offset right of the left camera (m). ``depth_range_m``:
    allowed target base depths (m). ``t_s``: time (s) of the caustics (None: random).
    ``noise_sigma``: sensor noise (grey levels, >= 0). ``projector``: False renders the
    scene unlit by the pattern (same seed: the same scene, draws and all, without it);
    ``projector_contrast``: the pattern's strength (edge.sim.pattern.CONTRAST, >= 0; it
    draws nothing, so the scene is the same at any strength).
    ``cutouts``: real targets (:class:`edge.sim.targets.Cutout`); each target is one of them
    (of its kind where there is one) with probability ``cutout_p``, else a parametric body.
    Without cutouts nothing more is drawn: frames equal those rendered before they existed.
    """
    h, w = _check_size(size)
    if isinstance(seed, np.random.Generator):
        rng = seed
    elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        rng = np.random.default_rng(int(seed))
    else:
        raise ValueError(f"seed must be an int >= 0 or a numpy Generator, got {seed!r}")
    f = 0.9 * w if focal_px is None else _positive("focal_px", focal_px)
    b = _positive("baseline_m", baseline_m)
    bp = _positive("proj_baseline_m", proj_baseline_m, zero=True)
    sigma = _positive("noise_sigma", noise_sigma, zero=True)
    pc = _positive("projector_contrast", projector_contrast, zero=True)
    if n_targets is not None and (isinstance(n_targets, bool) or n_targets not in range(4)):
        raise ValueError(f"n_targets must be 0..3 or None, got {n_targets!r}")
    if not kinds or any(k not in TARGET_KINDS for k in kinds):
        raise ValueError(f"kinds must be a non-empty sequence of {TARGET_KINDS}, got {kinds!r}")
    if not (bubbles is None or bubbles == "random" or isinstance(bubbles, BubbleCondition)):
        raise ValueError(f"bubbles must be a BubbleCondition, None or 'random', got {bubbles!r}")
    if not 0.0 <= cutout_p <= 1.0 or any(not isinstance(c, Cutout) for c in cutouts):
        raise ValueError(f"need Cutout cutouts and 0 <= cutout_p <= 1, got {cutout_p!r}")
    lo, hi = (_positive("depth_range_m", v) for v in depth_range_m)
    if not lo < hi:
        raise ValueError(f"depth_range_m must be (lo, hi) with lo < hi, got {depth_range_m!r}")
    if isinstance(backgrounds, BackgroundLibrary):
        lib = backgrounds
    else:
        lib = _library(str(Path(backgrounds) if backgrounds is not None else DEFAULT_BACKGROUNDS))

    fb = f * b
    pad = math.ceil(fb / lo) + 2
    wc = w + pad
    water = random_water(rng)
    pattern = _static_pattern(h, w)
    t = float(rng.uniform(0, 100)) if t_s is None else float(t_s)

    # 1. background plane, far
    bg, bg_path = _background(lib, rng, h, wc)
    z_bg = float(rng.uniform(4.0, 12.0))
    d_bg = fb / z_bg
    z_bg_map = np.full((h, wc), z_bg, np.float32)
    net = caustics((h, wc), rng, t_s=t, scale_px=0.5 * f / z_bg + 8.0)
    light = caustic_light(net, z_bg, water)
    if projector:
        light = light * project_pattern(
            pattern, z_bg_map, focal_px=f, proj_baseline_m=bp, contrast=pc
        )
    bg = attenuate(bg * light[..., None], float(rng.uniform(0.0, 3.0)), water)
    # drawn before the targets, so a frame with the same seed and fewer targets is the
    # same scene with those targets missing
    gain = flicker_gain(rng, h) * np.float32(rng.uniform(0.9, 1.6))

    # 2. targets, far to near
    layers: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # seen colour, alpha, disp
    drawn: list[TargetLayer] = []
    for kind in _targets_choice(rng, n_targets, kinds):
        if cutouts and rng.random() < cutout_p:  # no draw without cutouts: old frames stay
            pool = [c for c in cutouts if c.kind == kind] or list(cutouts)
            cut = pool[int(rng.integers(len(pool)))]
            layer = cutout_target(cut, (h, wc), w, rng, focal_px=f, depth_range_m=(lo, hi))
        else:
            layer = sample_target(kind, (h, wc), w, rng, focal_px=f, depth_range_m=(lo, hi))
        drawn.append(layer)
    drawn.sort(key=lambda t_: -t_.depth0_m)
    for layer in drawn:
        net = caustics((h, wc), rng, t_s=t, scale_px=0.5 * f / layer.depth0_m + 8.0)
        seen = np.zeros((h, wc, 3), np.float32)
        rows, cols = np.flatnonzero(layer.alpha.any(1)), np.flatnonzero(layer.alpha.any(0))
        if len(rows):  # shade only the target's bounding box
            y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
            z = layer.depth_m[y0:y1, x0:x1]
            lit = caustic_light(net[y0:y1, x0:x1], z, water)
            if projector:
                lit = lit * project_pattern(
                    pattern[y0:y1], z, focal_px=f, proj_baseline_m=bp, x0=int(x0), contrast=pc
                )
            col = layer.colour[y0:y1, x0:x1] * lit[..., None]
            seen[y0:y1, x0:x1] = attenuate(col, z, water, rows=(int(y0), h))
        layers.append((seen, layer.alpha, (fb / layer.depth_m).astype(np.float32)))

    # compose both views, flicker and exposure (drawn with the background above), quantise
    views, disparity, mask = compose_views(bg, d_bg, layers, gain, w, rgb=rgb)

    # 4. bubbles in front
    cond: BubbleCondition | None
    if bubbles == "random":
        cond = None if rng.random() < 0.25 else PAPER_CONDITIONS[int(rng.integers(8))]
    else:
        cond = bubbles
    views, bubble_mask = bubbles_and_noise(views, cond, float(disparity.max()), rng, sigma)
    return SimFrame(
        left=views[0],
        right=views[1],
        mask=mask.astype(np.uint8),
        disparity=disparity,
        bubble_mask=bubble_mask,
        focal_px=f,
        baseline_m=b,
        background_disp=d_bg,
        background=bg_path,
        kinds=tuple(layer.kind for layer in drawn),
        bubbles=cond,
    )
