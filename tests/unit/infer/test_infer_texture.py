"""edge.infer.texture: the Restorer on a real exported net (grey and RGB, padded sizes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="exporting a test net needs torch (the test extra)")

from edge.core.errors import ShapeMismatchError  # noqa: E402
from edge.infer.session import load_model  # noqa: E402
from edge.infer.texture import Restorer, TextureStage  # noqa: E402
from models.export import export_onnx  # noqa: E402
from models.texture_net import TextureNet  # noqa: E402


@pytest.fixture(scope="module")
def net_and_model(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    torch.manual_seed(0)
    net = TextureNet()
    with torch.no_grad():  # a visible, non-identity change
        net.fine[-1].weight.normal_(0, 0.05)
        net.fine[-1].bias.fill_(0.02)
    path = tmp_path_factory.mktemp("m") / "t.onnx"
    export_onnx(net.eval(), torch.rand(1, 1, 32, 32), path, {"name": "t"},
                output_names=("restored",))  # fmt: skip
    return net, load_model(path)


def _torch(net: TextureNet, grey: np.ndarray) -> np.ndarray:
    """The reference: edge-replicated to a multiple of 4, run, cropped, rounded."""
    h, w = grey.shape
    pad = np.pad(grey, ((0, -h % 4), (0, -w % 4)), mode="edge")
    with torch.no_grad():
        y = net(torch.from_numpy(pad.astype(np.float32)[None, None] / 255.0))[0, 0].numpy()
    return np.clip(np.rint(np.clip(y, 0, 1) * 255.0), 0, 255).astype(np.uint8)[:h, :w]


def test_grey_frame_of_a_size_not_a_multiple_of_4(net_and_model) -> None:  # type: ignore[no-untyped-def]
    net, model = net_and_model
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 256, (30, 42), dtype=np.uint8)
    r = Restorer(model, grey.shape)
    out = r(grey)
    assert out.shape == grey.shape and out.dtype == np.uint8
    assert not np.array_equal(out, grey)
    assert np.abs(out.astype(int) - _torch(net, grey)).max() <= 1


def test_rgb_frame_is_restored_per_channel(net_and_model) -> None:  # type: ignore[no-untyped-def]
    net, model = net_and_model
    rgb = np.random.default_rng(1).integers(0, 256, (32, 40, 3), dtype=np.uint8)
    out = TextureStage(model)(rgb)
    assert out.shape == rgb.shape
    for c in range(3):
        assert np.abs(out[..., c].astype(int) - _torch(net, rgb[..., c])).max() <= 1


def test_wrong_frames(net_and_model, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, model = net_and_model
    r = Restorer(model, (16, 16))
    with pytest.raises(ShapeMismatchError):
        r(np.zeros((16, 20), np.uint8))
    with pytest.raises(ShapeMismatchError):
        r(np.zeros((16, 16), np.float32))
    with pytest.raises(ValueError, match="shape must be"):
        Restorer(model, (16, 16, 2))


def test_a_chain_applies_its_removers_in_order(net_and_model, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """[texture] model then pattern_model: the second net takes the first one's uint8 output
    (what `train_texture --evaluate A B` scores), and the order matters."""
    net, model = net_and_model
    torch.manual_seed(1)
    other = TextureNet()
    with torch.no_grad():
        other.fine[-1].weight.normal_(0, 0.05)
        other.fine[-1].bias.fill_(-0.03)
    path = tmp_path / "u.onnx"
    export_onnx(other.eval(), torch.rand(1, 1, 32, 32), path, {"name": "u"},
                output_names=("restored",))  # fmt: skip
    second = load_model(path)
    grey = np.random.default_rng(2).integers(0, 256, (30, 42), dtype=np.uint8)
    out = TextureStage(model, second)(grey).copy()
    assert np.abs(out.astype(int) - _torch(other, _torch(net, grey))).max() <= 1
    flipped = TextureStage(second, model)(grey)
    assert np.abs(flipped.astype(int) - _torch(net, _torch(other, grey))).max() <= 1
    assert not np.array_equal(out, flipped)
    with pytest.raises(ValueError, match="at least one"):
        TextureStage()
