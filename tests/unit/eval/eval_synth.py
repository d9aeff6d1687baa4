"""Synthetic scenes for the evaluation-harness tests (helpers; fixtures are in conftest)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from edge.formats.images import write_image

SHARED_DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data"


def shifted_pair(h: int = 64, w: int = 160, shift: int = 7, seed: int = 0):
    """Random texture seen with a constant disparity: left (x) matches right (x - shift).

    -> (left, right) uint8 (h, w) grey.
    """
    rng = np.random.default_rng(seed)
    tex = rng.integers(0, 256, (h, w + shift), dtype=np.uint8)
    tex = cv2.GaussianBlur(tex, (3, 3), 0)
    left = np.ascontiguousarray(tex[:, :w])  # left[x] = tex[x]
    right = np.ascontiguousarray(tex[:, shift:])  # right[x - shift] = tex[x]
    return left, right


def write_meta(folder: Path, kind: str, divide_by: float, invalid: str, **extra: object) -> None:
    meta = {"gt": {"kind": kind, "divide_by": divide_by, "invalid": invalid}, **extra}
    (folder / "meta.json").write_text(json.dumps(meta), encoding="utf-8")


def write_png8_scene(folder: Path, shift: int = 7, rgb: bool = True) -> Path:
    """Scene with GT = shift px stored as PNG u8 value 4 * shift, 0 (unknown) in the first
    ``shift`` columns; a non-occluded mask marks the first 2 * shift columns occluded."""
    folder.mkdir(parents=True, exist_ok=True)
    left, right = shifted_pair(shift=shift)
    if rgb:
        left, right = (np.repeat(a[:, :, None], 3, axis=2) for a in (left, right))
    write_image(folder / "left.png", left)
    write_image(folder / "right.png", right)
    h, w = left.shape[:2]
    gt = np.full((h, w), 4 * shift, np.uint8)
    gt[:, :shift] = 0
    write_image(folder / "disp_left.png", gt)
    mask = np.full((h, w), 255, np.uint8)
    mask[:, : 2 * shift] = 0
    write_image(folder / "mask_nonocc.png", mask)
    write_meta(folder, "png8", 4, "0", dataset="synth", scene=folder.name)
    return folder
