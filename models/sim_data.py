"""Rendered training pairs from the project's own domain (``edge.sim``), with exact disparity.

Each pair is one :func:`edge.sim.frames.render_frame`: a real underwater photo far behind
0-3 fish and divers, through water (attenuation, backscatter, caustics, flicker), lit by the
projector's static pattern or not (``projector_off`` of the pairs), with bubbles in one of the
paper's 8 conditions or none (``bubbles``: the render's own draw, none 25 %). Pair ``i`` of
seed ``s`` is drawn from ``numpy.random.default_rng([s, i])``: the same seed gives the same
pairs, bit for bit, and pair i does not depend on how many are drawn.

GT, float32 (H, W) px as :class:`models.stereo_data.Pair` wants it: the renderer's left
disparity (exact: both views are sampled from one canvas at x and x - d), NaN where the match
is not visible in the right view, so the loss never supervises an invisible match: the match
leaves the image (x - d < 0) or a nearer surface covers it (occluded: see :func:`occluded`).
Bubble pixels keep the scene's GT, as the real scenes of the bubble database do.
Views are uint8 RGB (H, W, 3) like the real scenes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from edge.sim.frames import BackgroundLibrary, render_frame
from models.stereo_data import Pair


def occluded(gt: np.ndarray, tol: float = 1.0) -> np.ndarray:
    """bool (H, W): left pixels whose match (x - d, y) is hidden in the right view by a
    surface more than ``tol`` px nearer (larger disparity). ``gt`` float32 (H, W), finite.

    The right view's visible disparity is the largest left disparity landing on each right
    column (both neighbours of x - d, so a sloped surface leaves no holes)."""
    h, w = gt.shape
    xr = np.arange(w, dtype=np.float32)[None, :] - gt
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    right = np.full((h, w), -np.inf, np.float32)
    for col in (np.floor(xr), np.ceil(xr)):
        inside = (col >= 0) & (col < w)
        np.maximum.at(right, (rows[inside], col[inside].astype(np.int64)), gt[inside])
    near = np.clip(np.rint(xr), 0, w - 1).astype(np.int64)
    return np.take_along_axis(right, near, axis=1) > gt + tol


def sim_pair(
    seed: int,
    index: int,
    size: tuple[int, int] = (384, 512),
    *,
    bubbles: bool = True,
    projector_off: float = 0.3,
    backgrounds: BackgroundLibrary | str | Path | None = None,
) -> Pair:
    """Pair ``index`` of ``seed`` (see the module docstring)."""
    rng = np.random.default_rng([seed, index])
    on = bool(rng.random() >= projector_off)
    fr = render_frame(
        rng,
        size,
        backgrounds=backgrounds,
        bubbles="random" if bubbles else None,
        rgb=True,
        projector=on,
    )
    w = fr.disparity.shape[1]
    gt = fr.disparity.astype(np.float32, copy=True)
    leaves = np.arange(w, dtype=np.float32)[None, :] - gt < 0
    gt[leaves | occluded(fr.disparity)] = np.nan
    cond = fr.bubbles.name if fr.bubbles is not None else "clean"
    name = f"sim/{seed}-{index}+{cond}{'' if on else '+projector-off'}"
    return Pair(name, fr.left, fr.right, gt)


def sim_pairs(
    n: int,
    seed: int = 0,
    size: tuple[int, int] = (384, 512),
    *,
    bubbles: bool = True,
    projector_off: float = 0.3,
    backgrounds: BackgroundLibrary | str | Path | None = None,
) -> list[Pair]:
    """``n`` rendered pairs of ``seed`` (the backgrounds decoded once for all)."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not 0.0 <= projector_off <= 1.0:
        raise ValueError(f"projector_off must be in [0, 1], got {projector_off}")
    lib = (
        backgrounds
        if isinstance(backgrounds, BackgroundLibrary)
        else BackgroundLibrary(backgrounds)
    )
    return [
        sim_pair(seed, i, size, bubbles=bubbles, projector_off=projector_off, backgrounds=lib)
        for i in range(n)
    ]


def mix_weights(real: Sequence[Pair], sim: Sequence[Pair], sim_fraction: float) -> np.ndarray:
    """Sampling weights of ``[*real, *sim]`` (float64, sum 1): ``sim_fraction`` of the crops
    come from the rendered pairs, the rest from the real ones, each group's pairs in
    proportion to their valid GT (as the crop sampler weighs a single group)."""
    if not 0.0 <= sim_fraction <= 1.0:
        raise ValueError(f"sim_fraction must be in [0, 1], got {sim_fraction}")
    if (sim_fraction > 0 and not sim) or (sim_fraction < 1 and not real):
        raise ValueError(f"sim_fraction {sim_fraction} needs pairs of both kinds")
    out = []
    for group, share in ((real, 1.0 - sim_fraction), (sim, sim_fraction)):
        v = np.array([np.isfinite(p.gt).sum() for p in group], np.float64)
        out.append(v / v.sum() * share if len(v) and v.sum() > 0 else np.zeros(len(v)))
    return np.concatenate(out)
