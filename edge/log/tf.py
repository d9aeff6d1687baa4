"""The /tf tree of a recording: ``odom -> base_link -> stereo_left -> stereo_right``.

Frames (REP-103 / REP-105, what Foxglove and ROS tools expect, z up):

* ``odom``: world-fixed, ENU (x east, y north, z up), origin at the surface above the start.
* ``base_link``: the vehicle body, FLU (x forward, y left, z up). ArduSub reports attitude
  as roll, pitch, yaw of its FRD body (forward, right, down) in NED; :func:`odom_to_base_link`
  turns that into FLU in ENU (as MAVROS does): the same physical pose, other axes.
* ``stereo_left``: the left camera's optical frame (x right, y down, z along the optical
  axis), the frame the points, images and calibration are in.
* ``stereo_right``: the right optical frame, ``baseline_m`` along stereo_left's x.

Pure functions of numbers: quaternions are (x, y, z, w) as foxglove.FrameTransform stores
them, translations in metres, angles in radians unless the name says ``_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from edge.log.records import TransformRecord
from edge.log.schemas import LEFT_FRAME_ID, RIGHT_FRAME_ID

ODOM_FRAME_ID = "odom"
BASE_FRAME_ID = "base_link"

Quat = tuple[float, float, float, float]  # x, y, z, w

_H = math.sqrt(0.5)
# NED -> ENU (swap x and y, negate z): a half turn about (1, 1, 0)/sqrt(2)
_ENU_FROM_NED: Quat = (_H, _H, 0.0, 0.0)
# FLU -> FRD (negate y and z): a half turn about x; its own inverse
_FRD_FROM_FLU: Quat = (1.0, 0.0, 0.0, 0.0)
# the optical frame in a forward-looking camera body (FLU): optical z = body x,
# optical x = -body y, optical y = -body z (REP-103's camera_optical_frame)
_BODY_FROM_OPTICAL: Quat = (-0.5, 0.5, -0.5, 0.5)


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a * b`` (apply ``b``, then ``a``)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> Quat:
    """Fixed-axis roll about x, then pitch about y, then yaw about z (R = Rz Ry Rx)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def base_link_to_stereo_left(
    mount_xyz_m: Sequence[float], mount_rpy_deg: Sequence[float]
) -> TransformRecord:
    """The camera mount (``[camera] mount_xyz_m``, ``mount_rpy_deg``, see
    :class:`edge.core.config.CameraConfig`): the left optical frame in base_link (FLU)."""
    r, p, y = (math.radians(v) for v in mount_rpy_deg)
    q = quat_mul(quat_from_rpy(r, p, y), _BODY_FROM_OPTICAL)
    x, yy, z = (float(v) for v in mount_xyz_m)
    return TransformRecord(BASE_FRAME_ID, LEFT_FRAME_ID, (x, yy, z), q)


def stereo_left_to_right(baseline_m: float) -> TransformRecord:
    """The right optical frame in the left one: ``baseline_m`` along x, no rotation."""
    return TransformRecord(LEFT_FRAME_ID, RIGHT_FRAME_ID, (float(baseline_m), 0.0, 0.0))


def odom_to_base_link(q_ned_frd_wxyz: Sequence[float], depth_m: float) -> TransformRecord:
    """The vehicle in odom from its attitude and depth.

    ``q_ned_frd_wxyz``: (w, x, y, z), the FRD body in NED (ArduSub's ATTITUDE as
    ``Pose.quaternion()`` gives it); ``depth_m``: metres below the surface (positive down).
    Horizontal position is unknown here and stays 0.
    """
    w, x, y, z = (float(v) for v in q_ned_frd_wxyz)
    q = quat_mul(quat_mul(_ENU_FROM_NED, (x, y, z, w)), _FRD_FROM_FLU)
    return TransformRecord(ODOM_FRAME_ID, BASE_FRAME_ID, (0.0, 0.0, -float(depth_m)), q)


__all__ = [
    "BASE_FRAME_ID",
    "ODOM_FRAME_ID",
    "base_link_to_stereo_left",
    "odom_to_base_link",
    "quat_from_rpy",
    "quat_mul",
    "stereo_left_to_right",
]
