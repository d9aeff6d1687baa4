"""Disparity -> 3-D points (metres, left camera frame), with grid-neighbour outlier removal.

    pc = PointCloudBuilder((H, W), stride=..., ...)           # [points]; buffers allocated here
    n = pc.build(disp, image, focal_px, cx, cy, baseline_m)    # fills pc.xyz[:n], pc.rgb[:n]

``image`` is the left view the disparity refers to: uint8 (H, W, 3) RGB (each point takes its
pixel's colour) or uint8 (H, W) grey (the grey in r, g and b).

Every ``stride``-th pixel with a finite disparity d > 0 gives Z = f B / d, X = (x - cx) Z / f,
Y = (y - cy) Z / f (x right, y down, z forward: the optical frame). A point is kept when
Z <= max_depth_m and at least ``min_neighbours`` of its 8 neighbours on the stride grid have a
finite disparity within ``neighbour_tol_px`` of its own: isolated specks and the flying
pixels at depth edges, which a statistical k-NN filter would also remove, at a fraction of
the cost (no search tree; the image grid is the neighbourhood).
"""

from __future__ import annotations

import numba
import numpy as np

from edge.core.memory import commit


@numba.njit(cache=True, nogil=True)
def _build(disp, image, stride, f, cx, cy, b, max_depth, min_nb, tol, xyz, rgb):  # pragma: no cover
    # image: (H, W, C) with C = 3 (RGB) or 1 (grey, a view of the (H, W) buffer)
    h, w = disp.shape
    nc = image.shape[2]
    n = 0
    cap = xyz.shape[0]
    fb = f * b
    for y in range(0, h, stride):
        for x in range(0, w, stride):
            d = disp[y, x]
            if not (d > 0.0):  # NaN fails too
                continue
            z = fb / d
            if z > max_depth:
                continue
            if min_nb > 0:
                good = 0
                for dy in (-stride, 0, stride):
                    for dx in (-stride, 0, stride):
                        if dy == 0 and dx == 0:
                            continue
                        yy, xx = y + dy, x + dx
                        if 0 <= yy < h and 0 <= xx < w:
                            dn = disp[yy, xx]
                            if abs(dn - d) <= tol:
                                good += 1
                if good < min_nb:
                    continue
            if n >= cap:
                return n
            xyz[n, 0] = (x - cx) * z / f
            xyz[n, 1] = (y - cy) * z / f
            xyz[n, 2] = z
            for c in range(3):
                rgb[n, c] = image[y, x, c if nc == 3 else 0]
            n += 1
    return n


class PointCloudBuilder:
    """Fixed buffers for one frame's points: ``xyz`` float32 (N, 3) m, ``rgb`` uint8 (N, 3).

    N = the number of stride-grid pixels of ``shape``, so any frame fits. The four keywords
    are the ``[points]`` settings (edge.core.config.PointsConfig), with no default here.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        *,
        stride: int,
        max_depth_m: float,
        min_neighbours: int,
        neighbour_tol_px: float,
    ) -> None:
        if stride < 1 or not 0 <= min_neighbours <= 8 or max_depth_m <= 0 or neighbour_tol_px <= 0:
            raise ValueError("need stride >= 1, 0 <= min_neighbours <= 8, positive depth and tol")
        h, w = shape
        self.shape = (int(h), int(w))
        self.stride = int(stride)
        self.max_depth_m = float(max_depth_m)
        self.min_neighbours = int(min_neighbours)
        self.tol = float(neighbour_tol_px)
        cap = -(-h // stride) * -(-w // stride)
        self.xyz = np.zeros((cap, 3), np.float32)
        self.rgb = np.zeros((cap, 3), np.uint8)
        commit(self.xyz, self.rgb)  # a frame fills the front: resident now (edge.core.memory)
        self.count = 0

    @property
    def buffer_bytes(self) -> int:
        return self.xyz.nbytes + self.rgb.nbytes

    def build(
        self,
        disp: np.ndarray,
        image: np.ndarray,
        focal_px: float,
        cx: float,
        cy: float,
        baseline_m: float,
    ) -> int:
        """disp float32 (H, W) NaN invalid, image uint8 (H, W, 3) RGB or (H, W) grey -> number
        of points written."""
        if disp.shape != self.shape or image.shape not in (self.shape, (*self.shape, 3)):
            raise ValueError(
                f"disp must be {self.shape} and image {self.shape} or {(*self.shape, 3)}, "
                f"got {disp.shape}, {image.shape}"
            )
        if disp.dtype != np.float32 or image.dtype != np.uint8:
            raise ValueError(
                f"need float32 disparity, uint8 image; got {disp.dtype}, {image.dtype}"
            )
        if image.ndim == 2:  # one kernel for both: grey is a one-channel image
            image = image[:, :, None]
        if not (focal_px > 0 and baseline_m > 0):
            raise ValueError("focal_px and baseline_m must be > 0")
        self.count = int(
            _build(
                disp,
                image,
                self.stride,
                float(focal_px),
                float(cx),
                float(cy),
                float(baseline_m),
                self.max_depth_m,
                self.min_neighbours,
                self.tol,
                self.xyz,
                self.rgb,
            )
        )
        return self.count


__all__ = ["PointCloudBuilder"]
