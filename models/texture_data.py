"""Training and validation pairs for the texture-recovery nets (models.texture_net).

Two kinds of pair, grey uint8 (H, W) (ITU-R 601 luma, the runtime's stereo images):

* ``pattern``: :func:`pattern_pair` renders one edge.sim frame twice from the same seed, the
  projector on and off (the same targets, water, caustics and draws; bubbles off). The input
  carries the camera's sensor noise (1 grey level); the clean one is rendered without noise,
  the texture the restoration is to recover. Brightness and contrast are matched as the paper
  did, since the projector also adds light: the clean image is mapped by the gain and offset
  that best fit its blurred copy to the blurred lit one (:func:`match_brightness`; blurring
  keeps the dots themselves out of the fit).
* ``bubbles``: :func:`bubble_pair` overlays edge.sim.bubbles (one of the paper's 8
  conditions) on a real photo (../shared/data/underwater, the training/validation split of
  models.seg_data.background_split; SUIM test samples only for the final check) or on the
  left view of a stereo scene (../shared/data/stereo, models.stereo_data's split).

Pattern pairs also carry the rendered target mask (the pattern only falls on the targets:
the background is beyond the projector's reach), so a score can be taken over those pixels.

Held-out frames use seeds ``[seed, 1_000_000 + i]`` over the held-out photos; training frames
``[seed, i]`` over the training photos: the two never share a frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.sim.bubbles import PAPER_CONDITIONS, BubbleCondition, overlay_bubbles
from edge.sim.frames import DEFAULT_BACKGROUNDS, BackgroundLibrary, SimFrame, render_frame
from edge.sim.pattern import CONTRAST as PATTERN_CONTRAST

VAL_OFFSET = 1_000_000
# the projector matters at close range (its light fades with the square of the distance):
# targets at 0.5-2 m, the paper's swimmer and fish distances
DEPTH_RANGE_M = (0.5, 2.0)
SUIM = DEFAULT_BACKGROUNDS / "suim_test_samples" / "images"


@dataclass
class PairSet:
    """inputs, targets: uint8 (N, H, W); names: one per pair; kinds: "pattern" | "bubbles";
    masks: uint8 (N, H, W) 0/1 target pixels (edge.sim's mask), None where a set has none."""

    inputs: np.ndarray
    targets: np.ndarray
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    masks: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.inputs)

    def select(self, kind: str) -> PairSet:
        idx = [i for i, k in enumerate(self.kinds) if k == kind]
        masks = None if self.masks is None else self.masks[idx]
        return PairSet(self.inputs[idx], self.targets[idx], tuple(self.names[i] for i in idx),
                       tuple(self.kinds[i] for i in idx), masks)  # fmt: skip


def concat(sets: Sequence[PairSet]) -> PairSet:
    """One set of all pairs. Masks: None if no set has them, else a set without masks (the
    bubble pairs: no rendered target) counts as no target pixels."""
    has = any(s.masks is not None for s in sets)
    masks = [s.masks if s.masks is not None else np.zeros(s.inputs.shape, np.uint8) for s in sets]
    return PairSet(
        np.concatenate([s.inputs for s in sets]),
        np.concatenate([s.targets for s in sets]),
        tuple(n for s in sets for n in s.names),
        tuple(k for s in sets for k in s.kinds),
        np.concatenate(masks) if has else None,
    )


def match_brightness(clean: np.ndarray, lit: np.ndarray, sigma: float = 4.0) -> np.ndarray:
    """uint8 (H, W) ``clean`` mapped by a * clean + b, (a, b) the least-squares fit of the
    blurred clean image to the blurred ``lit`` one -> uint8 (H, W)."""
    c = cv2.GaussianBlur(clean.astype(np.float32), (0, 0), sigma).ravel()
    t = cv2.GaussianBlur(lit.astype(np.float32), (0, 0), sigma).ravel()
    a, b = np.polyfit(c, t, 1) if np.ptp(c) > 0 else (1.0, float(t.mean() - c.mean()))
    return np.clip(np.rint(a * clean.astype(np.float32) + b), 0, 255).astype(np.uint8)


def pattern_pair(
    lib: BackgroundLibrary,
    seed: Sequence[int],
    size: tuple[int, int],
    bubbles: BubbleCondition | None = None,
    contrast: float = PATTERN_CONTRAST,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pattern-lit input, matched clean target, 0/1 target mask), each uint8 (H, W), of one
    frame, see the module docstring. Both renders draw the same targets, so one mask.
    ``bubbles``: the input also has these bubbles in front (the vehicle's case; they are drawn
    after the scene, so the scene is the same), the clean target none. ``contrast``: the
    projector's strength (edge.sim.pattern.CONTRAST by default)."""

    def draw(projector: bool, noise: float, cond: BubbleCondition | None) -> SimFrame:
        return render_frame(
            np.random.default_rng(list(seed)), size, backgrounds=lib, bubbles=cond,
            depth_range_m=DEPTH_RANGE_M, noise_sigma=noise, projector=projector,
            projector_contrast=contrast,
        )  # fmt: skip

    lit, off = draw(True, 1.0, bubbles), draw(False, 0.0, None)
    # the gain and offset are fitted without the bubbles (they add light the clean one lacks)
    ref = lit if bubbles is None else draw(True, 0.0, None)
    return lit.left, match_brightness(off.left, ref.left), lit.mask


def pattern_set(lib: BackgroundLibrary, n: int, seed: int, size: tuple[int, int],
                *, offset: int = 0, bubbles: bool = False,
                contrast: float | tuple[float, float] = PATTERN_CONTRAST) -> PairSet:  # fmt: skip
    """``n`` pattern pairs with seeds ``[seed, offset + i]``; ``bubbles``: frame i also has
    the bubbles of the paper's condition i mod 8 in its input (kind "pattern+bubbles").
    ``contrast``: the projector's strength, or a (lo, hi) range each frame draws from
    uniformly (from its own seed, so the scene is the one drawn at any strength)."""
    conds = [PAPER_CONDITIONS[i % len(PAPER_CONDITIONS)] if bubbles else None for i in range(n)]
    if isinstance(contrast, tuple):
        lo, hi = contrast
        cs = [float(np.random.default_rng([seed, offset + i, 1]).uniform(lo, hi))
              for i in range(n)]  # fmt: skip
    else:
        cs = [float(contrast)] * n
    pairs = [pattern_pair(lib, (seed, offset + i), size, conds[i], cs[i]) for i in range(n)]
    kind = "pattern+bubbles" if bubbles else "pattern"
    return PairSet(
        np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]),
        tuple(f"{kind}[{seed},{offset + i}]" for i in range(n)), (kind,) * n,
        np.stack([p[2] for p in pairs]),
    )  # fmt: skip


def fit_grey(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """uint8 RGB or grey image -> grey (H, W) = ``size``: centre crop to the aspect, area resize."""
    g = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    h, w = size
    ih, iw = g.shape
    s = min(ih / h, iw / w)
    ch, cw = round(h * s), round(w * s)
    y0, x0 = (ih - ch) // 2, (iw - cw) // 2
    return cv2.resize(g[y0 : y0 + ch, x0 : x0 + cw], (w, h), interpolation=cv2.INTER_AREA)


def bubble_pair(clean: np.ndarray, seed: int) -> np.ndarray:
    """``clean`` grey uint8 (H, W) with bubbles of one of the paper's conditions (by seed);
    the bubbles' disparity range is that of a scene up to 10 % of the width."""
    cond = PAPER_CONDITIONS[seed % len(PAPER_CONDITIONS)]
    out, _, _ = overlay_bubbles(clean, clean, cond, 0.1 * clean.shape[1], seed)
    return out


def bubble_set(images: Sequence[np.ndarray], names: Sequence[str], size: tuple[int, int],
               seed: int) -> PairSet:  # fmt: skip
    clean = np.stack([fit_grey(im, size) for im in images])
    noisy = np.stack([bubble_pair(c, seed * 10007 + i) for i, c in enumerate(clean)])
    return PairSet(noisy, clean, tuple(f"bubbles[{n}]" for n in names), ("bubbles",) * len(clean))


def photo_bubble_set(lib: BackgroundLibrary, size: tuple[int, int], seed: int) -> PairSet:
    images = [lib.image(i) for i in range(len(lib))]
    return bubble_set(images, [Path(p).name for p in lib.paths], size, seed)


def suim_bubble_set(size: tuple[int, int], seed: int, folder: Path = SUIM) -> PairSet:
    """The SUIM test photos (never a training background) with bubbles added."""
    from edge.formats.images import read_image

    paths = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in (".jpg", ".png"))
    return bubble_set([read_image(p) for p in paths], [p.name for p in paths], size, seed)


def stereo_bubble_set(scene_dirs: Sequence[Path], size: tuple[int, int], seed: int) -> PairSet:
    """Left views of stereo scenes (models.stereo_data's training split) with bubbles."""
    from edge.formats.images import read_image

    images, names = [], []
    for d in scene_dirs:
        if (Path(d) / "left.png").is_file():  # the layout of edge.eval.datasets
            images.append(read_image(Path(d) / "left.png"))
            names.append(f"{Path(d).parent.name}/{Path(d).name}")
    return bubble_set(images, names, size, seed)


__all__ = [
    "DEPTH_RANGE_M",
    "VAL_OFFSET",
    "PairSet",
    "bubble_pair",
    "concat",
    "fit_grey",
    "match_brightness",
    "pattern_pair",
    "pattern_set",
    "photo_bubble_set",
    "stereo_bubble_set",
    "suim_bubble_set",
]
