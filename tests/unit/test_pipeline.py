"""StereoPipeline: census and CNN costs composed with the matcher, in fixed buffers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge.pipeline import StereoPipeline


def _pair(h: int = 64, w: int = 120, d: int = 7) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + d)).astype(np.float32), (0, 0), 1.2)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return tex[:, :w].copy(), tex[:, d : d + w].copy()  # right[x - d] == left[x]


def test_census_pipeline_matches_the_shift() -> None:
    left, right = _pair()
    pipe = StereoPipeline((64, 120), 32, cost="census")
    disp = pipe.process(left, right)
    inner = disp[8:-8, 40:-8]
    assert np.nanmedian(np.abs(inner - 7)) < 0.5
    assert pipe.timings.match > 0 and pipe.timings.features == pytest.approx(0, abs=1e-3)


def test_cnn_pipeline_runs_a_real_onnx_model(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch", reason="exporting a test model needs torch")
    from models.export import export_onnx
    from models.msnet import MSNet

    torch.manual_seed(0)
    net = MSNet(2, ch=8, depth=2, feat=8)
    arch = {**net.config, "receptive_field_px": net.receptive_field}
    path = tmp_path / "m.onnx"
    export_onnx(net, torch.zeros(1, 1, 32, 32), path, {"architecture": arch},
                output_names=("features",))  # fmt: skip
    left, right = _pair()
    pipe = StereoPipeline((64, 120), 32, cost="cnn", model=path, threads=1, tile_rows=16, levels=1)
    assert pipe.extractor is not None and pipe.matcher.feature_dim == 8
    buf = pipe.process(left, right)
    assert buf.shape == (64, 120) and buf.dtype == np.float32
    assert np.isfinite(buf).mean() > 0.3  # an untrained net still yields some matches
    assert pipe.timings.features > 0
    again = pipe.process(left, right)
    assert again is buf  # the matcher's buffer, reused
    with pytest.raises(ValueError, match="cost"):
        StereoPipeline((64, 120), 32, cost="sad")


def test_every_cost_and_rule_has_settings_and_the_config_takes_fused() -> None:
    from edge.core.config import StereoConfig
    from edge.pipeline import COSTS, default_params

    for cost in COSTS:
        assert default_params(cost).penalties == "uniform"
        assert default_params(cost, "guided").penalties == "guided"
    with pytest.raises(ValueError, match="no settings"):
        default_params("census", "adaptive")
    assert StereoConfig(cost="fused").cost == "fused"


def test_fused_pipeline_runs_a_real_onnx_model(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch", reason="exporting a test model needs torch")
    from models.export import export_onnx
    from models.msnet import MSNet

    torch.manual_seed(0)
    net = MSNet(2, ch=8, depth=2, feat=8)
    arch = {**net.config, "receptive_field_px": net.receptive_field}
    path = tmp_path / "m.onnx"
    export_onnx(net, torch.zeros(1, 1, 32, 32), path, {"architecture": arch},
                output_names=("features",))  # fmt: skip
    left, right = _pair()
    pipe = StereoPipeline((64, 120), 32, cost="fused", penalties="guided", model=path, levels=1,
                          threads=1, tile_rows=16)  # fmt: skip
    assert pipe.matcher.fused is not None and pipe.matcher.params.penalties == "guided"
    disp = pipe.process(left, right)
    inner = disp[8:-8, 40:-8]
    assert np.nanmedian(np.abs(inner - 7)) < 0.5  # census carries an untrained net
