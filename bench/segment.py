"""Segmentation: IoU against input resolution against time per mask (issue 16 item 3).

The U-Net (``--model``, default models/unet) runs through ``edge.infer.segment.Segmenter``
on 640x480 grey frames at each ``--sizes`` input size (the frame shrunk with area
interpolation, the mask scaled back, no dilation), one ORT thread. Scored at 480x640:

* SUIM: the real fish + diver masks of the samples ``--suim`` (default: the fold the
  shipped model did not train on, from its card; ``all``: the 8);
* rendered: ``--frames`` held-out frames (seeds [0, 1_000_000 + i], the cards' validation
  seeds) over the clean validation photos, with the held-out SUIM images' fish and divers
  pasted in (p 0.6 per target) and, as the first card measured, without cut-outs over the
  first card's validation photos.

Time: median ms per call (resize, standardise, ORT, mask back) over ``--calls`` calls on one
frame, after ``--warmup``; the load average is printed beside it (the machine is shared).

    .venv/bin/python bench/segment.py [--model unet] [--sizes 96x128 144x192 192x256]
        [--frames 40] [--calls 30] [--json bench/results/segment.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import load_average, machine, md_table, write_json  # noqa: E402
from edge.infer.segment import Segmenter  # noqa: E402
from edge.infer.session import SessionConfig, load_model  # noqa: E402
from models.seg_data import (  # noqa: E402
    SUIM_NAMES,
    SegSet,
    background_split,
    load_suim,
    render_set,
    suim_cutouts,
)
from models.unet import iou  # noqa: E402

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


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="unet")
    ap.add_argument("--sizes", type=_hw, nargs="+", default=[(96, 128), (144, 192), (192, 256)])
    ap.add_argument("--suim", nargs="+", default=None, help="SUIM stems, or 'all'")
    ap.add_argument("--frames", type=int, default=40, help="held-out rendered frames")
    ap.add_argument("--calls", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    model = load_model(args.model)
    card_cuts = model.card.get("training_data", {}).get("real_cutouts", {})
    if args.suim == ["all"]:
        held: Sequence[str] = SUIM_NAMES
    else:
        held = args.suim or card_cuts.get("held_out_suim_images") or SUIM_NAMES
    suim = load_suim(None, (H, W), held)
    _, val_clean = background_split(clean=True)
    _, val_first = background_split()
    cuts = suim_cutouts(None, held)
    rendered = render_set(val_clean, args.frames, 0, (H, W), offset=1_000_000, cutouts=cuts)
    plain = render_set(val_first, args.frames, 0, (H, W), offset=1_000_000)
    frame = rendered.images[0]

    rows, results = [], []
    for hw in args.sizes:
        seg = Segmenter(model, (H, W), SessionConfig(threads=1), dilate_px=0, input_hw=hw)
        load = load_average()[0]
        ms = time_ms(seg, frame, args.calls, args.warmup)
        r = {
            "input_hw": list(hw),
            "ms_per_mask": round(ms, 2),
            "load_1min": round(load, 2),
            "suim": score(seg, suim),
            "rendered_cutouts": score(seg, rendered)["iou_pooled"],
            "rendered_plain": score(seg, plain)["iou_pooled"],
        }
        results.append(r)
        rows.append(
            [
                f"{hw[0]}x{hw[1]}",
                f"{r['suim']['iou_pooled']:.3f}",
                " ".join(
                    f"{v:.2f}" if v is not None else "-" for v in r["suim"]["per_image"].values()
                ),
                f"{r['rendered_cutouts']:.3f}",
                f"{r['rendered_plain']:.3f}",
                f"{ms:.1f}",
                f"{load:.1f}",
            ]
        )
        print(rows[-1], flush=True)
    print(f"model {model.path.name} sha256 {model.sha256[:12]}; SUIM images {list(held)}")
    print(
        md_table(
            [
                "input HxW",
                "SUIM IoU pooled",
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
        "model": model.path.name,
        "sha256": model.sha256,
        "suim_images": list(held),
        "frames": args.frames,
        "results": results,
        "machine": machine(),
    }
    print(f"wrote {write_json('segment', doc, args.json)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
