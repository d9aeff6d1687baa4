"""Screened Poisson meshes of a point cloud: the one place PyMeshLab is imported.

PyMeshLab (``pip install 'auv-edge[mesh]'``) wraps MeshLab's filters, among them Kazhdan's
own screened Poisson reconstruction (PoissonRecon), which also gives each output vertex the
sampling density it was built from -- what :func:`mesh_points` trims on.

:func:`mesh_points` runs, in order:

1. outlier removal: MeshLab's point-cloud outlier selection (local outlier probability over
   ``outlier_neighbours`` nearest neighbours; a point whose probability exceeds
   ``outlier_probability`` goes), the statistical test of the kNN distances;
2. normals from ``normal_neighbours`` neighbours, flipped toward ``viewpoint_m`` (the camera:
   a stereo point is always seen from the camera side of the surface);
3. screened Poisson at the octree depth :func:`poisson_depth` picks from the cloud's size
   (the smallest depth whose cell is <= ``voxel_m``), vertex colours interpolated from the
   points;
4. density trimming: vertices whose density is more than ``trim_octaves`` below the median
   (in octaves: the density is an octree depth) are dropped with their faces -- Poisson
   closes the surface where there were no points, and those patches have low density.

Units: metres; points float32 (N, 3) in the camera frame; colours uint8 (N, 3) RGB.

PyMeshLab is imported at the first call, not with this module: its wheel ships an older
libtbb.so.12, and a process whose Numba thread pool has not started yet would find that one
(NumbaWarning, TBB layer disabled). The export commands never start Numba; a process that
does both starts Numba's pool first (tests/unit/mesh/conftest.py does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.core.errors import ConfigError, FormatError


@dataclass(frozen=True, slots=True)
class MeshParams:
    """How :func:`mesh_points` meshes a cloud (see the module docstring for each step)."""

    voxel_m: float = 0.0015  # finest Poisson cell wanted (m); sets the depth from the size
    min_depth: int = 5
    max_depth: int = 10  # 2**10 cells across: a 1.5 m cloud at 1.5 mm
    outlier_probability: float = 0.8
    outlier_neighbours: int = 16
    normal_neighbours: int = 10
    trim_octaves: float = 1.0
    min_points: int = 100  # fewer points than this: no mesh (Poisson needs support)
    threads: int = 1

    def __post_init__(self) -> None:
        if not self.voxel_m > 0:
            raise ValueError(f"voxel_m must be > 0, got {self.voxel_m}")
        if not 1 <= self.min_depth <= self.max_depth <= 14:
            raise ValueError(f"need 1 <= min_depth <= max_depth <= 14, got "
                             f"{self.min_depth}, {self.max_depth}")  # fmt: skip
        if not 0.0 < self.outlier_probability <= 1.0:
            raise ValueError(
                f"outlier_probability must be in (0, 1], got {self.outlier_probability}"
            )
        if self.outlier_neighbours < 2 or self.normal_neighbours < 3 or self.min_points < 4:
            raise ValueError(
                "need outlier_neighbours >= 2, normal_neighbours >= 3, min_points >= 4"
            )
        if self.trim_octaves < 0:
            raise ValueError(f"trim_octaves must be >= 0, got {self.trim_octaves}")


@dataclass(frozen=True, slots=True)
class TriMesh:
    """A triangle mesh: vertices float32 (V, 3) m, faces int32 (F, 3) vertex indices,
    colours uint8 (V, 3) RGB or None; ``depth``: the Poisson octree depth used (0 if read)."""

    vertices: NDArray[np.float32]
    faces: NDArray[np.int32]
    colours: NDArray[np.uint8] | None
    depth: int = 0


POISSON_SCALE = 1.1  # the octree spans the cloud's bounding box times this (PoissonRecon's)


def _ml() -> Any:
    try:
        import pymeshlab
    except ImportError as exc:
        raise ConfigError("mesh", f"needs PyMeshLab (pip install 'auv-edge[mesh]'): {exc}") from exc
    return pymeshlab


def check_available() -> None:
    """ConfigError now, before any work, if PyMeshLab is not installed."""
    _ml()


def poisson_depth(points: NDArray[np.float32], params: MeshParams) -> int:
    """Octree depth whose cell (bounding-box extent x 1.1 / 2**depth) is <= ``voxel_m``,
    clamped to [min_depth, max_depth]."""
    extent = float(np.ptp(np.asarray(points, np.float64), axis=0).max()) if len(points) else 0.0
    if not extent > 0:
        return params.min_depth
    depth = math.ceil(math.log2(POISSON_SCALE * extent / params.voxel_m))
    return min(max(depth, params.min_depth), params.max_depth)


def _check_cloud(points: object, colours: object) -> tuple[np.ndarray, np.ndarray | None]:
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3 or not np.issubdtype(p.dtype, np.floating):
        raise ValueError(f"points must be float (N, 3), got {p.dtype} {p.shape}")
    keep = np.isfinite(p).all(axis=1)
    if colours is None:
        return p[keep].astype(np.float64), None
    c = np.asarray(colours)
    if c.shape != p.shape or c.dtype != np.uint8:
        raise ValueError(f"colours must be uint8 {p.shape}, got {c.dtype} {c.shape}")
    return p[keep].astype(np.float64), c[keep]


def _rgba(colours: np.ndarray) -> np.ndarray:
    out = np.ones((len(colours), 4), np.float64)
    out[:, :3] = colours / 255.0
    return out


def _result(m: Any, depth: int) -> TriMesh:
    colours = None
    if m.has_vertex_color():
        colours = np.clip(np.rint(m.vertex_color_matrix()[:, :3] * 255.0), 0, 255).astype(np.uint8)
    return TriMesh(
        np.ascontiguousarray(m.vertex_matrix(), np.float32),
        np.ascontiguousarray(m.face_matrix(), np.int32),
        colours,
        depth,
    )


def mesh_points(
    points: NDArray[np.float32],
    colours: NDArray[np.uint8] | None = None,
    *,
    viewpoint_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    params: MeshParams | None = None,
) -> TriMesh | None:
    """Mesh one cloud (see the module docstring); None when fewer than ``min_points`` finite
    points remain after outlier removal. Rows with a non-finite coordinate are ignored."""
    prm = params or MeshParams()
    p, c = _check_cloud(points, colours)
    if len(p) < prm.min_points:
        return None
    ml = _ml()
    ms = ml.MeshSet()
    kw = {} if c is None else {"v_color_matrix": _rgba(c)}
    ms.add_mesh(ml.Mesh(vertex_matrix=p, **kw))
    ms.compute_selection_point_cloud_outliers(
        propthreshold=prm.outlier_probability, knearest=prm.outlier_neighbours
    )
    ms.meshing_remove_selected_vertices()
    if ms.current_mesh().vertex_number() < prm.min_points:
        return None
    ms.compute_normal_for_point_clouds(
        k=prm.normal_neighbours, flipflag=True, viewpos=np.asarray(viewpoint_m, np.float64)
    )
    depth = poisson_depth(ms.current_mesh().vertex_matrix(), prm)
    ms.generate_surface_reconstruction_screened_poisson(
        depth=depth, scale=POISSON_SCALE, preclean=True, threads=prm.threads
    )
    density = ms.current_mesh().vertex_scalar_array()
    cut = float(np.median(density)) - prm.trim_octaves
    ms.compute_selection_by_condition_per_vertex(condselect=f"(q < {cut!r})")
    ms.meshing_remove_selected_vertices()
    ms.meshing_remove_unreferenced_vertices()
    return _result(ms.current_mesh(), depth)


def write_ply(mesh: TriMesh, path: Path | str) -> Path:
    """Binary PLY of ``mesh`` (vertices, faces, vertex colours when there are some)."""
    ml = _ml()
    kw = {} if mesh.colours is None else {"v_color_matrix": _rgba(mesh.colours)}
    ms = ml.MeshSet()
    ms.add_mesh(
        ml.Mesh(
            vertex_matrix=mesh.vertices.astype(np.float64),
            face_matrix=mesh.faces.astype(np.int32),
            **kw,
        )
    )
    out = Path(path)
    ms.save_current_mesh(
        str(out), binary=True, save_vertex_color=mesh.colours is not None,
        save_vertex_quality=False, save_vertex_normal=False, save_face_color=False,
    )  # fmt: skip
    return out


def read_ply(path: Path | str) -> TriMesh:
    """A PLY read back with PyMeshLab (FormatError if it cannot load it)."""
    ml = _ml()
    ms = ml.MeshSet()
    try:
        ms.load_new_mesh(str(path))
    except ml.PyMeshLabException as exc:
        raise FormatError(str(path), f"PyMeshLab cannot load it: {exc}") from exc
    return _result(ms.current_mesh(), 0)


__all__ = [
    "POISSON_SCALE",
    "MeshParams",
    "TriMesh",
    "check_available",
    "mesh_points",
    "poisson_depth",
    "read_ply",
    "write_ply",
]
