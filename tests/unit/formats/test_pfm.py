"""PFM in the Middlebury convention: round trip, row order, byte order, inf, corrupt files."""

from __future__ import annotations

import numpy as np
import pytest

from edge.core.errors import FormatError
from edge.formats.pfm import read_pfm, write_pfm


def test_round_trip_with_invalid_pixels(tmp_path) -> None:
    disp = np.arange(12, dtype=np.float32).reshape(3, 4) / 3
    disp[1, 2] = np.nan
    path = tmp_path / "d.pfm"
    write_pfm(path, disp)
    back = read_pfm(path)
    np.testing.assert_array_equal(np.isnan(back), np.isnan(disp))
    np.testing.assert_array_equal(back[~np.isnan(back)], disp[~np.isnan(disp)])
    raw = read_pfm(path, nan_invalid=False)
    assert np.isposinf(raw[1, 2])


def test_on_disk_layout_is_bottom_to_top_little_endian(tmp_path) -> None:
    disp = np.array([[1.0, 2.0], [3.0, 4.0]], np.float32)
    path = tmp_path / "d.pfm"
    write_pfm(path, disp)
    blob = path.read_bytes()
    assert blob.startswith(b"Pf\n2 2\n-1.0\n")
    data = np.frombuffer(blob[len(b"Pf\n2 2\n-1.0\n") :], "<f4")
    assert data.tolist() == [3.0, 4.0, 1.0, 2.0]  # last row first


def test_reads_big_endian_and_ignores_scale_magnitude(tmp_path) -> None:
    path = tmp_path / "be.pfm"
    rows = np.array([[5.0, 6.0], [7.0, 8.0]], ">f4")  # stored bottom row first
    path.write_bytes(b"Pf\n2 2\n0.003922\n" + rows.tobytes())
    assert read_pfm(path).tolist() == [[7.0, 8.0], [5.0, 6.0]]


@pytest.mark.parametrize(
    "blob,match",
    [(b"P5\n2 2\n255\n0000", "not a PFM"), (b"Pf\n4 4\n-1.0\n" + b"\0" * 20, "truncated")],
)
def test_corrupt_files_raise_format_error(tmp_path, blob, match) -> None:
    path = tmp_path / "bad.pfm"
    path.write_bytes(blob)
    with pytest.raises(FormatError, match=match):
        read_pfm(path)
    with pytest.raises(FormatError, match="cannot be read"):
        read_pfm(tmp_path / "missing.pfm")
