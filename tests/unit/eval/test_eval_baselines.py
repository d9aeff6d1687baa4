from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from eval_synth import shifted_pair

from edge.core.errors import ConfigError, FormatError, ShapeMismatchError
from edge.eval.baselines import (
    DEFAULT_PARAMS,
    PARAMS_FILE,
    OpenCVParams,
    best_params,
    opencv_disparity,
)

SHIFT, D = 7, 16


@pytest.mark.parametrize("mode", ["hh", "sgbm"])
def test_constant_shift_is_recovered(mode: str) -> None:
    left, right = shifted_pair(shift=SHIFT)
    d = opencv_disparity(left, right, D, mode, OpenCVParams(pad_left=False))  # type: ignore[arg-type]
    assert d.dtype == np.float32 and d.shape == left.shape
    assert np.isnan(d[:, :D]).all()  # OpenCV's invalid band of numDisparities columns
    inner = d[4:-4, D:-4]
    assert np.mean(np.abs(inner - SHIFT) <= 0.5) > 0.95


@pytest.mark.parametrize("mode", ["hh", "sgbm"])
def test_pad_left_fills_the_left_band(mode: str) -> None:
    left, right = shifted_pair(shift=SHIFT)
    d = opencv_disparity(left, right, D, mode, OpenCVParams(pad_left=True))  # type: ignore[arg-type]
    assert d.shape == left.shape
    band = d[4:-4, SHIFT + 1 : D]  # columns < SHIFT see nothing in the right image
    assert np.mean(np.abs(band - SHIFT) <= 0.5) > 0.9
    assert np.mean(np.abs(d[4:-4, D:-4] - SHIFT) <= 0.5) > 0.95


def test_colour_input_is_made_grey() -> None:
    left, right = shifted_pair(shift=SHIFT)
    rgb = [np.repeat(a[:, :, None], 3, axis=2) for a in (left, right)]
    a = opencv_disparity(left, right, D, "sgbm", DEFAULT_PARAMS)
    b = opencv_disparity(rgb[0], rgb[1], D, "sgbm", DEFAULT_PARAMS)
    np.testing.assert_array_equal(a, b)


def test_argument_checks() -> None:
    left, right = shifted_pair()
    with pytest.raises(ConfigError, match="max_disp"):
        opencv_disparity(left, right, 20, "sgbm", DEFAULT_PARAMS)
    with pytest.raises(ConfigError, match="mode"):
        opencv_disparity(left, right, 16, "bm", DEFAULT_PARAMS)  # type: ignore[arg-type]
    with pytest.raises(ShapeMismatchError):
        opencv_disparity(left, right[:, 1:], 16, "sgbm", DEFAULT_PARAMS)
    with pytest.raises(ConfigError, match="block_size"):
        OpenCVParams(block_size=4)
    with pytest.raises(ConfigError):
        OpenCVParams(p1_scale=8, p2_scale=8)


def test_best_params_file_handling(tmp_path: Path) -> None:
    assert best_params("hh", tmp_path / "absent.json") == DEFAULT_PARAMS
    f = tmp_path / "p.json"
    good = OpenCVParams(block_size=3, uniqueness_ratio=0, pad_left=False)
    f.write_text(json.dumps({"modes": {"sgbm": {"params": good.to_json()}}}))
    assert best_params("sgbm", f) == good
    assert best_params("hh", f) == DEFAULT_PARAMS  # mode not swept yet
    f.write_text(json.dumps({"modes": {"sgbm": {"params": {"block_size": "five"}}}}))
    with pytest.raises(FormatError, match=r"p\.json"):
        best_params("sgbm", f)


def test_committed_params_load() -> None:
    if not PARAMS_FILE.is_file():
        pytest.skip("opencv_params.json not generated yet")
    for mode in ("hh", "sgbm"):
        assert isinstance(best_params(mode), OpenCVParams)  # type: ignore[arg-type]
