"""A small picture of a mesh for the HTML report (numpy + OpenCV; no mesh library).

The mesh is seen from the camera that took it (the left camera, at the origin of the frame
the vertices are in, looking along +z): each face is projected through a pinhole whose field
just holds the mesh, shaded by its vertex colours times a Lambert term of its normal toward
the camera, and drawn far to near (painter's order: a near face covers a far one).
"""

from __future__ import annotations

import cv2
import numpy as np

from edge.mesh.poisson import TriMesh


def render_thumbnail(mesh: TriMesh, width: int = 200, height: int = 150) -> np.ndarray:
    """uint8 (height, width, 3) RGB: ``mesh`` seen from the origin (black where no face)."""
    out = np.zeros((height, width, 3), np.uint8)
    v = mesh.vertices.astype(np.float64)
    f = mesh.faces
    if len(f) == 0 or len(v) == 0:
        return out
    z = v[:, 2]
    front = z > 1e-6
    f = f[front[f].all(axis=1)]
    if len(f) == 0:
        return out
    u, w = v[:, 0] / np.where(front, z, 1.0), v[:, 1] / np.where(front, z, 1.0)
    used = np.unique(f)
    lo = np.array([u[used].min(), w[used].min()])
    hi = np.array([u[used].max(), w[used].max()])
    scale = 0.92 * min(width / max(hi[0] - lo[0], 1e-9), height / max(hi[1] - lo[1], 1e-9))
    centre = (lo + hi) / 2
    px = np.stack([(u - centre[0]) * scale + width / 2, (w - centre[1]) * scale + height / 2], 1)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    view = -tri.mean(axis=1)
    view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-12)
    lam = 0.25 + 0.75 * np.abs((n * view).sum(axis=1))
    base = mesh.colours[f].mean(axis=1) if mesh.colours is not None else np.full((len(f), 3), 200.0)
    shade = np.clip(base * lam[:, None], 0, 255).astype(np.uint8)
    order = np.argsort(-tri[:, :, 2].mean(axis=1))  # far first
    pts = np.rint(px[f] * 4).astype(np.int32)  # 2 fractional bits
    for i in order:
        cv2.fillConvexPoly(out, pts[i], tuple(int(c) for c in shade[i]), cv2.LINE_8, 2)
    return out


__all__ = ["render_thumbnail"]
