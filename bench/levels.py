"""Cost per level of the default coarse-to-fine pipeline: features, cost, SGM, checks.

    .venv/bin/python -m bench.levels [--frames 40] [--width 640 --height 480 --max-disp 128]
                                     [--no-window] [--json OUT]

Plays the sim clip of the runtime's benchmark (``camera.sim.clip`` frames, rendered once and
cached) through the default ``StereoPipeline`` (``build_pipeline``, as the runtime) and, after
each frame, times each level's parts again on the same inputs, interleaved:

- features: the coarse level's learned features (down-sampling included);
- cost: the census transform of the pair at that level (the per-disparity costs are formed
  inside the SGM kernel, row by row, from these codes and the features: they have no time
  of their own);
- SGM: the kernel (costs, aggregation, winner-take-all, right-view disparities): the
  matcher's compute with every check and filter off (a twin matcher on the same settings);
- checks: the matcher's compute minus the twin's (left-right, uniqueness is in the kernel,
  speckles, median, fill and its median);
- ranges (the fine level): the per-pixel ranges from the coarse disparity and their fit.

Medians over the frames after the first 5 (ms), 2 threads as the runtime.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench._common import RESULTS, load_average, machine
from edge.core.config import Config, with_overrides
from edge.pipeline import workspace_for
from edge.runtime.compose import build_pipeline
from edge.stereo import StereoMatcher, census_transform
from edge.stereo.census import CENSUS_BLOCKS
from edge.stereo.ranges import fit_ranges

REPO = Path(__file__).resolve().parents[1]


def _twin(m: StereoMatcher, workspace_mb: float) -> StereoMatcher:
    """A matcher on ``m``'s settings (and its budget, so its strips) with every check and
    filter after the kernel off."""
    p = replace(m.params, lr_max_diff=-1.0, speckle_size=0, median=0, fill=False, max_match=1.0)
    twin = StereoMatcher(
        m.shape, m.max_disp, m.min_disp, paths=m.paths, params=p, ranges=m.ranges,
        n_workers=m.planned_workers, tile_rows=None, feature_dim=m.feature_dim,
        feature_scale=m.feature_scale, fused=m.fused, feature_stride=m.feature_stride,
        workspace_mb=workspace_mb,
    )  # fmt: skip
    if not np.array_equal(twin.strips, m.strips):
        raise SystemExit("the twin matcher's strips differ from the pipeline's")
    return twin


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--max-disp", type=int, default=128)
    ap.add_argument("--no-window", action="store_true")
    ap.add_argument("--clip", type=int, default=60)
    ap.add_argument("--json", type=Path, default=RESULTS / "levels.json")
    args = ap.parse_args(argv)
    cfg = with_overrides(Config(), {
        "camera.width": args.width, "camera.height": args.height,
        "stereo.max_disp": args.max_disp, "stereo.window": not args.no_window,
        "camera.sim.clip": args.clip,
    })  # fmt: skip
    from edge.camera.sources import rig_params
    from edge.sim.clip import Clip
    from edge.sim.rig import SimRig

    sim = cfg.camera.sim
    params = rig_params(sim, cfg.camera.fps)
    rig = SimRig((args.height, args.width), **params)
    clip = Clip.open_or_render(rig, args.clip, params)
    st = cfg.stereo
    pipe = build_pipeline(st, (args.height, args.width))
    c = pipe.coarse
    if c is None:
        raise SystemExit("bench/levels.py measures levels >= 2 (stereo.levels)")
    assert pipe.matcher.ranges is not None
    twin_c = _twin(c.matcher, workspace_for(st.workspace_mb, c.shape, c.max_disp - c.min_disp))
    twin_f = _twin(pipe.matcher, workspace_for(st.workspace_mb, pipe.shape,
                                               pipe.matcher.ranges.mean_width))  # fmt: skip
    win_c = c.matcher.params.census_window
    win_f = pipe.matcher.params.census_window
    parts: dict[str, list[float]] = {}
    load = load_average()
    h, w = pipe.shape
    codes = np.empty((h, w), np.uint64)
    scratch = np.empty((CENSUS_BLOCKS, w), np.uint8)
    cg = c.grey
    ccodes = np.empty(cg.shape[1:], np.uint64)
    cscratch = np.empty((CENSUS_BLOCKS, cg.shape[2]), np.uint8)
    m = pipe.matcher
    assert m.ranges is not None
    clock = time.perf_counter
    for i in range(args.frames):
        left, right = (np.ascontiguousarray(v) for v in clip.pair(i % clip.frames))
        pipe.process(left, right)
        gl, gr = m.as_grey(left, 0), m.as_grey(right, 1)
        win = pipe.last_window
        cwin = c.window(win) if win is not None else None
        t0 = clock()
        c.features(gl, gr, cwin)
        t1 = clock()
        f = c.coarse_features
        for g in cg:
            census_transform(g, win_c, ccodes, cscratch)
        t2 = clock()
        c.matcher.compute(cg[0], cg[1], features=f, window=cwin)
        t3 = clock()
        twin_c.compute(cg[0], cg[1], features=f, window=cwin)
        t4 = clock()
        band = (win.d_lo, win.d_hi) if win is not None else (pipe.min_disp, pipe.max_disp - 1)
        target = pipe.last_mask if win is not None else None
        lo, hi = c.ranges(band, pipe.fine_radius, pipe.edge_radius, target)
        fit_ranges(lo, hi, m.ranges.max_width, m.ranges.row_capacity(w))
        t5 = clock()
        for g in (gl, gr):
            census_transform(g, win_f, codes, scratch)
        t6 = clock()
        m.compute(gl, gr, disp_range=(lo, hi))
        t7 = clock()
        twin_f.compute(gl, gr, disp_range=(lo, hi))
        t8 = clock()
        feats_t, t_c_cost, t_c_all, t_c_sgm = t1 - t0, t2 - t1, t3 - t2, t4 - t3
        t_r, t_f_cost, t_f_all, t_f_sgm = t5 - t4, t6 - t5, t7 - t6, t8 - t7
        if i < 5:
            continue
        row = {
            "coarse features": feats_t, "coarse cost (census)": t_c_cost,
            "coarse SGM (kernel)": t_c_sgm - t_c_cost, "coarse checks": t_c_all - t_c_sgm,
            "ranges": t_r, "fine cost (census)": t_f_cost,
            "fine SGM (kernel)": t_f_sgm - t_f_cost, "fine checks": t_f_all - t_f_sgm,
        }  # fmt: skip
        for k, v in row.items():
            parts.setdefault(k, []).append(v)
    med = {k: round(1e3 * statistics.median(v), 1) for k, v in parts.items()}
    total = round(sum(med.values()), 1)
    print(f"{args.width}x{args.height}x{args.max_disp}, window {not args.no_window}, "
          f"{args.frames} frames, load {load}")  # fmt: skip
    for k, v in med.items():
        print(f"  {k:24s} {v:7.1f} ms")
    print(f"  {'sum':24s} {total:7.1f} ms")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"ms_median": med, "sum_ms": total, "machine": machine(),
                                     "load": load, "args": vars(args) | {"json": str(args.json)}},
                                    indent=1))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
