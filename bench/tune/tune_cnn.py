"""Pick the SGM penalties (and the fused cost's constants) per cost on *training* scenes.

Never the validation scenes (``models.stereo_data.VALIDATION``) nor the blind pairs. Features
of each (scene, bubble condition) are computed once; then a grid of (P1, P2, P2 gamma,
uniqueness), of the guided rule's (Q1, Q2, threshold, V) with ``--penalties guided``, and of
(lambda_census, lambda_cnn, weight) with ``--cost fused`` reruns only the matcher (fill on,
as in the evaluation). The score is the mean bad-2.0 over clean and bubbled pairs. Prints
the table and the best settings, which go into ``edge.pipeline`` by hand.

    .venv/bin/python -m bench.tune.tune_cnn [--cost census|cnn|fused] [--model msnet3] [--scenes 6]
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bench._common import DATA_DIR
from edge.eval.datasets import load_scene
from edge.eval.metrics import score
from edge.eval.runner import condition_seed
from edge.formats.images import to_grey
from edge.pipeline import DEFAULT_CNN, FEATURE_SCALE, FUSED_COST
from edge.sim.bubbles import PAPER_CONDITIONS, overlay_bubbles
from edge.stereo import SGMParams, StereoMatcher
from edge.stereo.fused import FusedCost
from models.stereo_data import split_scenes

REPO = Path(__file__).resolve().parents[2]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cost", choices=("census", "cnn", "fused"), default="cnn")
    ap.add_argument("--penalties", choices=("uniform", "guided"), default="uniform")
    ap.add_argument("--model", default=DEFAULT_CNN)
    ap.add_argument("--scenes", type=int, default=6, help="training scenes used (spread out)")
    ap.add_argument("--conditions", type=int, default=3, help="bubble conditions per scene")
    ap.add_argument("--p1", type=int, nargs="+", default=[2, 4, 8])
    ap.add_argument("--p2", type=int, nargs="+", default=[16, 32, 64, 128])
    ap.add_argument("--gamma", type=float, nargs="+", default=[0.0, 8.0])
    ap.add_argument("--uniq", type=int, nargs="+", default=[5])
    ap.add_argument("--q1", type=float, nargs="+", default=[4.0], help="guided only")
    ap.add_argument("--q2", type=float, nargs="+", default=[2.0], help="guided only")
    ap.add_argument("--thresh", type=int, nargs="+", default=[5], help="guided: grey levels")
    ap.add_argument("--v", type=float, nargs="+", default=[1.5], help="guided only")
    ap.add_argument("--lambda-census", type=float, nargs="+", default=[FUSED_COST.lambda_census])
    ap.add_argument("--lambda-cnn", type=float, nargs="+", default=[FUSED_COST.lambda_cnn])
    ap.add_argument("--weight", type=float, nargs="+", default=[FUSED_COST.weight])
    ap.add_argument("--scale", type=float, default=FEATURE_SCALE, help="cost = scale (1 - cos)")
    args = ap.parse_args(argv)
    train, _ = split_scenes(DATA_DIR)
    pick = train[:: max(1, len(train) // args.scenes)][: args.scenes]
    learned = args.cost != "census"
    fx_model = None
    if learned:
        from edge.infer import FeatureExtractor, SessionConfig, load_model

        fx_model = load_model(args.model)
    cases = []  # (scene, grey l, grey r, features or None)
    for path in pick:
        sc = load_scene(path)
        pairs = [(sc.left, sc.right)]
        for k in range(args.conditions):
            cond = PAPER_CONDITIONS[(k * 3) % len(PAPER_CONDITIONS)]
            lb, rb, _ = overlay_bubbles(sc.left, sc.right, cond, sc.gt_max,
                                        condition_seed(0, sc.name, k))  # fmt: skip
            pairs.append((lb, rb))
        fx = None
        if fx_model is not None:
            fx = FeatureExtractor(fx_model, sc.shape, tile_rows=None, config=SessionConfig(2))
        for lft, rgt in pairs:
            gl, gr = to_grey(lft), to_grey(rgt)
            f = None if fx is None else [a.copy() for a in fx(gl, gr)]
            cases.append((sc, gl, gr, f))
        print(f"{sc.name}: {len(pairs)} pairs", flush=True)
    guided = args.penalties == "guided"
    rule = list(itertools.product(args.q1, args.q2, args.thresh, args.v)) if guided else [None]
    fuse = (
        list(itertools.product(args.lambda_census, args.lambda_cnn, args.weight))
        if args.cost == "fused"
        else [None]
    )
    grid = list(itertools.product(args.p1, args.p2, args.gamma, args.uniq, rule, fuse))
    results = []
    matchers: dict[tuple[tuple[int, int], int], StereoMatcher] = {}
    for p1, p2, gamma, uniq, rl, fu in grid:
        extra = {}
        if rl is not None:
            extra = dict(penalties="guided", q1=rl[0], q2=rl[1], guide_thresh=rl[2], v=rl[3])
        # fill without its median (fill_median 0), as when the penalties were chosen (issue 15)
        params = SGMParams(p1=p1, p2=p2, p2_gamma=gamma, uniqueness=uniq, fill=True,
                           fill_median=0, **extra)  # fmt: skip
        fused = None if fu is None else FusedCost(lambda_census=fu[0], lambda_cnn=fu[1],
                                                  weight=fu[2])  # fmt: skip
        bad = []
        for sc, gl, gr, f in cases:
            key = (sc.shape, sc.max_disp)
            if key not in matchers:
                matchers[key] = StereoMatcher(
                    sc.shape, sc.max_disp, feature_dim=0 if f is None else f[0].shape[0],
                    feature_scale=args.scale, fused=fused or (FUSED_COST if fu else None),
                )  # fmt: skip
            m = matchers[key]
            m.set_params(params, fused)  # same buffers, new penalties
            d = m.compute(gl, gr, features=None if f is None else (f[0], f[1]))
            bad.append(score(d, sc.gt).bad_2)
        results.append((float(np.mean(bad)), p1, p2, gamma, uniq, rl, fu))
        print(f"p1 {p1:3d} p2 {p2:4d} gamma {gamma:4.1f} uniq {uniq} rule {rl} fused {fu}: "
              f"bad2 {100 * results[-1][0]:.2f}%", flush=True)  # fmt: skip
    results.sort(key=lambda r: r[0])
    print("best:", results[:5])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
