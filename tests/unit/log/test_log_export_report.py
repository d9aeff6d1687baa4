"""edge.log.export (PLY) and edge.log.report (self-contained HTML)."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np
import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory

from edge.core.config import RecorderConfig
from edge.log import schemas
from edge.log.export import export_ply
from edge.log.reader import open_recording
from edge.log.recorder import Recorder
from edge.log.report import svg_plot, write_report


@pytest.fixture
def recording(tmp_path: Path, make_frame: FrameFactory) -> Path:
    cfg = RecorderConfig(min_free_mb=0, fsync="off")
    with Recorder(cfg, tmp_path / "rec", "r", FakeClock()) as rec:
        rec.write_json(schemas.RUN_CONFIG, 0, {"run": 1})
        for i in range(5):
            t = 10**8 * (i + 1)
            rec.write_frame(make_frame(i, t))
            rec.write_json(
                schemas.HEALTH, t,
                {"fps": 10.0, "latency_ms": {"sgm": 40.0 + i, "rectify": 3.0},
                 "target_range_m": 2.0 - 0.1 * i, "valid_ratio": 0.8},
            )  # fmt: skip
    return rec.files[0]


def test_export_ply_binary_round_trip(
    tmp_path: Path, recording: Path, make_frame: FrameFactory
) -> None:
    paths = export_ply(open_recording(recording), tmp_path / "ply")
    assert [p.name for p in paths] == [f"frame-{i:06d}.ply" for i in range(5)]
    raw = paths[2].read_bytes()
    head, body = raw.split(b"end_header\n", 1)
    assert b"format binary_little_endian 1.0" in head and b"element vertex 50" in head
    assert head.index(b"property float x") < head.index(b"property uchar red")
    v = np.frombuffer(body, dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)])
    src = make_frame(2, 0)
    assert src.points is not None and src.colours is not None
    np.testing.assert_array_equal(v["xyz"], src.points)
    np.testing.assert_array_equal(v["rgb"], src.colours)  # RGB in, RGB in the file


def test_report_is_one_self_contained_page(tmp_path: Path, recording: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    out = write_report(open_recording(recording), tmp_path / "rep")
    page = out.read_text()
    assert out.name == "report.html"
    assert page.count("<svg") == 4  # frame rate, latency, range, valid ratio
    for title in ("Frame rate", "Stage latency", "Target range", "Valid disparity ratio"):
        assert f"<h3>{title}</h3><svg" in page
    assert "rectify" in page and "sgm" in page
    assert not re.search(r"(src|href)=['\"]https?:", page)  # nothing fetched from outside
    img_re = r"<img alt='(\w+)[^']*' src='data:image/png;base64,([A-Za-z0-9+/=]+)'"
    thumbs = re.findall(img_re, page)
    assert [a for a, _ in thumbs] == ["left", "disparity"] * 5  # each left beside its disparity
    for _, b64 in thumbs[:2]:
        img = cv2.imdecode(np.frombuffer(base64.b64decode(b64), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape[1] == 320
    assert "<h2>Target measurement</h2><p class='nodata'>not measured</p>" in page


def test_a_missing_value_is_no_point_and_breaks_the_line() -> None:
    """A frame without target has no range (None in /health): nothing is drawn there, and
    the line does not bridge it."""
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    y = [float("nan"), 0.9, 0.91, float("nan"), 0.92, float("nan")]
    svg = svg_plot("Target range", "m", {"r": (t, y)})
    lines = re.findall(r"<polyline[^>]*points='([^']*)'", svg)
    dots = re.findall(r"<circle cx='([\d.]+)'", svg)
    assert len(lines) == 1 and len(lines[0].split()) == 2 and len(dots) == 1
    xs = [float(p.split(",")[0]) for p in lines[0].split()] + [float(d) for d in dots]
    # t = 1, 2, 4 on an axis from t = 1 to 4 (56 .. 708 px): none at t = 0, 3 or 5
    assert xs == pytest.approx([56.0, 56 + 652 / 3, 708.0], abs=0.1)


def test_svg_plot_without_data_says_so() -> None:
    assert "no data" in svg_plot("x", "m", {"a": ([0.0, 1.0], [float("nan")] * 2)})
    svg = svg_plot("x", "m", {"a": ([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])})
    assert svg.count("<polyline") == 1 and "3 s" not in svg and "2 s" in svg
