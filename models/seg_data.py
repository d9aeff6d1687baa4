"""Segmentation data: synthetic masked frames from edge.sim, augmented; real SUIM samples.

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
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.formats.images import read_image, to_grey
from edge.sim.frames import DEFAULT_BACKGROUNDS, BackgroundLibrary, render_frame

VAL_SEED_OFFSET = 1_000_000  # validation frames use seeds [seed, 1_000_000 + i]


@dataclass(frozen=True, slots=True)
class SegSet:
    """images: uint8 (N, H, W) grey; masks: uint8 (N, H, W) 0/1; names: one per image."""

    images: np.ndarray
    masks: np.ndarray
    names: tuple[str, ...]


def background_split(
    folder: str | Path | None = None, every: int = 5
) -> tuple[BackgroundLibrary, BackgroundLibrary]:
    """Background photos of ``folder`` -> (training, validation) libraries (1 in ``every``
    held out, by sorted path)."""
    lib = BackgroundLibrary(folder)
    paths = lib.paths
    val = [p for i, p in enumerate(paths) if i % every == every - 1]
    train = [p for i, p in enumerate(paths) if i % every != every - 1]
    return BackgroundLibrary(lib.root, files=train), BackgroundLibrary(lib.root, files=val)


def render_set(
    lib: BackgroundLibrary, n: int, seed: int, size: tuple[int, int], *, offset: int = 0
) -> SegSet:
    """``n`` frames of ``size`` = (H, W) with seeds [seed, offset + i] -> grey images + masks."""
    h, w = size
    images, masks = np.zeros((n, h, w), np.uint8), np.zeros((n, h, w), np.uint8)
    for i in range(n):
        fr = render_frame(np.random.default_rng([seed, offset + i]), size, backgrounds=lib)
        images[i], masks[i] = fr.left, fr.mask
    return SegSet(images, masks, tuple(f"sim[{seed},{offset + i}]" for i in range(n)))


def augment(data: SegSet, copies: int, rng: np.random.Generator) -> SegSet:
    """Each frame as is plus ``copies - 1`` random scale/rotation/translation variants."""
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
            names.append(f"{data.names[i]}#{c}")
    return SegSet(images, masks, tuple(names))


def training_set(
    lib: BackgroundLibrary, frames: int, copies: int, seed: int, size: tuple[int, int]
) -> SegSet:
    """``frames`` rendered frames augmented to ``frames * copies`` (the paper: 200 -> 2000)."""
    base = render_set(lib, frames, seed, size)
    return augment(base, copies, np.random.default_rng([seed, 7]))


def validation_set(lib: BackgroundLibrary, frames: int, seed: int, size: tuple[int, int]) -> SegSet:
    """Held-out frames: seeds disjoint from training, over the held-out photos."""
    return render_set(lib, frames, seed, size, offset=VAL_SEED_OFFSET)


def load_suim(folder: str | Path | None = None, size: tuple[int, int] = (240, 320)) -> SegSet:
    """SUIM test samples (folder/suim_test_samples) resized to ``size`` = (H, W): grey images,
    masks = fish (masks/FV) or divers (masks/HD). Raises FileNotFoundError if absent."""
    root = (Path(folder) if folder is not None else DEFAULT_BACKGROUNDS) / "suim_test_samples"
    files = sorted((root / "images").glob("*.jpg"))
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
