"""``auv-edge replay IN -o OUT --texture`` with the shipped texture net: OUT carries
/stereo/left/image_restored (the net's output on each left image, rgb8 like the left) and the
points take their colours from it; the disparity still replays bit for bit."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edge import cli
from edge.camera import PinholeRig
from edge.camera.sources import FilesSource
from edge.core.config import Config, TextureConfig, with_overrides
from edge.infer.texture import open_texture
from edge.log.reader import open_recording
from edge.log.schemas import LEFT_RESTORED
from edge.runtime.compose import build_runtime
from edge.runtime.sink import open_sink

H, W = 120, 160
RIG = PinholeRig(200.0, W / 2 - 0.5, H / 2 - 0.5, 0.1, (H, W))
SHIFT = 8


def _record(tmp_path: Path) -> str:
    (tmp_path / "pairs" / "left").mkdir(parents=True)
    (tmp_path / "pairs" / "right").mkdir()
    rng = np.random.default_rng(3)
    for i in range(2):
        rgb = rng.integers(0, 256, (H // 2, W // 2, 3), dtype=np.uint8).repeat(2, 0).repeat(2, 1)
        bgr = rgb[:, :, ::-1]
        cv2.imwrite(str(tmp_path / "pairs" / "left" / f"{i}.png"), bgr)
        cv2.imwrite(str(tmp_path / "pairs" / "right" / f"{i}.png"), np.roll(bgr, -SHIFT, axis=1))
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
         "camera.width": W, "camera.height": H, "projector.port": ""},
    )  # fmt: skip
    sink = open_sink(cfg, tmp_path / "run.mcap")
    summary = build_runtime(
        cfg, source=FilesSource(tmp_path / "pairs", (H, W), rig=RIG), sink=sink
    ).run()
    assert summary.frames_recorded == 2
    return summary.files[0]


def test_replay_texture_records_restored_and_colours_points(tmp_path: Path) -> None:
    first = _record(tmp_path)
    assert LEFT_RESTORED not in open_recording(first).message_counts()  # off by default
    out = tmp_path / "tex.mcap"
    assert cli.main(["replay", first, "-o", str(out), "--texture", "--quiet"]) == 0
    rec = open_recording(out)
    assert rec.message_counts()[LEFT_RESTORED] == 2
    assert rec.config is not None and rec.config["texture"]["enabled"] is True
    t = TextureConfig()  # the defaults: the chain [texture] runs
    ref = open_texture(t.model, 1, t.pattern_model)
    before = list(open_recording(first).frames())
    for a, b in zip(before, rec.frames(), strict=True):
        assert b.left is not None and b.restored is not None and b.restored.shape == (H, W, 3)
        np.testing.assert_array_equal(b.restored, ref(b.left))  # the net's output, recorded
        assert not np.array_equal(b.restored, b.left)
        assert b.points is not None and b.colours is not None and b.calibration is not None
        K = b.calibration.K
        x = np.rint(b.points[:, 0] * K[0, 0] / b.points[:, 2] + K[0, 2]).astype(int)
        y = np.rint(b.points[:, 1] * K[1, 1] / b.points[:, 2] + K[1, 2]).astype(int)
        np.testing.assert_array_equal(b.colours, b.restored[y, x])  # coloured from it
        assert a.disparity is not None and b.disparity is not None
        assert np.array_equal(a.disparity.view(np.uint32), b.disparity.view(np.uint32))


@pytest.mark.parametrize("key", ["texture.model", "texture.pattern_model"])
def test_texture_with_a_missing_model_fails_clearly(
    key: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = _record(tmp_path)
    code = cli.main(["replay", first, "-o", str(tmp_path / "x.mcap"), "--texture",
                     "--set", f"{key}=nope"])  # fmt: skip
    assert code == 2
    assert "nope.onnx" in capsys.readouterr().err
