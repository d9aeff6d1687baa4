"""edge.geometry.calibration: Band/CalibrationSet, TOML writer and reader."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomllib

from edge.core.errors import FormatError
from edge.geometry.calibration import (
    Band,
    CalibrationSet,
    band_edges,
    dumps_calibration,
    read_calibration,
    write_calibration,
)


def make_band(dist: float, lo: float, hi: float, seed: int = 0) -> Band:
    rng = np.random.default_rng(seed)
    k = np.array([[500.0 + rng.random(), 0, 320.1], [0, 501.0, 239.7], [0, 0, 1]])
    p1 = np.hstack([k, np.zeros((3, 1))])
    p2 = p1.copy()
    p2[0, 3] = -50.123456789
    return Band(
        distance_m=dist, min_depth_m=lo, max_depth_m=hi,
        K1=k, D1=rng.normal(0, 0.1, 5), K2=k * 1.0001, D2=rng.normal(0, 0.1, 5),
        R=np.eye(3), T=np.array([-0.1, 1e-17, 3.3e-4]), R1=np.eye(3), R2=np.eye(3),
        P1=p1, P2=p2, Q=np.eye(4), reprojection_error_px=0.0812, n_pairs=7,
    )  # fmt: skip


def make_set() -> CalibrationSet:
    edges = band_edges([0.5, 0.6, 0.7])
    bands = tuple(
        make_band(d, lo, hi, i)
        for i, (d, (lo, hi)) in enumerate(zip([0.5, 0.6, 0.7], edges, strict=True))
    )
    return CalibrationSet((640, 480), bands, board='chessboard "9x6"')


def test_band_edges_nearest_distance_rule() -> None:
    assert band_edges([0.5, 0.6, 0.7]) == [(0.0, 0.55), (0.55, 0.65), (0.65, math.inf)]
    with pytest.raises(ValueError, match="increasing"):
        band_edges([0.6, 0.5])


def test_round_trip_is_exact(tmp_path) -> None:
    cal = make_set()
    write_calibration(tmp_path / "c.toml", cal)
    back = read_calibration(tmp_path / "c.toml")
    assert back.image_size == (640, 480) and back.board == cal.board
    assert len(back.bands) == 3 and math.isinf(back.bands[2].max_depth_m)
    for a, b in zip(cal.bands, back.bands, strict=True):
        for name in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert (a.reprojection_error_px, a.n_pairs) == (b.reprojection_error_px, b.n_pairs)
    doc = tomllib.loads((tmp_path / "c.toml").read_text())
    assert doc["schema_version"] == 1 and doc["band"][1]["reprojection_error_px"] == 0.0812


def test_band_for_depth() -> None:
    cal = make_set()
    assert [cal.band_for_depth(z) for z in (0.1, 0.549, 0.55, 0.7, 9.0)] == [0, 0, 1, 2, 2]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("schema_version = 1", "schema_version = 9"), "schema_version"),
        (lambda t: t.replace("image_width = 640\n", ""), "image_width: missing"),
        (lambda t: t.replace("K1 = [[", "K1 = [[1.0, 2.0], [", 1), r"band\[0\]\.K1"),
        (lambda t: t.replace("D2 = [", 'D2 = ["a", ', 1), r"band\[0\]\.D2"),
        (lambda t: t.replace("max_depth_m = 0.55", "max_depth_m = 0.2", 1), r"band\[0\]"),
        (lambda t: t.replace("min_depth_m = 0.55", "min_depth_m = 0.56", 1), "contiguous"),
        (lambda t: t.split("[[band]]")[0], "band: missing"),
        (lambda t: t + "\n[[[oops", "not valid TOML"),
    ],
)
def test_bad_files_name_the_key(tmp_path, edit, message) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(edit(dumps_calibration(make_set())))
    with pytest.raises(FormatError, match=message) as err:
        read_calibration(path)
    assert str(path) in str(err.value)


def test_missing_file() -> None:
    with pytest.raises(FormatError, match="no such file"):
        read_calibration("/nonexistent/calib.toml")


def test_band_validation() -> None:
    with pytest.raises(ValueError, match="K1"):
        Band(**{**_fields(make_band(0.5, 0, 1)), "K1": np.eye(2)})
    with pytest.raises(ValueError, match="D1"):
        Band(**{**_fields(make_band(0.5, 0, 1)), "D1": np.zeros(3)})
    with pytest.raises(ValueError, match="sorted"):
        CalibrationSet((64, 48), (make_band(0.6, 0, 0.55), make_band(0.5, 0.55, 1)))


def _fields(b: Band) -> dict:
    return {f: getattr(b, f) for f in Band.__dataclass_fields__}
