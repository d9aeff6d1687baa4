"""Item 6: the HTML report's before/after images and mesh thumbnails; the thumbnail renderer."""

from __future__ import annotations

import base64
import importlib.util
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from mesh_scenes import sphere_cloud

from edge import cli
from edge.core.config import RecorderConfig
from edge.log.recorder import Recorder
from edge.log.records import FrameRecord
from edge.mesh.poisson import mesh_points
from edge.mesh.thumbnail import render_thumbnail

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("pymeshlab") is None,
    reason="the [mesh] extra (PyMeshLab) is not installed",
)


def test_thumbnail_of_a_sphere_cap() -> None:
    cloud = sphere_cloud((320, 240))
    mesh = mesh_points(cloud.points, cloud.colours)
    assert mesh is not None
    img = render_thumbnail(mesh, 120, 100)
    assert img.shape == (100, 120, 3) and img.dtype == np.uint8
    assert img[50, 60].sum() > 100  # the cap fills the centre
    assert img[0, 0].sum() == 0 and img[99, 0].sum() == 0  # a disc leaves the corners black
    assert (
        img[15, 60, 0] > img[15, 60, 1] and img[85, 60, 1] > img[85, 60, 0]
    )  # red top, green below


def test_report_shows_before_after_and_mesh(tmp_path: Path) -> None:
    cloud = sphere_cloud((160, 120), step=1)
    left = np.full((120, 160), 90, np.uint8)
    with Recorder(RecorderConfig(min_free_mb=0, fsync="off"), tmp_path, "r", lambda: 0) as rec:
        for k in range(2):
            rec.write_frame(FrameRecord(k, (k + 1) * 10**8, left, left, None, cloud.points,
                                        cloud.colours, restored=left // 2))  # fmt: skip
    out = tmp_path / "rep"
    assert cli.main(["report", str(rec.files[0]), "-o", str(out), "--mesh"]) == 0
    page = (out / "report.html").read_text()
    assert "<h3>Texture recovery and meshes</h3>" in page
    for what in ("before", "after (restored)", "mesh"):
        assert page.count(f"<figcaption>{what}</figcaption>") == 2
    after = re.search(r"alt='after \(restored\)[^']*' src='data:image/png;base64,([^']+)'", page)
    assert after is not None
    png = cv2.imdecode(np.frombuffer(base64.b64decode(after.group(1)), np.uint8), 0)
    assert int(np.median(png)) == 45  # the restored image, not the left one


def test_report_without_restored_or_mesh_has_no_texture_section(tmp_path: Path) -> None:
    left = np.zeros((48, 64), np.uint8)
    with Recorder(RecorderConfig(min_free_mb=0, fsync="off"), tmp_path, "r", lambda: 0) as rec:
        rec.write_frame(FrameRecord(0, 10**8, left, left))
    assert cli.main(["report", str(rec.files[0]), "-o", str(tmp_path / "rep")]) == 0
    assert "Texture recovery" not in (tmp_path / "rep" / "report.html").read_text()
