"""Tests of the segmentation U-Net: shapes, a few training steps, ONNX export parity, cards."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
import pytest
import torch

from models.export import MAX_BYTES, export_onnx, sha256_file
from models.seg_data import SegSet, augment, load_suim
from models.train_unet import evaluate, to_tensor, train
from models.unet import UNet, iou, standardise

torch.set_num_threads(1)
cv2.setNumThreads(1)
MODELS = Path(__file__).resolve().parents[3] / "models"
SHARED_UNDERWATER = MODELS.parents[1] / "shared" / "data" / "underwater"


def _discs(n: int, h: int = 32, w: int = 32, seed: int = 0) -> SegSet:
    """Bright discs on a noisy dark ground and their masks: a task a few steps can learn."""
    rng = np.random.default_rng(seed)
    images = rng.integers(20, 90, (n, h, w)).astype(np.uint8)
    masks = np.zeros((n, h, w), np.uint8)
    for i in range(n):
        c = (int(rng.integers(8, w - 8)), int(rng.integers(8, h - 8)))
        cv2.circle(masks[i], c, int(rng.integers(4, 8)), 1, -1)
    images[masks == 1] = np.clip(images[masks == 1].astype(int) + 120, 0, 255).astype(np.uint8)
    return SegSet(images, masks, tuple(str(i) for i in range(n)))


def test_five_levels_shapes_and_parameter_count() -> None:
    net = UNet()
    assert net.levels == 5 and net.multiple == 16
    assert len(net.down) == 5 and len(net.up) == 4
    out = net.eval()(torch.zeros(2, 1, 48, 64))
    assert out.shape == (2, 2, 48, 64)
    params = sum(p.numel() for p in net.parameters())
    assert 300_000 < params < MAX_BYTES / 4  # float32 weights must fit the 5 MB limit
    with pytest.raises(ValueError, match="levels"):
        UNet(levels=1)


def test_standardise_and_iou_hand_cases() -> None:
    s = standardise(np.array([[0, 2], [4, 6]], np.uint8))
    np.testing.assert_allclose(s, (np.array([[0, 2], [4, 6]]) - 3) / np.sqrt(5), atol=1e-6)
    assert standardise(np.full((4, 4), 7, np.uint8)).max() == 0.0  # flat image: no NaN
    a = np.array([[1, 1, 0, 0]], bool)
    b = np.array([[0, 1, 1, 0]], bool)
    assert iou(a, b) == pytest.approx(1 / 3)
    assert np.isnan(iou(np.zeros(3, bool), np.zeros(3, bool)))


def test_a_few_training_steps_reduce_the_cross_entropy() -> None:
    torch.manual_seed(0)
    net = UNet(base=4)
    data = _discs(16)
    losses = train(net, data, seconds=60.0, max_steps=40, batch=4, lr=3e-3, log_every=0)
    assert len(losses) == 40
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])
    assert evaluate(net, data)["iou_pooled"] > 0.2


def test_onnx_export_matches_torch_in_onnxruntime(tmp_path: Path) -> None:
    torch.manual_seed(1)
    net = UNet(base=4)
    train(net, _discs(8), seconds=30.0, max_steps=3, batch=4, log_every=0)  # BN stats move
    net.eval()
    card = export_onnx(
        net, torch.zeros(1, 1, 32, 32), tmp_path / "u.onnx", {"name": "t"}, output_names=("logits",)
    )
    assert card["sha256"] == sha256_file(tmp_path / "u.onnx")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(tmp_path / "u.onnx"), opts, providers=["CPUExecutionProvider"])
    x = to_tensor(_discs(2, 48, 64, seed=3).images)  # another size: H, W are dynamic
    with torch.no_grad():
        ref = net(x).numpy()
    (got,) = sess.run(["logits"], {"image": x.numpy()})
    assert got.shape == (2, 2, 48, 64)
    np.testing.assert_allclose(got, ref, atol=1e-4, rtol=0)


def test_augment_keeps_the_original_and_binary_masks() -> None:
    data = _discs(3, 48, 64)
    aug = augment(data, 4, np.random.default_rng(0))
    assert aug.images.shape == (12, 48, 64) and aug.masks.dtype == np.uint8
    np.testing.assert_array_equal(aug.images[::4], data.images)
    assert set(np.unique(aug.masks)) <= {0, 1}
    assert not np.array_equal(aug.masks[1], data.masks[0])  # the copies are transformed


@pytest.mark.skipif(not SHARED_UNDERWATER.is_dir(), reason="../shared/data/underwater absent")
def test_suim_samples_load_with_fish_and_diver_targets() -> None:
    suim = load_suim(SHARED_UNDERWATER, (240, 320))
    assert suim.images.shape == (8, 240, 320)
    assert all(m.any() for m in suim.masks)  # every sample shows a fish or a diver


@pytest.mark.skipif(not (MODELS / "unet.onnx").is_file(), reason="models/unet.onnx not trained")
def test_shipped_unet_matches_its_card() -> None:
    card = json.loads((MODELS / "unet.json").read_text())
    assert card["file"] == "unet.onnx"
    assert card["sha256"] == sha256_file(MODELS / "unet.onnx")
    assert card["bytes"] == (MODELS / "unet.onnx").stat().st_size <= MAX_BYTES
    assert card["opset"] == 17 and "reproduce" in card and "training_data" in card
    hw = "x".join(str(v) for v in card["input_hw"])
    assert card["validation"]["synthetic_held_out"][hw]["iou_pooled"] > 0
    cuts = card["training_data"]["real_cutouts"]  # SUIM figures only from images not trained on
    assert not set(cuts["suim_images"]) & set(cuts["held_out_suim_images"])
    assert "suim_held_out" in card["validation"] or not cuts["held_out_suim_images"]


@pytest.mark.skipif(not SHARED_UNDERWATER.is_dir(), reason="../shared/data/underwater absent")
@pytest.mark.skipif(not (MODELS / "unet.onnx").is_file(), reason="models/unet.onnx not trained")
def test_shipped_unet_holds_on_the_suim_images_it_was_not_trained_on() -> None:
    """Through the runtime's Segmenter at the card's input size, on 640x480 frames. A floor
    against regressions (main's first model: 0.27 on these), not issue 16's goal of 0.5."""
    from edge.infer.segment import Segmenter
    from edge.infer.session import SessionConfig, load_model

    model = load_model(MODELS / "unet.onnx")
    held = model.card["training_data"]["real_cutouts"]["held_out_suim_images"]
    assert len(held) == 4
    suim = load_suim(SHARED_UNDERWATER, (480, 640), held)
    seg = Segmenter(model, (480, 640), SessionConfig(threads=1), dilate_px=0)
    pred = np.stack([seg(g).copy() for g in suim.images])
    assert iou(pred, suim.masks) >= 0.35
