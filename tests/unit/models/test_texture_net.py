"""The texture-recovery net, its data and scores: shapes, pairs, the baseline, ONNX parity,
the shipped cards."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
import pytest
import torch
import torch.nn.functional as F

from models.export import export_onnx, sha256_file
from models.texture_data import (
    PairSet,
    bubble_pair,
    concat,
    fit_grey,
    match_brightness,
    pattern_pair,
)
from models.texture_eval import classical_restore, detect_bright_mask, psnr, ssim
from models.texture_net import TextureNet
from models.train_texture import onnx_restorer, restore, scores, target_psnr

torch.set_num_threads(1)
cv2.setNumThreads(1)
MODELS = Path(__file__).resolve().parents[3] / "models"
SHARED_UNDERWATER = MODELS.parents[1] / "shared" / "data" / "underwater"


def test_three_resolutions_residual_starts_at_identity() -> None:
    net = TextureNet()
    x = torch.rand(2, 1, 24, 36)
    with torch.no_grad():
        assert torch.equal(net(x), x)  # the residual head starts at zero
        d = TextureNet(residual=False)(x)
    assert d.shape == x.shape and not torch.equal(d, torch.zeros_like(d))
    assert sum(p.numel() for p in net.parameters()) < 50_000
    # each resolution's CNN is its own module; the finer two see the image + 8 features
    assert net.coarse[0].in_channels == 1
    assert net.middle[0].in_channels == net.fine[0].in_channels == 1 + 8


def test_a_few_steps_learn_to_remove_dots() -> None:
    """Bright dots on smooth ramps: 150 steps of MSE take most of them away."""
    rng = np.random.default_rng(0)
    ramp = np.linspace(60, 160, 32, dtype=np.float32)
    clean = np.stack([ramp[None, :] + rng.uniform(-20, 20) for _ in range(16)])
    clean = np.repeat(clean, 32, axis=1).reshape(16, 32, 32)
    dots = (rng.random((16, 32, 32)) < 0.1) * 60.0
    x = torch.from_numpy(np.clip(clean + dots, 0, 255)[:, None] / 255.0).float()
    y = torch.from_numpy(clean[:, None] / 255.0).float()
    net = TextureNet()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    before = F.mse_loss(x, y).item()
    for _ in range(150):
        loss = F.mse_loss(net(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.3 * before


def test_onnx_matches_torch_at_another_size(tmp_path: Path) -> None:
    net = TextureNet(residual=False).eval()  # non-zero output, so the parity means something
    card = export_onnx(net, torch.rand(1, 1, 32, 48), tmp_path / "t.onnx", {"name": "t"},
                       output_names=("restored",))  # fmt: skip
    assert card["sha256"] == sha256_file(tmp_path / "t.onnx")
    x = torch.rand(3, 1, 60, 80)
    sess = ort.InferenceSession(str(tmp_path / "t.onnx"), providers=["CPUExecutionProvider"])
    (got,) = sess.run(None, {"image": x.numpy()})
    with torch.no_grad():
        np.testing.assert_allclose(got, net(x).numpy(), atol=1e-5)


def test_psnr_ssim_by_hand() -> None:
    a = np.full((16, 16), 100, np.uint8)
    b = a.copy()
    b[0, 0] = 116  # MSE = 256 / 256 = 1
    assert psnr(b, a) == pytest.approx(10 * np.log10(255**2))
    assert psnr(a, a) == float("inf")
    assert ssim(a, a) == pytest.approx(1.0)
    assert ssim(b, a) < 1.0
    with pytest.raises(ValueError, match="shapes differ"):
        psnr(a, a[:8])


def test_classical_baseline_inpaints_dots() -> None:
    rng = np.random.default_rng(1)
    clean = cv2.GaussianBlur(rng.integers(60, 200, (64, 64)).astype(np.uint8), (0, 0), 4)
    lit = clean.copy()
    ys, xs = rng.integers(2, 62, 40), rng.integers(2, 62, 40)
    lit[ys, xs] = 255
    assert detect_bright_mask(lit)[ys, xs].mean() > 200  # the dots are found
    assert psnr(classical_restore(lit), clean) > psnr(lit, clean) + 5


def test_match_brightness_undoes_gain_and_offset() -> None:
    rng = np.random.default_rng(2)
    clean = cv2.GaussianBlur(rng.integers(40, 200, (48, 64)).astype(np.uint8), (0, 0), 6)
    lit = np.clip(1.3 * clean.astype(np.float32) + 12, 0, 255).astype(np.uint8)
    assert np.abs(match_brightness(clean, lit).astype(int) - lit).max() <= 2


@pytest.fixture
def backgrounds():  # type: ignore[no-untyped-def]
    if not SHARED_UNDERWATER.is_dir():
        pytest.skip("../shared/data/underwater not present (CI always has it)")
    from edge.sim.frames import BackgroundLibrary

    return BackgroundLibrary(SHARED_UNDERWATER)


def test_pattern_pair_differs_by_the_pattern_only(backgrounds) -> None:  # type: ignore[no-untyped-def]
    lit, clean, mask = pattern_pair(backgrounds, (0, 3), (96, 128))
    assert lit.shape == clean.shape == mask.shape == (96, 128)
    assert lit.dtype == clean.dtype == mask.dtype == np.uint8
    assert 25.0 < psnr(lit, clean) < 60.0  # not the same image, the same scene
    # matched: the blurred brightness agrees (the pattern's light is not counted as texture)
    blur = [cv2.GaussianBlur(v.astype(np.float32), (0, 0), 4) for v in (lit, clean)]
    assert abs(float(blur[0].mean() - blur[1].mean())) < 1.0
    again = pattern_pair(backgrounds, (0, 3), (96, 128))
    assert np.array_equal(again[0], lit) and np.array_equal(again[1], clean)
    assert np.array_equal(again[2], mask)


def test_pattern_pair_mask_is_where_the_pattern_falls(backgrounds) -> None:  # type: ignore[no-untyped-def]
    """The projector lights the (near) targets only: off the mask the pair differs by the
    sensor noise, on it by the pattern, so a score over the mask sees what the frame hides."""
    seen = 0
    for i in range(6):
        lit, clean, mask = pattern_pair(backgrounds, (0, i), (120, 160))
        assert set(np.unique(mask)) <= {0, 1}
        on = mask.astype(bool)
        if not on.any() or on.all():
            continue
        seen += 1
        diff = np.abs(lit.astype(float) - clean.astype(float))
        assert diff[on].mean() > diff[~on].mean()
        assert target_psnr(lit, clean, mask) < psnr(lit, clean)
    assert seen >= 2  # seeds 0..5 draw frames with targets


def test_target_psnr_by_hand() -> None:
    ref = np.full((8, 8), 100, np.uint8)
    est = ref.copy()
    est[0, :4] = 104  # MSE over those 4 pixels = 16
    mask = np.zeros_like(ref)
    mask[0, :4] = 1
    assert target_psnr(est, ref, mask) == pytest.approx(10 * np.log10(255**2 / 16))
    assert target_psnr(est, ref, 1 - mask) == float("inf")  # nothing changed off the mask
    assert target_psnr(est, ref, np.zeros_like(mask)) is None  # a frame without targets


def test_scores_over_target_pixels_and_sets_keep_masks() -> None:
    rng = np.random.default_rng(3)
    clean = rng.integers(50, 200, (3, 16, 16)).astype(np.uint8)
    lit = clean.copy()
    masks = np.zeros_like(clean)
    masks[0, :4, :4] = masks[1, 8:, 8:] = 1  # frame 2 has no targets
    lit[masks.astype(bool)] += 8
    data = PairSet(lit, clean, ("a", "b", "c"), ("pattern",) * 3, masks)
    got = scores(data, lambda x: x)
    assert got["images"] == 3 and got["target_images"] == 2
    assert got["target_share"] == pytest.approx(masks.mean(), abs=1e-4)
    assert got["input"]["target_psnr_db"] == pytest.approx(10 * np.log10(255**2 / 64), abs=0.01)
    assert got["net"]["target_psnr_db"] == got["input"]["target_psnr_db"]
    assert got["input"]["psnr_db"] > got["input"]["target_psnr_db"]  # the frame hides it
    bubbles = PairSet(clean, clean, ("d",) * 3, ("bubbles",) * 3)
    assert "target_psnr_db" not in scores(bubbles, None)["input"]
    assert concat([data, data]).masks.shape == (6, 16, 16)  # type: ignore[union-attr]
    both = concat([data, bubbles])  # the bubble pairs have no rendered target: zero masks
    assert both.masks is not None and both.masks[3:].sum() == 0
    assert np.array_equal(both.masks[:3], masks)
    assert concat([bubbles, bubbles]).masks is None
    assert np.array_equal(both.select("pattern").inputs, lit)


def test_focused_crops_are_centred_on_target_pixels() -> None:
    """--focus 1: every crop of a frame with a target is centred on a target pixel (clamped
    at the border, so it still holds one); without focus most crops miss a small target;
    focus 0 draws what the earlier versions drew (the shipped cards' reproduce)."""
    from models.train_texture import crop_origins, crops

    rng = np.random.default_rng(5)
    n, h, w, crop = 3, 60, 80, 16
    inputs = rng.integers(0, 256, (n, h, w)).astype(np.uint8)
    masks = np.zeros_like(inputs)
    masks[0, 55:58, 74:77] = 1  # a small target in a corner: the crop is clamped
    masks[1, 5:8, 30:33] = 1  # frame 2: no target
    data = PairSet(inputs, inputs, tuple("abc"), ("pattern",) * n, masks)

    def holds(idx: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> list[bool]:
        return [bool(masks[i, y : y + crop, x : x + crop].any())
                for i, y, x in zip(idx, ys, xs, strict=True) if i < 2]  # fmt: skip

    focused = holds(*crop_origins(data, 200, crop, np.random.default_rng(0), focus=1.0))
    uniform = holds(*crop_origins(data, 200, crop, np.random.default_rng(0), focus=0.0))
    assert len(focused) > 100 and all(focused)
    assert np.mean(uniform) < 0.3
    a, _ = crops(data, 8, crop, np.random.default_rng(1), focus=0.0)
    b, _ = crops(PairSet(inputs, inputs, tuple("abc"), ("pattern",) * n), 8, crop,
                 np.random.default_rng(1))  # fmt: skip
    assert torch.equal(a, b)


def test_pattern_pair_with_bubbles_keeps_the_scene_and_the_clean_target(backgrounds) -> None:  # type: ignore[no-untyped-def]
    """The vehicle's case: bubbles in front of the lit target; the same scene and the same
    clean target as without them."""
    from edge.sim.bubbles import PAPER_CONDITIONS

    lit, clean, mask = pattern_pair(backgrounds, (0, 3), (96, 128))
    blit, bclean, bmask = pattern_pair(backgrounds, (0, 3), (96, 128), PAPER_CONDITIONS[3])
    assert np.array_equal(bclean, clean) and np.array_equal(bmask, mask)
    assert psnr(blit, clean) < psnr(lit, clean)  # the bubbles degrade it further


def test_onnx_restorer_matches_the_torch_restore(tmp_path: Path) -> None:
    net = TextureNet()
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.05 * torch.randn_like(p))  # away from the identity it starts at
    export_onnx(net, torch.rand(1, 1, 32, 48), tmp_path / "t.onnx", {"name": "t"},
                output_names=("restored",))  # fmt: skip
    images = np.random.default_rng(4).integers(0, 256, (5, 40, 48)).astype(np.uint8)
    want = restore(net, images)
    assert not np.array_equal(want, images)
    got = onnx_restorer(tmp_path / "t.onnx", threads=1)(images)
    assert got.shape == images.shape and got.dtype == np.uint8
    assert np.abs(got.astype(int) - want).max() <= 1  # float rounding at the .5 boundary


def test_bubble_pair_over_a_photo(backgrounds) -> None:  # type: ignore[no-untyped-def]
    clean = fit_grey(backgrounds.image(0), (96, 128))
    assert clean.shape == (96, 128)
    noisy = bubble_pair(clean, 5)
    assert noisy.shape == clean.shape and psnr(noisy, clean) < 45.0
    assert np.array_equal(bubble_pair(clean, 5), noisy)


@pytest.mark.parametrize("name", ["texture", "texture_pattern", "texture_unsup"])
def test_shipped_cards(name: str) -> None:
    onnx_path = MODELS / f"{name}.onnx"
    card = json.loads(onnx_path.with_suffix(".json").read_text())
    assert card["sha256"] == sha256_file(onnx_path)
    assert card["reproduce"].startswith(
        "OMP_NUM_THREADS=1 .venv/bin/python -m models.train_texture"
    )
    val = card["validation"]["pattern_held_out"]
    for k in ("input", "classical", "net"):
        assert {"psnr_db", "ssim"} <= set(val[k])
    if name == "texture":
        assert {"bubbles_held_out_photos", "bubbles_suim_photos"} <= set(card["validation"])
    assert f"--out models/{name}.onnx" in card["reproduce"]
    if name != "texture":  # the pattern removers: their own held-out figures show a gain
        assert card["removes"] == ["pattern"]
        assert val["net"]["target_psnr_db"] > val["input"]["target_psnr_db"] + 1.0
