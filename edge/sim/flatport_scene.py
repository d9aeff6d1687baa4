"""Ray-traced scenes seen through the flat-port model (:mod:`edge.geometry.refraction`).

Every pixel is back-projected through the port into water (``FlatPortCamera.backproject``),
intersected analytically with the scene's surfaces, and shaded; ``ss`` x ``ss`` rays per
pixel (a regular sub-pixel grid, averaged) antialias edges. Because the intersection is exact,
:meth:`Scene.points` gives the exact 3-D point any (sub-)pixel sees: the ground truth of a
reconstruction.

Surfaces carry a texture attached to the surface (the project's random-dot pattern of
:func:`edge.sim.pattern.make_pattern`, sampled bilinearly at ``texel_m`` per texel) and a
Lambertian term from a light at ``light_m`` (rig frame), a function of the surface point only,
so corresponding points look the same in both views.

Frames: rig frame = the left camera's frame (metres, x right, y down, z forward).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from edge.geometry.refraction import FlatPortCamera, FlatPortRig
from edge.sim.pattern import make_pattern

# (origins (N, 3), dirs (N, 3)) -> grey values (N,) in [0, 1]
Shader = Callable[[np.ndarray, np.ndarray], np.ndarray]


def pixel_rays(camera: FlatPortCamera, rows: np.ndarray, width: int, ss: int) -> np.ndarray:
    """Sub-pixel sample positions float64 (len(rows) * ss, width * ss, 2) for the pixel rows
    ``rows`` (pixel centres at integer coordinates; ss x ss regular offsets in (-0.5, 0.5))."""
    off = (np.arange(ss) + 0.5) / ss - 0.5
    ys = (rows[:, None] + off[None, :]).ravel()
    xs = (np.arange(width)[:, None] + off[None, :]).ravel()
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx, gy], axis=-1)


def trace_image(
    camera: FlatPortCamera,
    size: tuple[int, int],
    shade: Shader,
    *,
    ss: int = 2,
    chunk_rows: int = 24,
    window: tuple[int, int, int, int] | None = None,
    fill: float = 0.0,
) -> np.ndarray:
    """Render ``size`` = (width, height) through ``camera`` -> float32 (H, W) in [0, 1].

    ``shade`` maps rays in water to grey values; ``ss`` x ``ss`` rays per pixel are averaged;
    rows are traced ``chunk_rows`` at a time to bound memory. ``window`` = (x0, y0, x1, y1)
    (pixels, end exclusive, clipped to the image) traces only that rectangle and sets the
    other pixels to ``fill`` (for a shader that is constant outside it).
    """
    w, h = int(size[0]), int(size[1])
    if ss < 1 or w < 1 or h < 1:
        raise ValueError(f"need size > 0 and ss >= 1, got {size}, {ss}")
    x0, y0, x1, y1 = (0, 0, w, h) if window is None else window
    x0, x1 = max(0, int(x0)), min(w, int(x1))
    y0, y1 = max(0, int(y0)), min(h, int(y1))
    out = np.full((h, w), fill, np.float32)
    if x1 <= x0 or y1 <= y0:
        return out
    for r0 in range(y0, y1, chunk_rows):
        rows = np.arange(r0, min(y1, r0 + chunk_rows), dtype=np.float64)
        px = pixel_rays(camera, rows, x1 - x0, ss)
        px[..., 0] += x0
        o, d = camera.backproject(px.reshape(-1, 2))
        v = shade(o, d).reshape(len(rows), ss, x1 - x0, ss)
        out[r0 : r0 + len(rows), x0:x1] = v.mean(axis=(1, 3))
    return out


def _dot3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) . (3,) -> (N,), component-wise (numpy's matmul is slow for this shape)."""
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _bilinear_wrap(tex: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples (N,) of ``tex`` (h, w) at float texel coordinates, wrapping around."""
    h, w = tex.shape
    x0f, y0f = np.floor(x), np.floor(y)
    fx, fy = x - x0f, y - y0f
    x0, y0 = x0f.astype(np.int64) % w, y0f.astype(np.int64) % h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    top = tex[y0, x0] * (1 - fx) + tex[y0, x1] * fx
    bot = tex[y1, x0] * (1 - fx) + tex[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def _texture(seed: int, texels: int) -> np.ndarray:
    return make_pattern((texels, texels), seed=seed, dot_px=2.0, density=0.35)


@dataclass(frozen=True, slots=True)
class Plane:
    """Plane through ``centre_m`` with unit normal ``R[:, 2]``; texture axes R[:, 0], R[:, 1].

    R: (3, 3) rotation plane -> rig; the texture covers ``extent_m`` (square side, m) around
    the centre; outside it the plane is not there (rays miss).
    """

    R: np.ndarray
    centre_m: np.ndarray
    extent_m: float = 1.0

    def hit(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ray parameter s (N,) (inf on a miss) and surface coordinates uv (N, 2) in metres."""
        n = self.R[:, 2]
        den = _dot3(d, n)
        safe = np.where(np.abs(den) > 1e-12, den, 1e-12)
        s = _dot3(self.centre_m - o, n) / safe
        s = np.where((np.abs(den) > 1e-12) & (s > 0), s, np.inf)
        x = o + np.where(np.isfinite(s), s, 0.0)[:, None] * d - self.centre_m
        uv = np.stack([_dot3(x, self.R[:, 0]), _dot3(x, self.R[:, 1])], axis=1)
        inside = (np.abs(uv) <= self.extent_m / 2).all(axis=1)
        return np.where(inside, s, np.inf), uv

    def normal(self, x: np.ndarray) -> np.ndarray:
        """Unit normals (N, 3) at points x (N, 3)."""
        return np.broadcast_to(self.R[:, 2], x.shape)


@dataclass(frozen=True, slots=True)
class Ellipsoid:
    """Axis-aligned ellipsoid (a body-like target): centre (m) and semi-axes (m).

    Texture coordinates are the hit point's (x, y) relative to the centre (a projection along
    the viewing axis: fine for the front half the rig sees).
    """

    centre_m: np.ndarray
    semi_axes_m: np.ndarray

    def hit(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest ray parameter s (N,) (inf on a miss) and uv (N, 2) in metres."""
        a = np.asarray(self.semi_axes_m, np.float64)
        oc = (o - self.centre_m) / a
        dd = d / a
        qa = (dd * dd).sum(1)
        qb = 2 * (oc * dd).sum(1)
        qc = (oc * oc).sum(1) - 1.0
        disc = qb * qb - 4 * qa * qc
        root = np.sqrt(np.maximum(disc, 0.0))
        s = (-qb - root) / (2 * qa)
        s = np.where((disc >= 0) & (s > 0), s, np.inf)
        x = o + np.where(np.isfinite(s), s, 0.0)[:, None] * d
        return s, (x - self.centre_m)[:, :2]

    def normal(self, x: np.ndarray) -> np.ndarray:
        """Unit outward normals (N, 3) at surface points x (N, 3)."""
        a = np.asarray(self.semi_axes_m, np.float64)
        g = (x - self.centre_m) / (a * a)
        return g / np.linalg.norm(g, axis=1, keepdims=True)


Surface = Plane | Ellipsoid


@dataclass(frozen=True, slots=True)
class Scene:
    """Textured surfaces in water; rays that miss all of them see ``background`` (grey).

    texel_m: texture resolution (m per texel); light_m: point light (rig frame, m).
    """

    surfaces: tuple[Surface, ...]
    texel_m: float = 0.0015
    background: float = 0.08
    light_m: tuple[float, float, float] = (0.05, -0.05, 0.0)
    seed: int = 0
    _textures: list[np.ndarray] = field(default_factory=list, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.surfaces:
            raise ValueError("a scene needs at least one surface")
        for i in range(len(self.surfaces)):
            self._textures.append(_texture(self.seed + i, 1024))

    def _nearest(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
        hits = [srf.hit(o, d) for srf in self.surfaces]
        s_all = np.stack([h[0] for h in hits])
        idx = np.argmin(s_all, axis=0)
        s = s_all[idx, np.arange(len(idx))]
        return s, idx, hits

    def points(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Exact points float64 (N, 3) the rays (o, d) hit (rig frame, m); NaN on a miss."""
        s, _, _ = self._nearest(o, d)
        x = o + np.where(np.isfinite(s), s, np.nan)[:, None] * d
        return x

    def shade(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Grey values (N,) in [0, 1] of rays (o, d) (the :data:`Shader` of this scene)."""
        s, idx, hits = self._nearest(o, d)
        out = np.full(len(s), self.background, np.float64)
        light = np.asarray(self.light_m, np.float64)
        for i, srf in enumerate(self.surfaces):
            sel = (idx == i) & np.isfinite(s)
            if not sel.any():
                continue
            x = o[sel] + s[sel, None] * d[sel]
            tex = self._textures[i]
            t = hits[i][1][sel] / self.texel_m + tex.shape[0] / 2
            alb = _bilinear_wrap(tex, t[:, 0], t[:, 1])
            to_l = light - x
            to_l /= np.linalg.norm(to_l, axis=1, keepdims=True)
            lam = np.abs((srf.normal(x) * to_l).sum(1))
            out[sel] = (0.15 + 0.8 * alb) * (0.35 + 0.65 * lam)
        return out


def plane_scene(
    distance_m: float, *, tilt_deg: Sequence[float] = (12.0, -18.0), seed: int = 0
) -> Scene:
    """A textured plane through (0, 0, distance_m), tilted about x and y by ``tilt_deg``."""
    ax, ay = np.deg2rad(tilt_deg[0]), np.deg2rad(tilt_deg[1])
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    return Scene((Plane(ry @ rx, np.array([0.0, 0.0, distance_m]), 2.0),), seed=seed)


def body_scene(distance_m: float, *, seed: int = 1) -> Scene:
    """A fish-like ellipsoid (0.40 x 0.26 x 0.16 m) centred between the cameras whose front
    is at ``distance_m`` - 0.04 m (the visible half spans distance_m - 0.04 .. + 0.04 m);
    nothing behind it."""
    centre = np.array([0.05, 0.005, distance_m + 0.04])
    return Scene((Ellipsoid(centre, np.array([0.20, 0.13, 0.08])),), seed=seed)


# placements of the targets of :func:`targets_scene`: fractions of the half field of view
# (x, y) at the target's depth -- the centre and the four quadrants
TARGET_PLACEMENTS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (-0.55, -0.5),
    (0.55, -0.5),
    (-0.55, 0.5),
    (0.55, 0.5),
)


def targets_scene(
    distance_m: float,
    rig: FlatPortRig,
    *,
    placements: Sequence[tuple[float, float]] = TARGET_PLACEMENTS,
    semi_axes_m: Sequence[float] = (0.085, 0.045, 0.04),
    texel_m: float = 0.001,
    seed: int = 2,
) -> Scene:
    """Fish-like ellipsoids (semi-axes ``semi_axes_m``, m), one per placement, their fronts at
    ``distance_m`` (the visible halves span distance_m .. + semi-axis z); nothing behind them.

    Placement (fx, fy) puts a body's centre at fx, fy times the half field of view seen at
    that depth (in water, ~ air angle / n_water), measured from the point midway between the
    cameras -- so bodies sit across the field, not only on the axis. ``texel_m``: pattern
    texel (the projected dots are 2 texels wide).
    """
    a = np.asarray(semi_axes_m, np.float64)
    cam = rig.left
    half = np.array([rig.width / cam.fx, rig.height / cam.fy]) / 2 / cam.port.n_water
    surfaces = []
    for fx, fy in placements:
        xy = np.array([fx, fy]) * half * distance_m + [rig.baseline_m / 2, 0.0]
        surfaces.append(Ellipsoid(np.array([xy[0], xy[1], distance_m + a[2]]), a))
    return Scene(tuple(surfaces), texel_m=texel_m, seed=seed)


def render_pair(
    rig: FlatPortRig, scene: Scene, *, ss: int = 2, noise: float = 1.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Left and right uint8 (H, W) images of ``scene`` through ``rig``; Gaussian sensor noise
    of ``noise`` grey levels (independent per view, from ``seed``)."""
    rng = np.random.default_rng(seed)
    out = []
    for cam in (rig.left, rig.right):
        img = trace_image(cam, (rig.width, rig.height), scene.shade, ss=ss) * 255.0
        img = img + rng.normal(0.0, noise, img.shape) if noise > 0 else img
        out.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return out[0], out[1]
