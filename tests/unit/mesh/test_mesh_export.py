"""edge.mesh.export and ``auv-edge export --mesh [--fuse N]`` on a recording of sphere clouds
seen by a vehicle sinking 2 cm a frame (the /tf the runtime writes: mount + odom -> base_link)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from mesh_scenes import CENTRE_M, RADIUS_M, sphere_cloud

from edge import cli
from edge.core.config import RecorderConfig
from edge.log.reader import open_recording
from edge.log.recorder import Recorder
from edge.log.records import FrameRecord
from edge.log.tf import base_link_to_stereo_left, odom_to_base_link
from edge.mesh.export import export_meshes
from edge.mesh.fuse import fuse_clouds
from edge.mesh.poisson import mesh_points, read_ply

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("pymeshlab") is None,
    reason="the [mesh] extra (PyMeshLab) is not installed",
)


SINK_M = 0.02  # the vehicle goes 2 cm deeper each frame


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 frames; the sphere is fixed in the water, so as the camera (looking forward, optical
    y down) sinks by k * 2 cm the sphere appears k * 2 cm higher: y - k * SINK_M."""
    out = tmp_path_factory.mktemp("rec")
    mount = base_link_to_stereo_left((0.2, 0.0, -0.1), (0.0, 0.0, 0.0))
    with Recorder(RecorderConfig(min_free_mb=0, fsync="off"), out, "r", lambda: 0) as rec:
        for k in range(3):
            cloud = sphere_cloud((320, 240), seed=k)
            pts = cloud.points - np.float32([0.0, k * SINK_M, 0.0])
            img = np.zeros((240, 320), np.uint8)
            tf = (mount, odom_to_base_link((1.0, 0.0, 0.0, 0.0), 1.0 + k * SINK_M))
            stamp = (k + 1) * 10**8
            rec.write_frame(FrameRecord(k, stamp, img, img, None, pts, cloud.colours, None, tf))
    return rec.files[0]


def _within_2mm(path: Path, centre: np.ndarray) -> float:
    v = read_ply(path).vertices.astype(np.float64)
    return float(np.mean(np.abs(np.linalg.norm(v - centre, axis=1) - RADIUS_M) < 0.002))


def test_one_mesh_per_frame(tmp_path: Path, recording: Path) -> None:
    paths = export_meshes(open_recording(recording), tmp_path)
    assert [p.name for p in paths] == [f"mesh-{k:06d}.ply" for k in range(3)]
    for k, p in enumerate(paths):
        assert _within_2mm(p, CENTRE_M - [0.0, k * SINK_M, 0.0]) >= 0.95


def test_fuse_merges_through_tf(tmp_path: Path, recording: Path) -> None:
    """Fused in the newest frame's camera frame: all three clouds on one sphere. Merged as
    they are (without /tf) the three caps 2 cm apart could not be within 2 mm of it."""
    assert cli.main(["export", str(recording), "--mesh", str(tmp_path), "--fuse", "3"]) == 0
    last = tmp_path / "mesh-000002.ply"
    assert _within_2mm(last, CENTRE_M - [0.0, 2 * SINK_M, 0.0]) >= 0.95
    # the same clouds merged as they are, without /tf: the check above fails
    clouds = [(np.eye(4), f.points, f.colours) for f in open_recording(recording).frames()]
    naive = mesh_points(*fuse_clouds(clouds))  # type: ignore[arg-type]
    assert naive is not None
    v = naive.vertices.astype(np.float64)
    d = np.abs(np.linalg.norm(v - (CENTRE_M - [0.0, 2 * SINK_M, 0.0]), axis=1) - RADIUS_M)
    assert float(np.mean(d < 0.002)) < 0.95


def test_export_needs_an_output(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["export", str(recording)]) == 2
    assert "--ply DIR, --mesh DIR" in capsys.readouterr().err
    assert cli.main(["export", str(recording), "--mesh", "x", "--fuse", "0"]) == 2
