"""Choose a U-Net's ``target_margin`` on its training fold's data only, and write it to its card.

::

    .venv/bin/python -m models.seg_margin --model models/unet.onnx [--frames 60] [--write]

edge.infer.segment.Segmenter marks a pixel target where logit1 - logit0 > the card's
``target_margin`` (default 0, the argmax). This sweeps ``--margins`` through the runtime's
Segmenter (the card's input_hw, one ORT thread, no dilation, 640x480 frames) on two sets that
hold nothing of the SUIM images the card holds out:

* the fold's own SUIM photos (``training_data.real_cutouts.suim_images``: trained on, so
  biased toward the margin the net was fitted at), and
* ``--frames`` composites (models.seg_data.composite_set, seeds [1, 2_000_000 + i]) of the
  fold's cut-outs over the clean *validation* photos (backgrounds the net never saw).

The score is the mean of the two pooled IoUs; the best margin is kept only where it beats
0 by more than ``--min-gain`` (else 0). ``--write`` stores ``target_margin`` and the whole
sweep (``target_margin_choice``) in the card; the .onnx and its sha256 stay as they are.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from edge.infer.segment import Segmenter
from edge.infer.session import ModelFile, SessionConfig, load_model
from models.seg_data import SegSet, background_split, composite_set, load_suim, suim_cutouts
from models.unet import iou

SIZE = (480, 640)


def pooled_iou(model: ModelFile, margin: float, data: SegSet) -> float:
    """Pooled IoU of the runtime's masks on ``data`` with the card's margin set to ``margin``."""
    card = {**model.card, "target_margin": margin}
    seg = Segmenter(replace(model, card=card), SIZE, SessionConfig(threads=1), dilate_px=0)
    pred = np.stack([seg(g).copy() for g in data.images])
    return round(iou(pred, data.masks), 4)


def choose(
    model: ModelFile, margins: Sequence[float], sets: dict[str, SegSet], min_gain: float
) -> dict[str, Any]:
    """Sweep ``margins`` on ``sets`` -> {"margin": the choice, "sweep": per margin figures}."""
    sweep = []
    for t in margins:
        row: dict[str, Any] = {"margin": t, **{k: pooled_iou(model, t, d) for k, d in sets.items()}}
        row["score"] = round(float(np.mean([row[k] for k in sets])), 4)
        sweep.append(row)
        print(row, flush=True)
    at_zero = next((r["score"] for r in sweep if r["margin"] == 0.0), None)
    if at_zero is None:
        raise ValueError("the margins must include 0 (the argmax) to compare against")
    best = max(sweep, key=lambda r: r["score"])
    chosen = best["margin"] if best["score"] > at_zero + min_gain else 0.0
    return {"margin": chosen, "sweep": sweep}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m models.seg_margin", description=__doc__)
    ap.add_argument("--model", default="unet")
    ap.add_argument("--margins", type=float, nargs="+", default=[i * 0.25 for i in range(-8, 9)])
    ap.add_argument("--frames", type=int, default=60, help="composite validation frames")
    ap.add_argument("--min-gain", type=float, default=0.01)
    ap.add_argument("--write", action="store_true", help="store the choice in the card")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    model = load_model(args.model)
    trained = model.card["training_data"]["real_cutouts"]["suim_images"]
    if not trained:
        raise SystemExit(f"{model.path}: trained on no SUIM fold; nothing to choose on")
    _, val_lib = background_split(clean=True)
    sets = {
        "suim_trained_on": load_suim(None, SIZE, trained),
        "composite_validation": composite_set(
            val_lib, suim_cutouts(None, trained), args.frames, 1, SIZE
        ),
    }
    result = choose(model, args.margins, sets, args.min_gain)
    print(f"target_margin {result['margin']}", flush=True)
    if args.write:
        card_path = model.path.with_suffix(".json")
        card = json.loads(card_path.read_text())
        card["target_margin"] = result["margin"]
        card["target_margin_choice"] = {
            "chosen_on": "the fold's trained-on SUIM photos and composites of its cut-outs "
            "over the clean validation photos (no held-out SUIM image); score = mean of "
            f"the two pooled IoUs; kept only if > the argmax's + {args.min_gain}",
            "input_hw": model.card["input_hw"],
            "sweep": result["sweep"],
            "command": "PYTHONPATH=. .venv/bin/python -m models.seg_margin "
            + shlex.join(sys.argv[1:] if argv is None else list(argv)),
        }
        card_path.write_text(json.dumps(card, indent=1) + "\n")
        print(f"wrote target_margin into {card_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
