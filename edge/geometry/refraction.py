"""Flat-port refraction: a pinhole camera in air behind a plane glass port, looking into water.

Geometry (camera frame: x right, y down, z along the optical axis, metres). The port is
perpendicular to the optical axis: its inner (air/glass) face is the plane z = d
(``port_distance_m``, from the camera's centre of projection), its outer (glass/water) face
z = d + t (``thickness_m``). A ray leaving the centre at angle theta_a to the axis keeps its
azimuth and bends at both faces by Snell's law, n_air sin(theta_a) = n_glass sin(theta_g) =
n_water sin(theta_w) = p (the ray's invariant). A point in water at radial distance r from
the axis and depth z > d + t is reached by the p solving

    f(p) = d tan(theta_a) + t tan(theta_g) + (z - d - t) tan(theta_w) - r = 0,
    tan(theta_i) = p / sqrt(n_i^2 - p^2),

which is increasing and convex on [0, n_air): :meth:`FlatPort.solve` runs a safeguarded
Newton iteration (bisection fallback inside a shrinking bracket), vectorised over points.

The rays do not meet in one point (no single viewpoint) -- that is why a central (pinhole
plus distortion) calibration is only right near the distance it was made at.

Stereo rig (:class:`FlatPortRig`): two identical cameras with parallel optical axes, the
right one ``baseline_m`` along +x, each behind its own flat port at the same distance. For
this parallel rig that is exactly the same as one shared port across both cameras (the port
is the same plane in both camera frames), so the model covers both housings. Rig frame =
the left camera's frame. The cameras are ideal pinholes in air (no lens distortion): all
"distortion" a calibration finds is refraction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

WATER_FRESH = 1.333  # fresh water, ~20 C, 589 nm
WATER_SALT = 1.339  # sea water, 35 PSU, ~20 C
GLASS_ACRYLIC = 1.49
GLASS_BK7 = 1.517
WATER_PRESETS: dict[str, float] = {"fresh": WATER_FRESH, "salt": WATER_SALT}

_NEWTON_ITERS = 60
_TOL_M = 1e-13


@dataclass(frozen=True, slots=True)
class FlatPort:
    """A plane port perpendicular to the optical axis.

    port_distance_m: camera centre to the inner glass face (m, >= 0); thickness_m: glass
    thickness (m, >= 0); n_air, n_glass, n_water: refractive indices (>= 1, n_air the
    smallest, so no total internal reflection on the way out).
    """

    port_distance_m: float = 0.03
    thickness_m: float = 0.01
    n_air: float = 1.0
    n_glass: float = GLASS_ACRYLIC
    n_water: float = WATER_FRESH

    def __post_init__(self) -> None:
        if not (math.isfinite(self.port_distance_m) and self.port_distance_m >= 0):
            raise ValueError(f"port_distance_m must be >= 0, got {self.port_distance_m}")
        if not (math.isfinite(self.thickness_m) and self.thickness_m >= 0):
            raise ValueError(f"thickness_m must be >= 0, got {self.thickness_m}")
        n = (self.n_air, self.n_glass, self.n_water)
        if not all(math.isfinite(v) and v >= 1.0 for v in n):
            raise ValueError(f"refractive indices must be finite and >= 1, got {n}")
        if self.n_air > min(self.n_glass, self.n_water):
            raise ValueError(f"n_air ({self.n_air}) must not exceed n_glass or n_water")

    @classmethod
    def in_water(cls, water: str = "fresh", **kw: float) -> FlatPort:
        """A port in ``water`` = "fresh" or "salt" (sets n_water); other fields by keyword."""
        if water not in WATER_PRESETS:
            raise ValueError(f"water must be one of {sorted(WATER_PRESETS)}, got {water!r}")
        return cls(n_water=WATER_PRESETS[water], **kw)

    @property
    def outer_z_m(self) -> float:
        """z of the glass/water face in the camera frame (m)."""
        return self.port_distance_m + self.thickness_m

    def trace(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised air ray (xn, yn, 1) from the centre -> (origins, directions) in water.

        xn, yn: float arrays of one shape S (x/z, y/z of the ray in air). Returns float64
        (*S, 3) points on the outer face and unit directions in water (camera frame).
        """
        xn = np.asarray(xn, np.float64)
        yn = np.asarray(yn, np.float64)
        rho = np.hypot(xn, yn)  # tan(theta_a)
        p = self.n_air * rho / np.sqrt(1.0 + rho * rho)
        tan_g = p / np.sqrt(self.n_glass**2 - p * p)
        sin_w = p / self.n_water
        cos_w = np.sqrt(1.0 - sin_w * sin_w)
        safe = np.where(rho > 0, rho, 1.0)
        ux, uy = np.where(rho > 0, xn / safe, 0.0), np.where(rho > 0, yn / safe, 0.0)
        r_out = self.port_distance_m * rho + self.thickness_m * tan_g
        origins = np.stack([r_out * ux, r_out * uy, np.full_like(rho, self.outer_z_m)], axis=-1)
        dirs = np.stack([sin_w * ux, sin_w * uy, cos_w], axis=-1)
        return origins, dirs

    def solve(self, points_cam: np.ndarray) -> np.ndarray:
        """Points in water (N, 3) camera frame (m, z > d + t) -> normalised air rays (N, 2).

        Returns float64 (N, 2) = (x/z, y/z) of the ray leaving the centre that reaches each
        point after both refractions. Raises ValueError for points not beyond the port.
        """
        pts = np.asarray(points_cam, np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError("points must be finite")
        z = pts[:, 2]
        if (z <= self.outer_z_m).any():
            raise ValueError(f"points must lie in water, beyond the port (z > {self.outer_z_m} m)")
        r = np.hypot(pts[:, 0], pts[:, 1])
        lengths = (self.port_distance_m, self.thickness_m)
        lw = z - self.outer_z_m
        na2, ng2, nw2 = self.n_air**2, self.n_glass**2, self.n_water**2
        lo = np.zeros_like(r)
        hi = np.full_like(r, self.n_air * (1.0 - 1e-15))
        # start from the straight line in water (close when the water path dominates)
        p = np.minimum(self.n_water * r / np.hypot(r, z), hi * (1 - 1e-9))
        for _ in range(_NEWTON_ITERS):
            qa, qg, qw = na2 - p * p, ng2 - p * p, nw2 - p * p
            f = lengths[0] * p / np.sqrt(qa) + lengths[1] * p / np.sqrt(qg)
            f = f + lw * p / np.sqrt(qw) - r
            df = lengths[0] * na2 / qa**1.5 + lengths[1] * ng2 / qg**1.5 + lw * nw2 / qw**1.5
            lo = np.where(f < 0, p, lo)
            hi = np.where(f > 0, p, hi)
            step = p - f / df
            bad = ~((step > lo) & (step < hi))
            p_new = np.where(bad, 0.5 * (lo + hi), step)
            if np.abs(f).max(initial=0.0) < _TOL_M:
                break
            p = p_new
        tan_a = p / np.sqrt(na2 - p * p)
        safe = np.where(r > 0, r, 1.0)
        scale = np.where(r > 0, tan_a / safe, 0.0)
        return np.stack([pts[:, 0] * scale, pts[:, 1] * scale], axis=1)


@dataclass(frozen=True, slots=True)
class FlatPortCamera:
    """A pinhole camera (fx, fy, cx, cy in px; no lens distortion) behind a :class:`FlatPort`,
    with its centre at ``centre_m`` in the rig frame and axes parallel to the rig's."""

    fx: float
    fy: float
    cx: float
    cy: float
    port: FlatPort = field(default_factory=FlatPort)
    centre_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be > 0, got {self.fx}, {self.fy}")

    def project(self, points_water: np.ndarray) -> np.ndarray:
        """Points in water (N, 3), rig frame (m) -> float64 pixels (N, 2) (x right, y down)."""
        pts = np.asarray(points_water, np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {pts.shape}")
        xy = self.port.solve(pts - np.asarray(self.centre_m, np.float64))
        return np.stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy], axis=1)

    def backproject(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) -> (origins, directions) float64 (..., 3) of the rays in water, rig
        frame: origins on the port's outer face, unit directions."""
        px = np.asarray(pixels, np.float64)
        if px.shape[-1] != 2:
            raise ValueError(f"pixels must be (..., 2), got {px.shape}")
        xn = (px[..., 0] - self.cx) / self.fx
        yn = (px[..., 1] - self.cy) / self.fy
        origins, dirs = self.port.trace(xn, yn)
        return origins + np.asarray(self.centre_m, np.float64), dirs


@dataclass(frozen=True, slots=True)
class FlatPortRig:
    """Two :class:`FlatPortCamera` of one image size (width, height in px); rig frame = left."""

    left: FlatPortCamera
    right: FlatPortCamera
    width: int
    height: int

    @classmethod
    def parallel(
        cls,
        width: int,
        height: int,
        *,
        focal_px: float | None = None,
        baseline_m: float = 0.1,
        port: FlatPort | None = None,
    ) -> FlatPortRig:
        """Parallel rig, principal points at the image centre, right camera at +baseline_m x.

        focal_px defaults to 0.625 * width (77 degrees horizontal field in air, ~57 in water).
        """
        if width < 16 or height < 16:
            raise ValueError(f"image size must be >= 16x16, got {width}x{height}")
        if not baseline_m > 0:
            raise ValueError(f"baseline_m must be > 0, got {baseline_m}")
        f = 0.625 * width if focal_px is None else float(focal_px)
        prt = port or FlatPort()
        cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
        return cls(
            left=FlatPortCamera(f, f, cx, cy, prt, (0.0, 0.0, 0.0)),
            right=FlatPortCamera(f, f, cx, cy, prt, (float(baseline_m), 0.0, 0.0)),
            width=int(width),
            height=int(height),
        )

    @property
    def baseline_m(self) -> float:
        """Distance between the two centres (m)."""
        return float(np.linalg.norm(np.subtract(self.right.centre_m, self.left.centre_m)))

    def camera(self, side: str) -> FlatPortCamera:
        """``side`` = "left" or "right"."""
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        return self.left if side == "left" else self.right
