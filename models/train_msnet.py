"""Train a multi-scale matching network (ms-cnn-fcn-N) and export it to ONNX with its card.

    .venv/bin/python -m models.train_msnet --scales 3 --steps 600 --out models/msnet3.onnx
    .venv/bin/python -m models.train_msnet --scales 3 --init models/msnet3.pt --bubbles \\
        --steps 200 --lr 3e-4 --out models/msnet3_trans.onnx      # transfer learning

Recipe (the same for every variant of the ablation): the input locally normalised over
5 x 5 px with eps 0.001 (``--norm``, ``--eps``; the nets of earlier sessions used 15 / 0.02
and were fine-tuned from there, as their cards' ``init_card`` chain says), dense crops of
the real training scenes (``models.stereo_data``: all shared scenes but the validation
families), photometric and water augmentation, and the dense contrastive loss (``--loss
ce``: softmax over the candidate disparities, soft target at the GT) or a hinge on cosine
similarities (``--loss hinge``: the GT match must beat each negative 2..10 px off by
``margin``). Adam, cosine-decayed learning rate, ``--threads`` threads. ``--bubbles``
draws the pairs from the bubble database (the paper's 8 conditions plus the clean pair):
the transfer-learning stage, started from ``--init``.

``--arch mc`` trains the small-receptive-field net instead (``models.msnet.MCNet``: ``--depth``
unpadded 3x3 convolutions, an 11 x 11 patch at depth 4 and ``--norm 3``), same recipe.
``--sim-fraction F`` draws F of the crops from ``--sim-pairs`` pairs rendered by ``edge.sim``
(``models.sim_data``: exact disparity, projector on and off, water, caustics; bubbles when
``--bubbles``), the rest from the real scenes; F = 1 trains on rendered pairs alone.
The weights are saved next to the ONNX file as ``.pt`` (for ``--init``; not shipped).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from models.export import export_onnx
from models.msnet import MCNet, MSNet
from models.sim_data import mix_weights, sim_pairs
from models.stereo_data import (
    NEG_MAX,
    NEG_MIN,
    VALIDATION,
    CropSampler,
    bubble_database,
    load_pairs,
    scene_key,
    split_scenes,
)

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "stereo"
OFFSETS = [o for o in range(-NEG_MAX, NEG_MAX + 1) if abs(o) >= NEG_MIN]


def hinge_loss(
    fl: torch.Tensor,
    fr: torch.Tensor,
    idx_l: torch.Tensor,
    idx_r: torch.Tensor,
    valid: torch.Tensor,
    margin: float,
) -> tuple[torch.Tensor, float]:
    """fl (B, F, h, w), fr (B, F, h, wr) unit features; idx_* (B, N) flat indices of each
    sampled left pixel and its GT match. Returns (loss, fraction of pixels whose match beats
    every negative)."""
    B, F = fl.shape[:2]
    flat_l = fl.reshape(B, F, -1)
    flat_r = fr.reshape(B, F, -1)
    gl = torch.gather(flat_l, 2, idx_l[:, None, :].expand(B, F, -1))  # (B, F, N)
    offs = torch.tensor([0, *OFFSETS], dtype=torch.int64)
    ir = idx_r[:, :, None] + offs  # (B, N, K); offsets stay in the row (sampler's margin)
    K = offs.numel()
    gr = torch.gather(flat_r, 2, ir.reshape(B, 1, -1).expand(B, F, -1)).reshape(B, F, -1, K)
    sim = (gl[..., None] * gr).sum(1)  # (B, N, K)
    pos, neg = sim[..., :1], sim[..., 1:]
    hinge = torch.relu(margin + neg - pos).mean(-1)  # (B, N)
    w = valid.float()
    loss = (hinge * w).sum() / w.sum().clamp(min=1.0)
    acc = ((pos[..., 0] > neg.max(-1).values).float() * w).sum() / w.sum().clamp(min=1.0)
    return loss, float(acc)


def contrastive_loss(
    fl: torch.Tensor,
    fr: torch.Tensor,
    gt: torch.Tensor,
    offset: Sequence[int],
    centre: Sequence[int],
    half: int = 32,
    temp: float = 0.1,
    sigma: float = 0.7,
    margin: int = 8,
) -> tuple[torch.Tensor, float]:
    """Dense contrastive loss over every candidate disparity (InfoNCE with soft targets).

    For each GT-valid left pixel, the cosine similarities to the right pixels of all
    disparities centre +- half are a softmax over candidates (temperature ``temp``); the
    target is a Gaussian (``sigma`` px) around the subpixel GT. Every candidate in the
    window is a negative, so far repetitions are penalised as well as near ones (what SGM
    needs), and every pixel of the crop is supervised. Returns (loss, fraction of pixels
    whose best candidate is within 1 px of the GT).

    All rows at once: one batched product gives every left-right similarity of a row
    (B, h, w, wr), the candidates are gathered from it (2x faster per training step than a
    loop over candidates, same loss).
    """
    B, _, h, w = fl.shape
    wr = fr.shape[-1]
    K = 2 * half + 1
    sim_full = torch.einsum("bfhw,bfhv->bhwv", fl, fr)
    off = torch.as_tensor(list(offset), dtype=torch.int64).view(B, 1, 1)
    dlo = torch.as_tensor(list(centre), dtype=torch.int64).view(B, 1, 1) - half
    ks = torch.arange(K).view(1, 1, K)
    xs = torch.arange(w).view(1, w, 1)
    col = xs + off - (dlo + ks)  # (B, w, K): right crop column of left x at candidate k
    vk = ((col >= 0) & (col < wr))[:, None].expand(B, h, w, K)
    idx = col.clamp(0, wr - 1)[:, None].expand(B, h, w, K)
    logits = (torch.gather(sim_full, 3, idx) / temp).masked_fill(~vk, -1e4)
    t = gt - dlo  # target index, float (B, h, w)
    use = torch.isfinite(t) & (t >= 1) & (t <= K - 2)
    use[:, :margin] = False
    use[:, h - margin :] = False
    use[:, :, :margin] = False
    use[:, :, w - margin :] = False
    if not bool(use.any()):
        return fl.sum() * 0.0, 0.0
    tt = torch.nan_to_num(t, nan=0.0)
    kf = torch.arange(K, dtype=torch.float32).view(1, 1, 1, K)
    target = torch.exp(-((kf - tt[..., None]) ** 2) / (2 * sigma**2)) * vk
    target = target / target.sum(-1, keepdim=True).clamp(min=1e-6)
    ce = -(target * torch.log_softmax(logits, dim=-1)).sum(-1)
    best = logits.argmax(-1).float()
    acc = float(((best - tt).abs() <= 1)[use].float().mean())
    return ce[use].mean(), acc


def train(
    net: MSNet | MCNet,
    sampler: CropSampler,
    steps: int,
    lr: float,
    batch: int,
    margin: float,
    log_every: int = 20,
    minutes: float | None = None,
    loss_kind: str = "ce",
    half: int = 32,
    checkpoint: Path | None = None,
    checkpoint_every: int = 0,
) -> list[dict[str, float]]:
    """Adam with cosine decay; returns the log (step, loss, accuracy, seconds). With
    ``checkpoint``, the weights are saved there every ``checkpoint_every`` steps (to watch
    the learning curve on validation while it trains)."""
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    t0 = time.perf_counter()
    log: list[dict[str, float]] = []
    run_l = run_a = 0.0
    net.train()
    for step in range(1, steps + 1):
        # cosine decay over the step budget, or over the time budget when that ends first
        frac = (step - 1) / steps
        if minutes is not None:
            frac = max(frac, (time.perf_counter() - t0) / (minutes * 60))
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0)))
        b = sampler.sample(batch)
        fl = net(torch.from_numpy(b.left))
        fr = net(torch.from_numpy(b.right))
        if loss_kind == "ce":
            assert b.gt is not None and b.offset is not None and b.centre is not None
            loss, acc = contrastive_loss(
                fl, fr, torch.from_numpy(b.gt), b.offset.tolist(), b.centre.tolist(), half
            )
        else:
            loss, acc = hinge_loss(
                fl,
                fr,
                torch.from_numpy(b.idx_l),
                torch.from_numpy(b.idx_r),
                torch.from_numpy(b.valid),
                margin,
            )
        opt.zero_grad()
        loss.backward()
        opt.step()
        run_l += float(loss.detach())
        run_a += acc
        out_of_time = minutes is not None and time.perf_counter() - t0 > minutes * 60
        if step % log_every == 0 or step == steps or out_of_time:
            # the log's last entry is the last step done, also when the time budget ends it
            n = step % log_every or log_every
            entry = {
                "step": step,
                "loss": round(run_l / n, 4),
                "acc": round(run_a / n, 4),
                "s": round(time.perf_counter() - t0, 1),
            }
            log.append(entry)
            print(json.dumps(entry), flush=True)
            run_l = run_a = 0.0
        if checkpoint is not None and checkpoint_every and step % checkpoint_every == 0:
            torch.save(net.state_dict(), checkpoint)
        if out_of_time:
            print(f"time budget reached at step {step}", flush=True)
            break
    net.eval()
    return log


def _load_weights(path: Path) -> dict[str, torch.Tensor]:
    """A state dict from a .pt, or from a shipped .onnx: the exporter keeps the module's
    parameter names as the graph's initializers, so the ONNX file (in git, unlike the .pt)
    is enough to start a transfer stage; ``load_state_dict`` then checks every name."""
    if path.suffix != ".onnx":
        return torch.load(path, map_location="cpu", weights_only=True)
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(str(path)).graph
    return {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in graph.initializer}


def _init_card(init: Path | None) -> dict[str, object] | None:
    """What the ``--init`` weights were: their card's recipe (the card beside the .pt), so a
    fine-tuned net's card tells the whole chain of commands that reproduces it."""
    if init is None or not init.with_suffix(".json").is_file():
        return None
    card = json.loads(init.with_suffix(".json").read_text())
    tr = card.get("training", {})
    return {
        "name": card.get("name"),
        "architecture": card.get("architecture"),
        "steps_done": tr.get("steps_done"),
        "bubble_database": tr.get("bubble_database"),
        "init_card": tr.get("init_card"),
        "reproduce": card.get("reproduce"),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", choices=("ms", "mc"), default="ms",
                    help="ms: MSNet (ms-cnn-fcn-N); mc: MCNet, small receptive field")  # fmt: skip
    ap.add_argument("--scales", type=int, default=3, help="ms only")
    ap.add_argument("--ch", type=int, default=32)
    ap.add_argument("--depth", type=int, default=4)
    ap.add_argument("--feat", type=int, default=32)
    ap.add_argument("--norm", type=int, default=None,
                    help="local normalisation window (px; default 5, --arch mc 3)")  # fmt: skip
    ap.add_argument("--eps", type=float, default=0.001, help="local normalisation: std + eps")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--minutes", type=float, default=None, help="stop early after this")
    ap.add_argument("--batch", type=int, default=6)
    ap.add_argument("--crop", type=int, default=128)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--margin", type=float, default=0.3, help="hinge loss margin")
    ap.add_argument("--loss", choices=("ce", "hinge"), default="ce")
    ap.add_argument("--half", type=int, default=32, help="ce: candidates centre +- half")
    ap.add_argument("--bubbles", action="store_true", help="train on the bubble database")
    ap.add_argument("--sim-fraction", type=float, default=0.0, help="crops from rendered pairs")
    ap.add_argument("--sim-pairs", type=int, default=120, help="pairs rendered (seed --seed)")
    ap.add_argument("--sim-backgrounds", type=Path, default=None,
                    help="photos behind the rendered targets (edge.sim's default)")  # fmt: skip
    ap.add_argument("--init", type=Path, default=None,
                    help="start from these weights: a .pt, or the shipped .onnx")  # fmt: skip
    ap.add_argument("--checkpoint-every", type=int, default=0, help="save the .pt every N steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--out", type=Path, required=True, help="ONNX file to write")
    ap.add_argument("--name", default=None, help="model name for the card")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    if not 0.0 <= args.sim_fraction <= 1.0:
        print(f"error: --sim-fraction must be in [0, 1], got {args.sim_fraction}", file=sys.stderr)
        return 2
    if args.norm is None:
        args.norm = 3 if args.arch == "mc" else 5
    net: MSNet | MCNet
    if args.arch == "mc":
        net = MCNet(args.ch, args.depth, args.feat, args.norm, args.eps)
    else:
        net = MSNet(args.scales, args.ch, args.depth, args.feat, args.norm, args.eps)
    if args.init is not None:
        state = _load_weights(args.init)
        try:
            net.load_state_dict(state)
        except RuntimeError as exc:  # another architecture: say which file, not a traceback
            first = str(exc).strip().splitlines()[-1].strip()
            print(f"error: {args.init} does not fit this architecture: {first}", file=sys.stderr)
            return 2
    train_paths = split_scenes(args.data_dir)[0] if args.sim_fraction < 1 else []
    if not train_paths and args.sim_fraction < 1:
        print(f"error: no scenes under {args.data_dir}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    pairs = load_pairs(train_paths)
    if args.bubbles:
        pairs = bubble_database(pairs, seed=args.seed)
    rendered = []
    if args.sim_fraction > 0:
        rendered = sim_pairs(
            args.sim_pairs, args.seed, bubbles=args.bubbles, backgrounds=args.sim_backgrounds
        )
    weights = mix_weights(pairs, rendered, args.sim_fraction)
    print(f"{len(pairs)} real + {len(rendered)} rendered training pairs in "
          f"{time.perf_counter() - t0:.0f}s", flush=True)  # fmt: skip
    sampler = CropSampler(
        [*pairs, *rendered], h=args.crop, w=args.crop, seed=args.seed, weights=weights
    )
    log = train(
        net,
        sampler,
        args.steps,
        args.lr,
        args.batch,
        args.margin,
        minutes=args.minutes,
        loss_kind=args.loss,
        half=args.half,
        checkpoint=args.out.with_suffix(".pt"),
        checkpoint_every=args.checkpoint_every,
    )
    torch.save(net.state_dict(), args.out.with_suffix(".pt"))

    name = args.name or args.out.stem
    cmd = ".venv/bin/python -m models.train_msnet " + shlex.join(
        sys.argv[1:] if argv is None else list(argv)
    )
    card = {
        "name": name,
        "task": "dense matching features: cost(d) = 1 - <f_L(x, y), f_R(x - d, y)>",
        "architecture": {
            "class": f"models.msnet.{type(net).__name__}",
            "scales": net.scales,
            **net.config,
            "receptive_field_px": net.receptive_field,
            "paper": (
                f"ms-cnn-fcn-{args.scales} (Ichimaru, Furukawa, Kawasaki, WACV)"
                if args.arch == "ms"
                else "MC-CNN-fast style (Zbontar & LeCun, JMLR 2016), unpadded, small RF"
            ),
        },
        "input_spec": "grey image / 255, float32 (N, 1, H, W); local normalisation inside",
        "output_spec": "float32 (N, F, H, W), unit length along F",
        "training": {
            "data": (
                "shared Middlebury 2001-2014 and ETH3D scenes (../shared/data/stereo)"
                if train_paths
                else "rendered pairs only (models.sim_data)"
            ),
            "training_scenes": [scene_key(p) for p in train_paths],
            "validation_scenes": list(VALIDATION),
            "bubble_database": bool(args.bubbles),
            "rendered": (
                {
                    "source": "models.sim_data (edge.sim.frames.render_frame), exact GT",
                    "pairs": len(rendered),
                    "fraction_of_crops": args.sim_fraction,
                    "seed": args.seed,
                }
                if rendered
                else None
            ),
            "init": str(args.init) if args.init else None,
            "init_card": _init_card(args.init),
            "steps_done": int(log[-1]["step"]) if log else 0,
            "batch": args.batch,
            "crop": args.crop,
            "loss": (
                f"contrastive (softmax over disparities centre +- {args.half}, soft target)"
                if args.loss == "ce"
                else f"hinge, margin {args.margin}, negatives {NEG_MIN}..{NEG_MAX} px off"
            ),
            "lr": args.lr,
            "seed": args.seed,
            "threads": args.threads,
            "seconds": round(time.perf_counter() - t0),
            "final_log": log[-3:],
        },
        "validation": {},
        "reproduce": cmd,
    }
    example = torch.zeros(1, 1, 64, 64)
    export_onnx(net, example, args.out, card, output_names=("features",))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
