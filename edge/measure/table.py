"""The measurement as CSV rows (for R or pandas): one per frame and target, one per target.

Columns are :data:`FRAME_COLUMNS` and :data:`TARGET_COLUMNS`; lengths in metres, angles in
degrees, times in seconds from the recording's start (and the frame's stamp in ns). An
empty ``flags`` is a frame that counts (``used`` 1); else its flags joined by ``;``.
"""

from __future__ import annotations

import math
from typing import Any

from edge.measure.frame import FrameMeasurement
from edge.measure.track import TargetSummary

FRAME_COLUMNS = (
    "time_s", "stamp_ns", "seq", "target_id", "length_m", "sigma_length_m", "height_m",
    "sigma_height_m", "range_m", "sigma_range_m", "azimuth_deg", "elevation_deg",
    "sigma_bearing_deg", "oblique_deg", "n_points", "n_end", "area_px", "flags", "used",
)  # fmt: skip
TARGET_COLUMNS = (
    "target_id", "n_frames", "n_used", "length_m", "length_se_m", "length_lo95_m",
    "length_hi95_m", "height_m", "height_se_m", "height_lo95_m", "height_hi95_m", "range_m",
    "first_s", "last_s",
)  # fmt: skip


def _f(x: float, digits: int = 5) -> str:
    return "" if math.isnan(x) else f"{x:.{digits}f}"


def frame_row(
    seq: int, stamp_ns: int, start_ns: int, target_id: int, m: FrameMeasurement
) -> dict[str, Any]:
    """One CSV row of :data:`FRAME_COLUMNS` (values as text)."""
    deg = math.degrees
    return {
        "time_s": f"{(stamp_ns - start_ns) / 1e9:.3f}",
        "stamp_ns": str(stamp_ns),
        "seq": str(seq),
        "target_id": str(target_id),
        "length_m": _f(m.length_m),
        "sigma_length_m": _f(m.sigma_length_m),
        "height_m": _f(m.height_m),
        "sigma_height_m": _f(m.sigma_height_m),
        "range_m": _f(m.range_m),
        "sigma_range_m": _f(m.sigma_range_m),
        "azimuth_deg": _f(deg(m.azimuth_rad), 3),
        "elevation_deg": _f(deg(m.elevation_rad), 3),
        "sigma_bearing_deg": _f(deg(m.sigma_bearing_rad), 3),
        "oblique_deg": _f(m.oblique_deg, 2),
        "n_points": str(m.n_points),
        "n_end": str(m.n_end),
        "area_px": str(m.area_px),
        "flags": ";".join(m.flags),
        "used": "1" if m.ok else "0",
    }


def target_row(s: TargetSummary, start_ns: int) -> dict[str, Any]:
    """One CSV row of :data:`TARGET_COLUMNS` (values as text; empty: no unflagged frame)."""
    return {
        "target_id": str(s.target_id),
        "n_frames": str(s.n_frames),
        "n_used": str(s.n_used),
        "length_m": _f(s.length.value),
        "length_se_m": _f(s.length.se),
        "length_lo95_m": _f(s.length.lo),
        "length_hi95_m": _f(s.length.hi),
        "height_m": _f(s.height.value),
        "height_se_m": _f(s.height.se),
        "height_lo95_m": _f(s.height.lo),
        "height_hi95_m": _f(s.height.hi),
        "range_m": _f(s.range_m, 3),
        "first_s": f"{(s.first_ns - start_ns) / 1e9:.3f}",
        "last_s": f"{(s.last_ns - start_ns) / 1e9:.3f}",
    }


__all__ = ["FRAME_COLUMNS", "TARGET_COLUMNS", "frame_row", "target_row"]
