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

The fine level's matcher and its call are ``edge.pipeline``'s ``_fine_matcher`` and
``_fine_compute``: the one place that knows which kernel searches the per-pixel ranges
(this module imports nothing of the pipeline's).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from edge.stereo import SGMParams, StereoMatcher
from edge.stereo.fused import FusedCost
from edge.stereo.matcher import workspace_for
from edge.stereo.pyramid import coarse_range, coarse_shape, downsample, fine_ranges
from edge.stereo.window import TargetBand, Window

if TYPE_CHECKING:
    from edge.infer import ModelFile


# the nearest coherent surface (CoarseLevel.surface): a cluster of the coarse disparities
# with at least this share of the valid ones (the rig's fish is 3-4 % of the frame, in front of
# a background that holds most of it) and this many pixels
SURFACE_SHARE = 0.02
SURFACE_PIXELS = 100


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
        fine_features: bool = False,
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
            self.extractor.warm_up()  # ORT's arena sized for every window's tile now
            feature_dim = self.extractor.feature_dim
        self.matcher = StereoMatcher(
            (h, w), self.max_disp, self.min_disp, paths=paths,
            params=replace(params, fill=False, median=0),
            workspace_mb=workspace_for(workspace_mb, (h, w), self.max_disp - self.min_disp),
            n_workers=strips, feature_dim=feature_dim,
            feature_scale=feature_scale, fused=fused if cost == "fused" else None,
        )  # fmt: skip
        self._features: tuple[np.ndarray, np.ndarray] | None = None
        # fine_features (s = 2): the features as the fine level reads them at stride 2,
        # (F, ceil(H / 2), ceil(W / 2)); an odd frame's last full-size row / column has no
        # whole block, so it takes the last coarse one (a copy; an even frame needs none)
        self._padded: np.ndarray | None = None
        if fine_features and self.extractor is not None and (H % s or W % s):
            F = self.extractor.feature_dim
            self._padded = np.zeros((2, F, -(-H // s), -(-W // s)), np.float32)
        # the nearest coherent surface (``surface``): the coarse band's feedback object
        # used once per frame (reset first), the surface's pixels, and at full size
        self._surface_band = TargetBand(
            (self.min_disp, self.max_disp - 1), margin=1, min_pixels=SURFACE_PIXELS,
            min_share=SURFACE_SHARE, gap=max(2, 8 // s),  # the fine band's 8 px gap
        )  # fmt: skip
        self._all = np.ones((h, w), np.uint8)
        self._surface = np.zeros((h, w), np.uint8)
        self.surface_mask = np.zeros((H, W), np.uint8)
        self._grown = np.zeros((H, W), np.uint8)
        self._blocks = np.zeros((h * s, w * s), np.uint8)
        self.disp = self.matcher._disp  # overwritten by each match
        self.lo = np.zeros((H, W), np.int32)
        self.hi = np.zeros((H, W), np.int32)

    def window(self, win: Window | None) -> Window | None:
        """The coarse window of a full-size one (its blocks, the disparities / s rounded
        out), or None (the whole coarse frame)."""
        if win is None:
            return None
        s, (h, w) = self.s, self.shape
        d_lo = max(win.d_lo // s, self.min_disp)
        d_hi = min(-(-win.d_hi // s), self.max_disp - 1)
        cw = Window(win.y0 // s, min(-(-win.y1 // s), h), win.x0 // s, min(-(-win.x1 // s), w),
                    d_lo, d_hi)  # fmt: skip
        return cw if cw.cols >= 2 and cw.rows >= 1 else None

    def features(self, gl: np.ndarray, gr: np.ndarray, win: Window | None = None) -> None:
        """Full-size grey uint8 (H, W) views -> the coarse pair (and its features: in the
        coarse window ``win`` only when given, :meth:`window`)."""
        downsample(gl, self.s, self.grey[0])
        downsample(gr, self.s, self.grey[1])
        if self.extractor is not None:
            if win is None:
                self._features = self.extractor(self.grey[0], self.grey[1])
            else:
                self._features = self.extractor.crop(
                    self.grey[0], self.grey[1], win.y0, win.y1, win.x0, win.x1
                )

    def match(self, win: Window | None = None) -> np.ndarray:
        """The coarse disparity of the pair :meth:`features` took (``disp``), in the coarse
        window ``win`` only when given (the same one; NaN outside)."""
        self.disp = self.matcher.compute(
            self.grey[0], self.grey[1], features=self._features, window=win
        )
        return self.disp

    @property
    def coarse_features(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(left, right) float32 (F, H // s, W // s) of the last pair, or None (census)."""
        return self._features

    def fine_features(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(left, right) float32 (F, ceil(H / s), ceil(W / s)) of the last pair, the
        coarse features as the fine level reads them at stride s (nearest: the matcher's
        ``feature_stride``), or None (census)."""
        f, pad = self._features, self._padded
        if f is None or pad is None:
            return f
        h, w = self.shape
        for v in range(2):
            pad[v, :, :h, :w] = f[v]
            pad[v, :, h:, :w] = f[v][:, h - 1 : h, :]
            pad[v, :, :, w:] = pad[v, :, :, w - 1 : w]
        return pad[0], pad[1]

    def surface(self, grow_px: int) -> tuple[np.ndarray, tuple[int, int]] | None:
        """The nearest coherent surface of the last coarse disparity, for a frame whose
        target mask is unsure: (uint8 (H, W) 1 on its blocks grown by ``grow_px``
        full-size px, its band in full-size disparities), or None (too few valid
        pixels). The surface: the nearest cluster of the coarse disparities holding
        ``SURFACE_SHARE`` of them (``TargetBand``'s rule, over the whole frame), its
        2..98 % quantiles widened by a coarse pixel."""
        tb = self._surface_band
        tb.reset()
        band = tb.update(self.disp, self._all)
        if band is None:
            return None
        lo, hi = band
        d = self.disp
        with np.errstate(invalid="ignore"):
            np.logical_and(d >= lo, d <= hi, out=self._surface.view(bool))
        h, w = self.shape
        s = self.s
        np.copyto(self._blocks.reshape(h, s, w, s), self._surface[:, None, :, None])
        full = self._grown  # the rows / columns past the last whole block stay 0
        full[: h * s, : w * s] = self._blocks
        k = 2 * int(grow_px) + 1
        cv2.dilate(full, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)),
                   dst=self.surface_mask)  # fmt: skip
        return self.surface_mask, (lo * s, hi * s + s - 1)

    def ranges(
        self,
        band: tuple[int, int],
        fine_radius: int,
        edge_radius: int,
        target: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The full-size ranges around the last coarse disparity, in ``lo``, ``hi``
        (``edge.stereo.pyramid.fine_ranges``); the radii in full-size px at any s (doubled
        at s = 4 they scored the same on 2x enlarged scenes: BENCHMARKS.md, issue 26,
        levels by the frame)."""
        return fine_ranges(
            self.disp, self.s, band, fine_radius, edge_radius, self.lo, self.hi, target
        )

    @property
    def buffer_bytes(self) -> int:
        own = self.grey.nbytes + self.lo.nbytes + self.hi.nbytes
        fx = self.extractor.buffer_bytes if self.extractor is not None else 0
        return own + fx + self.matcher.workspace_bytes


__all__ = ["CoarseLevel"]
