"""edge.mesh.fuse: /tf poses by hand-computed cases (pure numpy, no mesh library)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edge.log.records import TransformRecord
from edge.log.tf import base_link_to_stereo_left, odom_to_base_link
from edge.mesh.fuse import TfBuffer, fuse_clouds, pose_from_transform, transform_points


def test_quarter_turn_about_z() -> None:
    h = math.sqrt(0.5)
    pose = pose_from_transform(TransformRecord("a", "b", (1.0, 2.0, 3.0), (0.0, 0.0, h, h)))
    out = transform_points(pose, np.float32([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(out, [[1.0, 3.0, 3.0]], atol=1e-6)  # x -> y, then + t


def test_camera_pose_chains_mount_and_vehicle() -> None:
    """A forward camera at the body origin: optical z = body x; a level vehicle facing north
    (NED identity) at 3 m depth: body x = ENU y. So optical (0, 0, 1) is (0, 1, -3) in odom,
    and optical y (down) is odom -z."""
    buf = TfBuffer()
    buf.add(base_link_to_stereo_left((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    buf.add(odom_to_base_link((1.0, 0.0, 0.0, 0.0), 3.0), 10)
    buf.add(odom_to_base_link((1.0, 0.0, 0.0, 0.0), 5.0), 20)
    p = transform_points(buf.camera_pose(15), np.float32([[0, 0, 1], [0, 1, 0]]))
    np.testing.assert_allclose(p, [[0, 1, -3], [0, 0, -4]], atol=1e-6)
    p5 = transform_points(buf.camera_pose(25), np.float32([[0, 0, 1]]))
    np.testing.assert_allclose(p5, [[0, 1, -5]], atol=1e-6)
    # before the first vehicle pose: the oldest one, not identity
    np.testing.assert_allclose(transform_points(buf.camera_pose(0), np.float32([[0, 0, 1]])),
                               [[0, 1, -3]], atol=1e-6)  # fmt: skip


def test_no_tf_is_the_camera_frame() -> None:
    np.testing.assert_array_equal(TfBuffer().camera_pose(5), np.eye(4))


def test_fuse_into_the_last_frame() -> None:
    a, b = np.eye(4), np.eye(4)
    b[:3, 3] = [0.0, 0.5, 0.0]  # the second camera 0.5 m further along y
    pts, cols = fuse_clouds([
        (a, np.float32([[0, 1, 0]]), np.uint8([[1, 2, 3]])),
        (b, np.float32([[0, 0, 0]]), np.uint8([[4, 5, 6]])),
    ])  # fmt: skip
    np.testing.assert_allclose(pts, [[0, 0.5, 0], [0, 0, 0]])
    assert cols is not None and cols.tolist() == [[1, 2, 3], [4, 5, 6]]
    _, none = fuse_clouds([(a, np.zeros((1, 3), np.float32), None), (b, pts, cols)])
    assert none is None
    with pytest.raises(ValueError, match="at least one"):
        fuse_clouds([])
    with pytest.raises(ValueError, match="zero quaternion"):
        pose_from_transform(TransformRecord("a", "b", rotation_xyzw=(0.0, 0.0, 0.0, 0.0)))
