"""The matching networks train, export to ONNX, and run in onnxruntime as in torch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch", reason="torch is the training extra")

from models.export import MAX_BYTES, export_onnx, sha256_file  # noqa: E402
from models.msnet import MCNet, MSNet  # noqa: E402
from models.stereo_data import CropSampler, Pair  # noqa: E402
from models.train_msnet import train  # noqa: E402

MODELS = Path(__file__).resolve().parents[3] / "models"


def _tiny_pairs(n: int = 2, h: int = 96, w: int = 160, d: int = 6) -> list[Pair]:
    """Random blurred texture, right = left shifted by d: a GT that is exactly known."""
    import cv2

    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        tex = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + d)).astype(np.float32), (0, 0), 1.0)
        tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        left = np.repeat(tex[:, :w, None], 3, 2)
        right = np.repeat(tex[:, d : d + w, None], 3, 2)  # right[x - d] == left[x]
        gt = np.full((h, w), float(d), np.float32)
        out.append(Pair(f"tiny{i}", left, right, gt))
    return out


@pytest.mark.parametrize("scales", [1, 2, 3, "mc"])
def test_train_export_and_onnxruntime_agree(scales: int | str, tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = MCNet(ch=8, depth=4, feat=8) if scales == "mc" else MSNet(int(scales), 8, 2, 8)
    sampler = CropSampler(_tiny_pairs(), h=48, w=64, slack=32, n_pix=256, seed=1)
    log = train(net, sampler, steps=6, lr=3e-3, batch=2, margin=0.3, log_every=3)
    assert len(log) == 2 and all(np.isfinite(e["loss"]) for e in log)
    path = tmp_path / f"m{scales}.onnx"
    card = export_onnx(
        net,
        torch.zeros(1, 1, 64, 64),
        path,
        {"architecture": {**net.config, "receptive_field_px": net.receptive_field}},
        output_names=("features",),
    )
    assert card["sha256"] == sha256_file(path) and path.stat().st_size <= MAX_BYTES
    assert json.loads(path.with_suffix(".json").read_text())["parameters"] == sum(
        p.numel() for p in net.parameters()
    )
    x = np.random.default_rng(2).uniform(0, 1, (1, 1, 52, 77)).astype(np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(x)).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"image": x})[0]
    assert got.shape == (1, 8, 52, 77)
    np.testing.assert_allclose(got, want, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-4)


@pytest.mark.parametrize("loss", ["ce", "hinge"])
def test_training_separates_true_match_from_negatives(loss: str) -> None:
    """Thirty steps on an exactly known shift: the loss falls and the true match wins more."""
    torch.manual_seed(0)
    net = MSNet(1, ch=8, depth=2, feat=8)
    sampler = CropSampler(_tiny_pairs(), h=48, w=64, slack=32, n_pix=256, seed=1)
    log = train(net, sampler, steps=30, lr=3e-3, batch=2, margin=0.3, log_every=10,
                loss_kind=loss, half=12)  # fmt: skip
    assert log[-1]["loss"] < 0.8 * log[0]["loss"]
    assert log[-1]["acc"] > log[0]["acc"]


def test_shipped_models_match_their_cards() -> None:
    cards = sorted(MODELS.glob("*.json"))
    onnx = sorted(MODELS.glob("*.onnx"))
    if not onnx:
        pytest.skip("no models shipped yet")
    assert {p.stem for p in onnx} <= {p.stem for p in cards}, "every .onnx has a card"
    for path in onnx:
        card = json.loads(path.with_suffix(".json").read_text())
        assert card["sha256"] == sha256_file(path), path.name
        assert path.stat().st_size <= MAX_BYTES, path.name
        assert card.get("reproduce"), f"{path.name}: card lacks the command that reproduces it"


def test_time_budget_logs_the_last_step_done() -> None:
    """A run cut by --minutes reports the step it stopped at (the card's steps_done)."""
    torch.manual_seed(0)
    net = MSNet(1, ch=8, depth=2, feat=8)
    sampler = CropSampler(_tiny_pairs(), h=48, w=64, slack=32, n_pix=256, seed=1)
    log = train(net, sampler, steps=50, lr=3e-3, batch=2, margin=0.3, log_every=20,
                minutes=1e-9, half=12)  # fmt: skip
    assert [e["step"] for e in log] == [1]


def test_init_weights_of_another_architecture_are_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from models.train_msnet import main

    other = tmp_path / "other.pt"
    torch.save(MSNet(2, ch=8, depth=2, feat=8).state_dict(), other)
    argv = ["--scales", "1", "--ch", "8", "--depth", "2", "--feat", "8", "--init", str(other),
            "--data-dir", str(tmp_path), "--out", str(tmp_path / "m.onnx")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(other) in err and "does not fit this architecture" in err
    assert not (tmp_path / "m.onnx").exists()


@pytest.mark.parametrize(("depth", "norm", "side"), [(4, 3, 11), (3, 3, 9), (4, 5, 13)])
def test_mcnet_patch_is_exactly_its_receptive_field(depth: int, norm: int, side: int) -> None:
    """One changed input pixel changes exactly the outputs within the patch radius (an
    11 x 11 patch at depth 4, norm 3), and the output keeps the input's size."""
    torch.manual_seed(0)
    net = MCNet(ch=8, depth=depth, feat=8, norm=norm).eval()
    assert net.receptive_field == side
    x = torch.rand(1, 1, 41, 47)
    x2 = x.clone()
    x2[0, 0, 20, 23] += 0.5
    with torch.no_grad():
        y, y2 = net(x), net(x2)
    assert y.shape == (1, 8, 41, 47)
    ys, xs = np.nonzero((y2 - y).abs().sum(1)[0].numpy() > 0)
    r = side // 2
    assert (ys.min(), ys.max(), xs.min(), xs.max()) == (20 - r, 20 + r, 23 - r, 23 + r)
    with pytest.raises(ValueError, match="odd norm"):
        MCNet(norm=4)


def test_cli_trains_mcnet_on_rendered_pairs_and_writes_its_card(tmp_path: Path) -> None:
    """--arch mc --sim-fraction 1: rendered pairs alone (no real scenes), an ONNX file that
    onnxruntime runs and a card naming the architecture, its patch and the rendered data."""
    import cv2

    from edge.formats.images import write_image
    from models.train_msnet import main

    bg = tmp_path / "bg"
    bg.mkdir()
    small = np.random.default_rng(5).integers(0, 256, (12, 16, 3)).astype(np.uint8)
    write_image(bg / "p.png", cv2.resize(small, (320, 240), interpolation=cv2.INTER_CUBIC))
    out = tmp_path / "mc.onnx"
    argv = ["--arch", "mc", "--ch", "8", "--feat", "8", "--steps", "2", "--batch", "1",
            "--crop", "64", "--half", "12", "--sim-fraction", "1", "--sim-pairs", "2",
            "--sim-backgrounds", str(bg), "--data-dir", str(tmp_path / "none"),
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    arch = card["architecture"]
    assert arch["class"] == "models.msnet.MCNet" and arch["receptive_field_px"] == 11
    assert (arch["scales"], arch["depth"], arch["norm"]) == (1, 4, 3)
    assert card["training"]["rendered"]["pairs"] == 2
    assert card["training"]["training_scenes"] == [] and card["training"]["steps_done"] == 2
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"image": np.zeros((1, 1, 30, 41), np.float32)})[0]
    assert got.shape == (1, 8, 30, 41)
