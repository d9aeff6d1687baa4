"""Train the 5-level U-Net on synthetic frames with real cut-outs, validate, export to ONNX.

::

    .venv/bin/python -m models.train_unet --out models/unet.onnx [--minutes 30] [--frames 200]
        [--seed 0] [--fold 0|1|all|none ...]

Data (models.seg_data): ``--frames`` frames rendered by edge.sim over the training background
photos (``--clean``, the default: without the photos that show unlabelled divers or fish),
augmented ``--copies`` times (geometric and photometric). With ``--fold k`` the fish and
divers of SUIM fold k (models.seg_data.SUIM_FOLDS) are pasted into the scenes as real
targets (``--cutout-p`` per target), and the fold's 4 photos themselves join the training set
(``--suim-copies`` augmented copies each); the other fold is held out and scored. ``all``
trains on the cut-outs of all 8 (no SUIM figure is then held out), ``none`` on none (the
parametric targets only). ``--projector-p``: share of rendered frames under the pattern.

Multi-scale: every batch is drawn at one of ``--scales`` (the frames shrunk with area
interpolation), so the net serves the runtime at any of them; validation reports IoU at each
(held-out rendered frames; SUIM at the photos' size, shrunk to the scale and the mask scaled
back). Loss: cross-entropy + ``--dice`` x soft Dice of the target. Adam, cosine decay over
the time budget, random horizontal flips. One CPU thread (torch, OpenCV). Writes ``<out>``
and ``<out minus .onnx>.json`` (input_hw: ``--input-hw``, the runtime's size).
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

from edge.sim.targets import Cutout
from models.export import export_onnx
from models.seg_data import (
    SUIM_FOLDS,
    SUIM_NAMES,
    SegSet,
    augment,
    background_split,
    composite_set,
    fit_size,
    load_suim,
    suim_cutouts,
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


def resize_set(data: SegSet, size: tuple[int, int]) -> SegSet:
    """Images shrunk to ``size`` = (H, W) with area interpolation, masks nearest."""
    h, w = size
    if data.images.shape[1:] == (h, w):
        return data
    images = np.stack([cv2.resize(g, (w, h), interpolation=cv2.INTER_AREA) for g in data.images])
    masks = np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST) for m in data.masks])
    return SegSet(images, masks, data.names)


def evaluate(model: UNet, data: SegSet, input_hw: tuple[int, int] | None = None) -> dict[str, Any]:
    """IoU of the target class: pooled over all pixels, mean over images (NaN ones skipped),
    and per image. ``input_hw``: run the net at that size (images shrunk with area
    interpolation, as edge.infer.segment does) and score its mask scaled back (nearest) at
    the data's own size."""
    if input_hw is None:
        pred = predict(model, data.images)
    else:
        h, w = data.images.shape[1:]
        small = predict(model, resize_set(data, input_hw).images)
        pred = np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST) for m in small])
    per = [iou(p, t) for p, t in zip(pred, data.masks, strict=True)]
    valid = [v for v in per if not math.isnan(v)]
    names = zip(data.names, per, strict=True)
    return {
        "iou_pooled": round(iou(pred, data.masks), 4),
        "iou_mean": round(float(np.mean(valid)), 4) if valid else None,
        "images": len(per),
        "per_image": {n: (None if math.isnan(v) else round(v, 4)) for n, v in names},
    }


def dice_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - soft Dice of the target class over the batch (logits (N, 2, H, W), target (N, H, W))."""
    p = torch.softmax(logits, 1)[:, 1]
    t = target.float()
    return 1.0 - (2.0 * (p * t).sum() + 1.0) / (p.sum() + t.sum() + 1.0)


def train(
    model: UNet,
    data: SegSet | Sequence[SegSet],
    *,
    seconds: float,
    max_steps: int | None = None,
    batch: int = 8,
    lr: float = 2e-3,
    seed: int = 0,
    log_every: int = 50,
    dice: float = 0.0,
) -> list[float]:
    """Cross-entropy (+ ``dice`` x soft Dice) training with Adam until ``seconds`` or
    ``max_steps`` -> losses per step.

    ``data``: one set, or the same frames at several sizes (each batch is drawn from one of
    them at random: multi-scale training). The learning rate decays (cosine) over
    ``max_steps`` when given (then the run is deterministic for a seed, unless the time runs
    out first), else over ``seconds``.
    """
    gen = torch.Generator().manual_seed(seed)
    sets = [data] if isinstance(data, SegSet) else list(data)
    if not sets or len({len(d.images) for d in sets}) != 1:
        raise ValueError("need one or more sets of the same frames")
    n = len(sets[0].images)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses: list[float] = []
    start = time.monotonic()
    step = 0
    while True:
        order = torch.randperm(n, generator=gen)
        for i in range(0, len(order) - batch + 1, batch):
            elapsed = time.monotonic() - start
            if elapsed >= seconds or (max_steps is not None and step >= max_steps):
                return losses
            done = step / max_steps if max_steps else elapsed / seconds
            for g in opt.param_groups:  # cosine decay over the steps or the time budget
                g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * min(done, 1.0)))
            idx = order[i : i + batch].numpy()
            pick = (
                sets[int(torch.randint(len(sets), (), generator=gen))] if len(sets) > 1 else sets[0]
            )
            x = to_tensor(pick.images[idx])
            y = torch.from_numpy(pick.masks[idx].astype(np.int64))
            if torch.rand((), generator=gen) < 0.5:
                x, y = x.flip(-1), y.flip(-1)
            model.train()
            out = model(x)
            loss = F.cross_entropy(out, y)
            if dice > 0:
                loss = loss + dice * dice_loss(out, y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            step += 1
            if log_every and step % log_every == 0:
                recent = float(np.mean(losses[-log_every:]))
                print(f"step {step} loss {recent:.4f} t {elapsed / 60:.1f} min", flush=True)


def _hw(text: str) -> tuple[int, int]:
    """ "192x256" -> (192, 256), multiples of 16."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"need HxW, got {text!r}") from exc
    if h % 16 or w % 16 or h <= 0 or w <= 0:
        raise argparse.ArgumentTypeError(f"{text}: H and W must be positive multiples of 16")
    return h, w


def _iou_at(model: UNet, data: SegSet, scales: Sequence[tuple[int, int]]) -> dict[str, Any]:
    """evaluate() at each input size -> {"HxW": figures}."""
    return {f"{h}x{w}": evaluate(model, data, (h, w)) for h, w in scales}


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
    ap.add_argument("--scales", type=_hw, nargs="+", default=None, help="training sizes HxW")
    ap.add_argument("--input-hw", type=_hw, default=None, help="runtime size (card input_hw)")
    ap.add_argument(
        "--fold",
        choices=("0", "1", "all", "none"),
        nargs="+",
        default=["none"],
        help="several: one model each, in turn, in this process (the first to --out, the "
        "others to <out>_fold<k>.onnx), each with --minutes",
    )
    ap.add_argument("--eval-scales", type=_hw, nargs="+", default=None, help="default --scales")
    ap.add_argument("--cutout-p", type=float, default=0.6, help="P(target is a real cut-out)")
    ap.add_argument("--suim-copies", type=int, default=40, help="copies of each SUIM photo")
    ap.add_argument("--projector-p", type=float, default=1.0, help="share of lit frames")
    ap.add_argument("--photometric", action="store_true", help="photometric augmentation")
    ap.add_argument("--clean", action="store_true", help="no photos with unlabelled targets")
    ap.add_argument("--dice", type=float, default=0.0, help="weight of the soft Dice loss")
    ap.add_argument("--base", type=int, default=8, help="channels of the first level")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    ap.add_argument("--composite", type=int, default=0, help="cut-outs-on-photos frames")
    ap.add_argument("--composite-copies", type=int, default=1, help="augmented copies of each")
    ap.add_argument("--negative-p", type=float, default=0.15, help="composites with no target")
    ap.add_argument("--backgrounds", type=Path, default=None, help="folder of underwater photos")
    args = ap.parse_args(argv)
    for i, fold in enumerate(args.fold):
        out = args.out if i == 0 else args.out.with_name(f"{args.out.stem}_fold{fold}.onnx")
        run(args, fold, out, argv)
    return 0


def run(args: argparse.Namespace, fold: str, out: Path, argv: Sequence[str] | None) -> None:
    """Train, validate and export one model for ``fold`` (see the module docstring)."""
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    torch.manual_seed(args.seed)
    size = fit_size((args.height, args.width), 16)
    scales = sorted(set(args.scales or [size]))
    eval_scales = sorted(set(args.eval_scales or scales))
    input_hw = args.input_hw or size
    trained: tuple[str, ...]
    held: tuple[str, ...]
    if fold == "none":
        trained, held = (), SUIM_NAMES
    elif fold == "all":
        trained, held = SUIM_NAMES, ()
    else:
        trained, held = SUIM_FOLDS[int(fold)], SUIM_FOLDS[1 - int(fold)]

    t0 = time.monotonic()
    train_lib, val_lib = background_split(args.backgrounds, clean=args.clean)
    _, old_val_lib = background_split(args.backgrounds)  # the first card's validation photos
    cuts: list[Cutout] = suim_cutouts(args.backgrounds, trained) if trained else []
    held_cuts = suim_cutouts(args.backgrounds, held) if held else []
    data = training_set(
        train_lib,
        args.frames,
        args.copies,
        args.seed,
        size,
        cutouts=cuts,
        cutout_p=args.cutout_p,
        projector_p=args.projector_p,
        photo=args.photometric,
    )
    if trained and args.suim_copies > 0:
        photos = augment(
            load_suim(args.backgrounds, size, trained),
            args.suim_copies,
            np.random.default_rng([args.seed, 8]),
            photo=args.photometric,
        )
        data = SegSet(
            np.concatenate([data.images, photos.images]),
            np.concatenate([data.masks, photos.masks]),
            data.names + photos.names,
        )
    if cuts and args.composite > 0:
        comp = augment(
            composite_set(
                train_lib, cuts, args.composite, args.seed, size, negative_p=args.negative_p
            ),
            args.composite_copies,
            np.random.default_rng([args.seed, 9]),
            photo=args.photometric,
        )
        data = SegSet(
            np.concatenate([data.images, comp.images]),
            np.concatenate([data.masks, comp.masks]),
            data.names + comp.names,
        )
    per_scale = [resize_set(data, hw) for hw in scales]
    val = validation_set(old_val_lib, args.val_frames, args.seed, size)
    val_cut = (
        validation_set(val_lib, args.val_frames, args.seed, size, cutouts=held_cuts)
        if held_cuts
        else None
    )
    val_comp = (
        composite_set(val_lib, cuts, args.val_frames, args.seed + 1, size, negative_p=0.15)
        if cuts
        else None
    )
    print(
        f"data: {len(data.images)} training ({len(cuts)} cut-outs of {list(trained)}), "
        f"{len(val.images)} validation images {size}, scales {scales} "
        f"in {time.monotonic() - t0:.0f} s",
        flush=True,
    )

    model = UNet(base=args.base)
    t1 = time.monotonic()
    losses = train(
        model,
        per_scale,
        seconds=args.minutes * 60,
        max_steps=args.max_steps,
        batch=args.batch,
        lr=args.lr,
        seed=args.seed,
        dice=args.dice,
    )
    train_s = time.monotonic() - t1
    print(f"trained {len(losses)} steps in {train_s / 60:.1f} min", flush=True)

    synthetic = _iou_at(model, val, eval_scales)
    fit = SegSet(data.images[::20], data.masks[::20], data.names[::20])
    validation: dict[str, Any] = {
        "synthetic_held_out": synthetic,
        "synthetic_train_subset": {
            k: {m: v[m] for m in ("iou_pooled", "iou_mean", "images")}
            for k, v in _iou_at(model, fit, eval_scales).items()
        },
    }
    if val_cut is not None:
        validation["synthetic_held_out_cutouts"] = _iou_at(model, val_cut, eval_scales)
    if val_comp is not None:  # the trained fold's cut-outs over the validation photos
        validation["composite_validation"] = _iou_at(model, val_comp, eval_scales)
    try:
        if held:
            validation["suim_held_out"] = _iou_at(
                model, load_suim(args.backgrounds, (480, 640), held), eval_scales
            )
        if trained:
            validation["suim_trained_on"] = _iou_at(
                model, load_suim(args.backgrounds, (480, 640), trained), eval_scales
            )
    except FileNotFoundError as exc:
        validation["suim_held_out"] = f"not run: {exc}"
    for key, v in validation.items():
        if isinstance(v, dict):
            print(key, {k: r["iou_pooled"] for k, r in v.items()}, flush=True)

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
        "input_hw": list(input_hw),  # the size edge.infer.segment runs it at
        "input_spec": (
            "(N, 1, H, W) float32 grey image standardised per image ((g - mean) / max(std, 1)); "
            "H, W multiples of 16; grey = ITU-R 601 luma of RGB; frames shrunk to input_hw "
            "with area interpolation"
        ),
        "output_convention": "(N, 2, H, W) logits: 0 background, 1 target; mask = argmax",
        "loss": "cross-entropy" + (f" + {args.dice} x soft Dice (target)" if args.dice else ""),
        "training": {
            "optimizer": f"Adam lr {args.lr}, cosine decay over "
            + ("--max-steps" if args.max_steps else "the time budget (wall clock)"),
            "batch": args.batch,
            "scales_hw": [list(hw) for hw in scales],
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
            "real_cutouts": {
                "fold": fold,
                "suim_images": list(trained),
                "cutouts": len(cuts),
                "p_per_target": args.cutout_p if cuts else 0.0,
                "suim_photos_copies": args.suim_copies if trained else 0,
                "held_out_suim_images": list(held),
            },
            "projector_p": args.projector_p,
            "augmented_to": len(data.images),
            "augmentation": "scale 0.75-1.3, rotation +-30 deg, translation +-15 %; "
            + ("photometric (models.seg_data.photometric); " if args.photometric else "")
            + "random horizontal flips while training",
            "size_hw": list(size),
            "seeds": f"frame i: numpy default_rng([{args.seed}, i])",
            "background_root": str(train_lib.root),
            "backgrounds_clean": bool(args.clean),
            "backgrounds_train": [str(p.relative_to(train_lib.root)) for p in train_lib.paths],
            "backgrounds_validation": [str(p.relative_to(val_lib.root)) for p in val_lib.paths],
        },
        "validation": {
            **validation,
            "iou": "per input size HxW: the frame shrunk to it (area), the mask scaled back "
            "(nearest), no dilation; pooled over all pixels; SUIM at 480x640",
            "synthetic_frames": args.val_frames,
            "synthetic_seeds": f"default_rng([{args.seed}, 1000000 + i])",
            "synthetic_held_out_backgrounds": [
                str(p.relative_to(old_val_lib.root)) for p in old_val_lib.paths
            ],
            "suim_target": "fish (masks/FV) or divers (masks/HD) of suim_test_samples",
        },
        "reproduce": command,
    }
    example = to_tensor(val.images[:1]) if len(val.images) else torch.zeros(1, 1, *size)
    written = export_onnx(model, example, out, card, output_names=("logits",))
    print(
        f"wrote {out} ({written['bytes']} bytes, {written['parameters']} parameters, "
        f"sha256 {written['sha256']})",
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
