"""Train the texture-recovery net (models.texture_net), validate, export ONNX with a card.

::

    .venv/bin/python -m models.train_texture --mode supervised --out models/texture.onnx
        [--minutes 12] [--frames 120] [--threads 1] [--seed 0]
    .venv/bin/python -m models.train_texture --mode unsupervised --out models/texture_unsup.onnx
    .venv/bin/python -m models.train_texture --evaluate models/texture.onnx [--threads 1]

Data (models.texture_data), grey 240 x 320, random 64 x 64 crops with flips:

* supervised: pattern-on / pattern-off pairs rendered by edge.sim (``--frames``) and
  bubble / no-bubble pairs over the training photos and the training stereo scenes; one
  remover R for both, loss MSE(R(in), clean).
* unsupervised (the paper's variant for when no clean pairs exist): first a pattern detector
  D (the same architecture, no residual) trained on the pairs to output in - clean, for
  ``--detector-share`` of the time; then D is frozen and R is trained on OTHER rendered
  frames, inputs only, with MSE(in, R(in)) + lambda * MSE(D(R(in)), 0) (gradients into R
  only; ``--lam``).

Validation (never trained on): ``--val-frames`` pattern pairs with seeds
``[seed, 1000000 + i]`` over the held-out photos; bubbles over the held-out photos and over
the SUIM test photos. PSNR / SSIM of the input, of the classical baseline
(models.texture_eval.classical_restore) and of the net against the clean image.
Pattern pairs are also scored over the target pixels only (``target_psnr_db``): the pattern
falls on the targets alone (2-22 % of a frame), so the whole-frame PSNR hides most of it.
Runs on ``--threads`` torch threads; prints progress; writes ``<out>`` and its ``.json``.
``--evaluate A.onnx [B.onnx ...]`` prints the same validation of exported removers (applied
in that order, as the runtime's ``[texture]`` chain) and trains nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from edge.sim.pattern import CONTRAST as PATTERN_CONTRAST
from models.export import export_onnx
from models.seg_data import background_split
from models.stereo_data import split_scenes
from models.texture_data import (
    DEPTH_RANGE_M,
    VAL_OFFSET,
    PairSet,
    concat,
    pattern_set,
    photo_bubble_set,
    stereo_bubble_set,
    suim_bubble_set,
)
from models.texture_eval import classical_restore, psnr, ssim
from models.texture_net import TextureNet

SIZE = (240, 320)
STEREO = Path(__file__).resolve().parents[2] / "shared" / "data" / "stereo"
UNSUP_OFFSET = 500_000  # the remover's own frames in the unsupervised variant
STRONG_CONTRAST = 2.0  # a second held-out set: a projector 3.3x the rig's (dots 6x the ground)


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """uint8 (N, H, W) -> float32 (N, 1, H, W) / 255."""
    return torch.from_numpy(images.astype(np.float32)[:, None] / 255.0)


def restore(model: TextureNet, images: np.ndarray, batch: int = 4) -> np.ndarray:
    """uint8 (N, H, W) (H, W multiples of 4) -> uint8 (N, H, W) restored."""
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            y = model(to_tensor(images[i : i + batch]))[:, 0].numpy()
            out.append(np.clip(np.rint(y * 255.0), 0, 255).astype(np.uint8))
    return np.concatenate(out)


def target_psnr(est: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float | None:
    """PSNR (dB) of uint8 (H, W) ``est`` against ``ref`` over the pixels where ``mask`` is
    non-zero; None if there are none (a frame without targets)."""
    on = mask.astype(bool)
    if not on.any():
        return None
    mse = float(np.mean((est[on].astype(np.float64) - ref[on].astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * math.log10(255.0**2 / mse)


def scores(data: PairSet, restorer: Callable[[np.ndarray], np.ndarray] | None) -> dict[str, Any]:
    """Mean PSNR (dB) and SSIM of input, classical baseline and net (``restorer``: uint8
    (N, H, W) -> uint8 (N, H, W)) against the targets. Sets with masks also get the mean PSNR
    over the target pixels (``target_psnr_db``, frames with targets only)."""
    rows: dict[str, list[tuple[float, float]]] = {"input": [], "classical": [], "net": []}
    on_target: dict[str, list[float]] = {k: [] for k in rows}
    net = restorer(data.inputs) if restorer is not None else None
    for i, (x, y) in enumerate(zip(data.inputs, data.targets, strict=True)):
        made = {"input": x, "classical": classical_restore(x)}
        if net is not None:
            made["net"] = net[i]
        for k, v in made.items():
            rows[k].append((psnr(v, y), ssim(v, y)))
            t = target_psnr(v, y, data.masks[i]) if data.masks is not None else None
            if t is not None:
                on_target[k].append(t)
    out: dict[str, Any] = {"images": len(data)}
    if data.masks is not None:
        out["target_images"] = len(on_target["input"])
        out["target_share"] = round(float(data.masks.astype(bool).mean()), 4)
    for k, v in rows.items():
        if v:
            a = np.asarray(v)
            out[k] = {
                "psnr_db": round(float(a[:, 0].mean()), 2),
                "ssim": round(float(a[:, 1].mean()), 4),
            }
            if on_target[k]:
                out[k]["target_psnr_db"] = round(float(np.mean(on_target[k])), 2)
    return out


def onnx_restorer(*paths: Path, threads: int = 1) -> Callable[[np.ndarray], np.ndarray]:
    """Exported removers (each with its card), applied in order through the runtime's own
    chain (edge.infer.texture.TextureStage, uint8 between stages), as uint8 (N, H, W) ->
    uint8 (N, H, W)."""
    from edge.infer.session import SessionConfig, load_model
    from edge.infer.texture import TextureStage

    stage = TextureStage(*(load_model(p) for p in paths), config=SessionConfig(threads=threads))

    def run(images: np.ndarray) -> np.ndarray:
        return np.stack([stage(x).copy() for x in images])  # the stage reuses its buffer

    return run


def crop_origins(
    data: PairSet, n: int, crop: int, gen: np.random.Generator, focus: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where ``n`` random crop x crop pairs are cut: (pair index, top row, left column).

    ``focus``: the share of crops centred on a random target pixel (``data.masks``), where
    the pattern falls (clamped at the border); the others (and pairs without a target) are
    placed uniformly. 0 draws exactly what earlier versions drew.
    """
    idx = gen.integers(0, len(data), n)
    h, w = data.inputs.shape[1:]
    ys, xs = gen.integers(0, h - crop + 1, n), gen.integers(0, w - crop + 1, n)
    if focus > 0.0 and data.masks is not None:
        for k in np.flatnonzero(gen.random(n) < focus):
            ty, tx = np.nonzero(data.masks[idx[k]])
            if len(ty):
                j = gen.integers(len(ty))
                ys[k] = min(max(ty[j] - crop // 2, 0), h - crop)
                xs[k] = min(max(tx[j] - crop // 2, 0), w - crop)
    return idx, ys, xs


def crops(
    data: PairSet, n: int, crop: int, gen: np.random.Generator, focus: float = 0.0
) -> tuple[torch.Tensor, ...]:
    """``n`` random crop x crop pairs (:func:`crop_origins`) with random flips -> (inputs,
    targets) tensors."""
    idx, ys, xs = crop_origins(data, n, crop, gen, focus)
    a = np.stack(
        [data.inputs[i, y : y + crop, x : x + crop] for i, y, x in zip(idx, ys, xs, strict=True)]
    )
    b = np.stack(
        [data.targets[i, y : y + crop, x : x + crop] for i, y, x in zip(idx, ys, xs, strict=True)]
    )
    if gen.random() < 0.5:
        a, b = a[:, :, ::-1], b[:, :, ::-1]
    return to_tensor(np.ascontiguousarray(a)), to_tensor(np.ascontiguousarray(b))


def fit(
    model: torch.nn.Module,
    loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    data: PairSet,
    *,
    seconds: float,
    max_steps: int | None,
    batch: int,
    crop: int,
    lr: float,
    gen: np.random.Generator,
    tag: str,
    focus: float = 0.0,
    log_every: int = 50,
) -> list[float]:
    """Adam with cosine decay over the time (or steps) budget -> the loss of each step."""
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    losses: list[float] = []
    start = time.monotonic()
    step = 0
    while True:
        elapsed = time.monotonic() - start
        if elapsed >= seconds or (max_steps is not None and step >= max_steps):
            return losses
        done = step / max_steps if max_steps else elapsed / seconds
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * min(done, 1.0)))
        x, y = crops(data, batch, crop, gen, focus)
        model.train()
        loss = loss_fn(x, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        step += 1
        if log_every and step % log_every == 0:
            recent = float(np.mean(losses[-log_every:]))
            print(f"{tag} step {step} loss {recent:.3e} t {elapsed / 60:.1f} min", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m models.train_texture", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--mode", choices=("supervised", "unsupervised"), default="supervised")
    ap.add_argument("--out", type=Path, help="output .onnx path (needed unless --evaluate)")
    ap.add_argument(
        "--evaluate",
        type=Path,
        nargs="+",
        default=None,
        metavar="ONNX",
        help="score these removers, applied in this order (uint8 between them, as "
        "the runtime's [texture] chain); no training",
    )
    ap.add_argument("--minutes", type=float, default=12.0, help="training time budget")
    ap.add_argument("--max-steps", type=int, default=None, help="step budget (deterministic)")
    ap.add_argument("--frames", type=int, default=120, help="rendered pattern pairs")
    ap.add_argument("--val-frames", type=int, default=24, help="held-out rendered pairs")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--crop", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--lam", type=float, default=4.0, help="unsupervised: weight of D(R(in))")
    ap.add_argument("--detector-share", type=float, default=0.35, help="unsupervised: D's time")
    ap.add_argument(
        "--contrast",
        type=float,
        nargs=2,
        default=(PATTERN_CONTRAST, PATTERN_CONTRAST),
        metavar=("LO", "HI"),
        help="training frames' projector strength range (default: the sim rig's)",
    )
    ap.add_argument(
        "--focus",
        type=float,
        default=0.0,
        help="share of crops centred on a target pixel (where the pattern is)",
    )
    ap.add_argument(
        "--kinds",
        choices=("both", "pattern"),
        default="both",
        help="supervised: what the remover is trained on",
    )
    ap.add_argument(
        "--widths",
        type=int,
        nargs=3,
        default=(12, 16, 24),
        metavar="W",
        help="channels per resolution, fine to coarse",
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.out is None and args.evaluate is None:
        ap.error("--out is required unless --evaluate")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    gen = np.random.default_rng(args.seed)

    t0 = time.monotonic()
    train_lib, val_lib = background_split()
    val_pattern = pattern_set(val_lib, args.val_frames, args.seed, SIZE, offset=VAL_OFFSET)
    val_both = pattern_set(val_lib, args.val_frames, args.seed, SIZE, offset=VAL_OFFSET,
                           bubbles=True)  # fmt: skip
    val_strong = pattern_set(val_lib, args.val_frames, args.seed, SIZE, offset=VAL_OFFSET,
                             contrast=STRONG_CONTRAST)  # fmt: skip
    val_bubbles = photo_bubble_set(val_lib, SIZE, args.seed + 1)
    suim = suim_bubble_set(SIZE, args.seed + 2)
    held_out = {  # the validation, in the cards' order
        "pattern_held_out": val_pattern,
        "pattern_bubbles_held_out": val_both,
        "pattern_strong_held_out": val_strong,
        "bubbles_held_out_photos": val_bubbles,
        "bubbles_suim_photos": suim,
    }
    if args.evaluate is not None:
        net = onnx_restorer(*args.evaluate, threads=args.threads)
        print(json.dumps({k: scores(v, net) for k, v in held_out.items()}, indent=1), flush=True)
        return 0
    contrast = tuple(args.contrast) if args.contrast[0] != args.contrast[1] else args.contrast[0]
    pattern = pattern_set(train_lib, args.frames, args.seed, SIZE, contrast=contrast)
    with_bubbles = args.mode == "supervised" and args.kinds == "both"
    bubbles: PairSet | None = None
    if with_bubbles:  # rendered only for the net that trains on them
        train_scenes, _ = split_scenes(STEREO) if STEREO.is_dir() else ([], [])
        bubbles = concat([photo_bubble_set(train_lib, SIZE, args.seed),
                          stereo_bubble_set(train_scenes, SIZE, args.seed)])  # fmt: skip
    n_bubbles = len(bubbles) if bubbles is not None else 0
    print(f"data: {len(pattern)} pattern pairs, {n_bubbles} bubble pairs, "
          f"{time.monotonic() - t0:.0f} s", flush=True)  # fmt: skip

    seconds = args.minutes * 60.0
    common = dict(max_steps=args.max_steps, batch=args.batch, crop=args.crop, lr=args.lr, gen=gen,
                  focus=args.focus)  # fmt: skip
    widths = tuple(args.widths)
    model = TextureNet(widths=widths)
    losses: dict[str, list[float]] = {}
    t1 = time.monotonic()
    if args.mode == "supervised":
        data = concat([pattern, bubbles]) if bubbles is not None else pattern
        losses["R"] = fit(model, lambda x, y: F.mse_loss(model(x), y), data, seconds=seconds,
                          tag="R", **common)  # fmt: skip
        unsup_data: dict[str, Any] = {}
    else:
        det = TextureNet(widths=widths, residual=False)
        losses["D"] = fit(det, lambda x, y: F.mse_loss(det(x), x - y), pattern,
                          seconds=seconds * args.detector_share, tag="D", **common)  # fmt: skip
        for p in det.parameters():
            p.requires_grad_(False)
        det.eval()
        own = pattern_set(train_lib, args.frames, args.seed, SIZE, offset=UNSUP_OFFSET,
                          contrast=contrast)  # fmt: skip
        # inputs only, no clean images; the target masks stay (the U-Net gives them at run time)
        own = PairSet(own.inputs, own.inputs, own.names, own.kinds, own.masks)

        def unsup_loss(x: torch.Tensor, _: torch.Tensor) -> torch.Tensor:
            r = model(x)
            return F.mse_loss(r, x) + args.lam * F.mse_loss(det(r), torch.zeros_like(r))

        losses["R"] = fit(model, unsup_loss, own, seconds=seconds * (1 - args.detector_share),
                          tag="R", **common)  # fmt: skip
        unsup_data = {
            "remover_frames": len(own),
            "remover_seeds": f"[{args.seed}, {UNSUP_OFFSET} + i], inputs only",
        }
    train_s = time.monotonic() - t1

    validation = {k: scores(v, lambda x: restore(model, x)) for k, v in held_out.items()}
    print(f"validation {validation}", flush=True)
    command = (
        f"OMP_NUM_THREADS={args.threads} .venv/bin/python -m models.train_texture "
        + shlex.join(sys.argv[1:] if argv is None else list(argv))
    )
    steps = {k: len(v) for k, v in losses.items()}
    card = {
        "name": f"texture-{args.mode}"
        if with_bubbles or args.mode != "supervised"
        else "texture-pattern",
        "architecture": (
            "3-resolution texture net (full, 1/2, 1/4 by 2x2 average pooling), an independent "
            f"CNN per resolution ((3x3 conv + ReLU) x (3, 3, 4), widths {widths}), each "
            "output (8 ch) bilinearly up-sampled x2 and concatenated to the next finer image, "
            "residual 1-channel output"
        ),
        "input_spec": "(N, 1, H, W) float32 grey / 255; H, W multiples of 4; grey = ITU-R 601 luma",
        "output_convention": "(N, 1, H, W) float32 restored grey / 255 (clip to [0, 1])",
        "loss": (
            "MSE(R(in), clean)"
            if args.mode == "supervised"
            else f"D: MSE(D(in), in - clean); R: MSE(in, R(in)) + {args.lam} MSE(D(R(in)), 0) "
            "with D frozen"
        ),
        "removes": ["pattern", "bubbles"] if with_bubbles else ["pattern"],
        "training": {
            "optimizer": f"Adam lr {args.lr}, cosine decay over the time budget",
            "batch": args.batch,
            "crop": args.crop,
            "target_centred_crops": args.focus,
            "steps": steps,
            "minutes": round(train_s / 60, 1),
            "threads": args.threads,
            "seed": args.seed,
            "final_loss_mean_last_50": {k: float(np.mean(v[-50:])) for k, v in losses.items() if v},
        },
        "training_data": {
            "pattern_pairs": len(pattern),
            "pattern_source": "edge.sim.frames.render_frame twice per seed, projector on "
            "(sensor noise 1 grey level) and off (noise 0, brightness/contrast matched by "
            f"models.texture_data.match_brightness); bubbles off; targets at {DEPTH_RANGE_M} m; "
            f"projector contrast {contrast}",
            "pattern_seeds": f"[{args.seed}, i], i < {args.frames}",
            "bubble_pairs": n_bubbles,
            "bubble_source": "edge.sim.bubbles.overlay_bubbles (the 8 paper conditions by seed) "
            "over the training photos of models.seg_data.background_split and the left views "
            "of the training stereo scenes (models.stereo_data.split_scenes)",
            "size_hw": list(SIZE),
            **unsup_data,
        },
        "validation": {
            **validation,
            "pattern_seeds": f"[{args.seed}, {VAL_OFFSET} + i] over the held-out photos",
            "pattern_contrast": PATTERN_CONTRAST,
            "pattern_strong_contrast": STRONG_CONTRAST,
            "pattern_bubbles": "the pattern frames with the paper's condition i mod 8 in front",
            "metrics": "mean over images of PSNR (dB, whole image) and SSIM (Gaussian 11x11, "
            "sigma 1.5) against the clean image; target_psnr_db: mean PSNR over the target "
            "pixels of edge.sim's mask (frames with targets), where the pattern falls; "
            "classical = Telea inpainting over a white-top-hat mask (models.texture_eval)",
        },
        "reproduce": command,
    }
    example = to_tensor(val_pattern.inputs[:1])
    written = export_onnx(model, example, args.out, card, output_names=("restored",))
    print(f"wrote {args.out} ({written['bytes']} bytes, sha256 {written['sha256']})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
