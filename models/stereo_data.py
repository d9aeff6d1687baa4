"""Training pairs for the matching network: crops of real scenes with GT, augmented.

Scenes come from a folder laid out like ../shared/data/stereo (``edge.eval.datasets``). The
validation scenes (``VALIDATION``; whole families, as the data's own split keeps families
together) are never sampled. A sample is a left crop (h, w) and a right crop (h, w + slack)
placed so that the GT match ``x - d`` of most left pixels falls inside it; the loss is
taken on ``n_pix`` GT-valid left pixels whose match and negative offsets lie inside.

Augmentation (photometric only, so the GT stays exact): water-like colour attenuation with
backscatter (the red channel fades first), then grey, brightness, contrast and gamma (mostly
shared by the two views, with a small per-view difference), Gaussian blur and noise. With
``bubbles`` the pair is first drawn from a bubble database: each scene overlaid with the
project's bubbles in the paper's 8 conditions plus the clean pair (transfer learning).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.eval.datasets import Scene, find_scenes, load_scene

VALIDATION: tuple[str, ...] = (
    "middlebury2001/venus",
    "middlebury2003/cones",
    "middlebury2005/Reindeer",
    "middlebury2006/Rocks1",
    "middlebury2006/Rocks2",
    "middlebury2014/Adirondack",
)
NEG_MIN, NEG_MAX = 2, 10  # negative offsets: 2 <= |o| <= 10 px from the GT match


def scene_key(path: Path) -> str:
    """``dataset/scene`` from a scene folder path."""
    return f"{path.parent.name}/{path.name}"


def split_scenes(data_dir: str | Path) -> tuple[list[Path], list[Path]]:
    """(training, validation) scene folders."""
    paths = find_scenes(data_dir)
    val = [p for p in paths if scene_key(p) in VALIDATION]
    train = [p for p in paths if scene_key(p) not in VALIDATION]
    return train, val


def _rgb(img: np.ndarray) -> np.ndarray:
    return np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img


@dataclass
class Pair:
    """One training pair: colour views uint8 (H, W, 3) and GT float32 (H, W), NaN unknown."""

    name: str
    left: np.ndarray
    right: np.ndarray
    gt: np.ndarray


def load_pairs(paths: Sequence[Path]) -> list[Pair]:
    out = []
    for p in paths:
        sc: Scene = load_scene(p)
        gt = np.where(np.isfinite(sc.gt), sc.gt, np.nan).astype(np.float32)
        out.append(Pair(sc.name, _rgb(sc.left), _rgb(sc.right), gt))
    return out


def bubble_database(pairs: Sequence[Pair], seed: int = 0) -> list[Pair]:
    """Each pair with bubbles in each of the paper's 8 conditions, plus the clean pair."""
    from edge.sim.bubbles import PAPER_CONDITIONS, overlay_bubbles

    out = []
    for i, pr in enumerate(pairs):
        out.append(pr)
        gmax = float(np.nanmax(pr.gt))
        for j, cond in enumerate(PAPER_CONDITIONS):
            lb, rb, _ = overlay_bubbles(pr.left, pr.right, cond, gmax, seed * 100003 + i * 17 + j)
            out.append(Pair(f"{pr.name}+{cond.name}", lb, rb, pr.gt))
    return out


def _attenuate(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Water-like colour: per-channel transmission t_c = exp(-beta_c z) and a backscatter
    veil B_c (1 - t_c); channels in OpenCV order B, G, R (red fades fastest)."""
    z = rng.uniform(0.0, 3.0)
    beta = np.array([0.05, 0.12, 0.45]) * rng.uniform(0.5, 1.5, 3)
    t = np.exp(-beta * z)
    veil = np.array([rng.uniform(90, 200), rng.uniform(80, 190), rng.uniform(10, 60)])
    return rgb.astype(np.float32) * t + veil * (1.0 - t)


def augment_pair(
    left: np.ndarray, right: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Colour uint8 crops -> grey float32 in [0, 1], photometrically augmented."""
    views = [left.astype(np.float32), right.astype(np.float32)]
    if rng.random() < 0.6:
        state = rng.bit_generator.state
        views = []
        for v in (left, right):
            rng.bit_generator.state = state  # same water for both views
            views.append(_attenuate(v, rng))
    g = [cv2.cvtColor(np.clip(v, 0, 255).astype(np.uint8), cv2.COLOR_BGR2GRAY) for v in views]
    contrast = rng.uniform(0.5, 1.4)
    bright = rng.uniform(-0.25, 0.25)
    gamma = np.exp(rng.uniform(-0.4, 0.4))
    blur = rng.uniform(0.0, 1.2) if rng.random() < 0.4 else 0.0
    noise = rng.uniform(0.0, 0.03)
    out = []
    for v in g:
        x = v.astype(np.float32) / 255.0
        x = np.clip(x, 0, 1) ** (gamma * np.exp(rng.uniform(-0.05, 0.05)))
        x = (x - 0.5) * contrast * rng.uniform(0.95, 1.05) + 0.5 + bright + rng.uniform(-0.03, 0.03)
        if blur > 0:
            x = cv2.GaussianBlur(x, (0, 0), blur)
        x = x + rng.normal(0.0, noise, x.shape).astype(np.float32)
        out.append(np.clip(x, 0.0, 1.0).astype(np.float32))
    return out[0], out[1]


@dataclass
class Batch:
    """left (B, 1, h, w), right (B, 1, h, wr) float32; idx_l (B, N) flat left indices;
    idx_r (B, N) flat right indices of the GT match; valid (B, N) bool."""

    left: np.ndarray
    right: np.ndarray
    idx_l: np.ndarray
    idx_r: np.ndarray
    valid: np.ndarray
    gt: np.ndarray | None = None  # (B, h, w) GT disparity of the left crop, NaN unknown
    offset: np.ndarray | None = None  # (B,) c: left crop x matches right crop x + c - d
    centre: np.ndarray | None = None  # (B,) integer disparity at the middle of the window


class CropSampler:
    """Random training crops from ``pairs`` (probability proportional to valid GT, or to
    ``weights``, one per pair: ``models.sim_data.mix_weights`` mixes rendered pairs in)."""

    def __init__(
        self,
        pairs: Sequence[Pair],
        h: int = 128,
        w: int = 128,
        slack: int = 64,
        n_pix: int = 2048,
        margin: int = 8,
        seed: int = 0,
        weights: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        self.pairs = list(pairs)
        self.h, self.w, self.wr = h, w, w + slack
        self.n_pix, self.margin = n_pix, margin
        self.rng = np.random.default_rng(seed)
        if weights is None:
            weight = np.array([np.isfinite(p.gt).sum() for p in self.pairs], np.float64)
        else:
            weight = np.asarray(weights, np.float64)
            if weight.shape != (len(self.pairs),) or not (weight >= 0).all():
                raise ValueError(f"need one weight >= 0 per pair ({len(self.pairs)})")
        self.prob = weight / weight.sum()

    def sample(self, batch: int) -> Batch:
        h, w, wr, n = self.h, self.w, self.wr, self.n_pix
        L = np.zeros((batch, 1, h, w), np.float32)
        R = np.zeros((batch, 1, h, wr), np.float32)
        il = np.zeros((batch, n), np.int64)
        ir = np.zeros((batch, n), np.int64)
        ok = np.zeros((batch, n), bool)
        gts = np.full((batch, h, w), np.nan, np.float32)
        offs = np.zeros(batch, np.int64)
        centres = np.zeros(batch, np.int64)
        for b in range(batch):
            for _ in range(20):
                pr = self.pairs[self.rng.choice(len(self.pairs), p=self.prob)]
                H, W = pr.gt.shape
                if H < h or W < wr:
                    continue
                y0 = int(self.rng.integers(0, H - h + 1))
                x0 = int(self.rng.integers(0, W - w + 1))
                gt = pr.gt[y0 : y0 + h, x0 : x0 + w]
                if np.isfinite(gt).mean() < 0.3:
                    continue
                dmed = float(np.nanmedian(gt))
                xr0 = int(np.clip(round(x0 - dmed - (wr - w) / 2), 0, W - wr))
                lc = pr.left[y0 : y0 + h, x0 : x0 + w]
                rc = pr.right[y0 : y0 + h, xr0 : xr0 + wr]
                L[b, 0], R[b, 0] = augment_pair(lc, rc, self.rng)
                ys, xs = np.mgrid[0:h, 0:w]
                xm = x0 + xs - np.rint(np.nan_to_num(gt, nan=-1e4)) - xr0  # match, right crop
                m = self.margin
                good = (
                    np.isfinite(gt)
                    & (xm - NEG_MAX >= m)
                    & (xm + NEG_MAX < wr - m)
                    & (ys >= m)
                    & (ys < h - m)
                    & (xs >= m)
                    & (xs < w - m)
                )
                cand = np.flatnonzero(good)
                if cand.size < 64:
                    continue
                pick = self.rng.choice(cand, size=n, replace=cand.size < n)
                il[b] = pick
                ir[b] = ys.ravel()[pick] * wr + xm.ravel()[pick].astype(np.int64)
                ok[b] = True
                gts[b] = gt
                offs[b] = x0 - xr0
                centres[b] = round(dmed)
                break
        return Batch(L, R, il, ir, ok, gts, offs, centres)
