"""Per target over time: frames associated to targets, their lengths combined with a 95 % CI.

    tracker = TargetTracker(cfg.measure)
    tid = tracker.add(stamp_ns, m)            # the target id of one FrameMeasurement
    summaries = summarise(rows)               # rows: (target_id, FrameMeasurement)

Association (there is no identity tracker in the band: the pipeline's TargetBand follows
disparities, not targets): a measurement joins the live target whose last centroid is
nearest, if within ``max_jump_m``, its last length within a ratio of ``max_size_ratio``, and
it was seen at most ``max_gap_s`` before; else it starts a new target. A target is matched
once per frame (the nearest first).

Combination over the target's unflagged frames, as the published protocols average
replicate measurements: the inverse-variance weighted mean of the lengths (weights
1 / sigma_i^2, the per-frame sigmas), its standard error sqrt(1 / sum w) inflated by the
Birge ratio sqrt(chi^2 / (n - 1)) when the frames scatter more than their sigmas say (then
it is the t-interval of a weighted mean), and the 95 % interval mean +- t(0.975, n - 1) se
(one frame: +- 1.96 sigma). So the interval is never narrower than the per-frame
uncertainties allow, nor than the frames' own scatter.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from edge.core.config import MeasureConfig
from edge.measure.frame import FrameMeasurement

# t(0.975, df) for df = 1..30; beyond, the Cornish-Fisher expansion around z = 1.959964
_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
    2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
    2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip
_Z975 = 1.959964


def t975(df: int) -> float:
    """Student's t 97.5 % quantile for ``df`` >= 1 degrees of freedom (table to 30, then
    the expansion, within 1e-3)."""
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df * df)


@dataclass(slots=True)
class _Live:
    tid: int
    last_ns: int
    centroid: np.ndarray
    length_m: float


class TargetTracker:
    """Gives each measurement a target id (ints from 1), in time order (see the module)."""

    def __init__(self, cfg: MeasureConfig) -> None:
        self.cfg = cfg
        self._live: list[_Live] = []
        self._next = 1

    def add_frame(self, stamp_ns: int, found: Iterable[FrameMeasurement]) -> list[int]:
        """The target id of each of one frame's measurements (in their order)."""
        found = list(found)
        gap_ns = self.cfg.max_gap_s * 1e9
        self._live = [t for t in self._live if stamp_ns - t.last_ns <= gap_ns]
        pairs = []
        for i, m in enumerate(found):
            for j, t in enumerate(self._live):
                dist = float(np.linalg.norm(m.centroid_m - t.centroid))
                ratio = max(m.length_m, t.length_m) / max(min(m.length_m, t.length_m), 1e-9)
                if dist <= self.cfg.max_jump_m and ratio <= self.cfg.max_size_ratio:
                    pairs.append((dist, i, j))
        ids: list[int | None] = [None] * len(found)
        used: set[int] = set()
        for _, i, j in sorted(pairs):
            if ids[i] is None and j not in used:
                ids[i] = self._live[j].tid
                used.add(j)
        for i, m in enumerate(found):
            tid = ids[i]
            if tid is None:
                tid = self._next
                self._next += 1
                self._live.append(_Live(tid, stamp_ns, m.centroid_m, m.length_m))
            else:
                t = next(t for t in self._live if t.tid == tid)
                t.last_ns, t.centroid, t.length_m = stamp_ns, m.centroid_m, m.length_m
            ids[i] = tid
        return [int(t) for t in ids if t is not None]


@dataclass(frozen=True, slots=True)
class Estimate:
    """A combined value: ``value`` +- ``se`` (one sigma), 95 % interval [lo, hi]; NaN if none."""

    value: float
    se: float
    lo: float
    hi: float


def combine(values: Iterable[float], sigmas: Iterable[float]) -> Estimate:
    """Inverse-variance weighted mean with the Birge-inflated t-interval (module docstring)."""
    v = np.asarray(list(values), np.float64)
    s = np.asarray(list(sigmas), np.float64)
    if v.size == 0:
        nan = math.nan
        return Estimate(nan, nan, nan, nan)
    s = np.maximum(s, 1e-12)
    w = 1.0 / (s * s)
    mean = float(np.sum(w * v) / np.sum(w))
    se = math.sqrt(1.0 / float(np.sum(w)))
    if v.size == 1:
        k = _Z975
    else:
        chi2 = float(np.sum(w * (v - mean) ** 2))
        se *= max(1.0, math.sqrt(chi2 / (v.size - 1)))
        k = t975(v.size - 1)
    return Estimate(mean, se, mean - k * se, mean + k * se)


@dataclass(frozen=True, slots=True)
class TargetSummary:
    """One target over its frames: ``n_frames`` measured, ``n_used`` unflagged (combined);
    length and height as :class:`Estimate` (m), the median range (m); first / last stamp."""

    target_id: int
    n_frames: int
    n_used: int
    length: Estimate
    height: Estimate
    range_m: float
    first_ns: int
    last_ns: int


def summarise(rows: Iterable[tuple[int, int, FrameMeasurement]]) -> list[TargetSummary]:
    """rows (target_id, stamp_ns, measurement) -> one summary per target, by id."""
    by: dict[int, list[tuple[int, FrameMeasurement]]] = {}
    for tid, stamp, m in rows:
        by.setdefault(tid, []).append((stamp, m))
    out = []
    for tid in sorted(by):
        frames = by[tid]
        used = [m for _, m in frames if m.ok]
        stamps = [s for s, _ in frames]
        out.append(
            TargetSummary(
                target_id=tid,
                n_frames=len(frames),
                n_used=len(used),
                length=combine([m.length_m for m in used], [m.sigma_length_m for m in used]),
                height=combine([m.height_m for m in used], [m.sigma_height_m for m in used]),
                range_m=float(np.median([m.range_m for m in used])) if used else math.nan,
                first_ns=min(stamps),
                last_ns=max(stamps),
            )
        )
    return out


__all__ = ["Estimate", "TargetSummary", "TargetTracker", "combine", "summarise", "t975"]
