"""Coarse-to-fine against one level: dense bad-2 after the fill (clean, with bubbles).

Every (scene, bubble condition) pair of ``bench/tune/fill_checks.py``'s split is matched by a
``StereoPipeline`` per variant (levels, fine radii, fine cost) with the fill and its
median on (the runtime's checks), and scored as fill_checks' "filled" column; the share of
the bubbles' own pixels matched nearer than the truth (at a bubble's disparity) is shown
beside ("nearer": the share of GT-valid pixels matched more than 2 px nearer than the truth;
"at a bubble": ``edge.eval.metrics.bubble_match_share``, the share of the bubble-covered
GT-valid pixels matched within 1 px of the bubble's own disparity and > 2 px off the truth).

    .venv/bin/python -m bench.tune.coarse --split train --scenes 5 --conditions 2 \
        --variants 1 2:2:4 2:1:3 2:3:6
    .venv/bin/python -m bench.tune.coarse --split validation --conditions 8 --variants 1 2:2:4
    .venv/bin/python -m bench.tune.coarse --split validation --conditions 8 --upscale 2 \
        --variants 2 3

``--upscale K``: every pair (bubbles included) enlarged K times (cv2.INTER_CUBIC), its truth
and bubble disparities by nearest neighbour and times K, the range times K: a stand-in for
a camera of K times the resolution (the shared scenes are 400-740 px wide); bad-2 is then
in the enlarged pixels.

A variant is ``LEVELS[:FINE_RADIUS[:EDGE_RADIUS[:FINE_COST[:MEAN_WIDTH[:PENALTIES]]]]]``
(omitted or
empty: StereoConfig's).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench.tune.fill_checks import cases
from edge.core.config import StereoConfig
from edge.eval.metrics import bubble_match_share
from edge.formats.images import to_grey
from edge.pipeline import StereoPipeline, default_params

REPO = Path(__file__).resolve().parents[2]


def variant(text: str, st: StereoConfig) -> dict[str, object]:
    parts = text.split(":")
    out: dict[str, object] = {"levels": int(parts[0])}
    if len(parts) > 1 and parts[1]:
        out["fine_radius"] = int(parts[1])
    if len(parts) > 2 and parts[2]:
        out["edge_radius"] = int(parts[2])
    if len(parts) > 3 and parts[3]:
        out["fine_cost"] = parts[3]
    if len(parts) > 4 and parts[4]:
        out["range_mean_width"] = int(parts[4])
    if len(parts) > 5:
        out["penalties"] = parts[5]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", choices=("train", "validation"), default="train")
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--conditions", type=int, default=2)
    ap.add_argument("--variants", nargs="+", default=["1", "2"])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--upscale", type=int, default=1,
                    help="enlarge every pair and its truth K times (module docstring)")  # fmt: skip
    ap.add_argument("--cost", choices=("census", "cnn", "fused"), default=StereoConfig().cost,
                    help="stereo.cost: the coarse level's (one level: the only) cost")  # fmt: skip
    args = ap.parse_args(argv)
    st = replace(StereoConfig(), cost=args.cost)
    t0 = time.perf_counter()
    pairs = [_enlarged(c, args.upscale) for c in cases(args.split, args.scenes, args.conditions)]
    results = []
    for text in args.variants:
        kw = variant(text, st)
        pen = str(kw.get("penalties", st.penalties))
        params = replace(default_params(st.cost, pen), fill=True, fill_median=5)
        pipes: dict[tuple[tuple[int, int], int], StereoPipeline] = {}
        per: dict[str, list[tuple[float, ...]]] = {"clean": [], "bubbles": []}
        tv = time.perf_counter()
        for _sc, gt, max_disp, lft, rgt, kind, bubble in pairs:
            key = (gt.shape, max_disp)
            if key not in pipes:
                pipes[key] = StereoPipeline(
                    gt.shape, max_disp, cost=st.cost, params=params, model=st.model,
                    tile_rows=None, **kw,  # type: ignore[arg-type]
                )  # fmt: skip
            d = pipes[key].process(to_grey(lft), to_grey(rgt))
            g = np.isfinite(gt)
            ve = g & np.isfinite(d)
            err = np.abs(np.where(ve, d, 0) - np.where(g, gt, 0))
            bad = (g & (~ve | (err > 2))).sum() / g.sum()
            near = (ve & (d - np.where(g, gt, 0) > 2)).sum() / g.sum()  # matched nearer
            at_bubble = bubble_match_share(d, gt, bubble) if bubble is not None else np.nan
            per[kind].append((float(bad), float(near), float(at_bubble)))
        with warnings.catch_warnings():  # clean pairs have no bubble share (NaN)
            warnings.simplefilter("ignore", RuntimeWarning)
            row = {k: np.nanmean(np.array(v), axis=0).tolist() for k, v in per.items() if v}
        results.append({"variant": text, **kw, **row})
        txt = "  ".join(
            f"{k} {100 * v[0]:5.2f} (nearer {100 * v[1]:5.2f}"
            + (f", at a bubble {100 * v[2]:5.2f})" if k == "bubbles" else ")")
            for k, v in row.items()
        )
        print(f"{text:16s} {txt}  {time.perf_counter() - tv:.0f}s", flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    print(f"wall {time.perf_counter() - t0:.0f}s")
    return 0


def _enlarged(case: tuple[Any, ...], k: int) -> tuple[Any, ...]:
    """(scene, gt, max_disp, left, right, kind, bubble disparity) of a ``cases()`` pair,
    enlarged ``k`` times (module docstring; k = 1: as stored)."""
    sc, lft, rgt, kind, bubble = case
    if k == 1:
        return sc, sc.gt, sc.max_disp, lft, rgt, kind, bubble
    H, W = sc.gt.shape

    def big(a: np.ndarray, how: int) -> np.ndarray:
        return cv2.resize(a, (W * k, H * k), interpolation=how)

    bd = None if bubble is None else big(bubble, cv2.INTER_NEAREST) * k
    return (sc, big(sc.gt, cv2.INTER_NEAREST) * k, sc.max_disp * k,
            big(lft, cv2.INTER_CUBIC), big(rgt, cv2.INTER_CUBIC), kind, bd)  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
