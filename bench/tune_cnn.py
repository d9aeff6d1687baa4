"""Pick the SGM penalties for the CNN cost on *training* scenes (never the validation ones).

Features of each (scene, bubble condition) are computed once; then a grid of (P1, P2,
P2 gamma, uniqueness) reruns only the matcher (fill on, as in the evaluation). The score
is the mean bad-2.0 over clean and bubbled pairs. Prints the table and the best setting,
which goes into ``edge.pipeline.CNN_PARAMS`` by hand.

    .venv/bin/python bench/tune_cnn.py [--model msnet3] [--scenes 6]
"""

from __future__ import annotations

import argparse
import itertools
import sys
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bench._common import DATA_DIR  # noqa: E402
from edge.eval.datasets import load_scene  # noqa: E402
from edge.eval.metrics import score  # noqa: E402
from edge.eval.runner import condition_seed  # noqa: E402
from edge.formats.images import to_grey  # noqa: E402
from edge.infer import FeatureExtractor, SessionConfig, load_model  # noqa: E402
from edge.pipeline import DEFAULT_CNN, FEATURE_SCALE  # noqa: E402
from edge.sim.bubbles import PAPER_CONDITIONS, overlay_bubbles  # noqa: E402
from edge.stereo import SGMParams, StereoMatcher  # noqa: E402
from models.stereo_data import split_scenes  # noqa: E402


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=DEFAULT_CNN)
    ap.add_argument("--scenes", type=int, default=6, help="training scenes used (spread out)")
    ap.add_argument("--conditions", type=int, default=3, help="bubble conditions per scene")
    ap.add_argument("--p1", type=int, nargs="+", default=[2, 4, 8])
    ap.add_argument("--p2", type=int, nargs="+", default=[16, 32, 64, 128])
    ap.add_argument("--gamma", type=float, nargs="+", default=[0.0, 8.0])
    ap.add_argument("--uniq", type=int, nargs="+", default=[5])
    ap.add_argument("--scale", type=float, default=FEATURE_SCALE, help="cost = scale (1 - cos)")
    args = ap.parse_args(argv)
    train, _ = split_scenes(DATA_DIR)
    pick = train[:: max(1, len(train) // args.scenes)][: args.scenes]
    model = load_model(args.model)
    cases = []  # (scene, grey l, grey r, features, gt)
    for path in pick:
        sc = load_scene(path)
        fx = FeatureExtractor(model, sc.shape, tile_rows=None, config=SessionConfig(2))
        pairs = [(sc.left, sc.right)]
        for k in range(args.conditions):
            cond = PAPER_CONDITIONS[(k * 3) % len(PAPER_CONDITIONS)]
            lb, rb, _ = overlay_bubbles(sc.left, sc.right, cond, sc.gt_max,
                                        condition_seed(0, sc.name, k))  # fmt: skip
            pairs.append((lb, rb))
        for lft, rgt in pairs:
            gl, gr = to_grey(lft), to_grey(rgt)
            f = [a.copy() for a in fx(gl, gr)]
            cases.append((sc, gl, gr, f))
        print(f"{sc.name}: {len(pairs)} pairs", flush=True)
    grid = list(itertools.product(args.p1, args.p2, args.gamma, args.uniq))
    results = []
    matchers: dict[tuple[tuple[int, int], int], StereoMatcher] = {}
    for p1, p2, gamma, uniq in grid:
        params = SGMParams(p1=p1, p2=p2, p2_gamma=gamma, uniqueness=uniq, fill=True)
        bad = []
        for sc, gl, gr, f in cases:
            key = (sc.shape, sc.max_disp)
            if key not in matchers:
                matchers[key] = StereoMatcher(sc.shape, sc.max_disp, feature_dim=f[0].shape[0],
                                              feature_scale=args.scale)  # fmt: skip
            m = matchers[key]
            m.params, m._p2lut = params, params.p2_lut()  # same buffers, new penalties
            d = m.compute(gl, gr, features=(f[0], f[1]))
            bad.append(score(d, sc.gt).bad_2)
        results.append((float(np.mean(bad)), p1, p2, gamma, uniq))
        print(f"p1 {p1:3d} p2 {p2:4d} gamma {gamma:4.1f} uniq {uniq}: "
              f"bad2 {100 * results[-1][0]:.2f}%", flush=True)  # fmt: skip
    results.sort()
    print("best:", results[:5])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
