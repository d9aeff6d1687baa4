"""Merging consecutive frames' clouds through a recording's /tf (pure numpy, no I/O).

Poses are float64 (4, 4) homogeneous transforms ``T_parent_child`` (a point in the child
frame, multiplied on the left, lands in the parent frame), metres. Quaternions are
(x, y, z, w), as :class:`edge.log.records.TransformRecord` stores them.

:class:`TfBuffer` keeps every transform seen with its stamp and answers "the pose of the left
camera in ``odom`` at time t" with the newest transform of each link at or before t (the
recorder writes the static mount and the vehicle's attitude and depth with every frame, see
:mod:`edge.log.tf`). A recording without ``odom -> base_link`` (no vehicle link) has only the
static mount: its frames then share one vehicle frame and fusing merges them as they are.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from edge.log.records import TransformRecord
from edge.log.schemas import LEFT_FRAME_ID
from edge.log.tf import BASE_FRAME_ID, ODOM_FRAME_ID

Pose = NDArray[np.float64]


def pose_from_transform(tf: TransformRecord) -> Pose:
    """(4, 4) ``T_parent_child`` of one transform (the quaternion is normalised first)."""
    x, y, z, w = (float(v) for v in tf.rotation_xyzw)
    n = float(np.sqrt(x * x + y * y + z * z + w * w))
    if not n > 0:
        raise ValueError(f"{tf.parent_frame_id}->{tf.child_frame_id}: zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    out = np.eye(4)
    out[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    out[:3, 3] = tf.translation_m
    return out


def transform_points(pose: Pose, points: NDArray[np.float32]) -> NDArray[np.float32]:
    """``points`` float32 (N, 3) in the child frame -> float32 (N, 3) in the parent frame."""
    p = np.asarray(points, np.float64)
    return (p @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)


class TfBuffer:
    """Transforms by (parent, child) link, each link's history sorted by stamp (ns)."""

    def __init__(self) -> None:
        self._links: dict[tuple[str, str], tuple[list[int], list[Pose]]] = {}

    def add(self, tf: TransformRecord, stamp_ns: int) -> None:
        stamps, poses = self._links.setdefault((tf.parent_frame_id, tf.child_frame_id), ([], []))
        i = bisect.bisect_right(stamps, stamp_ns)
        stamps.insert(i, stamp_ns)
        poses.insert(i, pose_from_transform(tf))

    def lookup(self, parent: str, child: str, stamp_ns: int) -> Pose | None:
        """The newest ``T_parent_child`` at or before ``stamp_ns`` (the oldest if all are
        later: a static transform written just after the first frame), or None."""
        link = self._links.get((parent, child))
        if link is None:
            return None
        stamps, poses = link
        i = bisect.bisect_right(stamps, stamp_ns) - 1
        return poses[max(i, 0)]

    def camera_pose(self, stamp_ns: int) -> Pose:
        """``T_odom_stereo_left`` at ``stamp_ns``; missing links count as identity (no mount
        recorded: the camera is the vehicle; no vehicle link: the vehicle did not move)."""
        mount = self.lookup(BASE_FRAME_ID, LEFT_FRAME_ID, stamp_ns)
        body = self.lookup(ODOM_FRAME_ID, BASE_FRAME_ID, stamp_ns)
        return (np.eye(4) if body is None else body) @ (np.eye(4) if mount is None else mount)


def fuse_clouds(
    clouds: Sequence[tuple[Pose, NDArray[np.float32], NDArray[np.uint8] | None]],
) -> tuple[NDArray[np.float32], NDArray[np.uint8] | None]:
    """Merge clouds given as (``T_odom_camera``, points (N, 3) float32, colours (N, 3) uint8 or
    None) into the LAST cloud's camera frame, so a fused mesh is in the same frame as a
    single frame's (the left camera's, what Foxglove shows it in) and the newest camera sits
    at the origin. Colours are None unless every cloud has them."""
    if not clouds:
        raise ValueError("fuse_clouds needs at least one cloud")
    ref_inv = np.linalg.inv(clouds[-1][0])
    pts = [transform_points(ref_inv @ pose, p) for pose, p, _ in clouds]
    cols = [c for _, _, c in clouds if c is not None]
    colours: NDArray[np.uint8] | None = None
    if len(cols) == len(clouds):
        colours = np.concatenate(cols)
    return np.concatenate(pts), colours


__all__ = ["Pose", "TfBuffer", "fuse_clouds", "pose_from_transform", "transform_points"]
