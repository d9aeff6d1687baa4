"""The coarse level of coarse-to-fine stereo, and the fine level's match (issue 26).

    c = CoarseLevel((H, W), 2, 128, 0, "fused", model, params, ...)   # buffers allocated here
    c.features(gl, gr); c.match()                                     # the pair at 1/2
    lo, hi = c.ranges((0, 127), 2, 4, mask)                           # int32 (H, W), c's own

``StereoPipeline`` (levels >= 2) owns one. The pair is down-sampled by ``s`` (2 or 4,
``edge.stereo.pyramid.downsample``: INTER_AREA, the block mean) into buffers allocated at
start, its learned features computed there only, at that size, by a ``FeatureExtractor``
sized to the coarse image in one tile (the coarse frame is small: no seams, and the
extractor's halo only matters for tiles; the net's receptive field, 11 px for
mcnet11_trans2, spans 22 full-size px, the context that resolves the repeated texture the
fine level then need not), and matched with today's ``StereoMatcher`` over the scaled range
(min_disp // s .. ceil(max_disp / s)) with the pipeline's ``cost``. The coarse match keeps
its checks (the left-right check and the uniqueness decide "narrow" against "wide" in
:func:`edge.stereo.pyramid.fine_ranges`) and has no fill and no median (a filled pixel
would claim a surface the coarse level did not see).

The fine level's matcher and its call are :func:`fine_matcher` and :func:`fine_compute`:
the one place that knows which kernel searches the per-pixel ranges.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from edge.stereo import SGMParams, StereoMatcher
from edge.stereo.fused import FusedCost
from edge.stereo.pyramid import coarse_range, coarse_shape, downsample, fine_ranges
from edge.stereo.window import Window

if TYPE_CHECKING:
    from edge.infer import ModelFile
    from edge.pipeline import StereoPipeline


class CoarseLevel:
    """The pair at 1/``s`` of ``shape`` (H, W), its features and its disparity.

    cost "census", "cnn" or "fused" (``model`` for the last two); ``params``: the coarse
    level's SGM settings (fill and median are dropped: module docstring); the rest as
    ``StereoMatcher``'s. After :meth:`match`, ``disp`` is float32 (H // s, W // s) in coarse
    px, NaN where the checks rejected the match (the matcher's buffer)."""

    def __init__(
        self,
        shape: tuple[int, int],
        s: int,
        max_disp: int,
        min_disp: int,
        cost: str,
        model: ModelFile | None,
        params: SGMParams,
        *,
        fused: FusedCost,
        feature_scale: float,
        paths: int,
        threads: int,
        workspace_mb: float,
        strips: int | None,
    ) -> None:
        H, W = int(shape[0]), int(shape[1])
        h, w = coarse_shape((H, W), s)
        self.s = s
        self.shape = (h, w)
        self.min_disp, self.max_disp = coarse_range(min_disp, max_disp, s)
        self.max_disp = min(self.max_disp, self.min_disp + w)  # the matcher's D <= width
        self.grey = np.zeros((2, h, w), np.uint8)
        self.extractor = None
        feature_dim = 0
        if cost != "census":
            from edge.infer import FeatureExtractor, SessionConfig

            if model is None:
                raise ValueError(f"cost {cost!r} needs a model")
            self.extractor = FeatureExtractor(model, (h, w), None, SessionConfig(threads=threads))
            feature_dim = self.extractor.feature_dim
        self.matcher = StereoMatcher(
            (h, w), self.max_disp, self.min_disp, paths=paths,
            params=replace(params, fill=False, median=0),
            workspace_mb=workspace_mb, n_workers=strips, feature_dim=feature_dim,
            feature_scale=feature_scale, fused=fused if cost == "fused" else None,
        )  # fmt: skip
        self._features: tuple[np.ndarray, np.ndarray] | None = None
        self.disp = self.matcher._disp  # overwritten by each match
        self.lo = np.zeros((H, W), np.int32)
        self.hi = np.zeros((H, W), np.int32)

    def features(self, gl: np.ndarray, gr: np.ndarray) -> None:
        """Full-size grey uint8 (H, W) views -> the coarse pair (and its features)."""
        downsample(gl, self.s, self.grey[0])
        downsample(gr, self.s, self.grey[1])
        if self.extractor is not None:
            self._features = self.extractor(self.grey[0], self.grey[1])

    def match(self) -> np.ndarray:
        """The coarse disparity of the pair :meth:`features` took (``disp``)."""
        self.disp = self.matcher.compute(self.grey[0], self.grey[1], features=self._features)
        return self.disp

    @property
    def coarse_features(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(left, right) float32 (F, H // s, W // s) of the last pair, or None (census)."""
        return self._features

    def ranges(
        self,
        band: tuple[int, int],
        fine_radius: int,
        edge_radius: int,
        target: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The full-size ranges around the last coarse disparity, in ``lo``, ``hi``
        (``edge.stereo.pyramid.fine_ranges``)."""
        return fine_ranges(
            self.disp, self.s, band, fine_radius, edge_radius, self.lo, self.hi, target
        )

    @property
    def buffer_bytes(self) -> int:
        own = self.grey.nbytes + self.lo.nbytes + self.hi.nbytes
        fx = self.extractor.buffer_bytes if self.extractor is not None else 0
        return own + fx + self.matcher.workspace_bytes


def fine_matcher(p: StereoPipeline, params: SGMParams) -> StereoMatcher:
    """The full-size level's matcher of pipeline ``p`` (levels >= 2) with ``params``."""
    if p.fine_cost != "census":
        raise ValueError("fine_cost fused needs the ragged matcher (feature_stride)")
    return StereoMatcher(
        p.shape, p.max_disp, p.min_disp, paths=p.paths, params=params,
        workspace_mb=p.workspace_mb, n_workers=p.strips,
    )  # fmt: skip


def fine_compute(
    p: StereoPipeline,
    gl: np.ndarray,
    gr: np.ndarray,
    disp_range: tuple[np.ndarray, np.ndarray],
    win: Window | None,
) -> np.ndarray:
    """The full-size disparity of pipeline ``p`` in the per-pixel ranges ``disp_range``
    (inside the target's window ``win`` when there is one)."""
    return p.matcher.compute(gl, gr, disp_range=disp_range, window=win)


__all__ = ["CoarseLevel", "fine_compute", "fine_matcher"]
