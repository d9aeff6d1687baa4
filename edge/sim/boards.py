"""Chessboard and ChArUco calibration images rendered through the flat-port model (projector off).

:func:`write_board_set` writes the folder layout ``auv-edge calibrate`` reads::

    DIR/boards.json            board geometry (+ the simulated rig and exact board poses)
    DIR/d0.50/left_000.png     one folder per distance, named d<metres, 2 decimals>
    DIR/d0.50/right_000.png    pairs numbered left_NNN / right_NNN
    DIR/d0.60/...

``boards.json``::

    {"schema_version": 1,
     "board": {"type": "chessboard", "inner_corners": [cols, rows], "square_m": 0.03},
        (or {"type": "charuco", "squares": [cols + 1, rows + 1], "square_m": ...,
             "marker_m": ..., "dictionary": "DICT_5X5_100"})
     "sim": {"rig": {...FlatPortRig fields...},
             "poses": {"d0.50": [{"R": 3x3, "t": [x, y, z]}, ...], ...}}}

Only ``board`` is required by the calibrator (a real capture writes just that); ``sim`` holds
the truth: pose (R, t) maps board coordinates (u, v, 0) -- origin at the first inner corner,
u along the rows of corners, metres, OpenCV's object-point convention -- to the left camera:
X = R (u, v, 0) + t. The distance of a pose is the depth z of the board's centre.

Poses (:func:`sample_poses`): strongly tilted (0.6 .. 1 x 40 degrees about x and y) and
stratified over the field (corners, edges, centre), the whole board in both views.

Rendering: every pixel's ss x ss rays (default 4 x 4) are traced through the port onto the
board plane and the chessboard (black 0.1, white 0.9, one square of white margin) is
evaluated exactly (a ChArUco board: OpenCV's own drawing of it at 64 texels per square,
looked up nearest, so the squares' edges stay exact) -- only inside the board's bounding
box, the rest is background; rays that miss see dark water; 1 grey level of Gaussian noise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge.formats.images import write_image
from edge.geometry.calibrate import Board
from edge.geometry.refraction import FlatPort, FlatPortCamera, FlatPortRig
from edge.sim.flatport_scene import trace_image

BOARDS_JSON = "boards.json"
BOARDS_SCHEMA = 1


def distance_folder(distance_m: float) -> str:
    """Folder name of a distance: 0.5 -> "d0.50"."""
    return f"d{distance_m:.2f}"


@dataclass(frozen=True, slots=True)
class ChessBoard:
    """cols x rows inner corners, square side square_m (m)."""

    cols: int = 9
    rows: int = 6
    square_m: float = 0.03

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3 or self.cols == self.rows:
            raise ValueError(f"need >= 3 x 3 inner corners, cols != rows: {self.cols}x{self.rows}")
        if not self.square_m > 0:
            raise ValueError(f"square_m must be > 0, got {self.square_m}")

    def object_points(self) -> np.ndarray:
        """float32 (rows * cols, 3) inner corners (u, v, 0) in m, row-major (OpenCV order)."""
        u, v = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        pts = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1) * self.square_m
        return pts.astype(np.float32)

    @property
    def centre_m(self) -> np.ndarray:
        """Board centre (u, v, 0) in board coordinates (m)."""
        return np.array([(self.cols - 1) / 2, (self.rows - 1) / 2, 0.0]) * self.square_m

    def outline(self) -> np.ndarray:
        """float64 (4, 3) corners of the printed board incl. its margin (board coordinates)."""
        s = self.square_m
        u0, u1 = -2 * s, (self.cols + 1) * s
        v0, v1 = -2 * s, (self.rows + 1) * s
        return np.array([[u0, v0, 0], [u1, v0, 0], [u1, v1, 0], [u0, v1, 0]], np.float64)

    def value(self, uv: np.ndarray) -> np.ndarray:
        """Grey value (N,) of board points uv (N, 2): squares, white margin, NaN off the board."""
        s = self.square_m
        a = np.floor(uv[:, 0] / s)
        b = np.floor(uv[:, 1] / s)
        sq = (a >= -1) & (a <= self.cols - 1) & (b >= -1) & (b <= self.rows - 1)
        board = (uv[:, 0] >= -2 * s) & (uv[:, 0] <= (self.cols + 1) * s)
        board &= (uv[:, 1] >= -2 * s) & (uv[:, 1] <= (self.rows + 1) * s)
        black = sq & ((a + b) % 2 == 0)
        return np.where(board, np.where(black, 0.1, 0.9), np.nan)

    def spec(self) -> Board:
        """The calibrator's description of this board (edge.geometry.calibrate.Board)."""
        return Board(self.cols, self.rows, self.square_m)

    def describe(self) -> str:
        """One line, e.g. "chessboard 9x6 inner corners, 30.00 mm squares"."""
        return self.spec().describe()

    def to_json(self) -> dict[str, Any]:
        """The ``board`` entry of boards.json."""
        return {"type": "chessboard", "inner_corners": [self.cols, self.rows],
                "square_m": self.square_m}  # fmt: skip


_TEXELS = 64  # ChArUco texture: texels per square


@dataclass(frozen=True, slots=True)
class CharucoBoard(ChessBoard):
    """OpenCV's ChArUco board: (cols + 1) x (rows + 1) squares (cols x rows inner corners)
    with ArUco markers of side marker_m from ``dictionary`` in the white squares, one square
    of white margin. Same board coordinates as :class:`ChessBoard` (origin at the first
    inner corner), so corner id k sits at (k % cols, k // cols) x square_m."""

    marker_m: float = 0.022
    dictionary: str = "DICT_5X5_100"
    _texture: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ChessBoard.__post_init__(self)
        brd = self.spec().cv_board()  # validates marker_m and dictionary
        size = ((self.cols + 1) * _TEXELS, (self.rows + 1) * _TEXELS)
        tex = brd.generateImage(size, marginSize=0, borderBits=1)
        object.__setattr__(self, "_texture", np.where(tex > 127, 0.9, 0.1).astype(np.float32))

    def spec(self) -> Board:
        return Board(self.cols, self.rows, self.square_m, "charuco", self.marker_m, self.dictionary)

    def value(self, uv: np.ndarray) -> np.ndarray:
        s = self.square_m
        tx = np.floor((uv[:, 0] + s) / s * _TEXELS)
        ty = np.floor((uv[:, 1] + s) / s * _TEXELS)
        th, tw = self._texture.shape
        inside = (tx >= 0) & (tx < tw) & (ty >= 0) & (ty < th)
        board = (uv[:, 0] >= -2 * s) & (uv[:, 0] <= (self.cols + 1) * s)
        board &= (uv[:, 1] >= -2 * s) & (uv[:, 1] <= (self.rows + 1) * s)
        ix = np.clip(tx, 0, tw - 1).astype(np.intp)
        iy = np.clip(ty, 0, th - 1).astype(np.intp)
        val = np.where(inside, self._texture[iy, ix], 0.9)
        return np.where(board, val, np.nan)

    def to_json(self) -> dict[str, Any]:
        return {"type": "charuco", "squares": [self.cols + 1, self.rows + 1],
                "square_m": self.square_m, "marker_m": self.marker_m,
                "dictionary": self.dictionary}  # fmt: skip


def _rot(ax: float, ay: float, az: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = (
        math.cos(ax),
        math.sin(ax),
        math.cos(ay),
        math.sin(ay),
        math.cos(az),
        math.sin(az),
    )
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def sample_poses(
    rig: FlatPortRig,
    board: ChessBoard,
    distance_m: float,
    n: int,
    seed: int = 0,
    *,
    max_tilt_deg: float = 40.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (R (3, 3), t (3,)) whose centre is at depth ``distance_m`` and whose
    whole outline is inside both views. Deterministic (``seed``).

    Boards at one distance only constrain focal length, distance and distortion well when the
    poses are strongly tilted and reach the image corners, so the poses are stratified:
    pose i aims the board centre at cell i of a cycling 3 x 3 grid over the field of view
    (corners first, then edges, then the centre), tilted about x and y by 0.6 .. 1 x
    ``max_tilt_deg`` (roll up to 15 degrees). Off-centre boards turn their outer side away
    (it gets smaller, so the board reaches further out); the centre cell and every second
    round alternate the signs. When a board does not fit, it is pulled towards the centre
    in small steps, and its tilt reduced, until it does.
    """
    rng = np.random.default_rng(seed)
    cells = [(-1, -1), (1, 1), (1, -1), (-1, 1), (0, -1), (0, 1), (-1, 0), (1, 0), (0, 0)]
    # lateral half extent seen at this depth (in water ~ air angle / n_water)
    half = np.array([rig.width, rig.height]) / 2 / rig.left.fx / rig.left.port.n_water
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    for i in range(n):
        cell = np.array(cells[i % len(cells)], np.float64)
        rnd = i // len(cells)
        alt = np.array([1.0 if (rnd + i) % 2 == 0 else -1.0, 1.0 if rnd % 2 == 0 else -1.0])
        # about x: tilt (top away for cell y < 0); about y: pan (left away for cell x < 0)
        sign = np.where(cell != 0, np.array([cell[1], -cell[0]]), alt)
        mag = rng.uniform(0.6, 1.0, 2) * max_tilt_deg
        roll = rng.uniform(-15.0, 15.0)
        jitter = rng.uniform(-0.05, 0.05, 2)
        found = None
        for k in range(80):
            pull = max(0.0, 1.0 - 0.02 * k)  # towards the centre
            shrink = 1.0 if k < 20 else max(0.25, 1.0 - 0.02 * (k - 20))  # then less tilt
            ang = np.deg2rad([*(sign * mag * shrink), roll])
            R = _rot(*ang)
            frac = (cell + jitter) * pull
            centre = np.array([*(frac * half * distance_m + [rig.baseline_m / 2, 0]), distance_m])
            t = centre - R @ board.centre_m
            if _in_view(rig, board, R, t):
                found = (R, t)
                break
        if found is None:
            raise ValueError(
                f"cannot place {n} boards fully in view at {distance_m} m (board too large?)"
            )
        poses.append(found)
    return poses


def _in_view(rig: FlatPortRig, board: ChessBoard, R: np.ndarray, t: np.ndarray) -> bool:
    """True when the board's whole outline (incl. margin) is inside both views (2 px border)."""
    outline = board.outline() @ R.T + t
    for cam in (rig.left, rig.right):
        if (outline[:, 2] <= cam.port.outer_z_m + 0.01).any():
            return False
        px = cam.project(outline)
        inside = (px[:, 0] > 2) & (px[:, 0] < rig.width - 3)
        inside &= (px[:, 1] > 2) & (px[:, 1] < rig.height - 3)
        if not inside.all():
            return False
    return True


def render_board(
    camera: FlatPortCamera,
    size: tuple[int, int],
    board: ChessBoard,
    R: np.ndarray,
    t: np.ndarray,
    *,
    ss: int = 4,
    background: float = 0.25,
) -> np.ndarray:
    """float32 (H, W) in [0, 1]: the board at pose (R, t) seen by ``camera`` (size = (W, H))."""
    n = R[:, 2]

    def shade(o: np.ndarray, d: np.ndarray) -> np.ndarray:
        # component-wise: numpy's matmul is slow for (N, 3) @ (3,) with huge N
        ox, oy, oz = o[:, 0] - t[0], o[:, 1] - t[1], o[:, 2] - t[2]
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
        den = dx * n[0] + dy * n[1] + dz * n[2]
        s = -(ox * n[0] + oy * n[1] + oz * n[2]) / np.where(np.abs(den) > 1e-12, den, 1e-12)
        x, y, z = ox + s * dx, oy + s * dy, oz + s * dz
        u = x * R[0, 0] + y * R[1, 0] + z * R[2, 0]
        v = x * R[0, 1] + y * R[1, 1] + z * R[2, 1]
        val = board.value(np.stack([u, v], axis=1))
        return np.where((s > 0) & np.isfinite(val), val, background)

    # trace only the board's bounding box (its edges sampled densely: refraction bends them)
    ol = board.outline()
    edge_pts = np.concatenate(
        [ol[i] + np.linspace(0.0, 1.0, 33)[:, None] * (ol[(i + 1) % 4] - ol[i]) for i in range(4)]
    )
    world = edge_pts @ R.T + t
    if (world[:, 2] > camera.port.outer_z_m + camera.centre_m[2]).all():
        px = camera.project(world)
        lo, hi = np.floor(px.min(0)) - 3, np.ceil(px.max(0)) + 4
        win = (
            int(max(lo[0], 0)),
            int(max(lo[1], 0)),
            int(min(hi[0], size[0])),
            int(min(hi[1], size[1])),
        )
        return trace_image(camera, size, shade, ss=ss, window=win, fill=background)
    return trace_image(camera, size, shade, ss=ss)


def write_board_set(
    out_dir: str | Path,
    rig: FlatPortRig,
    distances_m: Sequence[float],
    *,
    board: ChessBoard | None = None,
    poses: int = 8,
    seed: int = 0,
    noise: float = 1.0,
    ss: int = 4,
) -> dict[str, Any]:
    """Render ``poses`` stereo pairs per distance into ``out_dir`` (layout: module docstring),
    ``ss`` x ``ss`` rays per pixel.

    Returns the boards.json document. The folder is created; existing files are overwritten.
    """
    brd = board or ChessBoard()
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    all_poses: dict[str, list[dict[str, Any]]] = {}
    size = (rig.width, rig.height)
    for k, dist in enumerate(distances_m):
        name = distance_folder(float(dist))
        folder = root / name
        folder.mkdir(exist_ok=True)
        plist = sample_poses(rig, brd, float(dist), poses, seed=seed * 1000 + k)
        all_poses[name] = []
        for i, (R, t) in enumerate(plist):
            for side, cam in (("left", rig.left), ("right", rig.right)):
                img = render_board(cam, size, brd, R, t, ss=ss) * 255.0
                img = img + rng.normal(0.0, noise, img.shape) if noise > 0 else img
                write_image(
                    folder / f"{side}_{i:03d}.png", np.clip(np.rint(img), 0, 255).astype(np.uint8)
                )
            all_poses[name].append({"R": R.tolist(), "t": t.tolist()})
    doc = {
        "schema_version": BOARDS_SCHEMA,
        "board": brd.to_json(),
        "sim": {"rig": rig_to_json(rig), "poses": all_poses},
    }
    (root / BOARDS_JSON).write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def rig_to_json(rig: FlatPortRig) -> dict[str, Any]:
    """JSON-able description of a rig (see :func:`rig_from_json`)."""
    return {
        "width": rig.width,
        "height": rig.height,
        "left": asdict(rig.left),
        "right": asdict(rig.right),
    }


def rig_from_json(doc: dict[str, Any]) -> FlatPortRig:
    """Inverse of :func:`rig_to_json`."""

    def cam(c: dict[str, Any]) -> FlatPortCamera:
        return FlatPortCamera(
            c["fx"], c["fy"], c["cx"], c["cy"], FlatPort(**c["port"]), tuple(c["centre_m"])
        )

    return FlatPortRig(cam(doc["left"]), cam(doc["right"]), int(doc["width"]), int(doc["height"]))
