"""Segmentation data: synthetic masked frames from edge.sim, augmented; real SUIM samples.

Real textures: :func:`suim_cutouts` cuts the fish (FV) and divers (HD) out of SUIM test
samples by their masks (one cut-out per connected part, plus the whole class of an image
where it has several parts: a school); ``render_set(..., cutouts=...)`` pastes them into the
rendered scenes as targets (edge.sim.targets.cutout_target: under the same pattern, caustics,
water and bubbles). :data:`SUIM_FOLDS` splits the 8 samples into two folds of 4 (alternating
by sorted name, each with fish and divers) so that a model trained on one fold's cut-outs is
scored on the other fold's images. :func:`augment` can add photometric changes (gamma,
contrast, brightness, illumination ramp, blur, noise) to the geometric ones.

Following the paper (200 manually masked frames augmented to 2000 by scalings, rotations and
translations), :func:`training_set` renders ``frames`` synthetic frames with
:func:`edge.sim.frames.render_frame` (grey left views and their target masks) over the
*training* background photos and adds ``copies - 1`` random similarity transforms of each
(scale 0.75-1.3, rotation +-30 deg, translation +-15 % of the size; images bilinear with
reflected borders, masks nearest). :func:`validation_set` renders frames from other seeds over
the *held-out* photos, not augmented. :func:`background_split` splits the photos by sorted
path: every 5th is held out. :func:`load_suim` reads the real SUIM test samples with
fish (FV) + divers (HD) as the target class.

All images are uint8 (N, H, W) grey, masks uint8 (N, H, W) 0/1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.formats.images import read_image, to_grey
from edge.sim.frames import DEFAULT_BACKGROUNDS, BackgroundLibrary, render_frame
from edge.sim.targets import Cutout, TargetKind

VAL_SEED_OFFSET = 1_000_000  # validation frames use seeds [seed, 1_000_000 + i]
SUIM_NAMES = (
    "d_r_47_", "d_r_598_", "f_r_1965_", "f_r_329_", "n_l_100_", "n_l_12_", "n_l_52_", "w_r_147_"
)  # fmt: skip
# fold k: every other sample by sorted name; both folds hold fish and divers
SUIM_FOLDS: tuple[tuple[str, ...], tuple[str, ...]] = (SUIM_NAMES[0::2], SUIM_NAMES[1::2])
SUIM_CLASSES: tuple[tuple[str, TargetKind], ...] = (("FV", "fish"), ("HD", "diver"))
MIN_CUTOUT_PX = 300  # smaller parts (at the photo's 640x480) are too few pixels to paste


@dataclass(frozen=True, slots=True)
class SegSet:
    """images: uint8 (N, H, W) grey; masks: uint8 (N, H, W) 0/1; names: one per image."""

    images: np.ndarray
    masks: np.ndarray
    names: tuple[str, ...]


# Background photos that show divers, fish or other vertebrates (turtles, rays, a manatee),
# by inspection of each: unlabelled, they would teach the net that a real diver or fish is
# background. ``background_split(clean=True)`` leaves them out.
PHOTOS_WITH_TARGETS = frozenset(
    [f"diver_following/multi/{n}" for n in (
        "multi4_8900.jpg", "multi6_11375.jpg", "multi6_25225.jpg", "multi6_25590.jpg",
        "multi8_frame_008190.png", "ocean4_video_youtube8_frame_008730.png",
        "video_3D_L5993_frame_007200.png", "video_3D_L5993_frame_022464.png", "xflippers0031.jpg",
    )]
    + [f"euvp_funiegan_test/A/{n}.jpg" for n in (
        1, 3, 4, 5, 6, 7, 8, 13, 14, 15, 16, 17, 18, 19, 20,
    )]
    + [f"usod_svam_test/{n}.jpg" for n in (
        "set_f5", "set_u24", "set_u43", "usod_test118", "usod_test12", "usod_test122",
        "usod_test182", "usod_test237", "usod_test257", "usod_test258", "usod_test295",
        "usod_test35", "usod_test5", "usod_test6", "usod_test61", "usod_test7", "usod_test9",
        "usod_test92", "usod_test99",
    )]
)  # fmt: skip


def background_split(
    folder: str | Path | None = None, every: int = 5, *, clean: bool = False
) -> tuple[BackgroundLibrary, BackgroundLibrary]:
    """Background photos of ``folder`` -> (training, validation) libraries (1 in ``every``
    held out, by sorted path); ``clean``: without :data:`PHOTOS_WITH_TARGETS`."""
    lib = BackgroundLibrary(folder)
    paths = lib.paths
    if clean:
        paths = tuple(p for p in paths if str(p.relative_to(lib.root)) not in PHOTOS_WITH_TARGETS)
    val = [p for i, p in enumerate(paths) if i % every == every - 1]
    train = [p for i, p in enumerate(paths) if i % every != every - 1]
    return BackgroundLibrary(lib.root, files=train), BackgroundLibrary(lib.root, files=val)


def _suim_root(folder: str | Path | None) -> Path:
    return (Path(folder) if folder is not None else DEFAULT_BACKGROUNDS) / "suim_test_samples"


def suim_cutouts(
    folder: str | Path | None = None, names: Sequence[str] = SUIM_NAMES
) -> list[Cutout]:
    """Fish and divers of the SUIM samples ``names`` (stems) as cut-outs: each connected part
    of >= MIN_CUTOUT_PX pixels, and the union of a class where an image has several parts.
    Alpha is the mask feathered by a 0.7 px Gaussian. Raises FileNotFoundError if absent."""
    root = _suim_root(folder)
    out: list[Cutout] = []
    for stem in names:
        path = root / "images" / f"{stem}.jpg"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no SUIM sample")
        rgb = read_image(path)
        for cls, kind in SUIM_CLASSES:
            target = read_image(root / "masks" / cls / f"{stem}.bmp", grey=True) >= 128
            n, labels, stats, _ = cv2.connectedComponentsWithStats(target.astype(np.uint8))
            parts = [j for j in range(1, n) if stats[j, cv2.CC_STAT_AREA] >= MIN_CUTOUT_PX]
            groups = [[j] for j in parts] + ([parts] if len(parts) > 1 else [])
            for g in groups:
                m = np.isin(labels, g)
                out.append(_cut(rgb, m, kind, f"{stem}:{cls}:{'+'.join(map(str, g))}"))
    return out


def _cut(rgb: np.ndarray, m: np.ndarray, kind: TargetKind, name: str) -> Cutout:
    """The bounding box (+2 px) of mask ``m`` in photo ``rgb`` -> a Cutout."""
    ys, xs = np.nonzero(m)
    y0, y1 = max(int(ys.min()) - 2, 0), min(int(ys.max()) + 3, m.shape[0])
    x0, x1 = max(int(xs.min()) - 2, 0), min(int(xs.max()) + 3, m.shape[1])
    alpha = cv2.GaussianBlur(m[y0:y1, x0:x1].astype(np.float32), (0, 0), 0.7)
    colour = rgb[y0:y1, x0:x1].astype(np.float32) * np.float32(1.0 / 255.0)
    return Cutout(kind, np.ascontiguousarray(colour), alpha, (m.shape[0], m.shape[1]), name)


def render_set(
    lib: BackgroundLibrary,
    n: int,
    seed: int,
    size: tuple[int, int],
    *,
    offset: int = 0,
    cutouts: Sequence[Cutout] = (),
    cutout_p: float = 0.5,
    projector_p: float = 1.0,
) -> SegSet:
    """``n`` frames of ``size`` = (H, W) with seeds [seed, offset + i] -> grey images + masks.

    ``cutouts``: real targets pasted with probability ``cutout_p`` per target;
    ``projector_p``: the share of frames lit by the pattern (decided by its own stream
    [seed, offset + i, 1], so 1.0 renders exactly the frames of before)."""
    h, w = size
    images, masks = np.zeros((n, h, w), np.uint8), np.zeros((n, h, w), np.uint8)
    for i in range(n):
        lit = (
            projector_p >= 1.0
            or np.random.default_rng([seed, offset + i, 1]).random() < projector_p
        )
        fr = render_frame(
            np.random.default_rng([seed, offset + i]),
            size,
            backgrounds=lib,
            cutouts=cutouts,
            cutout_p=cutout_p,
            projector=lit,
        )
        images[i], masks[i] = fr.left, fr.mask
    return SegSet(images, masks, tuple(f"sim[{seed},{offset + i}]" for i in range(n)))


COMPOSITE_SEED_OFFSET = 2_000_000  # composite frames use seeds [seed, 2_000_000 + i]


def composite_set(
    lib: BackgroundLibrary,
    cutouts: Sequence[Cutout],
    n: int,
    seed: int,
    size: tuple[int, int],
    *,
    negative_p: float = 0.15,
) -> SegSet:
    """``n`` real-looking frames of ``size`` = (H, W): real cut-outs pasted straight on crops
    of real photos (no render: no pattern, caustics or bubbles, the look of a SUIM photo).

    Frame i (seeds [seed, COMPOSITE_SEED_OFFSET + i]): a random crop (55-100 % of the
    shorter side, mirrored at p 0.5, blur sigma 0-1 px) of a photo of ``lib``; with
    probability ``negative_p`` nothing else (a hard negative: a clean photo is all
    background), else 1-3 cut-outs, each at the photo's scale x 0.5-2 (log-uniform), rotated
    +-30 deg, mirrored at p 0.5, its colour jittered (gain 0.7-1.3 per channel, gamma
    0.7-1.4) and hazed toward the background's mean colour (0-40 %), centred anywhere from 5 %
    before the frame's edges to 5 % beyond them (so some are cut by the frame's edge). Later
    cut-outs cover earlier ones; the mask is every pasted alpha >= 0.5.
    """
    if not cutouts:
        raise ValueError("composite_set needs at least one cut-out")
    if not 0.0 <= negative_p <= 1.0:
        raise ValueError(f"need 0 <= negative_p <= 1, got {negative_p!r}")
    h, w = size
    images, masks = np.zeros((n, h, w), np.uint8), np.zeros((n, h, w), np.uint8)
    for i in range(n):
        rng = np.random.default_rng([seed, COMPOSITE_SEED_OFFSET + i])
        img = lib.image(int(rng.integers(len(lib)))).astype(np.float32) * np.float32(1 / 255)
        ih, iw = img.shape[:2]
        ch = min(ih, iw * h / w) * rng.uniform(0.55, 1.0)
        cw = ch * w / h
        x0, y0 = int(rng.uniform(0, iw - cw + 1)), int(rng.uniform(0, ih - ch + 1))
        crop = img[y0 : y0 + int(ch), x0 : x0 + int(cw)]
        frame = cv2.resize(crop, (w, h), interpolation=cv2.INTER_AREA)
        if rng.random() < 0.5:
            frame = np.ascontiguousarray(frame[:, ::-1])
        blur = rng.uniform(0.0, 1.0)
        if blur > 0.3:
            frame = cv2.GaussianBlur(frame, (0, 0), blur)
        mask = np.zeros((h, w), bool)
        if rng.random() >= negative_p:
            mean = frame.reshape(-1, 3).mean(0)
            for _ in range(int(rng.choice([1, 2, 3], p=[0.6, 0.3, 0.1]))):
                cut = cutouts[int(rng.integers(len(cutouts)))]
                colour, alpha = _place(cut, (h, w), rng)
                colour = np.clip(colour * rng.uniform(0.7, 1.3, 3).astype(np.float32), 0, 1)
                colour = colour ** np.float32(rng.uniform(0.7, 1.4))
                haze = np.float32(rng.uniform(0.0, 0.4))
                colour = colour * (1 - haze) + mean * haze
                a = alpha[..., None]
                frame = frame * (1 - a) + colour * a
                mask |= alpha >= 0.5
        images[i] = to_grey(np.clip(np.rint(frame * 255), 0, 255).astype(np.uint8))
        masks[i] = mask
    return SegSet(images, masks, tuple(f"comp[{seed},{i}]" for i in range(n)))


def _place(
    cut: Cutout, size: tuple[int, int], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Cut-out warped onto an (H, W) frame (see :func:`composite_set`) -> colour float32
    (H, W, 3), alpha float32 (H, W)."""
    h, w = size
    ch, cw = cut.alpha.shape
    scale = min(h, w) / min(cut.source_hw) * math.exp(rng.uniform(-0.7, 0.7))
    m = np.asarray(
        cv2.getRotationMatrix2D((cw / 2, ch / 2), rng.uniform(-30.0, 30.0), scale), np.float64
    )
    if rng.random() < 0.5:
        m = m @ np.array([[-1.0, 0.0, cw - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    centre = (rng.uniform(-0.05, 1.05) * w, rng.uniform(-0.05, 1.05) * h)
    m[:, 2] += centre - m @ np.array([cw / 2, ch / 2, 1.0])
    rgba = np.concatenate([cut.rgb, cut.alpha[..., None]], axis=2)
    warped = cv2.warpAffine(rgba, m, (w, h), flags=cv2.INTER_LINEAR, borderValue=0.0)
    return np.ascontiguousarray(warped[..., :3]), np.clip(warped[..., 3], 0.0, 1.0)


def photometric(grey: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """uint8 (H, W) -> uint8 (H, W) with a random camera/water look: gamma 0.6-1.6,
    contrast 0.6-1.3 about the mean, brightness +-25, a linear illumination ramp (gain
    0.7-1.3 across, p 0.4), Gaussian blur (sigma 0.5-1.5, p 0.3), noise (sigma 1-6, p 0.5)."""
    h, w = grey.shape
    g = (grey.astype(np.float32) / 255.0) ** np.float32(rng.uniform(0.6, 1.6)) * 255.0
    g = (g - g.mean()) * np.float32(rng.uniform(0.6, 1.3)) + g.mean() + rng.uniform(-25, 25)
    if rng.random() < 0.4:
        ang, k = rng.uniform(0, 2 * math.pi), rng.uniform(0.15, 0.3)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        ramp = (math.cos(ang) * (xx / w - 0.5) + math.sin(ang) * (yy / h - 0.5)) * 2.0 * k
        g = g * (1.0 + ramp)
    if rng.random() < 0.3:
        g = cv2.GaussianBlur(g, (0, 0), rng.uniform(0.5, 1.5))
    if rng.random() < 0.5:
        g = g + rng.normal(0.0, rng.uniform(1.0, 6.0), g.shape).astype(np.float32)
    return np.clip(np.rint(g), 0, 255).astype(np.uint8)


def augment(data: SegSet, copies: int, rng: np.random.Generator, *, photo: bool = False) -> SegSet:
    """Each frame as is plus ``copies - 1`` random scale/rotation/translation variants
    (and, with ``photo``, :func:`photometric` changes of each variant)."""
    n, h, w = data.images.shape
    images = np.zeros((n * copies, h, w), np.uint8)
    masks = np.zeros((n * copies, h, w), np.uint8)
    names: list[str] = []
    for i in range(n):
        for c in range(copies):
            k = i * copies + c
            if c == 0:
                images[k], masks[k] = data.images[i], data.masks[i]
            else:
                s, ang = rng.uniform(0.75, 1.3), rng.uniform(-30.0, 30.0)
                m = np.asarray(cv2.getRotationMatrix2D((w / 2, h / 2), ang, s), np.float64)
                m[:, 2] += rng.uniform(-0.15, 0.15, 2) * (w, h)
                images[k] = cv2.warpAffine(
                    data.images[i],
                    m,
                    (w, h),
                    flags=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REFLECT_101,
                )
                masks[k] = cv2.warpAffine(
                    data.masks[i],
                    m,
                    (w, h),
                    flags=cv2.INTER_NEAREST,
                    borderMode=cv2.BORDER_REFLECT_101,
                )
                if photo:
                    images[k] = photometric(images[k], rng)
            names.append(f"{data.names[i]}#{c}")
    return SegSet(images, masks, tuple(names))


def training_set(
    lib: BackgroundLibrary,
    frames: int,
    copies: int,
    seed: int,
    size: tuple[int, int],
    *,
    cutouts: Sequence[Cutout] = (),
    cutout_p: float = 0.5,
    projector_p: float = 1.0,
    photo: bool = False,
) -> SegSet:
    """``frames`` rendered frames augmented to ``frames * copies`` (the paper: 200 -> 2000);
    real cut-outs, unlit frames and photometric changes as in :func:`render_set` and
    :func:`augment` (off by default: the training set of before)."""
    base = render_set(
        lib, frames, seed, size, cutouts=cutouts, cutout_p=cutout_p, projector_p=projector_p
    )
    return augment(base, copies, np.random.default_rng([seed, 7]), photo=photo)


def validation_set(
    lib: BackgroundLibrary,
    frames: int,
    seed: int,
    size: tuple[int, int],
    *,
    cutouts: Sequence[Cutout] = (),
    cutout_p: float = 0.5,
) -> SegSet:
    """Held-out frames: seeds disjoint from training, over the held-out photos (with
    ``cutouts``: held-out real targets pasted in)."""
    return render_set(
        lib, frames, seed, size, offset=VAL_SEED_OFFSET, cutouts=cutouts, cutout_p=cutout_p
    )


def load_suim(
    folder: str | Path | None = None,
    size: tuple[int, int] = (240, 320),
    names: Sequence[str] | None = None,
) -> SegSet:
    """SUIM test samples (folder/suim_test_samples; ``names``: these stems only) resized to
    ``size`` = (H, W): grey images, masks = fish (masks/FV) or divers (masks/HD). Raises
    FileNotFoundError if absent."""
    root = _suim_root(folder)
    files = sorted((root / "images").glob("*.jpg"))
    if names is not None:
        files = [f for f in files if f.stem in set(names)]
    if not files:
        raise FileNotFoundError(f"{root}/images: no SUIM samples")
    h, w = size
    images, masks = np.zeros((len(files), h, w), np.uint8), np.zeros((len(files), h, w), np.uint8)
    for i, f in enumerate(files):
        grey = to_grey(read_image(f))
        target = np.zeros(grey.shape, bool)
        for cls in ("FV", "HD"):
            target |= read_image(root / "masks" / cls / f"{f.stem}.bmp", grey=True) >= 128
        images[i] = cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA)
        masks[i] = cv2.resize(target.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    return SegSet(images, masks, tuple(f.name for f in files))


def fit_size(size: tuple[int, int], multiple: int) -> tuple[int, int]:
    """Round (H, W) down to multiples of ``multiple`` (at least one multiple)."""
    return tuple(max(multiple, math.floor(n / multiple) * multiple) for n in size)  # type: ignore[return-value]
