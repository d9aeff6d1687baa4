from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from eval_synth import SHARED_DATA, shifted_pair, write_meta, write_png8_scene

from edge.core.errors import FormatError, ImageReadError, InputError, ShapeMismatchError
from edge.eval.datasets import find_scenes, load_scene, scene_name, search_range
from edge.formats.images import write_image
from edge.formats.pfm import write_pfm

REPO = Path(__file__).resolve().parents[3]


def test_png8_decoding(png8_scene: Path) -> None:
    sc = load_scene(png8_scene)
    assert sc.name == "synth/shift7"
    assert sc.gt.dtype == np.float32 and sc.gt.shape == (64, 160) == sc.shape
    assert np.isnan(sc.gt[:, :7]).all()  # stored 0 = unknown
    assert (sc.gt[:, 7:] == 7.0).all()  # 28 / 4
    assert sc.left.shape == (64, 160, 3) and sc.left.dtype == np.uint8
    assert sc.mask_nonocc is not None and sc.mask_nonocc.dtype == bool
    assert not sc.mask_nonocc[:, :14].any() and sc.mask_nonocc[:, 14:].all()
    assert sc.gt_max == 7.0 and sc.max_disp == 16


def test_pfm_decoding(tmp_path: Path) -> None:
    folder = tmp_path / "ds" / "pfmscene"
    folder.mkdir(parents=True)
    left, right = shifted_pair(h=20, w=40)
    write_image(folder / "left.png", left)
    write_image(folder / "right.png", right)
    gt = np.linspace(0, 30, 20 * 40, dtype=np.float32).reshape(20, 40)
    gt[0, :5] = np.nan  # written as inf
    write_pfm(folder / "disp_left.pfm", gt)
    write_meta(folder, "pfm", 1, "inf")
    sc = load_scene(folder)
    assert sc.name == "ds/pfmscene"  # no dataset/scene in meta: folder names
    assert sc.mask_nonocc is None and sc.left.ndim == 2
    np.testing.assert_array_equal(np.isnan(sc.gt), np.isnan(gt))
    np.testing.assert_allclose(sc.gt[1:], gt[1:])
    assert sc.max_disp == 48  # 1.1 * 30 + 1 = 34 -> 48


def test_pgm_divide_by_and_invalid_value(tmp_path: Path) -> None:
    folder = tmp_path / "pgm"
    folder.mkdir()
    left, right = shifted_pair(h=8, w=16)
    write_image(folder / "left.ppm", np.repeat(left[:, :, None], 3, axis=2))
    write_image(folder / "right.ppm", np.repeat(right[:, :, None], 3, axis=2))
    raw = np.full((8, 16), 80, np.uint8)
    raw[0, 0] = 255
    write_image(folder / "disp_left.pgm", raw)
    write_meta(folder, "pgm", 8, "255")
    sc = load_scene(folder)
    assert np.isnan(sc.gt[0, 0]) and np.nanmin(sc.gt) == np.nanmax(sc.gt) == 10.0


@pytest.mark.parametrize(
    ("gt_max", "expected"),
    [(0.0, 16), (13.6, 16), (14.0, 32), (55.0, 64), (57.3, 80), (143.7, 160), (20.0, 32)],
)
def test_search_range(gt_max: float, expected: int) -> None:
    assert search_range(gt_max) == expected


def test_find_scenes_sorted_and_nested(tmp_path: Path) -> None:
    for rel in ("b/two", "a/one", "a/zz/deep"):
        (tmp_path / rel).mkdir(parents=True)
        (tmp_path / rel / "meta.json").write_text("{}")
    (tmp_path / "c").mkdir()  # no meta.json: not a scene
    assert [p.relative_to(tmp_path).as_posix() for p in find_scenes(tmp_path)] == [
        "a/one",
        "a/zz/deep",
        "b/two",
    ]
    with pytest.raises(InputError, match="no such data directory"):
        find_scenes(tmp_path / "missing")


def test_missing_gt_names_the_file(png8_scene: Path) -> None:
    (png8_scene / "disp_left.png").unlink()
    with pytest.raises(InputError, match=r"disp_left\.png"):
        load_scene(png8_scene)


def test_missing_right_image(png8_scene: Path) -> None:
    (png8_scene / "right.png").unlink()
    with pytest.raises(ImageReadError, match="right"):
        load_scene(png8_scene)


def test_corrupt_gt_png(png8_scene: Path) -> None:
    (png8_scene / "disp_left.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(FormatError, match=r"disp_left\.png"):
        load_scene(png8_scene)


def test_truncated_pfm(tmp_path: Path) -> None:
    folder = write_png8_scene(tmp_path / "s", shift=3)
    write_meta(folder, "pfm", 1, "inf")
    (folder / "disp_left.pfm").write_bytes(b"Pf\n160 64\n-1.0\n" + b"\0" * 100)
    with pytest.raises(FormatError, match="truncated"):
        load_scene(folder)


def test_gt_size_mismatch(png8_scene: Path) -> None:
    write_image(png8_scene / "disp_left.png", np.full((10, 10), 8, np.uint8))
    with pytest.raises(ShapeMismatchError, match=r"disp_left\.png"):
        load_scene(png8_scene)


def test_bad_meta(png8_scene: Path) -> None:
    meta = png8_scene / "meta.json"
    meta.write_text("{not json")
    with pytest.raises(FormatError, match=r"meta\.json"):
        load_scene(png8_scene)
    meta.write_text(json.dumps({"gt": {"kind": "exr", "divide_by": 1, "invalid": "0"}}))
    with pytest.raises(FormatError, match=r"gt\.kind"):
        load_scene(png8_scene)
    meta.unlink()
    with pytest.raises(FormatError, match="no such file"):
        load_scene(png8_scene)


def test_bundled_sample_scene() -> None:
    sc = load_scene(REPO / "edge" / "data" / "middlebury2003_cones")
    assert sc.name == "middlebury2003/cones"
    assert sc.gt_max == 55.0 and sc.max_disp == 64  # 220 / 4; 1.1 * 55 + 1 = 61.5


def test_shared_data_scenes() -> None:
    stereo = SHARED_DATA / "stereo"
    if not stereo.is_dir():
        pytest.skip("../shared/data not present")
    paths = find_scenes(stereo)
    assert len(paths) == 35
    assert "middlebury2014/Adirondack" in {scene_name(p) for p in paths}
    sc = load_scene(stereo / "middlebury2014" / "Adirondack")
    assert sc.mask_nonocc is not None and sc.max_disp == 80  # 1.1 * 63 + 1 = 70.3
