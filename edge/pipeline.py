"""StereoPipeline: one rectified pair in, one disparity map out; composes the stages.

    pipe = StereoPipeline((H, W), max_disp=128, cost="cnn")   # everything allocated here
    disp = pipe.process(left, right)                          # float32 (H, W), NaN invalid
    m = pipe.match(left, right, hint=h)                       # Matched: disparity, mask, ...

Stages: grey conversion -> [segmentation -> per-pixel disparity range [-> target window]]
-> matching cost (census, the multi-scale CNN's features (tiled), or both fused) -> SGM with
uniform or image-guided penalties -> WTA + subpixel -> LR check -> speckles [-> median]
[-> fill]. With ``window`` (and ``segment``) every stage after the segmentation runs in the
target's window only (``edge.stereo.window``: the mask's box grown by the halo and a margin,
over the band the frames before measured; ``last_window``), or on the whole frame at the
full range when the mask is unsure (``last_window`` None). Models are verified
``ModelFile`` objects, or names / paths that are
read and checked once here at construction; images are arrays. :meth:`StereoPipeline.match`
returns the frame's disparity with its mask, window and stage timings (seconds) as one
:class:`Matched`; ``process`` returns its disparity (``timings``, ``last_mask`` and
``last_window`` keep the last frame's, for the benchmarks and tests). The whole frame, from
the raw pair to its points, is edge.frame's ``FramePipeline``.

Feedback: the only thing a frame takes from the frames before it is the target band (the
window's disparities). :class:`FrameHint` names it (and the runtime's depth band) in one
object; ``process(..., hint=h)`` computes a frame from ``h`` instead of the pipeline's own
feedback, so a recorded frame with its recorded hint gives the same disparity on its own.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import cv2
import numpy as np

from edge.core.config import DEFAULT_CNN, DEFAULT_SEG, StereoConfig
from edge.stereo import SGMParams, StereoMatcher
from edge.stereo.fused import FusedCost
from edge.stereo.matcher import WORKSPACE_REFERENCE, workspace_for  # noqa: F401 (re-exported)
from edge.stereo.ranges import RangeBudget, fit_ranges
from edge.stereo.window import MARGIN_PX, TargetBand, Window, plan_window

if TYPE_CHECKING:
    from edge.coarse import CoarseLevel
    from edge.infer import ModelFile

# SGM penalties for the CNN cost (1 - cosine, x FEATURE_SCALE), tuned on training scenes
# (bench/tune/tune_cnn.py --scenes 5 --conditions 2 --gamma 8; never the validation or blind
# pairs). For msnet1_trans after its first bubble stage, two grids (--p1 8 16 32 --p2 128
# 256 512, then --p1 32 48 64 --p2 192 256 384) are flat (21.45 .. 22.55 %): p1 32 / p2 256
# first, 16 / 256 at 21.72 %; 32 / 256 changed the validation and blind figures by less
# than their noise (7.52 -> 7.49 % clean, 13.76 -> 13.85 % with bubbles), so 16 / 256
# stays, as for the earlier nets. The same grid for msnet1w_trans (the default since
# session 6) is as flat (21.04 .. 22.32 %, 32 / 256 first, 16 / 256 at 21.42 %).
# Census defaults are tuned for Hamming costs 0..63.
FEATURE_SCALE = 32.0
CNN_PARAMS = SGMParams(p1=16, p2=256, p2_gamma=8.0, uniqueness=5)

# Issue 15: the image-guided penalties (MC-CNN's rule) per cost and the fused cost, tuned on
# training scenes with bench/tune/tune_cnn.py (BENCHMARKS.md "Issue 15" has the grids and the
# figures looked at); never on the validation or blind pairs.
CENSUS_GUIDED = SGMParams(p1=24, p2=160, penalties="guided", q1=2.0, q2=1.5, guide_thresh=20)
# Issue 15 item 5: the checks (left-right tolerance, uniqueness, the winner's own cost
# ``max_match``) per cost on the same training pairs (bench/tune/fill_checks.py --split train;
# BENCHMARKS.md "Issue 15: checks, confidence and fill"). Only the guided CNN's uniqueness
# moved (5 -> 10 %: 20.52 -> 20.34 %); the census optimum (lr 2-3, uniqueness 2, max_match 0.5;
# 22.16 -> 21.58 %, guided 20.18 -> 19.68 %) was worse on the validation scenes (11.48 ->
# 12.35 % with bubbles), so census keeps lr 1 / uniqueness 5, as the other costs (flat grids).
CNN_GUIDED = SGMParams(
    p1=48, p2=384, penalties="guided", q1=4.0, q2=2.0, guide_thresh=10, v=1.0, uniqueness=10
)
FUSED_COST = FusedCost(lambda_census=160.0, lambda_cnn=4.0, weight=1.0)
FUSED_PARAMS = SGMParams(p1=16, p2=160, p2_gamma=8.0, uniqueness=5)
FUSED_GUIDED = SGMParams(p1=32, p2=160, penalties="guided", q1=4.0, q2=1.5, guide_thresh=10, v=1.0)
COSTS = ("census", "cnn", "fused")
# Issue 28: the share of the segmenter's mask's size (its box's longer side) the stereo's
# search is grown by when the target is measured in the frame (``measure.live``):
# bench.measure --pipeline default --grow G on the sim rig (BENCHMARKS.md, issue 28, live28).
MEASURE_GROW = 0.1

_DEFAULTS = {
    ("census", "uniform"): SGMParams(),
    ("census", "guided"): CENSUS_GUIDED,
    ("cnn", "uniform"): CNN_PARAMS,
    ("cnn", "guided"): CNN_GUIDED,
    ("fused", "uniform"): FUSED_PARAMS,
    ("fused", "guided"): FUSED_GUIDED,
}


def default_params(cost: str, penalties: str = "uniform") -> SGMParams:
    """The tuned SGM settings of a cost ("census", "cnn", "fused") and a penalty rule
    ("uniform": each cost's penalties before issue 15; "guided": MC-CNN's rule)."""
    try:
        return _DEFAULTS[(cost, penalties)]
    except KeyError:
        raise ValueError(f"no settings for cost {cost!r} with {penalties!r} penalties") from None


def _verified(model: str | Path | ModelFile) -> ModelFile:
    from edge.infer import ModelFile as _MF
    from edge.infer import load_model

    return model if isinstance(model, _MF) else load_model(model)


@dataclass(frozen=True, slots=True)
class FrameHint:
    """What one frame's computation took from the frames before it: recorded with the frame
    (``/stereo/hint``, edge.log.schemas), so a frame, or any subset of a recording, is a pure
    function of the config, the frame and its hint.

    ``target_band``: the disparities (absolute, inclusive) the target window was planned
    over, the :class:`~edge.stereo.window.TargetBand` before this frame; None: the full
    range (no band measured yet, or no window). ``depth_band``: the calibration set's band
    the raw pair was rectified with (edge.geometry BandSelector); None: no calibration set.
    """

    target_band: tuple[int, int] | None = None
    depth_band: int | None = None

    def as_json(self) -> dict[str, Any]:
        band = None if self.target_band is None else [int(v) for v in self.target_band]
        depth = None if self.depth_band is None else int(self.depth_band)
        return {"target_band": band, "depth_band": depth}

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> FrameHint:
        """The hint of a recorded ``/stereo/hint`` object; ValueError when it is not one."""
        band, depth = obj.get("target_band"), obj.get("depth_band")
        ok_band = band is None or (
            isinstance(band, (list, tuple))
            and len(band) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in band)
            and band[0] <= band[1]
        )
        ok_depth = depth is None or (
            isinstance(depth, int) and not isinstance(depth, bool) and depth >= 0
        )
        if not (ok_band and ok_depth):
            raise ValueError(f"not a frame hint: {dict(obj)!r}")
        return cls(None if band is None else (int(band[0]), int(band[1])), depth)


@dataclass
class StageTimes:
    """Seconds of the last frame's stages. With levels >= 2, ``features`` is the coarse
    level's features and ``match`` everything after them (the coarse match, the ranges and
    the fine match), itemised in ``coarse_match`` (its cost, SGM and checks), ``ranges``
    (down-sampling and the fine ranges) and ``fine`` (the fine cost, SGM and checks)."""

    grey: float = 0.0
    segment: float = 0.0
    features: float = 0.0
    match: float = 0.0
    coarse_match: float = 0.0
    ranges: float = 0.0
    fine: float = 0.0

    @property
    def total(self) -> float:
        return self.grey + self.segment + self.features + self.match

    def per_level(self) -> dict[str, float]:
        """The levels' own stages (empty with one level: ``features`` and ``match`` say it)."""
        if not (self.coarse_match or self.ranges or self.fine):
            return {}
        return {"coarse_match": self.coarse_match, "ranges": self.ranges, "fine": self.fine}


class Matched(NamedTuple):
    """One frame's stereo (:meth:`StereoPipeline.match`): ``disparity`` float32 (H, W), NaN
    invalid (the matcher's buffer, valid until the next frame); ``mask`` uint8 (H, W), the
    target's (the segmenter's buffer; None without segmentation); ``window`` the target's
    (None: the whole frame at the full range); ``timings`` the pipeline's :class:`StageTimes`
    (its fields were this frame's, until the next)."""

    disparity: np.ndarray
    mask: np.ndarray | None
    window: Window | None
    timings: StageTimes


# The runtime's defaults (edge.core.config) for what the CLI, the evaluation and the
# runtime share; cost, segment and median differ on purpose (the CLI's plain defaults).
_RUN = StereoConfig()


@dataclass
class StereoPipeline:
    """shape (H, W); disparities min_disp .. max_disp - 1; cost "census", "cnn" or "fused";
    params default to ``default_params(cost, penalties)``; fused: the combination (fused cost
    only, default ``FUSED_COST``)."""

    shape: tuple[int, int]
    max_disp: int
    min_disp: int = 0
    cost: str = _RUN.cost
    model: str | Path | ModelFile = DEFAULT_CNN
    params: SGMParams | None = None
    penalties: str = _RUN.penalties  # the rule of the default params (ignored with params)
    fused: FusedCost | None = None
    paths: int = _RUN.paths
    median: int | None = None  # overrides params.median (the runtime's stereo.median)
    threads: int = _RUN.threads
    tile_rows: int | None = _RUN.tile_rows  # rows kept per feature tile (None: whole image)
    workspace_mb: float = _RUN.workspace_mb
    segment: bool = False
    seg_model: str | Path | ModelFile | None = None
    target_disp: tuple[int, int] | None = None  # the target's disparity band; None: all
    window: bool = _RUN.window  # with segment: stereo only in the target's window
    # SGM strips (the matcher's n_workers; None: Numba's thread count). The disparity depends
    # on it (strip seams), not on the threads that run them: a fleet worker with one thread
    # keeps the strips of the machine it must reproduce (edge.fleet)
    strips: int | None = None
    # coarse-to-fine (StereoConfig has the meaning of each): 1 level, or the pair matched
    # first at 1 / 2 ** (levels - 1) of its size with ``cost``, then the full-size pixels
    # with ``fine_cost`` in their own ranges (edge.stereo.pyramid); 0: by the frame, resolved
    # to 2 or 3 at construction (edge.stereo.pyramid.auto_levels; ``levels`` then says which)
    levels: int = _RUN.levels
    fine_cost: str = _RUN.fine_cost
    fine_radius: int = _RUN.fine_radius
    edge_radius: int = _RUN.edge_radius
    range_max_width: int = _RUN.range_max_width
    range_mean_width: int = _RUN.range_mean_width
    # with segment: where the stereo searches is the mask dilated by this share of its box's
    # longer side (0: the mask as it is, the default). The U-Net's mask is coarse (IoU
    # 0.25-0.46 with the fish) and a measured target (``measure.live``) needs its ends:
    # MEASURE_GROW (BENCHMARKS.md, issue 28, live28). The band feedback, ``last_mask`` and
    # the result's mask stay the segmenter's own.
    target_grow: float = 0.0
    timings: StageTimes = field(default_factory=StageTimes)

    def __post_init__(self) -> None:
        if self.cost not in COSTS:
            raise ValueError(f"cost must be one of {COSTS}, got {self.cost!r}")
        if self.levels not in (0, 1, 2, 3):
            raise ValueError(f"levels must be 0 (by the frame), 1, 2 or 3, got {self.levels!r}")
        H, W = self.shape
        if self.levels == 0:
            from edge.stereo.pyramid import auto_levels

            D = self.max_disp - self.min_disp
            self.levels = auto_levels((H, W), D, fine_fused=self.fine_cost == "fused")
        # both paths: the target's mask (the segmenter) and the window's feedback
        self.segmenter = None
        self.last_mask: np.ndarray | None = None  # the target mask of the last frame
        if not 0.0 <= self.target_grow <= 2.0:
            raise ValueError(f"target_grow must be in 0 .. 2, got {self.target_grow!r}")
        self._grown = np.zeros((H, W), np.uint8) if self.target_grow > 0 else None
        if self.segment:
            from edge.infer import SessionConfig
            from edge.infer.segment import Segmenter

            seg = _verified(self.seg_model or DEFAULT_SEG)
            self.segmenter = Segmenter(seg, (H, W), SessionConfig(threads=self.threads))
        full = self.target_disp or (self.min_disp, self.max_disp - 1)
        self.band = TargetBand(full, MARGIN_PX)  # the per-frame feedback, in one place
        self.last_window: Window | None = None  # the last frame's window (None: whole frame)
        self.coarse: CoarseLevel | None = None  # levels >= 2: the coarse level
        if self.levels > 1:
            self._init_levels()
            return
        params = self.params or default_params(self.cost, self.penalties)
        self.extractor = None
        feature_dim = 0
        if self.cost in ("cnn", "fused"):
            from edge.infer import FeatureExtractor, SessionConfig

            model = _verified(self.model)
            self.extractor = FeatureExtractor(
                model, (H, W), self.tile_rows, SessionConfig(threads=self.threads)
            )
            feature_dim = self.extractor.feature_dim
        if self.segment:
            from edge.infer.segment import range_from_mask

            self._range_from_mask = range_from_mask
            self._range = (np.empty((H, W), np.int32), np.empty((H, W), np.int32))
        self._has_range = np.empty((H, W), bool)  # scratch: rows that need features
        cw, ch = params.census_window if self.cost != "cnn" else (1, 1)
        self.halo = max(cw // 2, ch // 2, self.extractor.halo if self.extractor else 0)
        if self.extractor is not None and self.segment and self.window:
            self.extractor.warm_up()
        self._rows = np.empty(H, bool)
        if self.median is not None:
            params = replace(params, median=self.median)
        self.matcher = StereoMatcher(
            (H, W),
            self.max_disp,
            self.min_disp,
            paths=self.paths,
            params=params,
            workspace_mb=workspace_for(self.workspace_mb, (H, W), self.max_disp - self.min_disp),
            n_workers=self.strips,
            feature_dim=feature_dim,
            feature_scale=FEATURE_SCALE,
            fused=(self.fused or FUSED_COST) if self.cost == "fused" else None,
        )

    def _init_levels(self) -> None:
        """levels >= 2 (after the segmenter and the window's feedback): the coarse level
        (features, matcher) and the fine matcher."""
        from edge.coarse import CoarseLevel

        H, W = self.shape
        if self.fine_cost == "fused" and self.cost != "fused":
            raise ValueError("fine_cost fused needs cost fused")
        self.extractor = None  # the coarse level owns its features
        params = self.params or default_params(self.cost, self.penalties)
        self.coarse = CoarseLevel(
            (H, W), 2 ** (self.levels - 1), self.max_disp, self.min_disp, self.cost,
            _verified(self.model) if self.cost != "census" else None, params,
            fused=self.fused or FUSED_COST, feature_scale=FEATURE_SCALE, paths=self.paths,
            threads=self.threads,
            workspace_mb=self.workspace_mb, strips=self.strips,
            fine_features=self.fine_cost == "fused",
        )  # fmt: skip
        # the fine level keeps the caller's checks and filters (fill, median) with the fine
        # cost's penalties; its census window is the only context it needs
        fine = default_params(self.fine_cost, self.penalties)
        fine = replace(
            fine, fill=params.fill, fill_max_run=params.fill_max_run,
            fill_median=params.fill_median,
            median=params.median if self.median is None else self.median,
        )  # fmt: skip
        # the window's context: the fine census's, and the coarse features' (s x theirs), so
        # the coarse features in the window's blocks equal the whole frame's on the target
        cw, ch = fine.census_window
        fx = self.coarse.extractor
        self.halo = max(cw // 2, ch // 2, self.coarse.s * (fx.halo if fx is not None else 4))
        self.matcher = _fine_matcher(self, fine)

    def feedback(self) -> tuple[int, int] | None:
        """The target band the next frame's window is planned over (None: the full range):
        the ``target_band`` of that frame's :class:`FrameHint`."""
        return self.band.band

    def reset_feedback(self) -> None:
        """Forget the frames before (a new run on a kept pipeline starts as a new one)."""
        self.band.reset()

    def _plan(self, mask: np.ndarray) -> Window | None:
        """The window of this frame's mask over the band the frames before measured, or
        None (an unsure mask: the whole frame at the full range; the band starts again)."""
        # a grown target (measured) is searched over the full range: its grown rim is the
        # background's, which the target's band would force onto the target's disparities
        band = self.band.full if self._grown is not None else self.band.current()
        win = plan_window(mask, band, halo=self.halo, margin=MARGIN_PX)
        if win is not None and self.extractor is not None:
            if self.extractor.tile_for(win.rows, win.cols) is None:
                win = None
        if win is None:
            self.band.reset()
        return win

    def _grow(self, mask: np.ndarray) -> np.ndarray:
        """Where the stereo searches for the target: ``mask``, or with ``target_grow`` the
        mask dilated (a square of side 2 k + 1, k = target_grow x its box's longer side)
        into the pipeline's own buffer."""
        if self._grown is None:
            return mask
        _, _, w, h = cv2.boundingRect(mask)
        k = round(self.target_grow * max(w, h))
        if k == 0:
            np.copyto(self._grown, mask)
            return self._grown
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * k + 1, 2 * k + 1))
        cv2.dilate(mask, kernel, dst=self._grown)
        return self._grown

    def check_hint(self, hint: FrameHint) -> None:
        """ValueError unless ``hint`` fits this pipeline (its band inside the range)."""
        band, (lo, hi) = hint.target_band, self.band.full
        if band is not None and not lo <= band[0] <= band[1] <= hi:
            raise ValueError(f"hint target_band {list(band)} is outside the range {lo}..{hi}")

    def process(
        self,
        left: np.ndarray,
        right: np.ndarray,
        disp_range: tuple[np.ndarray, np.ndarray] | None = None,
        hint: FrameHint | None = None,
    ) -> np.ndarray:
        """Rectified uint8 pair (grey or BGR) -> float32 (H, W), NaN invalid (the matcher's
        buffer, valid until the next call): :meth:`match`'s disparity."""
        return self.match(left, right, disp_range, hint).disparity

    def match(
        self,
        left: np.ndarray,
        right: np.ndarray,
        disp_range: tuple[np.ndarray, np.ndarray] | None = None,
        hint: FrameHint | None = None,
    ) -> Matched:
        """Rectified uint8 pair (grey or BGR) -> the frame's :class:`Matched`. ``hint``: the
        frame's recorded feedback (its ``target_band``, within ``min_disp .. max_disp - 1``),
        which replaces the pipeline's own before this frame; None: the frames before decide
        (:meth:`feedback`). ``disp_range``: each pixel's (lo, hi), instead of the mask's."""
        if hint is not None:
            self.check_hint(hint)
            self.band.band = hint.target_band
        if self.coarse is not None:
            return self._process_levels(left, right, disp_range)
        t = self.timings
        t0 = time.perf_counter()
        gl = self.matcher.as_grey(left, 0, "left")
        gr = self.matcher.as_grey(right, 1, "right")
        t1 = time.perf_counter()
        t.grey = t1 - t0
        win = None
        mask: np.ndarray | None = None  # the target's, when segmented this frame
        if self.segmenter is not None and disp_range is None:
            mask = self.last_mask = self.segmenter(gl)
            where = self._grow(mask)
            if self.window:
                win = self._plan(where)
                if win is not None:
                    disp_range = self._range_from_mask(where, win.d_lo, win.d_hi, out=self._range)
            else:
                lo, hi = self.target_disp or (self.min_disp, self.max_disp - 1)
                disp_range = self._range_from_mask(where, lo, hi, out=self._range)
        self.last_window = win
        t1b = time.perf_counter()
        t.segment = t1b - t1
        features = None
        if self.extractor is not None:
            if win is not None:
                features = self.extractor.crop(gl, gr, win.y0, win.y1, win.x0, win.x1)
            else:
                rows = None
                if disp_range is not None:  # only the rows where some pixel has a range
                    np.less_equal(disp_range[0], disp_range[1], out=self._has_range)
                    rows = np.any(self._has_range, axis=1, out=self._rows)
                features = self.extractor(gl, gr, rows)
        t2 = time.perf_counter()
        t.features = t2 - t1b
        disp = self.matcher.compute(gl, gr, disp_range=disp_range, features=features, window=win)
        if win is not None and self.last_mask is not None:
            self.band.update(disp, self.last_mask)
        t.match = time.perf_counter() - t2
        return Matched(disp, mask, win, t)

    def _process_levels(
        self,
        left: np.ndarray,
        right: np.ndarray,
        disp_range: tuple[np.ndarray, np.ndarray] | None,
    ) -> Matched:
        """levels >= 2: the target's mask and window as with one level (they decide where
        and over which band the fine level searches), the coarse level over the whole frame,
        then each full-size pixel in its range (``edge.coarse``)."""
        assert self.coarse is not None
        t = self.timings
        t0 = time.perf_counter()
        gl = self.matcher.as_grey(left, 0, "left")
        gr = self.matcher.as_grey(right, 1, "right")
        t1 = time.perf_counter()
        t.grey = t1 - t0
        win = None
        mask: np.ndarray | None = None  # the target's, when segmented this frame
        target = None
        band = self.band.full
        unsure = False
        if self.segmenter is not None and disp_range is None:
            mask = self.last_mask = self.segmenter(gl)
            target = self._grow(mask)
            if self.window:
                win = self._plan(target)
                if win is None:
                    target = None  # an unsure mask: the coarse level decides (below)
                    unsure = True
                else:
                    band = (win.d_lo, win.d_hi)
        t2 = time.perf_counter()
        t.segment = t2 - t1
        c = self.coarse
        cwin = c.window(win)  # the target's window at the coarse level (None: whole frame)
        c.features(gl, gr, cwin)
        t3 = time.perf_counter()
        t.features = t3 - t2
        c.match(cwin)
        if unsure:  # the nearest coherent surface of the whole coarse frame is the window;
            # none: the whole frame at the full range
            found = c.surface(self.halo + MARGIN_PX)
            if found is not None:
                target, (lo, hi) = found
                band = (max(lo, self.band.full[0]), min(hi, self.band.full[1]))
                # grown already; a "surface" filling the frame (a blank frame) is no target
                win = plan_window(target, band, halo=0, margin=0)
                if win is None:
                    target, band = None, self.band.full
        self.last_window = win
        t4 = time.perf_counter()
        t.coarse_match = t4 - t3
        if disp_range is None:
            disp_range = c.ranges(band, self.fine_radius, self.edge_radius, target)
        t5 = time.perf_counter()
        t.ranges = t5 - t4
        disp = _fine_compute(self, gl, gr, disp_range)
        if win is not None and self.last_mask is not None and not unsure:
            self.band.update(disp, self.last_mask)
        t6 = time.perf_counter()
        t.fine = t6 - t5
        t.match = t6 - t3
        return Matched(disp, mask, win, t)


def _fine_matcher(p: StereoPipeline, params: SGMParams) -> StereoMatcher:
    """The full-size level's matcher of pipeline ``p`` (levels >= 2) with ``params``: the
    ragged matcher (``edge.stereo.ragged``), its workspace sized by the range budget (W x
    ``range_mean_width`` per row, not W x D). The fused fine cost reads the coarse
    features at stride 2 (nearest; levels 2 only). Measured on the training scenes
    (bench/tune/coarse.py, 2:2:12 with mean width 32): census 15.19 % clean / 21.79 % with
    bubbles, fused at stride 2 17.42 / 22.38, fused with the features up-sampled
    bilinearly and normalised 17.27 / 22.39 (not kept): census is the fine cost."""
    D = p.max_disp - p.min_disp
    K = min(p.range_max_width or D, D)
    budget = RangeBudget(max_width=K, mean_width=min(p.range_mean_width, K))
    fused = p.fine_cost == "fused"
    if fused and p.levels != 2:
        raise ValueError(
            f"fine_cost fused reads the features at stride 2: levels 2, not {p.levels}"
        )
    assert p.coarse is not None
    fx = p.coarse.extractor
    return StereoMatcher(
        p.shape, p.max_disp, p.min_disp, paths=p.paths, params=params, ranges=budget,
        workspace_mb=workspace_for(p.workspace_mb, p.shape, budget.mean_width),
        n_workers=p.strips,
        feature_dim=fx.feature_dim if fused and fx is not None else 0,
        fused=(p.fused or FUSED_COST) if fused else None, feature_stride=2 if fused else 1,
    )  # fmt: skip


def _fine_compute(
    p: StereoPipeline,
    gl: np.ndarray,
    gr: np.ndarray,
    disp_range: tuple[np.ndarray, np.ndarray],
) -> np.ndarray:
    """The full-size disparity of pipeline ``p`` in the per-pixel ranges ``disp_range``
    (empty outside the target: the window needs no crop of its own): fitted to the range budget in
    place (the widest ranges of an over-full row narrowed about their centres), then the
    ragged match."""
    m = p.matcher
    assert m.ranges is not None and p.coarse is not None
    lo, hi = disp_range
    fit_ranges(lo, hi, m.ranges.max_width, m.ranges.row_capacity(p.shape[1]))
    feats = p.coarse.fine_features() if m.fused is not None else None
    return m.compute(gl, gr, disp_range=(lo, hi), features=feats)


__all__ = [
    "CENSUS_GUIDED",
    "CNN_GUIDED",
    "CNN_PARAMS",
    "COSTS",
    "DEFAULT_CNN",
    "DEFAULT_SEG",
    "FUSED_COST",
    "FUSED_GUIDED",
    "FUSED_PARAMS",
    "MEASURE_GROW",
    "FrameHint",
    "Matched",
    "StageTimes",
    "StereoPipeline",
    "default_params",
]
