"""Sessions and tiled features: verified model files, tiled == untiled, bound buffers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edge.core.errors import ModelError, ShapeMismatchError
from edge.infer import FeatureExtractor, SessionConfig, load_model
from edge.infer.features import plan_windows

torch = pytest.importorskip("torch", reason="exporting a test model needs torch")


@pytest.fixture(scope="module")
def model3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An (untrained) 3-scale network exported as the runtime receives it."""
    from models.export import export_onnx
    from models.msnet import MSNet

    torch.manual_seed(0)
    net = MSNet(3, ch=8, depth=3, feat=8)
    path = tmp_path_factory.mktemp("m") / "ms3.onnx"
    arch = {**net.config, "receptive_field_px": net.receptive_field}
    export_onnx(net, torch.zeros(1, 1, 64, 64), path, {"architecture": arch},
                output_names=("features",))  # fmt: skip
    return path


@pytest.fixture(scope="module")
def model_mc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An (untrained) small-receptive-field MCNet (11 x 11 patch), exported like the others."""
    from models.export import export_onnx
    from models.msnet import MCNet

    torch.manual_seed(0)
    net = MCNet(ch=8, depth=4, feat=8, norm=3)
    path = tmp_path_factory.mktemp("m") / "mc.onnx"
    arch = {"class": "models.msnet.MCNet", "scales": net.scales, **net.config,
            "receptive_field_px": net.receptive_field}  # fmt: skip
    export_onnx(net, torch.zeros(1, 1, 64, 64), path, {"architecture": arch},
                output_names=("features",))  # fmt: skip
    return path


def _pair(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    return (rng.integers(0, 256, (h, w), dtype=np.uint8),
            rng.integers(0, 256, (h, w), dtype=np.uint8))  # fmt: skip


def test_plan_windows_cover_every_row_once_with_halo() -> None:
    for H, win, halo, a in [(480, 288, 48, 4), (376, 112, 28, 4), (100, 400, 10, 4)]:
        wins = plan_windows(H, win, halo, a)
        kept = np.concatenate([np.arange(y0, y1) for _, y0, y1 in wins])
        np.testing.assert_array_equal(kept, np.arange(H))
        for start, y0, y1 in wins:
            assert start % a == 0 and start <= y0 < y1 <= start + min(win, H)
            assert y0 - start >= halo or start == 0
            assert start + win - y1 >= halo or start + win >= H


@pytest.mark.parametrize("shape", [(150, 203), (229, 66)])
def test_tiled_equals_untiled(model3: Path, shape: tuple[int, int]) -> None:
    m = load_model(model3)
    left, right = _pair(*shape)
    whole = FeatureExtractor(m, shape, tile_rows=None, config=SessionConfig(1))
    assert len(whole.windows) == 1
    ref = [f.copy() for f in whole(left, right)]
    tiled = FeatureExtractor(m, shape, tile_rows=16, config=SessionConfig(1))
    assert len(tiled.windows) >= 2 and tiled.win < whole.win
    got = tiled(left, right)
    for a, b in zip(ref, got, strict=True):
        assert np.abs(a - b).max() <= 1e-4
    assert np.allclose(np.linalg.norm(got[0], axis=0), 1.0, atol=1e-4)


@pytest.mark.parametrize("shape", [(150, 203), (229, 66)])
@pytest.mark.parametrize("halo", [None, 5])
def test_tiled_equals_untiled_for_the_small_receptive_field_net(
    model_mc: Path, shape: tuple[int, int], halo: int | None
) -> None:
    """The card's default halo, and a halo of exactly the net's receptive radius (5 px: the
    replicated border must not reach inside a tile), both give the untiled features."""
    m = load_model(model_mc)
    left, right = _pair(*shape)
    ref = [
        f.copy()
        for f in FeatureExtractor(m, shape, tile_rows=None, config=SessionConfig(1))(left, right)
    ]
    tiled = FeatureExtractor(m, shape, tile_rows=16, config=SessionConfig(1), halo=halo)
    assert len(tiled.windows) >= 3 and tiled.halo >= 5
    got = tiled(left, right)
    for a, b in zip(ref, got, strict=True):
        assert np.abs(a - b).max() <= 1e-4
    from models.msnet import MCNet

    torch.manual_seed(0)
    net = MCNet(ch=8, depth=4, feat=8, norm=3).eval()
    with torch.no_grad():
        want = net(torch.from_numpy(left[None, None] / np.float32(255))).numpy()[0]
    np.testing.assert_allclose(got[0], want, atol=1e-4)


def test_features_equal_torch_on_the_whole_image(model3: Path) -> None:
    from models.msnet import MSNet

    card = json.loads(model3.with_suffix(".json").read_text())
    cfg = card["architecture"]
    torch.manual_seed(0)
    keys = ("scales", "ch", "depth", "feat", "norm", "eps")
    net = MSNet(**{k: cfg[k] for k in keys if k in cfg}).eval()
    left, right = _pair(96, 128)  # multiples of 4: no padding
    fx = FeatureExtractor(load_model(model3), (96, 128), tile_rows=24, config=SessionConfig(1))
    fl, _ = fx(left, right)
    with torch.no_grad():
        want = net(torch.from_numpy(left[None, None] / np.float32(255))).numpy()[0]
    np.testing.assert_allclose(fl, want, atol=1e-4)


def test_outputs_land_in_the_preallocated_buffer(model3: Path) -> None:
    fx = FeatureExtractor(load_model(model3), (64, 80), tile_rows=16, config=SessionConfig(1))
    buf = fx.features
    left, right = _pair(64, 80)
    fl, _ = fx(left, right)
    assert fl.base is buf or np.shares_memory(fl, buf)
    first = buf.copy()
    fx(right, left)  # different input, same buffer, new values
    assert fx.features is buf and not np.allclose(first, buf)
    with pytest.raises(ShapeMismatchError):
        fx(left[:, :-1], right[:, :-1])


def test_missing_and_corrupt_model_files_are_named_with_their_hash(
    model3: Path, tmp_path: Path
) -> None:
    card = json.loads(model3.with_suffix(".json").read_text())
    bad = tmp_path / "ms3.onnx"
    bad.write_bytes(model3.read_bytes()[:-100])  # truncated copy under the real card
    bad.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(ModelError, match=card["sha256"]) as e:
        load_model(bad)
    assert str(bad) in str(e.value) and "corrupt" in str(e.value)
    gone = tmp_path / "gone.onnx"
    gone.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(ModelError, match="not found"):
        load_model(gone)
    with pytest.raises(ModelError, match="no model card"):
        nocard = tmp_path / "nocard.onnx"
        nocard.write_bytes(b"x")
        load_model(nocard)
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not an onnx file")
    import hashlib

    from edge.infer import make_session

    mf = load_model(garbage, expected_sha256=hashlib.sha256(b"not an onnx file").hexdigest())
    with pytest.raises(ModelError, match="onnxruntime cannot load"):
        make_session(mf)


@pytest.mark.parametrize("crop", [(10, 70, 20, 110), (0, 150, 150, 203), (100, 150, 0, 30)])
def test_a_crop_equals_the_whole_image_halo_inside(
    model3: Path, crop: tuple[int, int, int, int]
) -> None:
    """A target window's crop runs in one of the fixed tile shapes on the pooling grid:
    its features equal the whole image's wherever the pixel is ``halo`` inside the crop or
    at the image's edge; the crop is a packed view of the extractor's buffer."""
    m = load_model(model3)
    shape = (150, 203)
    left, right = _pair(*shape)
    whole = FeatureExtractor(m, shape, tile_rows=None, config=SessionConfig(1))
    ref = [f.copy() for f in whole(left, right)]
    whole.warm_up()
    y0, y1, x0, x1 = crop
    assert whole.tile_for(y1 - y0, x1 - x0) in whole.tile_shapes
    got = whole.crop(left, right, y0, y1, x0, x1)
    g = whole.halo
    iy0, iy1 = (y0 + g if y0 else 0), (y1 - g if y1 < shape[0] else y1)
    ix0, ix1 = (x0 + g if x0 else 0), (x1 - g if x1 < shape[1] else x1)
    for a, b in zip(ref, got, strict=True):
        assert b.shape == (8, y1 - y0, x1 - x0) and b.flags.c_contiguous
        assert np.shares_memory(b, whole.features)
        inner = b[:, iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0]
        assert np.abs(inner - a[:, iy0:iy1, ix0:ix1]).max() <= 1e-4
    with pytest.raises(ValueError, match="outside"):
        whole.crop(left, right, 0, 151, 0, 10)


def _vm_rss_mb() -> float:
    with open("/proc/self/status") as fh:
        return next(int(ln.split()[1]) for ln in fh if ln.startswith("VmRSS")) / 1024


def test_windows_of_any_size_after_the_warm_up_allocate_nothing_new() -> None:
    """The shipped feature net at 480x640: after ``warm_up`` (the largest tile, once), 60
    crops of random sizes (each in one of the fixed tile shapes) and whole frames leave the
    process's RSS within 4 MB (ORT's arena for this net is ~85 MB: a crop that planned new
    memory would show). The whole frame's output is the features buffer itself."""
    ext = FeatureExtractor(load_model("mcnet11_trans2"), (480, 640), 480, SessionConfig(2))
    assert ext.buffer_bytes < 2 * 16 * 480 * 640 * 4 + 4 * 2**20  # no second output buffer
    left, right = _pair(480, 640)
    ext.warm_up()
    ext.crop(left, right, 0, 30, 0, 30)  # the packing kernel's code loaded
    before = _vm_rss_mb()
    rng = np.random.default_rng(0)
    for k in range(60):
        h, w = int(rng.integers(20, 481)), int(rng.integers(20, 641))
        y0, x0 = int(rng.integers(0, 481 - h)), int(rng.integers(0, 641 - w))
        fl, _ = ext.crop(left, right, y0, y0 + h, x0, x0 + w)
        assert fl.shape == (16, h, w) and np.shares_memory(fl, ext.features)
        if k % 20 == 0:
            ext(left, right)
    assert _vm_rss_mb() - before <= 4.0
