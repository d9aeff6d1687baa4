"""StereoMatcher: census (or learned, or fused) cost + 8-path SGM in a workspace allocated once.

    m = StereoMatcher(shape=(480, 640), max_disp=128)        # allocates everything here
    disp = m.compute(left, right)                            # float32 (H, W), NaN invalid

``compute`` returns the matcher's own output buffer (overwritten by the next call; pass
``out=`` to keep results) and allocates nothing that grows with the image.

Memory budget. The aggregated cost S is int16 (rows, W, D), the one large buffer. The image
is cut into horizontal strips processed in parallel, one worker per core, each with its own
S of ``strip rows + 2 * overlap`` rows; ``workspace_mb`` bounds the sum over workers. The
overlap lets the vertical and diagonal paths settle before the rows that are kept, so the
strip seams are nearly invisible (tests bound the difference to the one-strip result).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from edge.core.config import StereoConfig
from edge.core.memory import commit
from edge.stereo.census import CENSUS_BLOCKS, census_transform
from edge.stereo.fused import Q_SCALE, FusedCost
from edge.stereo.postprocess import MedianFilter, fill_invalid, remove_speckles, to_grey_into
from edge.stereo.ragged import (
    RaggedSearch,
    feature_length,
    guide_length,
    n_vectors,
    ragged_strips,
    row_length,
    slot_length,
)
from edge.stereo.ranges import RangeBudget, ragged_offsets
from edge.stereo.sgm import (
    COST_CENSUS,
    COST_FEATURES,
    COST_FUSED,
    CostSource,
    Penalties,
    Search,
    Workspace,
    no_features,
    no_fusion,
    sgm_strips,
    uniform_table,
)
from edge.stereo.window import Window
from edge.stereo.wta import lr_check, match_check

_STEREO = StereoConfig()  # paths and workspace_mb default to the runtime's ([stereo])

PENALTY_RULES = ("uniform", "guided")


@dataclass(frozen=True, slots=True)
class SGMParams:
    """Matching parameters. Costs are census Hamming distances (0..63 for 9x7).

    The census defaults (p1 10, p2 100) date from the first commit (8193093), which kept no
    script for them (a ``bench/sweep_ours.py`` was cited here but never existed). They are
    checked on the training scenes by ``bench/tune/tune_cnn.py --cost census`` (BENCHMARKS.md,
    issue 15 "Tuning": 22.16 % mean bad-2.0 with ``fill``, uniform); OpenCV's settings come
    from ``bench/tune/sweep_opencv.py``.

    penalties: "uniform" (one P1; P2 from ``p2_gamma`` and the left image's step) or
    "guided" (MC-CNN's rule: P1 and P2 divided by q1 where the left or the right image steps
    by more than ``guide_thresh`` grey levels along the path, by q1 q2 where both do; P1 of
    the vertical paths divided by v; ``p2_gamma`` unused; the right image's step counts only
    for disparities inside a pixel's ``disp_range``). The threshold is in grey levels
    of the uint8 images, not of normalised ones (MC-CNN's 0.08 at a typical deviation of
    50-60 grey levels is 4-5).
    """

    p1: int = 10
    p2: int = 100
    p2_gamma: float = 8.0  # grey levels: P2 falls halfway to P1 at this step; 0 = constant P2
    penalties: str = "uniform"
    q1: float = 4.0
    q2: float = 2.0
    guide_thresh: int = 5  # grey levels
    v: float = 1.5
    uniqueness: int = 5  # percent; 0 disables the uniqueness test (confidence[0] < this / 100)
    max_match: float = 1.0  # invalid where the winner's own cost (confidence[1]) is above; 1 off
    subpixel: bool = True
    lr_max_diff: float = 1.0  # px; negative disables the left-right check
    speckle_size: int = 50  # px; 0 disables speckle removal
    speckle_range: float = 1.0  # px: neighbours closer than this join a speckle region
    median: int = 0  # k x k median of the valid disparities after the checks (3 or 5); 0 = off
    fill: bool = False  # fill invalid pixels from the background side of each row (dense output)
    fill_max_run: int = 0  # px: longer invalid runs stay invalid after the fill; 0 = fill all
    # k x k median of the filled map (3 or 5; 0 = off): MC-CNN's order, interpolation then
    # median, which smooths the fill's row streaks (issue 15: -0.2 .. -0.4 points bad-2 on
    # the training scenes for every cost, where a median before the fill gave half that)
    fill_median: int = 5
    census_window: tuple[int, int] = (9, 7)

    def __post_init__(self) -> None:
        if not 0 < self.p1 < self.p2 < 4000:
            raise ValueError(f"need 0 < p1 < p2 < 4000, got p1={self.p1}, p2={self.p2}")
        if self.p2_gamma < 0:
            raise ValueError(f"p2_gamma must be >= 0, got {self.p2_gamma}")
        if not 0 <= self.uniqueness < 100:
            raise ValueError(f"uniqueness must be in [0, 100), got {self.uniqueness}")
        if not 0 < self.max_match <= 1:
            raise ValueError(f"max_match must be in (0, 1], got {self.max_match}")
        if self.fill_max_run < 0:
            raise ValueError(f"fill_max_run must be >= 0 (0: no bound), got {self.fill_max_run}")
        if self.speckle_size < 0:
            raise ValueError(f"speckle_size must be >= 0, got {self.speckle_size}")
        if self.median not in (0, 3, 5):
            raise ValueError(f"median must be 0 (off), 3 or 5, got {self.median}")
        if self.fill_median not in (0, 3, 5):
            raise ValueError(f"fill_median must be 0 (off), 3 or 5, got {self.fill_median}")
        if self.penalties not in PENALTY_RULES:
            raise ValueError(f"penalties must be one of {PENALTY_RULES}, got {self.penalties!r}")
        if not (self.q1 >= 1 and self.q2 >= 1 and self.v >= 1):
            raise ValueError(f"need q1, q2, v >= 1, got {self.q1}, {self.q2}, {self.v}")
        if not 0 <= self.guide_thresh <= 255:
            raise ValueError(f"guide_thresh must be in 0..255, got {self.guide_thresh}")

    def p2_lut(self) -> np.ndarray:
        """int16 (256,): P2 for each absolute intensity step along a path."""
        step = np.arange(256, dtype=np.float64)
        if self.p2_gamma == 0:
            lut = np.full(256, float(self.p2))
        else:
            lut = self.p1 + (self.p2 - self.p1) * self.p2_gamma / (self.p2_gamma + step)
        return np.maximum(np.rint(lut), self.p1 + 1).astype(np.int16)

    def guided_table(self) -> np.ndarray:
        """int16 (2, 3, 2): [vertical path][steps above the threshold 0..2][P1, P2] of the
        guided rule, rounded, at least 1."""
        tab = np.empty((2, 3, 2), np.float64)
        for vert in (0, 1):
            for n, div in enumerate((1.0, self.q1, self.q1 * self.q2)):
                tab[vert, n, 0] = self.p1 / div / (self.v if vert else 1.0)
                tab[vert, n, 1] = self.p2 / div
        return np.maximum(np.rint(tab), 1).astype(np.int16)


# stereo.workspace_mb bounds a matcher of up to this many pixel-disparities (640 x 480 x 128,
# the rig's frame); a larger one gets it scaled by its own H x W x D (ragged: x the range
# budget's mean width), so a 1280x960 frame with 256 disparities runs with the default
WORKSPACE_REFERENCE = 640 * 480 * 128


def workspace_for(workspace_mb: float, shape: tuple[int, int], n_disp: int) -> float:
    """The budget (MB) of a matcher of ``shape`` (H, W) searching ``n_disp`` disparities
    per pixel (the full range, or a ragged level's mean width): ``workspace_mb`` up to
    ``WORKSPACE_REFERENCE`` pixel-disparities, proportionally more above."""
    return workspace_mb * max(1.0, shape[0] * shape[1] * n_disp / WORKSPACE_REFERENCE)


def plan_strips(
    height: int,
    row_bytes: int,
    n_workers: int,
    budget_bytes: int,
    overlap: int,
    tile_rows: int | None = None,
) -> tuple[np.ndarray, int, int]:
    """Cut ``height`` rows into strips -> (strips int64 (n, 4) of (r0, r1, o0, o1), rows per
    workspace, workers used).

    Rows o0..o1 of a strip are kept; r0..r1 adds up to ``overlap`` rows on each side. The
    number of strips is a multiple of the workers (balanced load), the smallest whose
    workspaces (``workers x rows x row_bytes``) fit the budget.
    """
    if height < 1 or n_workers < 1 or overlap < 0:
        raise ValueError("height and n_workers must be >= 1, overlap >= 0")
    m = 1
    while True:
        n = min(height, n_workers * m) if tile_rows is None else math.ceil(height / tile_rows)
        core = math.ceil(height / n)
        n = math.ceil(height / core)
        rows = min(height, core + (2 * overlap if n > 1 else 0))
        workers = min(n_workers, n)
        if tile_rows is not None or workers * rows * row_bytes <= budget_bytes:
            break
        if n >= height:
            need = workers * min(height, 1 + 2 * overlap) * row_bytes
            raise ValueError(
                f"workspace budget {budget_bytes / 2**20:.0f} MB is too small: "
                f"{need / 2**20:.0f} MB needed for one-row strips"
            )
        m += 1
    strips = np.empty((n, 4), np.int64)
    for i in range(n):
        o0 = i * core
        o1 = min(height, o0 + core)
        strips[i] = (max(0, o0 - overlap), min(height, o1 + overlap), o0, o1)
    rows = int((strips[:, 1] - strips[:, 0]).max())
    return strips, rows, workers


class StereoMatcher:
    """Census + SGM matcher for one image size and disparity range, in fixed memory.

    shape: (H, W) of the rectified pair; disparities ``min_disp .. max_disp - 1`` are searched
    (D = max_disp - min_disp values, OpenCV's numDisparities). paths: 8 or 4.
    workspace_mb bounds all of the matcher's buffers; n_workers defaults to Numba's thread count;
    tile_rows forces a strip height (tests). feature_dim > 0 prepares for learned costs:
    ``compute(..., features=(fl, fr))`` with float32 (feature_dim, H, W) unit vectors; the
    cost is round(feature_scale * (1 - cosine)), or with ``fused`` the census and the
    learned costs combined (``edge.stereo.fused``; feature_scale is then unused).

    ranges (``RangeBudget``): the ragged mode (``edge.stereo.ragged``, the fine level of
    coarse-to-fine): every ``compute`` gives per-pixel ranges and each pixel is searched in
    its own only; S, the costs and the path vectors are sized by the budget, not W x D.
    Features may then come at ``feature_stride`` 2: (feature_dim, ceil(H/2), ceil(W/2)),
    sampled nearest.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        max_disp: int,
        min_disp: int = 0,
        paths: int = _STEREO.paths,
        params: SGMParams | None = None,
        *,
        workspace_mb: float = _STEREO.workspace_mb,
        n_workers: int | None = None,
        overlap: int = 16,
        tile_rows: int | None = None,
        feature_dim: int = 0,
        feature_scale: float = 32.0,
        fused: FusedCost | None = None,
        ranges: RangeBudget | None = None,
        feature_stride: int = 1,
    ) -> None:
        H, W = (int(shape[0]), int(shape[1]))
        if H < 1 or W < 2:
            raise ValueError(f"shape must be (H >= 1, W >= 2), got {shape}")
        D = int(max_disp) - int(min_disp)
        if D < 1:
            raise ValueError(f"max_disp ({max_disp}) must exceed min_disp ({min_disp})")
        if D > W:
            raise ValueError(f"disparity range {D} exceeds the image width {W}")
        if paths not in (4, 8):
            raise ValueError(f"paths must be 4 or 8, got {paths}")
        if fused is not None and feature_dim < 1:
            raise ValueError("a fused cost needs feature_dim > 0")
        if feature_stride not in (1, 2) or (feature_stride != 1 and ranges is None):
            raise ValueError(
                f"feature_stride must be 1, or 2 with ranges (ragged mode), got {feature_stride}"
            )
        if ranges is not None and ranges.max_width > D:
            raise ValueError(f"ranges.max_width {ranges.max_width} exceeds the disparity range {D}")
        # --- ragged mode (``ranges``): a row of costs or sums is ``row`` flat entries, a
        # path vector a slot of ``vec_len``, the penalty and feature rows ``gl``, ``fw``;
        # else today's kernel: (W, D) and D + 2 ---
        self.ranges = ranges
        self.feature_stride = int(feature_stride)
        gl = W + D + abs(int(min_disp))
        fw = gl if feature_dim else 1
        if ranges is None:
            row: tuple[int, ...] = (W, D)
            n_vec, vec_len, t_row = 6 * (W + 2) + 2, D + 2, row
        else:
            row = (row_length(ranges.row_capacity(W)),)
            n_vec, vec_len, t_row = n_vectors(W), slot_length(ranges.max_width), row
            gl = guide_length(W, D, int(min_disp))
            fw = feature_length(W, D, int(min_disp)) if feature_dim else 1
        row_n = math.prod(row)
        self.shape = (H, W)
        self.min_disp = int(min_disp)
        self.max_disp = int(max_disp)
        self.n_disp = D
        self.paths = paths
        self.params = params or SGMParams()
        workers = n_workers or numba.get_num_threads()
        # the worker count the strips are planned for: the strip seams, and so the
        # disparities, depend on it (a replay elsewhere passes the recorded one)
        self.planned_workers = int(workers)
        # the budget covers every buffer: what is not S (per image and per worker) first
        per_image = H * W * (2 + 16 + 8 + 4 + 4 + 4 + 4 + 8)  # grey, census, range, disp x2,
        # labels, queue, confidence x2; and a window's grey, disparities and confidences
        # (the ragged mode has no window: the row offsets instead)
        per_image += H * W * (2 + 4 + 4 + 8) if ranges is None else H * (W + 1) * 4
        per_image += H * W * MedianFilter.BYTES_PER_PIXEL if self.params.median else 0
        per_worker = row_n + math.prod(t_row) * 2 + n_vec * (vec_len + 2) * 2 + W * 4
        per_worker += 17 * gl * 2  # guided penalty rows
        per_worker += max(int(feature_dim), 1) * (fw + W) * 4
        fixed = per_image + workers * per_worker
        budget = int(workspace_mb * 2**20) - fixed
        if budget <= 0:
            raise ValueError(
                f"workspace budget {workspace_mb:.0f} MB is too small: "
                f"{fixed / 2**20:.0f} MB are needed besides the aggregation buffers"
            )
        self.strips, rows, self.n_workers = plan_strips(
            H, row_n * 2, workers, budget, overlap, tile_rows
        )
        # keep each strip's costs for the backward pass when that needs no more strips
        # (saves one cost computation per row: ~10% with census, ~40% with CNN features)
        cached = plan_strips(H, row_n * 3, workers, budget, overlap, tile_rows)
        self.cost_cache = len(cached[0]) == len(self.strips)
        cw, ch = self.params.census_window
        self.fused = fused
        self._fuse_lut = fused.table() if fused is not None else no_fusion()
        self._cost_out = fused.max_cost if fused is not None else cw * ch
        self._p2lut = self.params.p2_lut()
        self._guided_table = self.params.guided_table()
        nw = self.n_workers
        # --- the workspace: everything compute() touches, allocated once ---
        self._S = np.empty((nw, rows, *row), np.int16)
        self._crow = np.empty((nw, *row), np.uint8)
        self._ccache = np.empty((nw, rows if self.cost_cache else 1, *row), np.uint8)
        self._T = np.empty((nw, 1, *t_row), np.int16)
        self._P = np.empty((nw, n_vec, vec_len), np.int16)
        self._Mv = np.empty((nw, n_vec), np.int16)
        self._off = np.zeros((H if ranges is not None else 1, W + 1), np.int32)
        self._rcost = np.empty((nw, W), np.int32)
        self._G = np.empty((nw, 17, gl), np.int16)
        self._grey = np.empty((2, H, W), np.uint8)
        self._census = np.empty((2, H, W), np.uint64)
        self._census_scratch = np.empty((CENSUS_BLOCKS, W), np.uint8)
        self._range = np.zeros((2, H, W), np.int32)
        self._disp = np.empty((H, W), np.float32)
        self._disp_r = np.empty((H, W), np.float32)
        self._conf = np.empty((2, H, W), np.float32)
        self._median = MedianFilter((H, W), self.params.median) if self.params.median else None
        fk = self.params.fill_median if self.params.fill else 0
        self._fill_median = MedianFilter((H, W), fk) if fk else None
        self._labels = np.empty((H, W), np.int32)
        self._queue = np.empty(H * W, np.int32)
        self._no_volume = np.zeros((1, 1, 1), np.uint8)
        self.feature_dim = int(feature_dim)
        self.feature_scale = float(feature_scale)
        nf = max(self.feature_dim, 1)
        self._frt = np.empty((nw, nf, fw), np.float32)
        self._flt = np.empty((nw, W if self.feature_dim else 1, nf), np.float32)
        self._no_features = no_features()
        self._uniform_table = uniform_table()
        self.overlap = int(overlap)
        # a window's own grey crops and outputs (the full-frame ones stay whole for the
        # caller); the rest of a window's views are packed into the buffers above
        wh, ww = (H, W) if ranges is None else (1, 1)  # the ragged mode has no window
        self._wgrey = np.empty((2, wh, ww), np.uint8)
        self._wstrips = np.empty_like(self.strips)
        self._wdisp = np.empty((wh, ww), np.float32)
        self._wdisp_r = np.empty((wh, ww), np.float32)
        self._wconf = np.empty((2, wh, ww), np.float32)
        self._full_views = _Views(
            Workspace(
                self._S, self._T, self._crow, self._ccache, self.cost_cache, self._P, self._Mv,
                self._rcost, self._flt, self._frt, self._G,
            ),
            self.strips, self.min_disp, self._grey, self._census, self._census_scratch,
            self._range[0], self._range[1], self._disp, self._disp_r, self._conf, self._labels,
            self._queue,
        )  # fmt: skip
        # every page written now: a window packs its views at the front of these buffers,
        # so untouched pages would be backed one new largest window at a time, and RSS
        # would creep for the whole run (edge.core.memory)
        commit(*self._buffers())

    def _buffers(self) -> tuple[np.ndarray, ...]:
        """The workspace's own buffers (the median filters hold theirs)."""
        return (
            self._S, self._T, self._crow, self._ccache, self._P, self._Mv, self._rcost, self._G,
            self._flt, self._frt, self._grey, self._census, self._census_scratch, self._range,
            self._disp, self._disp_r, self._conf, self._labels, self._queue, self._wgrey,
            self._wdisp, self._wdisp_r, self._wconf, self._off,
        )  # fmt: skip

    @property
    def workspace_bytes(self) -> int:
        """Bytes held by the matcher's buffers (all resident from construction)."""
        return sum(a.nbytes for a in self._buffers()) + sum(
            m.nbytes for m in (self._median, self._fill_median) if m is not None
        )

    def set_params(self, params: SGMParams, fused: FusedCost | None = None) -> None:
        """New penalties and checks (and fused-cost constants, for a fused matcher) on the
        same buffers (the tuning scripts); the census window and the median sizes stay."""

        def sizes(p: SGMParams) -> tuple[object, ...]:
            return p.census_window, p.median, p.fill_median if p.fill else 0

        if sizes(params) != sizes(self.params):
            raise ValueError("set_params cannot change census_window, median or fill_median")
        if fused is not None:
            if self.fused is None:
                raise ValueError("this matcher was built without a fused cost")
            self.fused = fused
            self._fuse_lut = fused.table()
            self._cost_out = fused.max_cost
        self.params = params
        self._p2lut = params.p2_lut()
        self._guided_table = params.guided_table()

    @property
    def confidence(self) -> np.ndarray:
        """float32 (2, H, W) of the last call: [0] the margin (s - b) / s of the aggregated
        costs (1 unique .. 0 ambiguous), [1] the winner's matching cost over the largest
        (0 perfect .. 1); ``edge.stereo.wta``. NaN where the disparity range was empty."""
        return self._conf

    @property
    def right_disparity(self) -> np.ndarray:
        """float32 (H, W): integer right-view disparities of the last call (NaN unknown)."""
        return self._disp_r

    def as_grey(self, img: np.ndarray, slot: int, name: str = "image") -> np.ndarray:
        """uint8 (H, W) grey of ``img`` (grey or BGR) in buffer ``slot`` (0 left, 1 right)."""
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8:
            raise ValueError(f"{name} image must be a uint8 ndarray")
        if (
            img.shape[:2] != self.shape
            or img.ndim not in (2, 3)
            or (img.ndim == 3 and img.shape[2] != 3)
        ):
            H, W = self.shape
            raise ValueError(f"{name} image must be ({H}, {W}) or ({H}, {W}, 3), got {img.shape}")
        g = self._grey[slot]
        if img.ndim == 3:
            to_grey_into(np.ascontiguousarray(img), g)
        else:
            np.copyto(g, img)
        return g

    def compute(
        self,
        left: np.ndarray,
        right: np.ndarray,
        disp_range: tuple[np.ndarray, np.ndarray] | None = None,
        out: np.ndarray | None = None,
        features: tuple[np.ndarray, np.ndarray] | None = None,
        window: Window | None = None,
    ) -> np.ndarray:
        """Rectified uint8 pair (grey or RGB) -> float32 (H, W) left disparity, NaN invalid.

        disp_range: optional (lo, hi) integer maps (H, W) of the allowed disparities per pixel
        (inclusive, absolute values); empty ranges (lo > hi) give NaN. Returns ``out`` if
        given, else the matcher's buffer, valid until the next call. features: learned
        (fl, fr) float32 (F, H, W) unit vectors replace the census cost, or join it with
        ``fused`` (the images still steer the penalties).

        window (``edge.stereo.window.Window``): every stage runs on rows y0..y1-1 and columns
        x0..x1-1 only, over disparities d_lo..d_hi, in views of the full-frame buffers (no
        allocation); features are then (F, rows, cols) of the window; outside it the output
        is NaN. The confidences and right disparities are NaN outside too.
        """
        gl = self.as_grey(left, 0, "left")
        gr = self.as_grey(right, 1, "right")
        if self.ranges is not None:
            disp = self._run_ragged(gl, gr, disp_range, features, window)
            if out is None:
                return disp
            np.copyto(out, disp)
            return out
        if disp_range is not None:
            for name, m in (("lo", disp_range[0]), ("hi", disp_range[1])):
                if np.shape(m) != self.shape:
                    raise ValueError(
                        f"disp_range {name} map must be {self.shape}, got {np.shape(m)}"
                    )
        if window is None:
            if disp_range is not None:
                np.copyto(self._range[0], disp_range[0], casting="unsafe")
                np.copyto(self._range[1], disp_range[1], casting="unsafe")
            v = self._full_views
            self._check_features(features, (self.feature_dim, *self.shape))
            disp = self._run(v, gl, gr, disp_range is not None, features)
        else:
            v = self._window_views(window)
            y0, y1, x0, x1 = window.y0, window.y1, window.x0, window.x1
            np.copyto(v.grey[0], gl[y0:y1, x0:x1])
            np.copyto(v.grey[1], gr[y0:y1, x0:x1])
            if disp_range is not None:
                np.copyto(v.lo, disp_range[0][y0:y1, x0:x1], casting="unsafe")
                np.copyto(v.hi, disp_range[1][y0:y1, x0:x1], casting="unsafe")
            self._check_features(features, (self.feature_dim, window.rows, window.cols))
            wd = self._run(v, v.grey[0], v.grey[1], disp_range is not None, features)
            for full, part in ((self._disp, wd), (self._disp_r, v.disp_r)):
                full.fill(np.nan)
                full[y0:y1, x0:x1] = part
            self._conf.fill(np.nan)
            self._conf[:, y0:y1, x0:x1] = v.conf
            disp = self._disp
        if out is None:
            return disp
        np.copyto(out, disp)
        return out

    def _check_features(
        self, features: tuple[np.ndarray, np.ndarray] | None, want: tuple[int, int, int]
    ) -> None:
        if features is None:
            if self.fused is not None:
                raise ValueError("this matcher's fused cost needs features")
            return
        for name, f in zip(("left", "right"), features, strict=True):
            if not self.feature_dim:
                raise ValueError("this matcher was built without feature_dim")
            if f.shape != want or f.dtype != np.float32 or not f.flags.c_contiguous:
                raise ValueError(f"{name} features must be C-contiguous float32 {want}")

    def _window_views(self, win: Window) -> _Views:
        """Packed (C-contiguous) views of the workspace for a window: same buffers, the
        window's shape; strips planned within the aggregation buffer's size."""
        H, W = self.shape
        h, w, D, d0 = win.rows, win.cols, win.n_disp, win.d_lo
        if not (0 <= win.y0 < win.y1 <= H and 0 <= win.x0 < win.x1 <= W and w >= 2):
            raise ValueError(f"window {tuple(win)} is not inside the frame {self.shape}")
        if d0 < self.min_disp or win.d_hi >= self.max_disp:
            raise ValueError(
                f"window disparities {d0}..{win.d_hi} outside {self.min_disp}..{self.max_disp - 1}"
            )
        strips, rows = self._clip_strips(win.y0, win.y1)
        nw = self.n_workers
        cache = nw * rows * w * D <= self._ccache.size
        nf = max(self.feature_dim, 1)
        fw = w + D + abs(d0)
        feat = self.feature_dim > 0
        return _Views(
            Workspace(
                _packed(self._S, (nw, rows, w, D)),
                _packed(self._T, (nw, 1, w, D)),
                _packed(self._crow, (nw, w, D)),
                _packed(self._ccache, (nw, rows if cache else 1, w, D)),
                cache,
                _packed(self._P, (nw, 6 * (w + 2) + 2, D + 2)),
                _packed(self._Mv, (nw, 6 * (w + 2) + 2)),
                _packed(self._rcost, (nw, w)),
                _packed(self._flt, (nw, w, nf)) if feat else self._flt[:nw],
                _packed(self._frt, (nw, nf, fw)) if feat else self._frt[:nw],
                _packed(self._G, (nw, 17, fw)),
            ),
            strips,
            d0,
            _packed(self._wgrey, (2, h, w)),
            _packed(self._census, (2, h, w)),
            _packed(self._census_scratch, (CENSUS_BLOCKS, w)),
            _packed(self._range[0], (h, w)),
            _packed(self._range[1], (h, w)),
            _packed(self._wdisp, (h, w)),
            _packed(self._wdisp_r, (h, w)),
            _packed(self._wconf, (2, h, w)),
            _packed(self._labels, (h, w)),
            self._queue[: h * w],
        )

    def _clip_strips(self, y0: int, y1: int) -> tuple[np.ndarray, int]:
        """The whole frame's strips clipped to rows y0..y1-1, in window rows, and the most
        rows one holds. The same seams as the whole frame: outside the window the range is
        empty and every path crosses at a constant cost, so a strip that starts above the
        window reaches it flat, exactly as the clipped strip starts (the windowed result
        equals the whole frame's; the window's own strips would move the seams)."""
        buf = self._wstrips
        n = 0
        for r0, r1, o0, o1 in self.strips:
            k0, k1 = max(o0, y0), min(o1, y1)
            if k0 < k1:
                buf[n] = (max(r0, y0) - y0, min(r1, y1) - y0, k0 - y0, k1 - y0)
                n += 1
        strips = buf[:n]
        return strips, int((strips[:, 1] - strips[:, 0]).max())

    def _run(
        self,
        v: _Views,
        gl: np.ndarray,
        gr: np.ndarray,
        use_range: bool,
        features: tuple[np.ndarray, np.ndarray] | None,
    ) -> np.ndarray:
        """Cost, SGM, checks and filters on one set of views -> the disparity view."""
        p = self.params
        src, pen = self._inputs(gl, gr, v.census, v.census_scratch, features)
        opt = Search(
            v.min_disp, self.paths == 8, p.uniqueness, p.subpixel, use_range, v.lo, v.hi,
            self._cost_out, False,
        )  # fmt: skip
        sgm_strips(src, pen, opt, v.ws, v.strips, v.disp, v.disp_r, v.conf)
        return self._checks(v)

    def _inputs(
        self,
        gl: np.ndarray,
        gr: np.ndarray,
        census: np.ndarray,
        scratch: np.ndarray,
        features: tuple[np.ndarray, np.ndarray] | None,
    ) -> tuple[CostSource, Penalties]:
        """The kernel's cost source and penalties for one pair (both kernels): the census
        rows computed into ``census`` (2, h, w) unless the cost is the features alone."""
        p = self.params
        mode = COST_CENSUS
        fl = fr = self._no_features
        cl, cr = census[0], census[1]
        if features is not None:
            fl, fr = features
            mode = COST_FEATURES if self.fused is None else COST_FUSED
        if mode != COST_FEATURES:
            census_transform(gl, p.census_window, cl, scratch)
            census_transform(gr, p.census_window, cr, scratch)
        scale = Q_SCALE if mode == COST_FUSED else self.feature_scale
        guided = p.penalties == "guided"
        src = CostSource(mode, cl, cr, self._no_volume, fl, fr, np.float32(scale), self._fuse_lut)
        pen = Penalties(
            gl, gr, np.int16(p.p1), self._p2lut, guided, np.int32(p.guide_thresh),
            self._guided_table if guided else self._uniform_table,
        )  # fmt: skip
        return src, pen

    def _checks(self, v: _Views) -> np.ndarray:
        """The checks and filters after the kernel, on one set of views -> the disparity."""
        p = self.params
        disp = v.disp
        if p.max_match < 1:
            match_check(disp, v.conf[1], np.float32(p.max_match))
        if p.lr_max_diff >= 0:
            lr_check(disp, v.disp_r, np.float32(p.lr_max_diff))
        if p.speckle_size > 0:
            remove_speckles(disp, p.speckle_size, np.float32(p.speckle_range), v.labels, v.queue)
        if self._median is not None:
            disp = self._median(disp)
        if p.fill:
            fill_invalid(disp, p.fill_max_run)
            if self._fill_median is not None:
                disp = self._fill_median(disp)
        return disp

    def _run_ragged(
        self,
        gl: np.ndarray,
        gr: np.ndarray,
        disp_range: tuple[np.ndarray, np.ndarray] | None,
        features: tuple[np.ndarray, np.ndarray] | None,
        window: Window | None,
    ) -> np.ndarray:
        """``_run`` of the ragged mode: ranges checked and laid out, cost, ragged SGM, the
        same checks and filters."""
        assert self.ranges is not None
        if window is not None:
            raise ValueError("a window is not used with ranges: give its outside empty ranges")
        if disp_range is None:
            raise ValueError("a matcher with ranges needs disp_range=(lo, hi) in every compute")
        H, W = self.shape
        lo, hi = self._range[0], self._range[1]
        maps = []
        for name, m in (("lo", disp_range[0]), ("hi", disp_range[1])):
            a = np.asarray(m)
            if a.shape != self.shape or a.dtype.kind not in "iu":
                raise ValueError(f"disp_range {name} must be an integer map {self.shape}, "
                                 f"got {a.dtype} {a.shape}")  # fmt: skip
            maps.append(a if a.dtype == np.int32 and a.flags.c_contiguous else None)
        if maps[0] is None or maps[1] is None:  # other integer types: through our buffers
            np.copyto(lo, disp_range[0], casting="unsafe")
            np.copyto(hi, disp_range[1], casting="unsafe")
            maps = [lo, hi]
        K = self.ranges.max_width
        cap = self.ranges.row_capacity(W)
        fault = ragged_offsets(maps[0], maps[1], self.min_disp, self.max_disp, K, cap, lo, hi,
                               self._off)  # fmt: skip
        if fault[0] == 1:
            raise ValueError(
                f"disp_range row {fault[1]}, column {fault[2]}: a range of {fault[3]} "
                f"disparities exceeds max_width {K} (fit_ranges narrows them)"
            )
        if fault[0] == 2:
            raise ValueError(
                f"disp_range row {fault[1]}: {fault[2]} disparities in total exceed the row "
                f"capacity {cap} ({W} x mean_width {self.ranges.mean_width}; fit_ranges)"
            )
        s = self.feature_stride
        self._check_features(features, (self.feature_dim, -(-H // s), -(-W // s)))
        p = self.params
        src, pen = self._inputs(gl, gr, self._census, self._census_scratch, features)
        opt = RaggedSearch(
            self.min_disp, self.paths == 8, p.uniqueness, p.subpixel, lo, self._off, K, s,
            self._cost_out, False,
        )  # fmt: skip
        v = self._full_views
        ragged_strips(src, pen, opt, v.ws, v.strips, v.disp, v.disp_r, v.conf)
        return self._checks(v)


class _Views(NamedTuple):
    """What one ``compute`` touches: the whole frame's buffers or packed views of them."""

    ws: Workspace
    strips: np.ndarray
    min_disp: int
    grey: np.ndarray
    census: np.ndarray
    census_scratch: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    disp: np.ndarray
    disp_r: np.ndarray
    conf: np.ndarray
    labels: np.ndarray
    queue: np.ndarray


def _packed(buf: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A C-contiguous view of the first prod(shape) elements of ``buf`` (C-contiguous)."""
    n = math.prod(shape)
    flat = buf.reshape(-1)
    if n > flat.size:
        raise ValueError(f"a {shape} view does not fit a buffer of {flat.size} elements")
    return flat[:n].reshape(shape)
