"""Speed of the learned cost: feature extraction at 640x480 and ``stereo --cost cnn`` at
640x480x128, beside our census SGM and OpenCV MODE_HH in the same process, interleaved.

The Adirondack pair resized to 640x480 (grey). Each method is built once (models loaded,
buffers allocated), then called round-robin: ``--warmup`` rounds untimed, ``--calls``
timed; medians in ms and frames per second. The CNN pipeline's per-stage medians
(segmentation, features, cost + SGM) come from its ``timings``. ORT uses the same
threads as Numba (2 on this machine), spinning off. Issue 15's variants (the CNN cost with
guided penalties, the fused cost uniform and guided) run in the same rounds; their cost + SGM
+ post medians are reported beside the plain CNN path's, and as a ratio to it.

    .venv/bin/python -m bench.cnn_speed [--model msnet3] [--calls 7]
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np

from bench._common import load_pair, machine, md_table, write_json
from bench.speed import build_opencv
from edge.eval.baselines import best_params
from edge.pipeline import DEFAULT_CNN, StereoPipeline

REPO = Path(__file__).resolve().parents[1]

W, H, D = 640, 480, 128
VARIANTS = (  # (name, cost, penalties) beside the plain CNN path
    ("cnn-guided", "cnn", "guided"),
    ("fused", "fused", "uniform"),
    ("fused-guided", "fused", "guided"),
)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=DEFAULT_CNN)
    ap.add_argument("--calls", type=int, default=7)
    ap.add_argument("--tile-rows", type=int, default=StereoPipeline.tile_rows)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/cnn_speed.json")
    args = ap.parse_args(argv)

    info = machine()
    left, right = load_pair(W, H)
    threads = numba.get_num_threads()
    # one level, as measured (issue 3, 15): the coarse-to-fine default (issue 26) owns its
    # features at the coarse level and has no whole-frame extractor to time
    cnn = StereoPipeline(
        (H, W), D, cost="cnn", model=args.model, threads=threads, tile_rows=args.tile_rows,
        levels=1,
    )  # fmt: skip
    census = StereoPipeline((H, W), D, cost="census", levels=1)
    hh = build_opencv("hh", best_params("hh"), D)
    fx = cnn.extractor
    assert fx is not None
    variants = {"cnn": cnn}
    for name, cost, pen in VARIANTS:
        variants[name] = StereoPipeline((H, W), D, cost=cost, penalties=pen, model=fx.model,
                                        threads=threads, tile_rows=args.tile_rows,
                                        levels=1)  # fmt: skip
    fns: dict[str, Callable[[], Any]] = {
        "features": lambda: fx(left, right),
        **{k: (lambda p=p: p.process(left, right)) for k, p in variants.items()},
        "census": lambda: census.process(left, right),
        "opencv-hh": lambda: hh.compute(left, right),
    }
    times: dict[str, list[float]] = {k: [] for k in fns}
    stages: dict[str, list[float]] = {"features": [], "match": []}
    match: dict[str, list[float]] = {k: [] for k in variants}
    for i in range(args.warmup + args.calls):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            dt = time.perf_counter() - t0
            if i >= args.warmup:
                times[name].append(dt)
                if name in variants:
                    match[name].append(variants[name].timings.match)
                if name == "cnn":
                    stages["features"].append(cnn.timings.features)
                    stages["match"].append(cnn.timings.match)
    med = {k: float(np.median(v)) * 1e3 for k, v in times.items()}
    match_ms = {k: float(np.median(v)) * 1e3 for k, v in match.items()}
    doc = {
        "machine": info,
        "size": [W, H, D],
        "model": str(fx.model.path.name),
        "model_sha256": fx.model.sha256,
        "tile_rows": cnn.tile_rows,
        "windows": len(fx.windows),
        "ort_threads": threads,
        "median_ms": med,
        "cnn_stage_median_ms": {k: float(np.median(v)) * 1e3 for k, v in stages.items()},
        "match_median_ms": match_ms,
        "match_ratio_to_cnn": {k: v / match_ms["cnn"] for k, v in match_ms.items()},
        "fps_cnn": 1e3 / med["cnn"],
        "cost_cache": cnn.matcher.cost_cache,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "calls": args.calls,
    }
    path = write_json("cnn_speed", doc, args.json)
    print(render(doc))
    print(f"\nwrote {path}")
    return 0


def render(doc: dict[str, Any]) -> str:
    m, st = doc["median_ms"], doc["cnn_stage_median_ms"]
    rows = [
        ["features (2 views, ORT)", f"{m['features']:.0f}", f"{1e3 / m['features']:.2f}"],
        ["stereo --cost cnn (whole)", f"{m['cnn']:.0f}", f"**{1e3 / m['cnn']:.2f}**"],
        ["  of which features", f"{st['features']:.0f}", ""],
        ["  of which cost + SGM + post", f"{st['match']:.0f}", ""],
        ["stereo --cost census", f"{m['census']:.0f}", f"{1e3 / m['census']:.2f}"],
        ["OpenCV MODE_HH", f"{m['opencv-hh']:.0f}", f"{1e3 / m['opencv-hh']:.2f}"],
    ]
    for k, v in doc.get("match_median_ms", {}).items():
        if k != "cnn":
            r = doc["match_ratio_to_cnn"][k]
            rows.append([f"stereo --cost {k}: cost + SGM + post", f"{v:.0f}", f"{r:.2f}x cnn's"])
    W, H, D = doc["size"]
    return (
        md_table([f"{W}x{H}x{D}, {doc['model']}", "median ms", "frames/s"], rows)
        + f"\n\nMedians of {doc['calls']} interleaved calls; ORT {doc['ort_threads']} threads, "
        f"{doc['windows']} tile windows; peak RSS {doc['peak_rss_mb']:.0f} MB (whole process)."
    )


if __name__ == "__main__":
    raise SystemExit(main())
