"""Calibration sets: one central (pinhole + distortion) stereo calibration per distance band.

A :class:`CalibrationSet` holds bands sorted by distance; band i is valid for target depths
``min_depth_m <= z < max_depth_m`` (metres; the first band starts at 0, the last ends at
``inf``, neighbouring bands share their edge: the edges are the midpoints between the
calibration distances, i.e. "use the calibration of the nearest distance", as the paper does).

The file is TOML (read with ``tomllib``; written by :func:`write_calibration`, a small writer
for exactly this schema, so no dependency)::

    schema_version = 1
    image_width = 640
    image_height = 480
    board = "chessboard 9x6 inner corners, 30.00 mm squares"   # informational

    [[band]]
    distance_m = 0.5            # where the board was captured
    min_depth_m = 0.0
    max_depth_m = 0.55
    reprojection_error_px = 0.08  # RMS of cv2.stereoCalibrate over both views
    n_pairs = 8                 # stereo pairs used
    K1 = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # left intrinsics (px)
    D1 = [k1, k2, p1, p2, k3, ...]               # left distortion (OpenCV order)
    K2 = ...   D2 = ...                          # right
    R = [[...3x3...]]  T = [tx, ty, tz]          # right-from-left (m), cv2.stereoCalibrate
    R1 = ... R2 = ... (3x3)  P1 = ... P2 = ... (3x4)  Q = ... (4x4)   # cv2.stereoRectify

Matrices are float64 ndarrays in memory. Every reading error is a FormatError naming the
file and the key (``band[1].K1: expected a 3x3 array of numbers``).
"""

from __future__ import annotations

import itertools
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge.core.errors import FormatError
from firmware_interface.common.files import write_text_atomic

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SCHEMA_VERSION = 1
_MATRICES: dict[str, tuple[int, ...]] = {
    "K1": (3, 3),
    "K2": (3, 3),
    "R": (3, 3),
    "T": (3,),
    "R1": (3, 3),
    "R2": (3, 3),
    "P1": (3, 4),
    "P2": (3, 4),
    "Q": (4, 4),
}
_DIST_LENGTHS = (4, 5, 8, 12, 14)  # what OpenCV accepts


def _as_matrix(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape or not np.isfinite(arr).all():
        raise ValueError(f"{name}: expected a finite {'x'.join(map(str, shape))} array")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True)
class Band:
    """One distance band's stereo calibration (see the module docstring for the fields).

    Arrays are float64, read-only: K1, K2 (3, 3); D1, D2 (n,) with n in 4, 5, 8, 12, 14;
    R (3, 3); T (3,) metres; R1, R2 (3, 3); P1, P2 (3, 4); Q (4, 4). Raises ValueError on a
    wrong shape, a non-finite value or an empty depth range.
    """

    distance_m: float
    min_depth_m: float
    max_depth_m: float
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    reprojection_error_px: float
    n_pairs: int = 0

    def __post_init__(self) -> None:
        for name, shape in _MATRICES.items():
            object.__setattr__(self, name, _as_matrix(name, getattr(self, name), shape))
        for name in ("D1", "D2"):
            d = np.array(getattr(self, name), dtype=np.float64).ravel()
            if d.size not in _DIST_LENGTHS or not np.isfinite(d).all():
                raise ValueError(f"{name}: expected {_DIST_LENGTHS} finite coefficients")
            d.setflags(write=False)
            object.__setattr__(self, name, d)
        if not (0 <= self.min_depth_m < self.max_depth_m) or math.isnan(self.max_depth_m):
            raise ValueError(
                f"depth range [{self.min_depth_m}, {self.max_depth_m}) m is empty or negative"
            )
        if not (math.isfinite(self.distance_m) and self.distance_m > 0):
            raise ValueError(f"distance_m must be > 0, got {self.distance_m}")
        if not (math.isfinite(self.reprojection_error_px) and self.reprojection_error_px >= 0):
            raise ValueError(
                f"reprojection_error_px must be >= 0, got {self.reprojection_error_px}"
            )

    @property
    def baseline_m(self) -> float:
        """|T| (m)."""
        return float(np.linalg.norm(self.T))

    @property
    def rectified_focal_px(self) -> float:
        """Focal length of the rectified views (P1[0, 0], px)."""
        return float(self.P1[0, 0])

    def contains(self, depth_m: float) -> bool:
        """True when min_depth_m <= depth_m < max_depth_m."""
        return self.min_depth_m <= depth_m < self.max_depth_m


@dataclass(frozen=True, slots=True)
class CalibrationSet:
    """Bands sorted by distance, contiguous (band i's max == band i+1's min), one image size.

    image_size: (width, height) px of the raw images. Raises ValueError otherwise.
    """

    image_size: tuple[int, int]
    bands: tuple[Band, ...]
    board: str = ""
    schema_version: int = field(default=SCHEMA_VERSION)

    def __post_init__(self) -> None:
        w, h = self.image_size
        if not (w > 0 and h > 0):
            raise ValueError(f"image_size must be positive, got {self.image_size}")
        if not self.bands:
            raise ValueError("a calibration set needs at least one band")
        for i, (a, b) in enumerate(zip(self.bands, self.bands[1:], strict=False)):
            if not a.distance_m < b.distance_m:
                raise ValueError(f"band[{i + 1}]: bands must be sorted by distance_m")
            if a.max_depth_m != b.min_depth_m:
                raise ValueError(
                    f"band[{i + 1}]: min_depth_m {b.min_depth_m} != band[{i}] max_depth_m "
                    f"{a.max_depth_m} (bands must be contiguous)"
                )

    def band_for_depth(self, depth_m: float) -> int:
        """Index of the band whose range holds ``depth_m`` (clamped to the first / last)."""
        for i, b in enumerate(self.bands):
            if depth_m < b.max_depth_m:
                return i
        return len(self.bands) - 1


def band_edges(distances_m: Sequence[float]) -> list[tuple[float, float]]:
    """Sorted distinct calibration distances -> (min, max) depth of each band: midpoints
    between neighbours, 0 below the first, inf above the last (nearest-distance rule)."""
    d = [float(x) for x in distances_m]
    if not d or any(not (math.isfinite(x) and x > 0) for x in d):
        raise ValueError(f"distances must be positive and finite, got {d}")
    if any(b <= a for a, b in itertools.pairwise(d)):
        raise ValueError(f"distances must be strictly increasing, got {d}")
    mids = [round((a + b) / 2.0, 9) for a, b in itertools.pairwise(d)]  # 0.65, not 0.6499..
    lows = [0.0, *mids]
    highs = [*mids, math.inf]
    return list(zip(lows, highs, strict=True))


# ------------------------------------------------------------------ TOML writer (this schema)


def _fmt_float(v: float) -> str:
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if math.isnan(v):
        return "nan"
    text = repr(float(v))  # shortest text that round-trips exactly
    return text if ("." in text or "e" in text or "n" in text) else text + ".0"


def _fmt_array(arr: np.ndarray) -> str:
    if arr.ndim == 1:
        return "[" + ", ".join(_fmt_float(float(x)) for x in arr) + "]"
    return "[" + ", ".join(_fmt_array(row) for row in arr) + "]"


def _fmt_str(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{out}"'


def dumps_calibration(cal: CalibrationSet) -> str:
    """TOML text of ``cal`` (floats written with repr: reading back gives the same values)."""
    lines = [
        "# auv-edge calibration set: one stereo calibration per distance band",
        f"schema_version = {int(cal.schema_version)}",
        f"image_width = {int(cal.image_size[0])}",
        f"image_height = {int(cal.image_size[1])}",
        f"board = {_fmt_str(cal.board)}",
    ]
    for b in cal.bands:
        lines += [
            "",
            "[[band]]",
            f"distance_m = {_fmt_float(b.distance_m)}",
            f"min_depth_m = {_fmt_float(b.min_depth_m)}",
            f"max_depth_m = {_fmt_float(b.max_depth_m)}",
            f"reprojection_error_px = {_fmt_float(b.reprojection_error_px)}",
            f"n_pairs = {int(b.n_pairs)}",
        ]
        for name in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
            lines.append(f"{name} = {_fmt_array(getattr(b, name))}")
    return "\n".join(lines) + "\n"


def write_calibration(path: str | os.PathLike[str], cal: CalibrationSet) -> None:
    """Write ``cal`` to ``path`` as TOML, atomically (``firmware_interface.common.files``: the old
    file or the
    complete new one, also after a power cut)."""
    write_text_atomic(path, dumps_calibration(cal))


# ------------------------------------------------------------------ reading


def _need(table: dict[str, Any], key: str, where: str, kind: type | tuple[type, ...]) -> Any:
    if key not in table:
        raise ValueError(f"{where}{key}: missing")
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, kind):
        raise ValueError(f"{where}{key}: expected {getattr(kind, '__name__', 'a number')}")
    return v


def loads_calibration(text: str, source: str = "<string>") -> CalibrationSet:
    """Parse TOML text -> CalibrationSet; FormatError(source, "<key>: <reason>") if invalid."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(source, f"not valid TOML: {exc}") from exc
    try:
        version = _need(doc, "schema_version", "", int)
        if version != SCHEMA_VERSION:
            raise ValueError(
                f"schema_version: {version} is not supported (expected {SCHEMA_VERSION})"
            )
        w = _need(doc, "image_width", "", int)
        h = _need(doc, "image_height", "", int)
        board = doc.get("board", "")
        if not isinstance(board, str):
            raise ValueError("board: expected a string")
        raw = doc.get("band")
        if not isinstance(raw, list) or not raw:
            raise ValueError("band: missing (need at least one [[band]] table)")
        bands = []
        for i, t in enumerate(raw):
            where = f"band[{i}]."
            num = (int, float)
            kw: dict[str, Any] = {
                k: float(_need(t, k, where, num))
                for k in ("distance_m", "min_depth_m", "max_depth_m", "reprojection_error_px")
            }
            kw["n_pairs"] = (
                int(t.get("n_pairs", 0)) if not isinstance(t.get("n_pairs"), bool) else 0
            )
            for name in (*_MATRICES, "D1", "D2"):
                value = _need(t, name, where, list)
                try:
                    kw[name] = np.array(value, dtype=np.float64)
                except (ValueError, TypeError):
                    shape = _MATRICES.get(name)
                    what = "x".join(map(str, shape)) if shape else "1-D"
                    raise ValueError(f"{where}{name}: expected a {what} array of numbers") from None
            try:
                bands.append(Band(**kw))
            except ValueError as exc:
                raise ValueError(f"{where}{exc}") from None
        return CalibrationSet(image_size=(w, h), bands=tuple(bands), board=board)
    except ValueError as exc:
        raise FormatError(source, str(exc)) from None


def read_calibration(path: str | os.PathLike[str]) -> CalibrationSet:
    """Read a calibration TOML file; FormatError naming the file and key when invalid."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError(str(p), "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(str(p), f"cannot be read: {exc}") from exc
    return loads_calibration(text, str(p))
