"""Train the 5-level U-Net on synthetic frames, validate, export to ONNX with a model card.

::

    .venv/bin/python -m models.train_unet --out models/unet.onnx [--minutes 30] [--frames 200]
        [--seed 0]

Data (models.seg_data): ``--frames`` frames rendered by edge.sim over the training background
photos, augmented ``--copies`` times (200 x 10 = 2000, as in the paper); validation on
``--val-frames`` frames with disjoint seeds over the held-out photos, and on the real SUIM
test samples (fish + divers = target). Cross-entropy, Adam, cosine learning-rate decay over
the time budget, random horizontal flips. Runs on one CPU thread (torch, OpenCV).
Prints progress to stdout; writes ``<out>`` and ``<out minus .onnx>.json``.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from models.export import export_onnx
from models.seg_data import (
    SegSet,
    background_split,
    fit_size,
    load_suim,
    training_set,
    validation_set,
)
from models.unet import UNet, iou, standardise


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """uint8 (N, H, W) grey -> float32 (N, 1, H, W), each image standardised."""
    return torch.from_numpy(np.stack([standardise(g) for g in images])[:, None])


def predict(model: UNet, images: np.ndarray, batch: int = 8) -> np.ndarray:
    """uint8 (N, H, W) grey -> uint8 (N, H, W) 0/1 target masks (argmax of the logits)."""
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            out.append(model(to_tensor(images[i : i + batch])).argmax(1).numpy().astype(np.uint8))
    return np.concatenate(out) if out else np.zeros(images.shape, np.uint8)


def evaluate(model: UNet, data: SegSet) -> dict[str, Any]:
    """IoU of the target class: pooled over all pixels, mean over images (NaN ones skipped),
    and per image."""
    pred = predict(model, data.images)
    per = [iou(p, t) for p, t in zip(pred, data.masks, strict=True)]
    valid = [v for v in per if not math.isnan(v)]
    names = zip(data.names, per, strict=True)
    return {
        "iou_pooled": round(iou(pred, data.masks), 4),
        "iou_mean": round(float(np.mean(valid)), 4) if valid else None,
        "images": len(per),
        "per_image": {n: (None if math.isnan(v) else round(v, 4)) for n, v in names},
    }


def train(
    model: UNet,
    data: SegSet,
    *,
    seconds: float,
    max_steps: int | None = None,
    batch: int = 8,
    lr: float = 2e-3,
    seed: int = 0,
    log_every: int = 50,
) -> list[float]:
    """Cross-entropy training with Adam until ``seconds`` or ``max_steps`` -> losses per step.

    The learning rate decays (cosine) over ``max_steps`` when given (then the run is
    deterministic for a seed, unless the time runs out first), else over ``seconds``.
    """
    gen = torch.Generator().manual_seed(seed)
    x_all = to_tensor(data.images)
    y_all = torch.from_numpy(data.masks.astype(np.int64))
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses: list[float] = []
    start = time.monotonic()
    step = 0
    while True:
        order = torch.randperm(len(x_all), generator=gen)
        for i in range(0, len(order) - batch + 1, batch):
            elapsed = time.monotonic() - start
            if elapsed >= seconds or (max_steps is not None and step >= max_steps):
                return losses
            done = step / max_steps if max_steps else elapsed / seconds
            for g in opt.param_groups:  # cosine decay over the steps or the time budget
                g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * min(done, 1.0)))
            idx = order[i : i + batch]
            x, y = x_all[idx], y_all[idx]
            if torch.rand((), generator=gen) < 0.5:
                x, y = x.flip(-1), y.flip(-1)
            model.train()
            loss = F.cross_entropy(model(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            step += 1
            if log_every and step % log_every == 0:
                recent = float(np.mean(losses[-log_every:]))
                print(f"step {step} loss {recent:.4f} t {elapsed / 60:.1f} min", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m models.train_unet", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--out", type=Path, required=True, help="output .onnx path")
    ap.add_argument("--minutes", type=float, default=30.0, help="training time budget")
    ap.add_argument("--frames", type=int, default=200, help="rendered training frames")
    ap.add_argument("--copies", type=int, default=10, help="augmented copies per frame")
    ap.add_argument("--val-frames", type=int, default=100, help="held-out synthetic frames")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--base", type=int, default=8, help="channels of the first level")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    ap.add_argument("--backgrounds", type=Path, default=None, help="folder of underwater photos")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    torch.manual_seed(args.seed)
    size = fit_size((args.height, args.width), 16)

    t0 = time.monotonic()
    train_lib, val_lib = background_split(args.backgrounds)
    data = training_set(train_lib, args.frames, args.copies, args.seed, size)
    val = validation_set(val_lib, args.val_frames, args.seed, size)
    print(
        f"data: {len(data.images)} training, {len(val.images)} validation images {size} "
        f"in {time.monotonic() - t0:.0f} s",
        flush=True,
    )

    model = UNet(base=args.base)
    t1 = time.monotonic()
    losses = train(
        model,
        data,
        seconds=args.minutes * 60,
        max_steps=args.max_steps,
        batch=args.batch,
        lr=args.lr,
        seed=args.seed,
    )
    train_s = time.monotonic() - t1
    print(f"trained {len(losses)} steps in {train_s / 60:.1f} min", flush=True)

    synthetic = evaluate(model, val)
    train_fit = evaluate(model, SegSet(data.images[::10], data.masks[::10], data.names[::10]))
    validation: dict[str, Any] = {
        "synthetic_held_out": synthetic,
        "synthetic_train_subset": {k: train_fit[k] for k in ("iou_pooled", "iou_mean", "images")},
    }
    try:
        validation["suim_real"] = evaluate(model, load_suim(args.backgrounds, (240, 320)))
        validation["suim_real"]["size_hw"] = [240, 320]
    except FileNotFoundError as exc:
        validation["suim_real"] = f"not run: {exc}"
    print(
        f"IoU held-out synthetic {synthetic['iou_pooled']} (mean {synthetic['iou_mean']}); "
        f"SUIM {validation['suim_real']}",
        flush=True,
    )

    command = "OMP_NUM_THREADS=1 .venv/bin/python -m models.train_unet " + shlex.join(
        sys.argv[1:] if argv is None else list(argv)
    )
    card = {
        "name": "unet-seg",
        "architecture": (
            f"U-Net, 5 resolution levels (4 max-poolings), widths {args.base}x(1,2,4,8,16), "
            "(3x3 conv + BN + ReLU) x 2 per level, 2x2 transposed-conv up-sampling, skip "
            "concatenation, 1x1 head"
        ),
        "input_hw": list(size),  # the size edge.infer.segment runs it at (trained at it)
        "input_spec": (
            "(N, 1, H, W) float32 grey image standardised per image ((g - mean) / max(std, 1)); "
            "H, W multiples of 16; grey = ITU-R 601 luma of RGB; frames shrunk to input_hw "
            "with area interpolation"
        ),
        "output_convention": "(N, 2, H, W) logits: 0 background, 1 target; mask = argmax",
        "loss": "cross-entropy",
        "training": {
            "optimizer": f"Adam lr {args.lr}, cosine decay over "
            + ("--max-steps" if args.max_steps else "the time budget (wall clock)"),
            "batch": args.batch,
            "steps": len(losses),
            "minutes": round(train_s / 60, 1),
            "final_loss_mean_last_50": round(float(np.mean(losses[-50:])), 4) if losses else None,
            "threads": 1,
            "seed": args.seed,
        },
        "training_data": {
            "source": "edge.sim.frames.render_frame: fish- and diver-like targets under the "
            "static projector pattern, bubbles (paper conditions), caustics, attenuation, "
            "over real underwater photos; grey left views and target masks",
            "frames": args.frames,
            "augmented_to": len(data.images),
            "augmentation": "scale 0.75-1.3, rotation +-30 deg, translation +-15 %; "
            "random horizontal flips while training",
            "size_hw": list(size),
            "seeds": f"frame i: numpy default_rng([{args.seed}, i])",
            "background_root": str(train_lib.root),
            "backgrounds_train": [str(p.relative_to(train_lib.root)) for p in train_lib.paths],
            "backgrounds_validation": [str(p.relative_to(val_lib.root)) for p in val_lib.paths],
        },
        "validation": {
            **validation,
            "synthetic_frames": args.val_frames,
            "synthetic_seeds": f"default_rng([{args.seed}, 1000000 + i])",
            "suim_target": "fish (masks/FV) or divers (masks/HD) of suim_test_samples",
        },
        "reproduce": command,
    }
    example = to_tensor(val.images[:1]) if len(val.images) else torch.zeros(1, 1, *size)
    written = export_onnx(model, example, args.out, card, output_names=("logits",))
    print(
        f"wrote {args.out} ({written['bytes']} bytes, {written['parameters']} parameters, "
        f"sha256 {written['sha256']})",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
