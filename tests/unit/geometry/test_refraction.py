"""edge.geometry.refraction: flat-port forward and backward projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edge.geometry.refraction import WATER_SALT, FlatPort, FlatPortCamera, FlatPortRig


def test_project_backproject_round_trip() -> None:
    rig = FlatPortRig.parallel(320, 240, port=FlatPort(0.05, 0.012))
    rng = np.random.default_rng(1)
    px = np.c_[rng.uniform(-20, 340, 500), rng.uniform(-20, 260, 500)]
    for cam in (rig.left, rig.right):
        o, d = cam.backproject(px)
        assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
        pts = o + rng.uniform(0.2, 3.0, (500, 1)) * d
        assert np.abs(cam.project(pts) - px).max() < 1e-6


def test_snell_at_each_face_hand_computed() -> None:
    """A 30 degree ray in air: directions in water follow n_air sin a = n_water sin w."""
    port = FlatPort(0.02, 0.01, n_glass=1.5, n_water=1.333)
    o, d = port.trace(np.array([math.tan(math.radians(30))]), np.array([0.0]))
    sin_w = math.sin(math.radians(30)) / 1.333
    assert d[0, 0] == pytest.approx(sin_w, abs=1e-12) and d[0, 1] == 0
    tan_g = 0.5 / 1.5 / math.sqrt(1 - (0.5 / 1.5) ** 2)
    assert o[0, 0] == pytest.approx(0.02 * math.tan(math.radians(30)) + 0.01 * tan_g, abs=1e-12)
    assert o[0, 2] == pytest.approx(0.03)


def test_paraxial_focal_is_scaled_by_water_index() -> None:
    """Near the axis a flat port multiplies the focal length by n_water (depth-independent
    to first order), so a point far away lands near f * n_water * X / Z."""
    cam = FlatPortCamera(400.0, 400.0, 0.0, 0.0, FlatPort(0.0, 0.0))
    x = cam.project(np.array([[0.001, 0.0, 10.0]]))
    assert x[0, 0] == pytest.approx(400.0 * 1.333 * 0.001 / 10.0, rel=1e-4)


def test_depth_dependence_grows_with_port_distance() -> None:
    """The same ray direction in water seen at two depths: the non-central offset, i.e.
    pixels differ from a central model, grows with the port distance."""

    def spread(d_m: float) -> float:
        cam = FlatPortCamera(400.0, 400.0, 0.0, 0.0, FlatPort(d_m, 0.01))
        # points on one line through the centre at 0.5 and 1.0 m project differently
        pts = np.array([[0.25, 0.0, 0.5], [0.5, 0.0, 1.0]])
        p = cam.project(pts)
        return abs(p[0, 0] - p[1, 0])

    assert spread(0.0) < spread(0.03) < spread(0.1)


def test_salt_preset_and_bad_ports() -> None:
    assert FlatPort.in_water("salt").n_water == WATER_SALT
    with pytest.raises(ValueError, match="water"):
        FlatPort.in_water("brine")
    with pytest.raises(ValueError, match="port_distance_m"):
        FlatPort(-0.01)
    with pytest.raises(ValueError, match="n_air"):
        FlatPort(n_air=1.5, n_water=1.33)


def test_project_rejects_points_not_in_water() -> None:
    cam = FlatPortRig.parallel(64, 48).left
    with pytest.raises(ValueError, match="beyond the port"):
        cam.project(np.array([[0.0, 0.0, 0.02]]))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        cam.project(np.zeros((3, 2)))
