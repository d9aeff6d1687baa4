"""Depth-dependent stereo calibration: one OpenCV stereo calibration per distance band.

Input folder (written by ``auv-edge sim boards``, or by hand from a real capture)::

    DIR/boards.json          {"board": {"type": "chessboard", "inner_corners": [cols, rows],
                                        "square_m": 0.03}, ...}   (other keys are ignored)
    DIR/d0.50/left_000.png   one folder per capture distance d<metres>; pairs left_NNN/right_NNN
    DIR/d0.50/right_000.png  (any image suffix of edge.formats.images)

Per band: the board is detected in both views of each pair (cv2.findChessboardCorners, then
cv2.cornerSubPix), each camera is calibrated alone (cv2.calibrateCamera, a first guess; by
default radial k1, k2 only, see DEFAULT_FLAGS), then both jointly (cv2.stereoCalibrate with
the intrinsic guess), and rectified (cv2.stereoRectify, zero disparity at infinity,
alpha = 0: only valid pixels). Bands' depth
ranges meet at the midpoints between capture distances (nearest-distance rule).

Failures raise CalibrationError (band named: too few detections, a band folder without pairs,
a left image without its right), ShapeMismatchError (image sizes differ) or FormatError
(boards.json).
"""

from __future__ import annotations

import itertools
import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.core.errors import CalibrationError, FormatError, InputError, ShapeMismatchError
from edge.formats.images import IMAGE_SUFFIXES, read_image
from edge.geometry.calibration import Band, CalibrationSet, band_edges

BOARDS_JSON = "boards.json"
MIN_PAIRS = 4
# The port is perpendicular to the optical axis, so refraction "distortion" is radially
# symmetric: no tangential terms. k3 is fixed (0): with boards that cannot reach the far
# image corners (a whole board must be seen by both cameras) a free k3 extrapolates wildly
# there. Measured on the flat-port bench (bench/calibration.py), these two roughly halve the
# 3-D error at a band's own distance against the full 5-coefficient model.
DEFAULT_FLAGS = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
_FOLDER = re.compile(r"^d(\d+(?:\.\d+)?)$")
_PAIR = re.compile(r"^(left|right)_(\d+)$")


@dataclass(frozen=True, slots=True)
class Board:
    """Chessboard: cols x rows inner corners, square side square_m (m)."""

    cols: int
    rows: int
    square_m: float

    def object_points(self) -> np.ndarray:
        """float32 (rows * cols, 3) inner corners (u, v, 0), metres, OpenCV's order."""
        u, v = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        pts = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1) * self.square_m
        return pts.astype(np.float32)

    def describe(self) -> str:
        """e.g. "chessboard 9x6 inner corners, 30.00 mm squares"."""
        mm = 1e3 * self.square_m
        return f"chessboard {self.cols}x{self.rows} inner corners, {mm:.2f} mm squares"


@dataclass(frozen=True, slots=True)
class BandInput:
    """A distance folder: its distance (m), name and (left, right) image paths."""

    distance_m: float
    name: str
    pairs: tuple[tuple[Path, Path], ...]


@dataclass(frozen=True, slots=True)
class BandResult:
    """What calibrating one band found, besides the :class:`Band` itself.

    corners_left: float32 (n_used, rows * cols, 2) detections in the left images (px);
    used: indices of the pairs used (board found in both views); rvecs, tvecs: float64
    (n_used, 3) board poses in the (calibrated) left camera frame; per_view_error_px: RMS
    reprojection error of each used pair (px).
    """

    name: str
    band: Band
    n_pairs: int
    used: tuple[int, ...]
    corners_left: np.ndarray
    rvecs: np.ndarray
    tvecs: np.ndarray
    per_view_error_px: np.ndarray


@dataclass(frozen=True, slots=True)
class CalibrationResult:
    """The calibration set and each band's details (for reports)."""

    calibration: CalibrationSet
    bands: tuple[BandResult, ...]
    board: Board


def read_board(root: Path) -> Board:
    """boards.json of ``root`` -> Board; FormatError naming the key when it is invalid."""
    path = root / BOARDS_JSON
    if not path.is_file():
        raise FormatError(
            str(path), "no such file (it describes the board: see edge.geometry.calibrate)"
        )
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(str(path), f"not valid JSON: {exc}") from exc
    b = doc.get("board") if isinstance(doc, dict) else None
    if not isinstance(b, dict):
        raise FormatError(
            str(path), "board: missing (an object with type, inner_corners, square_m)"
        )
    if b.get("type") != "chessboard":
        raise FormatError(str(path), f"board.type: {b.get('type')!r} is not supported (chessboard)")
    ic = b.get("inner_corners")
    if not (
        isinstance(ic, list) and len(ic) == 2 and all(isinstance(n, int) and n >= 3 for n in ic)
    ):
        raise FormatError(str(path), "board.inner_corners: expected [cols, rows], ints >= 3")
    sq = b.get("square_m")
    if isinstance(sq, bool) or not isinstance(sq, (int, float)) or not (0 < sq < 1):
        raise FormatError(str(path), "board.square_m: expected a square side in metres (0 < s < 1)")
    return Board(int(ic[0]), int(ic[1]), float(sq))


def scan_bands(root: Path) -> list[BandInput]:
    """The distance folders of ``root``, sorted by distance; CalibrationError if a folder has
    no pairs or a left image without its right one (or the reverse)."""
    if not root.is_dir():
        raise InputError(f"{root}: not a folder")
    found = []
    for sub in sorted(root.iterdir()):
        m = _FOLDER.match(sub.name)
        if not (sub.is_dir() and m):
            continue
        sides: dict[str, dict[int, Path]] = {"left": {}, "right": {}}
        for f in sub.iterdir():
            pm = _PAIR.match(f.stem)
            if pm and f.suffix.lower() in IMAGE_SUFFIXES:
                sides[pm.group(1)][int(pm.group(2))] = f
        left, right = sides["left"], sides["right"]
        if not left and not right:
            raise CalibrationError(
                f"band {sub.name}", f"no image pairs in {sub} (left_NNN / right_NNN)"
            )
        lonely = sorted(set(left) ^ set(right))
        if lonely:
            i = lonely[0]
            side = "right" if i in left else "left"
            raise CalibrationError(f"band {sub.name}", f"pair {i:03d} has no {side} image")
        pairs = tuple((left[i], right[i]) for i in sorted(left))
        found.append(BandInput(float(m.group(1)), sub.name, pairs))
    if not found:
        raise InputError(f"{root}: no distance folders (d0.50, d0.60, ...) found")
    found.sort(key=lambda b: b.distance_m)
    for a, b in itertools.pairwise(found):
        if math.isclose(a.distance_m, b.distance_m):
            raise CalibrationError(f"band {b.name}", f"same distance as {a.name}")
    return found


def detect_corners(img: np.ndarray, board: Board) -> np.ndarray | None:
    """uint8 grey (H, W) -> float32 (rows * cols, 2) sub-pixel inner corners, or None.

    cv2.findChessboardCorners, then cv2.cornerSubPix with a half window of 0.35 x the
    shortest corner spacing (3 .. 7 px)."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(img, (board.cols, board.rows), flags=flags)
    if not ok or corners is None:
        return None
    # refinement window: larger averages noise and aliasing, but it must stay well inside
    # the squares (larger windows jump to wrong edges on tilted boards): half size 0.35 x
    # the shortest corner spacing, 3 .. 7 px
    c = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.linalg.norm(np.diff(c, axis=1), axis=2).min()),
        float(np.linalg.norm(np.diff(c, axis=0), axis=2).min()),
    )
    half = int(np.clip(round(0.35 * spacing), 3, 7))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    corners = cv2.cornerSubPix(img, corners, (half, half), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(np.float32)


def _same_order(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Right corners in the left's order (findChessboardCorners may start from either end)."""
    dl = left[-1] - left[0]
    dr = right[-1] - right[0]
    return right[::-1].copy() if float(dl @ dr) < 0 else right


def calibrate_band(
    inp: BandInput,
    board: Board,
    depth_range: tuple[float, float],
    *,
    image_size: tuple[int, int] | None = None,
    min_pairs: int = MIN_PAIRS,
    flags: int = DEFAULT_FLAGS,
) -> tuple[BandResult, tuple[int, int]]:
    """Calibrate one band -> (BandResult, image size (W, H)).

    ``image_size``: the size every image must have (the first band's, for the later bands);
    ``flags``: cv2.CALIB_* flags of both calibrations (default :data:`DEFAULT_FLAGS`: radial
    k1, k2 only; pass 0 for OpenCV's full 5-coefficient model).
    """
    where = f"band {inp.name}"
    objp = board.object_points()
    obj: list[np.ndarray] = []
    cl: list[np.ndarray] = []
    cr: list[np.ndarray] = []
    used: list[int] = []
    size = image_size
    for i, (lp, rp) in enumerate(inp.pairs):
        left, right = read_image(lp, grey=True), read_image(rp, grey=True)
        if left.shape != right.shape:
            raise ShapeMismatchError(f"{lp} and {rp}", left.shape, right.shape)
        if size is None:
            size = (left.shape[1], left.shape[0])
        elif (left.shape[1], left.shape[0]) != size:
            raise ShapeMismatchError(
                f"{lp} (all images must have one size)", left.shape, (size[1], size[0])
            )
        a, b = detect_corners(left, board), detect_corners(right, board)
        if a is None or b is None:
            continue
        obj.append(objp)
        cl.append(a)
        cr.append(_same_order(a, b))
        used.append(i)
    assert size is not None  # at least one pair was read (scan_bands guarantees it)
    if len(used) < min_pairs:
        raise CalibrationError(
            where,
            f"the board ({board.describe()}) was found in both views of only {len(used)} of "
            f"{len(inp.pairs)} pairs (need >= {min_pairs})",
        )
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-10)
    try:
        _, k1, d1, _, _ = cv2.calibrateCamera(obj, cl, size, None, None, flags=flags, criteria=crit)
        _, k2, d2, _, _ = cv2.calibrateCamera(obj, cr, size, None, None, flags=flags, criteria=crit)
        err, k1, d1, k2, d2, R, T, _, _, rv, tv, per_view = cv2.stereoCalibrateExtended(
            obj, cl, cr, k1, d1, k2, d2, size, np.eye(3), np.zeros((3, 1)),
            flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=crit,
        )  # fmt: skip
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            k1, d1, k2, d2, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0
        )
    except cv2.error as exc:
        raise CalibrationError(where, f"OpenCV calibration failed: {exc}") from exc
    band = Band(
        distance_m=inp.distance_m,
        min_depth_m=depth_range[0],
        max_depth_m=depth_range[1],
        K1=k1, D1=d1.ravel(), K2=k2, D2=d2.ravel(), R=R, T=T.ravel(),
        R1=R1, R2=R2, P1=P1, P2=P2, Q=Q,
        reprojection_error_px=float(err),
        n_pairs=len(used),
    )  # fmt: skip
    res = BandResult(
        name=inp.name,
        band=band,
        n_pairs=len(inp.pairs),
        used=tuple(used),
        corners_left=np.stack(cl),
        rvecs=np.array([r.ravel() for r in rv], np.float64),
        tvecs=np.array([t.ravel() for t in tv], np.float64),
        per_view_error_px=np.sqrt(np.mean(np.square(per_view), axis=1)).ravel(),
    )
    return res, size


def calibrate_folder(
    root: str | Path,
    *,
    min_pairs: int = MIN_PAIRS,
    flags: int = DEFAULT_FLAGS,
    pooled: bool = False,
    progress: Callable[[str], None] | None = None,
) -> CalibrationResult:
    """Calibrate every distance folder of ``root`` (layout: module docstring).

    ``pooled=True`` instead pools all folders into one band covering all depths (the single,
    depth-independent calibration the depth-dependent one is compared with).
    """
    path = Path(root)
    board = read_board(path)
    inputs = scan_bands(path)
    if pooled:
        pairs = tuple(p for b in inputs for p in b.pairs)
        mid = float(np.median([b.distance_m for b in inputs]))
        inputs = [BandInput(mid, "pooled(" + "+".join(b.name for b in inputs) + ")", pairs)]
    edges = band_edges([b.distance_m for b in inputs])
    results: list[BandResult] = []
    size: tuple[int, int] | None = None
    for inp, rng in zip(inputs, edges, strict=True):
        res, size = calibrate_band(
            inp, board, rng, image_size=size, min_pairs=min_pairs, flags=flags
        )
        results.append(res)
        if progress:
            progress(
                f"{inp.name}: {len(res.used)}/{res.n_pairs} pairs, "
                f"reprojection error {res.band.reprojection_error_px:.3f} px"
            )
    assert size is not None
    cal = CalibrationSet(
        image_size=size, bands=tuple(r.band for r in results), board=board.describe()
    )
    return CalibrationResult(cal, tuple(results), board)
