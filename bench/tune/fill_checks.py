"""Checks, confidence and fill per cost: density beside error, on training or validation scenes.

Each (scene, bubble condition) pair is matched once per method with every check off
(uniqueness 0, no left-right check, no speckle removal, no fill); the disparities, the
right view and the two confidences (``StereoMatcher.confidence``) are kept, and then a grid
of checks (left-right tolerance, uniqueness margin, winner's matching cost) and fills is
applied to copies: the matcher's own kernels, in the matcher's order, so a grid point gives
what ``SGMParams`` with those values gives. Scores per grid point: bad-2 with invalid counted
as bad (unfilled), density, bad-2 among valid pixels, bad-2 after the fill, and with bubbles
"at bubble": of the GT-valid pixels a bubble covers (its own opacity > 0.5), the share the
final map matched at that bubble's disparity (within 1 px of it, more than 2 px from the GT;
``edge.eval.metrics.bubble_match_share``) and "covered", the share of GT-valid pixels a
bubble covers (their product: the points of bad-2 matched at a bubble).

    .venv/bin/python -m bench.tune.fill_checks --split train --scenes 5 --conditions 2
    .venv/bin/python -m bench.tune.fill_checks --split validation --conditions 8

``--split train`` takes bench/tune/tune_cnn.py's training scenes and conditions; ``validation``
all 6 validation scenes (``models.stereo_data.VALIDATION``) with the runner's seeds.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bench._common import DATA_DIR
from edge.eval.datasets import load_scene
from edge.eval.metrics import bubble_match_share
from edge.eval.runner import condition_seed
from edge.formats.images import to_grey
from edge.pipeline import DEFAULT_CNN, FEATURE_SCALE, FUSED_COST, default_params
from edge.sim.bubbles import PAPER_CONDITIONS, overlay_bubbles_with_disparity
from edge.stereo import StereoMatcher
from edge.stereo.postprocess import MedianFilter, fill_invalid, remove_speckles
from edge.stereo.wta import lr_check
from models.stereo_data import VALIDATION, split_scenes

REPO = Path(__file__).resolve().parents[2]

METHODS = [(c, p) for c in ("census", "cnn", "fused") for p in ("uniform", "guided")]


def cases(split: str, n_scenes: int, n_cond: int) -> list[tuple[Any, ...]]:
    """(scene, left, right, kind, bubble disparity) of every pair: the clean one (no bubble
    map), then ``n_cond`` bubble conditions."""
    train, val = split_scenes(DATA_DIR)
    if split == "train":
        paths = train[:: max(1, len(train) // n_scenes)][:n_scenes]
    else:
        order = {k: i for i, k in enumerate(VALIDATION)}
        paths = sorted(val, key=lambda p: order.get(f"{p.parent.name}/{p.name}", 0))
    out = []
    for path in paths:
        sc = load_scene(path)
        out.append((sc, sc.left, sc.right, "clean", None))
        for k in range(n_cond):
            # training: tune_cnn.py's conditions; validation: the runner's (all 8, seed 0)
            j = (k * 3) % len(PAPER_CONDITIONS) if split == "train" else k
            cond = PAPER_CONDITIONS[j]
            s = condition_seed(0, sc.name, k if split == "train" else j)
            lb, rb, _, bd = overlay_bubbles_with_disparity(sc.left, sc.right, cond, sc.gt_max, s)
            out.append((sc, lb, rb, "bubbles", bd))
    return out


def apply(
    raw: dict[str, Any], lr: float, uniq: float, match: float, fill: str, median: int = 0
) -> np.ndarray:
    """The checks, the fill and the median after it (``SGMParams.fill_median``, the
    matcher's last step) on a copy of an unchecked map; returns the final map."""
    d = _fill(raw, lr, uniq, match, fill)
    return MedianFilter(d.shape, median)(d).copy() if median else d


def _fill(raw: dict[str, Any], lr: float, uniq: float, match: float, fill: str) -> np.ndarray:
    d = raw["disp"].copy()
    m, c = raw["conf"]
    d[m < uniq / 100.0] = np.nan
    if match < 1.0:
        d[c > match] = np.nan
    if lr >= 0:
        lr_check(d, raw["disp_r"], np.float32(lr))
    H, W = d.shape
    remove_speckles(d, 50, np.float32(1.0), np.empty((H, W), np.int32), np.empty(H * W, np.int32))
    raw["checked"] = d.copy()
    if fill.startswith("rows"):  # "rows" or "rows:MAX_RUN": the matcher's own fill
        fill_invalid(d, int(fill.partition(":")[2] or 0))
    elif fill != "none":
        raise ValueError(f"fill {fill!r}: rows, rows:MAX_RUN or none")
    return d


def scores(
    est: np.ndarray, checked: np.ndarray, gt: np.ndarray, bubble: np.ndarray | None = None
) -> tuple[float, ...]:
    g = np.isfinite(gt)
    n = g.sum()
    v = g & np.isfinite(checked)
    err_c = np.abs(np.where(v, checked, 0) - gt)
    bad_raw = (g & (~v | (err_c > 2))).sum() / n
    bad_valid = (v & (err_c > 2)).sum() / max(v.sum(), 1)
    ve = g & np.isfinite(est)
    err = np.abs(np.where(ve, est, 0) - gt)
    bad_fill = (g & (~ve | (err > 2))).sum() / n
    at_bubble = cover = float("nan")
    if bubble is not None:  # the share of covered pixels, and the covered share of GT-valid
        at_bubble = bubble_match_share(est, gt, bubble)
        cover = (g & np.isfinite(bubble)).sum() / n
    return bad_raw, v.sum() / n, bad_valid, bad_fill, ve.sum() / n, at_bubble, cover


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", choices=("train", "validation"), default="train")
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--conditions", type=int, default=2)
    ap.add_argument("--model", default=DEFAULT_CNN)
    ap.add_argument("--methods", nargs="+", default=[f"{c}-{p}" for c, p in METHODS])
    ap.add_argument("--lr", type=float, nargs="+", default=[1.0])
    ap.add_argument("--uniq", type=float, nargs="+", default=[5.0])
    ap.add_argument("--match", type=float, nargs="+", default=[1.0])
    ap.add_argument("--fill", nargs="+", default=["rows"])
    ap.add_argument("--fill-median", type=int, nargs="+", default=[0],
                    help="k x k median after the fill (SGMParams.fill_median): 0 3 5")  # fmt: skip
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    pairs = cases(args.split, args.scenes, args.conditions)
    methods = [tuple(m.split("-")) for m in args.methods]
    fx_model = None
    if any(c != "census" for c, _ in methods):
        from edge.infer import FeatureExtractor, SessionConfig, load_model

        fx_model = load_model(args.model)
    feats: list[Any] = []
    extractors: dict[tuple[int, int], Any] = {}
    for sc, lft, rgt, _, _ in pairs:
        f = None
        if fx_model is not None:
            if sc.shape not in extractors:
                extractors[sc.shape] = FeatureExtractor(fx_model, sc.shape, None, SessionConfig(2))
            f = [a.copy() for a in extractors[sc.shape](to_grey(lft), to_grey(rgt))]
        feats.append(f)
    print(f"{len(pairs)} pairs, features {time.perf_counter() - t0:.0f}s", flush=True)
    results = []
    for cost, pen in methods:
        base = default_params(cost, pen)
        params = replace(base, uniqueness=0, lr_max_diff=-1.0, speckle_size=0, fill=False)
        raws = []
        for (sc, lft, rgt, kind, bub), f in zip(pairs, feats, strict=True):
            m = StereoMatcher(
                sc.shape, sc.max_disp, params=params,
                feature_dim=0 if cost == "census" else f[0].shape[0],
                feature_scale=FEATURE_SCALE, fused=FUSED_COST if cost == "fused" else None,
            )  # fmt: skip
            feat = None if cost == "census" else (f[0], f[1])
            d = m.compute(to_grey(lft), to_grey(rgt), features=feat).copy()
            raws.append({"disp": d, "disp_r": m.right_disparity.copy(),
                         "conf": m.confidence.copy(), "gt": sc.gt, "kind": kind,
                         "bubble": bub})  # fmt: skip
        grid = itertools.product(args.lr, args.uniq, args.match, args.fill, args.fill_median)
        for lr, uq, mt, fl, fm in grid:
            per: dict[str, list[tuple[float, ...]]] = {"clean": [], "bubbles": []}
            for raw in raws:
                est = apply(raw, lr, uq, mt, fl, fm)
                per[raw["kind"]].append(scores(est, raw["checked"], raw["gt"], raw["bubble"]))
            row = {k: np.mean(v, axis=0).tolist() for k, v in per.items() if v}
            allm = np.nanmean([s for v in per.values() for s in v], axis=0).tolist()
            results.append({"method": f"{cost}-{pen}", "lr": lr, "uniq": uq, "match": mt,
                            "fill": fl, "fill_median": fm, **row, "all": allm})  # fmt: skip
            txt = "  ".join(
                f"{k}: raw {100 * v[0]:5.2f} dens {100 * v[1]:5.2f} valid {100 * v[2]:5.2f} "
                f"filled {100 * v[3]:5.2f}"
                + (
                    ""
                    if k == "clean"
                    else f" at bubble {100 * v[5]:5.2f} covered {100 * v[6]:5.2f}"
                )
                for k, v in row.items()
            )
            print(f"{cost}-{pen} lr {lr} uniq {uq} match {mt} fill {fl} median {fm}: {txt}  "
                  f"all filled {100 * allm[3]:.2f}", flush=True)  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    print(f"wall {time.perf_counter() - t0:.0f}s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
