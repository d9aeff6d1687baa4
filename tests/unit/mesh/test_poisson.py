"""edge.mesh.poisson: screened Poisson meshes of a cloud with a known surface (PyMeshLab)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from mesh_scenes import sphere_cloud

from edge.mesh.poisson import MeshParams, mesh_points, poisson_depth, read_ply, write_ply

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("pymeshlab") is None,
    reason="the [mesh] extra (PyMeshLab) is not installed",
)


@pytest.fixture(scope="module")
def sphere():  # type: ignore[no-untyped-def]
    return sphere_cloud()


@pytest.fixture(scope="module")
def sphere_mesh(sphere):  # type: ignore[no-untyped-def]
    mesh = mesh_points(sphere.points, sphere.colours)
    assert mesh is not None
    return mesh


def test_mesh_within_2mm_of_a_sphere_at_0_56_to_0_66_m(sphere, sphere_mesh) -> None:  # type: ignore[no-untyped-def]
    d = sphere.distance_m(sphere_mesh.vertices)
    assert len(sphere_mesh.vertices) > 5000 and len(sphere_mesh.faces) > 10000
    assert float(np.mean(d < 0.002)) >= 0.95, np.percentile(d, [50, 95, 99])
    # the seen cap only: nothing much behind the rim (the camera sees just the front)
    assert sphere_mesh.vertices[:, 2].max() < 0.66 + 0.01


def test_density_trim_removes_the_unsupported_patches(sphere, sphere_mesh) -> None:  # type: ignore[no-untyped-def]
    """Without the trim Poisson's closing patches stay, centimetres off the surface."""
    untrimmed = mesh_points(sphere.points, sphere.colours, params=MeshParams(trim_octaves=99.0))
    assert untrimmed is not None
    assert sphere.distance_m(untrimmed.vertices).max() > 0.02
    assert sphere.distance_m(sphere_mesh.vertices).max() < 0.005


def test_vertex_colours_come_from_the_points(sphere_mesh) -> None:  # type: ignore[no-untyped-def]
    assert (
        sphere_mesh.colours is not None and sphere_mesh.colours.shape == sphere_mesh.vertices.shape
    )
    v, c = sphere_mesh.vertices, sphere_mesh.colours.astype(int)
    top, bottom = v[:, 1] < np.percentile(v[:, 1], 10), v[:, 1] > np.percentile(v[:, 1], 90)
    assert c[top, 0].mean() > 180 and c[bottom, 1].mean() > 180  # red at the top, green below


def test_ply_opens_again_in_pymeshlab(tmp_path: Path, sphere_mesh) -> None:  # type: ignore[no-untyped-def]
    path = write_ply(sphere_mesh, tmp_path / "m.ply")
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian")
    back = read_ply(path)
    np.testing.assert_allclose(back.vertices, sphere_mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.faces, sphere_mesh.faces)
    assert back.colours is not None and sphere_mesh.colours is not None
    assert np.abs(back.colours.astype(int) - sphere_mesh.colours).max() <= 1


def test_depth_follows_the_target_size() -> None:
    p = MeshParams(voxel_m=0.001)
    box = np.array([[0, 0, 0], [0.2, 0.1, 0.1]], np.float32)
    assert poisson_depth(box, p) == 8  # 0.22 m / 1 mm = 220 cells -> 2**8
    assert poisson_depth(box * 4, p) == 10  # 880 cells
    assert poisson_depth(box * 100, p) == p.max_depth
    assert poisson_depth(box[:1], p) == p.min_depth


def test_small_or_bad_clouds() -> None:
    assert mesh_points(np.zeros((10, 3), np.float32)) is None
    with pytest.raises(ValueError, match="points must be float"):
        mesh_points(np.zeros((10, 2), np.float32))
    with pytest.raises(ValueError, match="colours must be uint8"):
        mesh_points(np.zeros((10, 3), np.float32), np.zeros((10, 3), np.float32))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="voxel_m"):
        MeshParams(voxel_m=0)


def test_read_ply_of_a_bad_file(tmp_path: Path) -> None:
    from edge.core.errors import FormatError

    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(FormatError, match=r"bad\.ply"):
        read_ply(bad)
