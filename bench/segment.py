"""Segmentation: IoU against input resolution against time per mask (issue 16 item 3).

The U-Nets ``--models`` (default models/unet; several: the leave-fold-out models, e.g.
``unet unet_fold1``) run through ``edge.infer.segment.Segmenter`` on 640x480 grey frames at
each ``--sizes`` input size (the frame shrunk with area interpolation, the mask scaled back,
no dilation), one ORT thread. Scored at 480x640:

* SUIM: each model on the real fish + diver masks of the samples its card holds out
  (``--suim``: these stems for every model instead; ``all``: the 8), and, with several
  models, the held-out figures pooled (intersections and unions summed over the models:
  each image scored once, by the model that never saw it);
* rendered (first model): ``--frames`` held-out frames (seeds [0, 1_000_000 + i], the cards'
  validation seeds) over the clean validation photos, with its held-out SUIM images' fish
  and divers pasted in (p 0.6 per target) and, as the first card measured, without cut-outs
  over the first card's validation photos.

Time (first model): median ms per call (resize, standardise, ORT, mask back) over
``--calls`` calls on one frame, after ``--warmup``; the load average is printed beside it
(the machine is shared). ``--card``: also write the figures into the first model's card
(``validation.suim_k_fold``; the .onnx and its sha256 stay as they are).

    .venv/bin/python -m bench.segment [--models unet [unet_fold1]] [--sizes 96x128 144x192]
        [--frames 40] [--calls 30] [--card] [--json bench/results/segment.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench._common import load_average, machine, md_table, write_json
from edge.infer.segment import Segmenter
from edge.infer.session import ModelFile, SessionConfig, load_model
from models.seg_data import (
    SUIM_NAMES,
    SegSet,
    background_split,
    load_suim,
    render_set,
    suim_cutouts,
)
from models.unet import iou

REPO = Path(__file__).resolve().parents[1]

H, W = 480, 640


def _hw(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def score(seg: Segmenter, data: SegSet) -> dict[str, Any]:
    """Pooled and per-image IoU of ``seg``'s masks on ``data`` (480x640)."""
    pred = np.stack([seg(g).copy() for g in data.images])
    per = {n: iou(p, t) for n, p, t in zip(data.names, pred, data.masks, strict=True)}
    p, t = pred.astype(bool), data.masks.astype(bool)
    return {
        "iou_pooled": round(iou(pred, data.masks), 4),
        "intersection_px": int(np.count_nonzero(p & t)),  # to pool over folds
        "union_px": int(np.count_nonzero(p | t)),
        "per_image": {n: (None if np.isnan(v) else round(v, 4)) for n, v in per.items()},
    }


def time_ms(seg: Segmenter, grey: np.ndarray, calls: int, warmup: int) -> float:
    for _ in range(warmup):
        seg(grey)
    ts = []
    for _ in range(calls):
        t = time.perf_counter()
        seg(grey)
        ts.append(time.perf_counter() - t)
    return float(np.median(ts) * 1e3)


def held_out(model: ModelFile, suim: Sequence[str] | None) -> tuple[str, ...]:
    """The SUIM stems to score ``model`` on: ``suim`` (``["all"]``: the 8), else its card's
    held-out images (all 8 when the card holds none out)."""
    if suim == ["all"]:
        return SUIM_NAMES
    cuts = model.card.get("training_data", {}).get("real_cutouts", {})
    return tuple(suim or cuts.get("held_out_suim_images") or SUIM_NAMES)


def pool(scores: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Several models' score() on disjoint images -> IoU of the summed intersections over
    the summed unions, and every image's IoU."""
    union = sum(s["union_px"] for s in scores)
    per: dict[str, Any] = {}
    for s in scores:
        per.update(s["per_image"])
    inter = sum(s["intersection_px"] for s in scores)
    return {"iou_pooled": round(inter / union, 4) if union else None, "per_image": per}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", nargs="+", default=["unet"])
    ap.add_argument("--sizes", type=_hw, nargs="+", default=[(96, 128), (144, 192), (192, 256)])
    ap.add_argument("--suim", nargs="+", default=None, help="SUIM stems, or 'all'")
    ap.add_argument("--frames", type=int, default=40, help="held-out rendered frames")
    ap.add_argument("--calls", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--card", action="store_true", help="write into the first model's card")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    models = [load_model(m) for m in args.models]
    helds = [held_out(m, args.suim) for m in models]
    if len(models) > 1 and len({n for h in helds for n in h}) < sum(len(h) for h in helds):
        raise SystemExit("the models' held-out images overlap: pooled figures need disjoint ones")
    suims = [load_suim(None, (H, W), h) for h in helds]
    _, val_clean = background_split(clean=True)
    _, val_first = background_split()
    cuts = suim_cutouts(None, helds[0])
    rendered = render_set(val_clean, args.frames, 0, (H, W), offset=1_000_000, cutouts=cuts)
    plain = render_set(val_first, args.frames, 0, (H, W), offset=1_000_000)
    frame = rendered.images[0]

    rows, results = [], []
    for hw in args.sizes:
        segs = [
            Segmenter(m, (H, W), SessionConfig(threads=1), dilate_px=0, input_hw=hw) for m in models
        ]
        load = load_average()[0]
        ms = time_ms(segs[0], frame, args.calls, args.warmup)
        per_model = [score(seg, suim) for seg, suim in zip(segs, suims, strict=True)]
        pooled = pool(per_model)
        r = {
            "input_hw": list(hw),
            "ms_per_mask": round(ms, 2),
            "load_1min": round(load, 2),
            "suim": {m.path.stem: s for m, s in zip(models, per_model, strict=True)},
            "suim_pooled": pooled,
            "rendered_cutouts": score(segs[0], rendered)["iou_pooled"],
            "rendered_plain": score(segs[0], plain)["iou_pooled"],
        }
        results.append(r)
        rows.append(
            [
                f"{hw[0]}x{hw[1]}",
                *(f"{s['iou_pooled']:.3f}" for s in per_model),
                f"{pooled['iou_pooled']:.3f}",
                " ".join(
                    f"{v:.2f}" if v is not None else "-" for v in pooled["per_image"].values()
                ),
                f"{r['rendered_cutouts']:.3f}",
                f"{r['rendered_plain']:.3f}",
                f"{ms:.1f}",
                f"{load:.1f}",
            ]
        )
        print(rows[-1], flush=True)
    for m, h in zip(models, helds, strict=True):
        print(f"model {m.path.name} sha256 {m.sha256[:12]}: SUIM images {list(h)}")
    print(
        md_table(
            [
                "input HxW",
                *(f"SUIM {m.path.stem}" for m in models),
                "SUIM pooled",
                "per image",
                "rendered + cut-outs",
                "rendered (first card's)",
                "ms / mask",
                "load 1 min",
            ],
            rows,
        )
    )
    doc = {
        "bench": "segment",
        "models": {m.path.name: m.sha256 for m in models},
        "suim_images": {m.path.name: list(h) for m, h in zip(models, helds, strict=True)},
        "frames": args.frames,
        "results": results,
        "machine": machine(),
    }
    if args.card:
        card_path = models[0].path.with_suffix(".json")
        card = json.loads(card_path.read_text())
        card["validation"]["suim_k_fold"] = {
            "what": "each model scored through edge.infer.segment.Segmenter (one ORT thread, "
            "no dilation, 480x640) on the SUIM images its card holds out; pooled: summed "
            "intersections over summed unions",
            "command": ".venv/bin/python -m bench.segment "
            + " ".join(sys.argv[1:] if argv is None else argv),
            "models": doc["models"],
            "by_input_hw": {
                "x".join(map(str, r["input_hw"])): {
                    "pooled_held_out": r["suim_pooled"]["iou_pooled"],
                    "per_model": {k: v["iou_pooled"] for k, v in r["suim"].items()},
                    "per_image": r["suim_pooled"]["per_image"],
                    "ms_per_mask_first_model": r["ms_per_mask"],
                    "load_1min": r["load_1min"],
                    "rendered_480x640_cutouts_first_model": r["rendered_cutouts"],
                    "rendered_480x640_plain_first_model": r["rendered_plain"],
                }
                for r in results
            },
        }
        card_path.write_text(json.dumps(card, indent=1) + "\n")
        print(f"wrote validation.suim_k_fold into {card_path}")
    print(f"wrote {write_json('segment', doc, args.json)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
