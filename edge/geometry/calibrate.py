"""Depth-dependent stereo calibration: one OpenCV stereo calibration per distance band.

Input folder (written by ``auv-edge sim boards``, or by hand from a real capture)::

    DIR/boards.json          {"board": {"type": "chessboard", "inner_corners": [cols, rows],
                                        "square_m": 0.03}, ...}   (other keys are ignored)
                             or {"board": {"type": "charuco", "squares": [9, 7],
                                 "square_m": 0.03, "marker_m": 0.022,
                                 "dictionary": "DICT_5X5_100"}}  (OpenCV's ChArUco board)
    DIR/d0.50/left_000.png   one folder per capture distance d<metres>; pairs left_NNN/right_NNN
    DIR/d0.50/right_000.png  (any image suffix of edge.formats.images)

Per band: the board is detected in both views of each pair (chessboard:
cv2.findChessboardCorners, then cv2.cornerSubPix; ChArUco: cv2.aruco.CharucoDetector, which
identifies each corner, so a board partly hidden or cut off by the image border still gives
the corners both views see), each camera is calibrated alone (cv2.calibrateCamera, a first guess; by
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


BOARD_TYPES = ("chessboard", "charuco")
MIN_CHARUCO_CORNERS = 12  # corners both views must share for a ChArUco pair to count


@dataclass(frozen=True, slots=True)
class Board:
    """A calibration target with cols x rows inner corners, square side square_m (m).

    ``kind`` "chessboard", or "charuco": OpenCV's ChArUco board of (cols + 1) x (rows + 1)
    squares with ArUco markers of side ``marker_m`` from the predefined ``dictionary`` in its
    white squares (``cv2.aruco.CharucoBoard``; corner id k is inner corner (k % cols,
    k // cols)).
    """

    cols: int
    rows: int
    square_m: float
    kind: str = "chessboard"
    marker_m: float = 0.0
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.kind not in BOARD_TYPES:
            raise ValueError(f"board type {self.kind!r} is not one of {BOARD_TYPES}")
        if self.kind == "charuco":
            if not 0 < self.marker_m < self.square_m:
                raise ValueError(
                    f"marker side {self.marker_m} m must be in (0, square side {self.square_m})"
                )
            if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
                raise ValueError(f"{self.dictionary!r} is not an OpenCV ArUco dictionary")

    def object_points(self) -> np.ndarray:
        """float32 (rows * cols, 3) inner corners (u, v, 0), metres, OpenCV's order (the
        ChArUco corner ids' order too)."""
        u, v = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        pts = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1) * self.square_m
        return pts.astype(np.float32)

    def describe(self) -> str:
        """e.g. "chessboard 9x6 inner corners, 30.00 mm squares"."""
        mm = 1e3 * self.square_m
        if self.kind == "charuco":
            return (
                f"ChArUco {self.cols + 1}x{self.rows + 1} squares ({self.cols}x{self.rows} "
                f"inner corners), {mm:.2f} mm squares, {1e3 * self.marker_m:.2f} mm "
                f"{self.dictionary} markers"
            )
        return f"chessboard {self.cols}x{self.rows} inner corners, {mm:.2f} mm squares"

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV ChArUco board (charuco only)."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.cols + 1, self.rows + 1), self.square_m, self.marker_m, d
        )


@dataclass(frozen=True, slots=True)
class BandInput:
    """A distance folder: its distance (m), name and (left, right) image paths."""

    distance_m: float
    name: str
    pairs: tuple[tuple[Path, Path], ...]


@dataclass(frozen=True, slots=True)
class BandResult:
    """What calibrating one band found, besides the :class:`Band` itself.

    corners_left: float32 (n_used, rows * cols, 2) detections in the left images (px; NaN
    where a ChArUco corner was not seen in both views);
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
    kind = b.get("type")
    if kind not in BOARD_TYPES:
        raise FormatError(str(path), f"board.type: {kind!r} is not supported {BOARD_TYPES}")
    sq_any = b.get("square_m")
    bad_square = (
        isinstance(sq_any, bool) or not isinstance(sq_any, (int, float)) or not 0 < sq_any < 1
    )
    sq = float(sq_any) if isinstance(sq_any, (int, float)) and not bad_square else 0.0
    square_error = "board.square_m: expected a square side in metres (0 < s < 1)"
    if kind == "charuco":
        n = b.get("squares")
        if not (
            isinstance(n, list) and len(n) == 2 and all(isinstance(k, int) and k >= 4 for k in n)
        ):
            raise FormatError(str(path), "board.squares: expected [cols, rows] squares, ints >= 4")
        if bad_square:
            raise FormatError(str(path), square_error)
        mk = b.get("marker_m")
        if isinstance(mk, bool) or not isinstance(mk, (int, float)) or not (0 < mk < sq):
            raise FormatError(str(path), "board.marker_m: expected a marker side < square_m (m)")
        dictionary = b.get("dictionary", "DICT_5X5_100")
        try:
            return Board(n[0] - 1, n[1] - 1, sq, "charuco", float(mk), str(dictionary))
        except ValueError as exc:
            raise FormatError(str(path), f"board.dictionary: {exc}") from exc
    ic = b.get("inner_corners")
    if not (
        isinstance(ic, list) and len(ic) == 2 and all(isinstance(n, int) and n >= 3 for n in ic)
    ):
        raise FormatError(str(path), "board.inner_corners: expected [cols, rows], ints >= 3")
    if bad_square:
        raise FormatError(str(path), square_error)
    return Board(int(ic[0]), int(ic[1]), sq)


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


_DETECTORS: dict[Board, cv2.aruco.CharucoDetector] = {}


def detect_board(img: np.ndarray, board: Board) -> tuple[np.ndarray, np.ndarray] | None:
    """uint8 grey (H, W) -> (ids int64 (N,) ascending, float32 (N, 2) sub-pixel corners), or
    None. A chessboard gives all its corners or none (ids 0 .. N - 1, in the order
    findChessboardCorners found them); a ChArUco board the corners whose neighbouring markers
    were found (cv2.aruco.CharucoDetector: corners interpolated from the markers and refined
    to sub-pixel)."""
    if board.kind == "chessboard":
        pts = detect_corners(img, board)
        return None if pts is None else (np.arange(len(pts)), pts)
    det = _DETECTORS.get(board)
    if det is None:
        det = _DETECTORS[board] = cv2.aruco.CharucoDetector(board.cv_board())
    corners, ids, _, _ = det.detectBoard(img)
    if ids is None or len(ids) < 4:
        return None
    ids = ids.ravel().astype(np.int64)
    order = np.argsort(ids)
    # (cornerSubPix on top, with the chessboard's window rule, measured worse: 0.29 / 0.45 px
    # against 0.15 / 0.30 px reprojection error at 0.5 / 0.7 m, 640x480: the markers'
    # edges near each corner pull it)
    return ids[order], corners.reshape(-1, 2)[order].astype(np.float32)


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
    cids: list[np.ndarray] = []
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
        da, db = detect_board(left, board), detect_board(right, board)
        if da is None or db is None:
            continue
        if board.kind == "chessboard":
            ids, a, b = da[0], da[1], _same_order(da[1], db[1])
        else:  # the corners both views identified
            ids = np.intersect1d(da[0], db[0])
            if ids.size < MIN_CHARUCO_CORNERS:
                continue
            a = da[1][np.searchsorted(da[0], ids)]
            b = db[1][np.searchsorted(db[0], ids)]
        obj.append(objp[ids])
        cl.append(a)
        cr.append(b)
        cids.append(ids)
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
        corners_left=_by_id(cl, cids, len(objp)),
        rvecs=np.array([r.ravel() for r in rv], np.float64),
        tvecs=np.array([t.ravel() for t in tv], np.float64),
        per_view_error_px=np.sqrt(np.mean(np.square(per_view), axis=1)).ravel(),
    )
    return res, size


def _by_id(points: list[np.ndarray], ids: list[np.ndarray], n: int) -> np.ndarray:
    """float32 (views, n, 2): each view's points at their corner ids, NaN where not seen."""
    out = np.full((len(points), n, 2), np.nan, np.float32)
    for k, (p, i) in enumerate(zip(points, ids, strict=True)):
        out[k, i] = p
    return out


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
