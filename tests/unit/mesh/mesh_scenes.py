"""Clouds with a known surface for the edge.mesh tests: a sphere (and a plane behind it) of
edge.sim.flatport_scene, each pixel's exact point through the flat port, plus depth noise and
uniform outliers. A uniquely named module (not conftest) so the tests import it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edge.geometry.refraction import FlatPortRig
from edge.sim.flatport_scene import Ellipsoid, Scene, pixel_rays

CENTRE_M = np.array([0.03, -0.01, 0.66])  # the sphere's front at 0.56 m, its rim at 0.66 m
RADIUS_M = 0.10


@dataclass(frozen=True)
class SphereCloud:
    points: np.ndarray  # float32 (N, 3) camera frame, m
    colours: np.ndarray  # uint8 (N, 3)
    n_outliers: int

    @staticmethod
    def distance_m(v: np.ndarray) -> np.ndarray:
        """Exact distance (m) of points (N, 3) to the sphere's surface."""
        return np.abs(np.linalg.norm(np.asarray(v, np.float64) - CENTRE_M, axis=1) - RADIUS_M)


def sphere_cloud(
    size: tuple[int, int] = (640, 480), *, noise_m: float = 0.0005, outliers: float = 0.01,
    seed: int = 0, step: int = 1,
) -> SphereCloud:  # fmt: skip
    """Every ``step``-th pixel's exact sphere point seen by the left camera of a 10 cm rig,
    Gaussian noise of ``noise_m`` along the ray's depth (what stereo errs in) and a fraction
    ``outliers`` of points uniform in the cloud's box; colours: red to green with height."""
    w, h = size
    rig = FlatPortRig.parallel(w, h)
    scene = Scene((Ellipsoid(CENTRE_M, np.array([RADIUS_M] * 3)),))
    px = pixel_rays(rig.left, np.arange(0, h, step, dtype=np.float64), w, 1)
    px = px[:, ::step].reshape(-1, 2)
    o, d = rig.left.backproject(px)
    p = scene.points(o, d)
    p = p[np.isfinite(p).all(axis=1)]
    rng = np.random.default_rng(seed)
    p = p * (1.0 + rng.normal(0.0, noise_m, (len(p), 1)) / p[:, 2:3])
    n_out = round(outliers * len(p))
    p = np.vstack([p, rng.uniform(p.min(0), p.max(0), (n_out, 3))])
    t = (p[:, 1] - p[:, 1].min()) / np.ptp(p[:, 1])
    cols = np.stack([255 * (1 - t), 255 * t, np.full_like(t, 40)], axis=1)
    return SphereCloud(p.astype(np.float32), np.rint(cols).astype(np.uint8), n_out)
