"""The target window against the whole frame on the shared validation scenes (issue 16).

    .venv/bin/python -m bench.window_exact [--conditions 8] [--cost fused]

Each validation scene (``models.stereo_data.VALIDATION``; clean, then ``--conditions`` of
the paper's bubble conditions with the evaluation runner's seeds) gets a target from its
GT: the GT-valid pixels of the central half of the frame (rows and columns), dilated 9x9
as the U-Net's mask is, over the band of their GT disparities +- 4 px. The default pipeline
(cost, penalties, net, median 5) computes the whole frame with that per-pixel range, then
the window ``edge.stereo.window.plan_window`` makes of the same mask (features of the
window's tile only). Reported: bad-2 (invalid counted as bad) and density over the GT-valid
target pixels for both, their difference, the largest disparity difference where both are
valid, and the window's share of the frame.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from bench._common import RESULTS, load_average, machine
from edge.core.config import StereoConfig
from edge.eval.datasets import load_scene
from edge.eval.runner import bubbled_pairs
from edge.infer.segment import range_from_mask
from edge.pipeline import StereoPipeline
from edge.stereo.window import MARGIN_PX, plan_window
from models.stereo_data import VALIDATION, split_scenes

REPO = Path(__file__).resolve().parents[1]

DATA_DIR = REPO.parent / "shared" / "data" / "stereo"


def target(gt: np.ndarray) -> np.ndarray:
    """uint8 mask: GT-valid pixels of the central half, dilated 9x9."""
    H, W = gt.shape
    m = np.zeros((H, W), np.uint8)
    m[H // 4 : 3 * H // 4, W // 4 : 3 * W // 4] = 1
    m &= np.isfinite(gt).astype(np.uint8)
    return cv2.dilate(m, np.ones((9, 9), np.uint8))


def bad2(d: np.ndarray, gt: np.ndarray, on: np.ndarray) -> tuple[float, float]:
    g = on & np.isfinite(gt)
    v = g & np.isfinite(d)
    err = np.abs(np.where(v, d, 0) - np.where(g, gt, 0))
    return float((g & (~v | (err > 2))).sum() / g.sum()), float(v.sum() / g.sum())


def run(args: argparse.Namespace) -> list[dict[str, object]]:
    st = StereoConfig()
    cost = args.cost or st.cost
    _, val = split_scenes(DATA_DIR)
    order = {k: i for i, k in enumerate(VALIDATION)}
    rows = []
    val = sorted(val, key=lambda p: order.get(f"{p.parent.name}/{p.name}", 0))
    for path in val[: args.scenes]:
        sc = load_scene(path)
        # one level, as measured (issue 16): the window against the whole frame of one matcher
        pipe = StereoPipeline(
            sc.shape, sc.max_disp, cost=cost, median=st.median, threads=2, tile_rows=None, levels=1
        )
        if pipe.extractor is not None:
            pipe.extractor.warm_up()
        mask = target(sc.gt)
        gtm = sc.gt[(mask > 0) & np.isfinite(sc.gt)]
        band = (max(int(gtm.min()) - 4, 0), min(int(np.ceil(gtm.max())) + 4, sc.max_disp - 1))
        on = mask > 0
        pairs = [("clean", sc.left, sc.right)]
        for j, (_cond, _s, lb, rb, _cov, _bd) in enumerate(bubbled_pairs(sc, 0, args.conditions)):
            pairs.append((f"bubbles{j}", lb, rb))
        for cond, left, right in pairs:
            gl = pipe.matcher.as_grey(left, 0).copy()
            gr = pipe.matcher.as_grey(right, 1).copy()
            rng = range_from_mask(mask, *band)
            feats = pipe.extractor(gl, gr) if pipe.extractor is not None else None
            whole = pipe.matcher.compute(gl, gr, disp_range=rng, features=feats).copy()
            win = plan_window(mask, band, halo=pipe.halo, margin=MARGIN_PX)
            if win is None:
                raise RuntimeError(f"{sc.name}: no window for its target")
            if pipe.extractor is not None:
                feats = pipe.extractor.crop(gl, gr, win.y0, win.y1, win.x0, win.x1)
            part = pipe.matcher.compute(gl, gr, disp_range=rng, features=feats, window=win)
            bw, dw = bad2(whole, sc.gt, on)
            bp, dp = bad2(part, sc.gt, on)
            both = np.isfinite(whole) & np.isfinite(part)
            rows.append(
                {
                    "scene": sc.name,
                    "condition": cond,
                    "band": band,
                    "window_share": round(win.rows * win.cols / (sc.shape[0] * sc.shape[1]), 3),
                    "bad2_whole": round(100 * bw, 3),
                    "bad2_window": round(100 * bp, 3),
                    "density_whole": round(100 * dw, 2),
                    "density_window": round(100 * dp, 2),
                    "max_abs_diff_px": float(np.abs(whole[both] - part[both]).max())
                    if both.any()
                    else 0.0,
                    "valid_pixels_differ": int((np.isfinite(whole) != np.isfinite(part)).sum()),
                }
            )
            r = rows[-1]
            print(
                f"{sc.name:28s} {cond:9s} window {r['window_share']:.2f} of the frame, "
                f"bad-2 whole {r['bad2_whole']:.2f} window {r['bad2_window']:.2f} %, "
                f"max |diff| {r['max_abs_diff_px']:.2g} px, "
                f"valid differ {r['valid_pixels_differ']}",
                flush=True,
            )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--conditions", type=int, default=2, help="bubble conditions (0..8)")
    ap.add_argument("--cost", default=None, help="stereo.cost (default: the config's)")
    ap.add_argument("--scenes", type=int, default=None, help="the first N scenes (default all)")
    ap.add_argument("--json", type=Path, default=RESULTS / "window_exact.json")
    args = ap.parse_args(argv)
    load = load_average()
    rows = run(args)
    bw = float(np.mean([r["bad2_whole"] for r in rows]))  # type: ignore[misc]
    bp = float(np.mean([r["bad2_window"] for r in rows]))  # type: ignore[misc]
    print(f"mean bad-2 over {len(rows)} pairs: whole {bw:.3f} %, window {bp:.3f} %, "
          f"difference {bp - bw:+.3f} points")  # fmt: skip
    args.json.parent.mkdir(parents=True, exist_ok=True)
    doc = {"machine": machine(), "load_before": load, "rows": rows,
           "mean_bad2_whole": bw, "mean_bad2_window": bp}  # fmt: skip
    args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
