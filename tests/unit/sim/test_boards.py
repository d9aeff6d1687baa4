"""edge.sim.boards and edge.sim.flatport_scene: boards and scenes through the flat port."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.formats.images import read_image
from edge.geometry.calibrate import Board, detect_board, detect_corners
from edge.geometry.refraction import FlatPort, FlatPortRig
from edge.sim.boards import (
    CharucoBoard,
    ChessBoard,
    render_board,
    rig_from_json,
    sample_poses,
    write_board_set,
)
from edge.sim.flatport_scene import (
    TARGET_PLACEMENTS,
    body_scene,
    plane_scene,
    render_pair,
    targets_scene,
    trace_image,
)

RIG = FlatPortRig.parallel(320, 240, port=FlatPort(0.03, 0.01))


def test_board_corners_land_where_the_port_model_projects_them(tmp_path) -> None:
    """Detected corners agree with the exact projection of the board's corners (< 0.3 px)."""
    doc = write_board_set(tmp_path, RIG, [0.5], poses=2, seed=3, ss=4)
    assert (tmp_path / "d0.50" / "left_001.png").is_file()
    on_disk = json.loads((tmp_path / "boards.json").read_text())
    assert on_disk["board"] == {"type": "chessboard", "inner_corners": [9, 6], "square_m": 0.03}
    rig = rig_from_json(on_disk["sim"]["rig"])
    assert rig == RIG
    brd = ChessBoard()
    for side, cam in (("left", RIG.left), ("right", RIG.right)):
        pose = doc["sim"]["poses"]["d0.50"][1]
        truth = cam.project(brd.object_points() @ np.array(pose["R"]).T + np.array(pose["t"]))
        img = read_image(tmp_path / "d0.50" / f"{side}_001.png", grey=True)
        found = detect_corners(img, Board(9, 6, 0.03))
        assert found is not None
        if np.linalg.norm(found[0] - truth[0]) > np.linalg.norm(found[-1] - truth[0]):
            found = found[::-1]
        assert np.abs(found - truth).max() < 0.3


def test_poses_in_view_at_their_distance() -> None:
    poses = sample_poses(RIG, ChessBoard(), 0.6, 5, seed=1)
    assert len(poses) == 5
    for R, t in poses:
        assert np.allclose(R @ R.T, np.eye(3))
        centre = R @ ChessBoard().centre_m + t
        assert centre[2] == pytest.approx(0.6)
    with pytest.raises(ValueError, match="cannot place"):
        sample_poses(RIG, ChessBoard(9, 6, 0.2), 0.5, 1)


def test_scene_points_are_exact_and_pairs_render() -> None:
    scene = plane_scene(0.6, tilt_deg=(0.0, 0.0))
    px = np.array([[160.0, 120.0], [10.0, 20.0]])
    o, d = RIG.left.backproject(px)
    pts = scene.points(o, d)
    assert np.allclose(pts[:, 2], 0.6)  # fronto-parallel plane at 0.6 m
    assert np.allclose(RIG.left.project(pts), px, atol=1e-6)
    left, right = render_pair(RIG, body_scene(0.6), ss=1, noise=0.0)
    assert left.shape == right.shape == (240, 320) and left.dtype == np.uint8
    # the body is textured (dots) and the background is dark
    assert left[100:140, 140:180].std() > 20 and left[:10, :10].max() < 40


def test_poses_are_tilted_and_cover_the_field() -> None:
    """Stratified poses: every one tilted >= 10 degrees, the projected boards reach all four
    image quadrants and well over half the frame (what conditions a one-distance calibration)."""
    brd = ChessBoard(7, 5, 0.02)
    poses = sample_poses(RIG, brd, 0.5, 9, seed=2)
    quadrants = set()
    lo, hi = np.array([np.inf, np.inf]), np.array([-np.inf, -np.inf])
    for R, t in poses:
        tilt = np.degrees(np.arccos(abs(R[2, 2])))
        assert tilt >= 10.0
        px = RIG.left.project(brd.object_points() @ R.T + t)
        lo, hi = np.minimum(lo, px.min(0)), np.maximum(hi, px.max(0))
        c = px.mean(0)
        quadrants.add((bool(c[0] > 160), bool(c[1] > 120)))
    assert len(quadrants) == 4
    assert (hi - lo > 0.55 * np.array([320, 240])).all()


def test_board_render_window_matches_full_trace() -> None:
    """render_board traces only the board's bounding box; outside it is background."""
    brd = ChessBoard()
    R, t = sample_poses(RIG, brd, 0.6, 2, seed=4)[1]
    fast = render_board(RIG.left, (320, 240), brd, R, t, ss=1)
    n = R[:, 2]

    def shade(o: np.ndarray, d: np.ndarray) -> np.ndarray:
        s = ((t - o) @ n) / (d @ n)
        x = o + s[:, None] * d - t
        val = brd.value(np.stack([x @ R[:, 0], x @ R[:, 1]], axis=1))
        return np.where(np.isfinite(val), val, 0.25)

    full = trace_image(RIG.left, (320, 240), shade, ss=1)
    assert np.abs(fast - full).max() < 1e-5
    assert (fast == np.float32(0.25)).mean() > 0.2  # the window skipped a real part


def test_targets_scene_places_bodies_across_the_field() -> None:
    scene = targets_scene(0.6, RIG)
    assert len(scene.surfaces) == len(TARGET_PLACEMENTS)
    fronts = [s.centre_m[2] - s.semi_axes_m[2] for s in scene.surfaces]
    assert np.allclose(fronts, 0.6)
    px = RIG.left.project(np.array([s.centre_m for s in scene.surfaces]))
    assert px[:, 0].min() < 100 and px[:, 0].max() > 220  # left and right of the image
    assert px[:, 1].min() < 80 and px[:, 1].max() > 160


def test_charuco_corners_are_identified_and_land_where_the_port_model_projects_them() -> None:
    """Each ChArUco corner the detector reports has the right id and sits < 0.3 px from the
    exact projection; a board partly outside the image still gives the corners it shows."""
    rig = FlatPortRig.parallel(640, 480, port=FlatPort(0.03, 0.01))
    brd = CharucoBoard(9, 6, 0.03, 0.022, "DICT_4X4_50")
    board = Board(9, 6, 0.03, "charuco", 0.022, "DICT_4X4_50")
    objp = brd.object_points().astype(np.float64)
    R, t = sample_poses(rig, brd, 0.55, 1, seed=2)[0]
    # moved right until a third of its corners leave the view
    for dx in np.arange(0.0, 0.4, 0.01):
        if (rig.left.project(objp @ R.T + t + [dx, 0, 0])[:, 0] > 639).mean() > 0.33:
            break
    for shift in (0.0, dx):
        tt = t + np.array([shift, 0.0, 0.0])
        img = np.clip(render_board(rig.left, (640, 480), brd, R, tt, ss=3) * 255, 0, 255)
        found = detect_board(np.rint(img).astype(np.uint8), board)
        assert found is not None
        ids, pts = found
        truth = rig.left.project(objp @ R.T + tt)
        inside = (truth[:, 0] > 0) & (truth[:, 0] < 639)
        assert np.abs(pts - truth[ids]).max() < 0.3
        if shift:
            assert not inside.all() and 20 <= ids.size < len(objp)
            assert inside[ids].all()
        else:
            assert ids.size == len(objp)


def test_charuco_board_validation() -> None:
    with pytest.raises(ValueError, match="marker"):
        CharucoBoard(9, 6, 0.03, 0.04)
    with pytest.raises(ValueError, match="marker side"):
        Board(9, 6, 0.03, "charuco", 0.0)
    with pytest.raises(ValueError, match="dictionary"):
        Board(9, 6, 0.03, "charuco", 0.02, "DICT_NOPE")
    with pytest.raises(ValueError, match="board type"):
        Board(9, 6, 0.03, "circles")
