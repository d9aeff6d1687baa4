"""Where a matching cost loses: winner-take-all on the raw costs, then after SGM, split by
distance to the GT's disparity edges, census against each learned cost.

The question this answers: is a net's cost worse than census locally (WTA), or does SGM lose
what the cost had (SGM)? And are the errors at depth edges (receptive field, fattening) or
away from them? A pixel is "near an edge" when a GT disparity jump of more than 2 px lies
within 4 px (9 x 9 dilation); "too near" counts the errors with disparity > GT + 2 (the
foreground carried outward). Validation scenes only (never trained on), clean pairs and,
with ``--bubbles N``, the first N of the evaluation's 8 bubble conditions (its seeds; scored
against the clean GT), SGM with the evaluation's settings (fill on; CNN_PARAMS for the
learned costs).

    .venv/bin/python bench/diagnose_cnn.py [--models msnet1_trans msnet1w_trans] [--bubbles 8]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import DATA_DIR, md_table  # noqa: E402
from edge.eval.datasets import load_scene  # noqa: E402
from edge.eval.runner import bubbled_pairs  # noqa: E402
from edge.formats.images import to_grey  # noqa: E402
from edge.infer import FeatureExtractor, SessionConfig, load_model  # noqa: E402
from edge.pipeline import CNN_PARAMS, DEFAULT_CNN, FEATURE_SCALE  # noqa: E402
from edge.sim.bubbles import PAPER_CONDITIONS  # noqa: E402
from edge.stereo import SGMParams, StereoMatcher  # noqa: E402
from edge.stereo.census import census_transform, hamming_cost_volume  # noqa: E402
from edge.stereo.feature_cost import feature_cost_volume  # noqa: E402
from models.stereo_data import split_scenes  # noqa: E402

REGIONS = ("all", "near edges", "away from edges")


def _regions(gt: np.ndarray) -> dict[str, np.ndarray]:
    valid = np.isfinite(gt)
    g = np.nan_to_num(gt)
    jump = np.zeros(gt.shape, bool)
    jump[:, 1:] |= np.abs(np.diff(g, axis=1)) > 2
    jump[1:, :] |= np.abs(np.diff(g, axis=0)) > 2
    near = cv2.dilate(jump.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & valid
    return {"all": valid, "near edges": near, "away from edges": valid & ~near}


def _pairs(paths: Sequence[Path], n_bubbles: int) -> Any:
    """(kind, left grey, right grey, scene): each clean pair, then its bubble pairs
    (the evaluation's conditions and seeds, as ``auv-edge eval --bubbles``)."""
    for path in paths:
        sc = load_scene(path)
        yield "clean", to_grey(sc.left), to_grey(sc.right), sc
        for _cond, _s, lb, rb, _cov, _bd in bubbled_pairs(sc, 0, n_bubbles):
            yield "bubbles", to_grey(lb), to_grey(rb), sc


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=[DEFAULT_CNN])
    ap.add_argument("--bubbles", type=int, default=0, help="also N bubble conditions (<= 8)")
    args = ap.parse_args(argv)
    _, val = split_scenes(DATA_DIR)
    if not val:
        print(f"error: no validation scenes under {DATA_DIR}", file=sys.stderr)
        return 2
    models = {name: load_model(name) for name in args.models}
    methods = ["census", *models]
    # counts[(kind, method, stage, region)] = [bad, too near, pixels]
    counts: dict[tuple[str, str, str, str], list[int]] = {}
    kinds = ["clean"] + (["bubbles"] if args.bubbles else [])
    for kind, gl, gr, sc in _pairs(val, min(args.bubbles, len(PAPER_CONDITIONS))):
        regions = _regions(sc.gt)
        g = np.nan_to_num(sc.gt)
        census = StereoMatcher(sc.shape, sc.max_disp, paths=8, params=SGMParams(fill=True))
        results = {("census", "SGM"): census.compute(gl, gr).copy()}
        win = census.params.census_window
        vol = hamming_cost_volume(census_transform(gl, win), census_transform(gr, win), sc.max_disp)
        results[("census", "WTA")] = vol.argmin(-1).astype(np.float32)
        for name, mf in models.items():
            fx = FeatureExtractor(mf, sc.shape, tile_rows=None, config=SessionConfig(2))
            fl, fr = (np.ascontiguousarray(f) for f in fx(gl, gr))
            vol = feature_cost_volume(fl, fr, sc.max_disp, scale=FEATURE_SCALE)
            results[(name, "WTA")] = vol.argmin(-1).astype(np.float32)
            m = StereoMatcher(sc.shape, sc.max_disp, paths=8,
                              params=replace(CNN_PARAMS, fill=True), feature_dim=fl.shape[0],
                              feature_scale=FEATURE_SCALE)  # fmt: skip
            results[(name, "SGM")] = m.compute(gl, gr, features=(fl, fr)).copy()
        for (name, stage), d in results.items():
            err = np.where(np.isfinite(d), d - g, np.inf)
            for reg, mask in regions.items():
                c = counts.setdefault((kind, name, stage, reg), [0, 0, 0])
                e = err[mask]
                c[0] += int((~(np.abs(e) <= 2)).sum())
                c[1] += int((e > 2).sum())
                c[2] += int(mask.sum())
        print(f"{sc.name} {kind}: done", flush=True)
    for kind in kinds:
        rows = []
        for reg in REGIONS:
            for stage in ("WTA", "SGM"):
                row = [f"{reg}, {stage}"]
                for name in methods:
                    bad, near, n = counts[(kind, name, stage, reg)]
                    row.append(f"{100 * bad / n:.2f} ({100 * near / n:.2f})")
                rows.append(row)
        print(f"\n{kind}:")
        print(md_table(["bad-2 % (too near %)", *methods], rows))
    c = counts
    share = (
        c[("clean", methods[0], "SGM", "near edges")][2] / c[("clean", methods[0], "SGM", "all")][2]
    )
    print(f"\n{len(val)} validation scenes; {100 * share:.1f} % of GT pixels near edges")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
