"""Speed: our matcher vs OpenCV StereoSGBM (MODE_HH, MODE_SGBM) on a real pair, same process.

For each size (640x480 with D = 128, 1024x768 with D = 256) the Middlebury 2014 Adirondack pair
is resized (grey) and four matchers are built once: ours with 8 and with 4 paths, OpenCV
MODE_HH and MODE_SGBM. They are then called round-robin (ours-8, HH, ours-4, SGBM, ours-8,
...): ``--warmup`` rounds untimed, then ``--calls`` timed rounds, so any slow phase of the
machine hits all of them alike. A row reports the medians (ms) and ours / OpenCV of the medians.

OpenCV: the clean-tuned settings of ``best_params(mode)`` (block size, penalties, uniqueness,
speckle, disp12MaxDiff, preFilterCap) with numDisparities = D, minDisparity 0; the StereoSGBM
object is created once and only ``compute`` is timed, on the unpadded images (its int16 output,
no conversion) -- the fastest way to call it. ``pad_left`` of the evaluation wrapper (a D-column
border that gives the left band estimates too) is not applied: it would make OpenCV's images
(W + D) wide. Ours returns float32 with NaN for invalid, post-processing included (the
defaults of ``SGMParams``; ``fill=False``).

The whole measurement is repeated ``--runs`` times (default 3) in the same process; each row
reports the run with the median ratio, and the spread of the ratio over the runs.

    .venv/bin/python -m bench.speed [--runs 3] [--calls 7] [--json bench/results/speed.json]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numba
import numpy as np

from bench._common import load_average, load_pair, machine, md_table, write_json
from edge.eval.baselines import Mode, OpenCVParams, best_params

REPO = Path(__file__).resolve().parents[1]

SIZES: tuple[tuple[int, int, int], ...] = ((640, 480, 128), (1024, 768, 256))  # W, H, D
# call order within a round; ours-8g: 8 paths with the image-guided penalties (issue 15)
METHODS = ("ours-8", "opencv-hh", "ours-4", "opencv-sgbm", "ours-8g")
# (ours, opencv) pairs reported, per size
PAIRS = (
    ("ours-8", "opencv-hh"),
    ("ours-8", "opencv-sgbm"),
    ("ours-4", "opencv-sgbm"),
    ("ours-8g", "opencv-hh"),
)
NOISY = 0.10  # a method's timings are flagged when (p75 - p25) / median exceeds this

Fn = Callable[[], object]


def build_opencv(mode: Mode, params: OpenCVParams, max_disp: int) -> cv2.StereoSGBM:
    """A StereoSGBM with ``params`` as ``edge.eval.baselines.opencv_disparity`` sets them."""
    area = params.block_size**2
    return cv2.StereoSGBM.create(
        minDisparity=0,
        numDisparities=max_disp,
        blockSize=params.block_size,
        P1=params.p1_scale * area,
        P2=params.p2_scale * area,
        disp12MaxDiff=params.disp12_max_diff,
        preFilterCap=params.pre_filter_cap,
        uniquenessRatio=params.uniqueness_ratio,
        speckleWindowSize=params.speckle_window,
        speckleRange=params.speckle_range,
        mode=cv2.STEREO_SGBM_MODE_HH if mode == "hh" else cv2.STEREO_SGBM_MODE_SGBM,
    )


def build_all(width: int, height: int, max_disp: int) -> dict[str, Fn]:
    """The four matchers of one size, each as a zero-argument call on the test pair."""
    from edge.stereo import SGMParams, StereoMatcher

    left, right = load_pair(width, height)
    fns: dict[str, Fn] = {}
    for name, paths, params in (
        ("ours-8", 8, SGMParams()),
        ("ours-4", 4, SGMParams()),
        ("ours-8g", 8, SGMParams(penalties="guided")),
    ):
        m = StereoMatcher(shape=(height, width), max_disp=max_disp, paths=paths, params=params)
        fns[name] = lambda m=m: m.compute(left, right)
    for mode in ("hh", "sgbm"):
        cv = build_opencv(mode, best_params(mode), max_disp)  # type: ignore[arg-type]
        fns[f"opencv-{mode}"] = lambda cv=cv: cv.compute(left, right)
    return fns


def measure(fns: dict[str, Fn], warmup: int, calls: int) -> dict[str, list[float]]:
    """Round-robin over METHODS; -> seconds of each timed call per method."""
    times: dict[str, list[float]] = {k: [] for k in METHODS}
    for rnd in range(warmup + calls):
        for name in METHODS:
            t0 = time.perf_counter()
            fns[name]()
            dt = time.perf_counter() - t0
            if rnd >= warmup:
                times[name].append(dt)
    return times


@dataclass
class Row:
    """One (size, ours, opencv) comparison, from the run with the median ratio."""

    size: str
    ours: str
    opencv: str
    ours_ms: float
    opencv_ms: float
    ratio: float
    run: int  # index of the reported run
    run_ratios: list[float]
    noisy: bool  # a timing of the reported run had a wide spread


def _stats(ts: Sequence[float]) -> dict[str, float]:
    q = np.percentile(ts, [25, 50, 75])
    return {
        "median_ms": 1e3 * float(q[1]),
        "min_ms": 1e3 * min(ts),
        "max_ms": 1e3 * max(ts),
        "iqr_rel": float((q[2] - q[0]) / q[1]),
    }


def summarise(runs: list[dict[str, Any]]) -> list[Row]:
    rows: list[Row] = []
    for size in runs[0]["sizes"]:
        for ours, cv in PAIRS:
            per = [r["sizes"][size] for r in runs]
            ratios = [p[ours]["median_ms"] / p[cv]["median_ms"] for p in per]
            k = sorted(range(len(ratios)), key=ratios.__getitem__)[len(ratios) // 2]
            rows.append(
                Row(
                    size=size,
                    ours=ours,
                    opencv=cv,
                    ours_ms=per[k][ours]["median_ms"],
                    opencv_ms=per[k][cv]["median_ms"],
                    ratio=ratios[k],
                    run=k,
                    run_ratios=ratios,
                    noisy=max(per[k][ours]["iqr_rel"], per[k][cv]["iqr_rel"]) > NOISY,
                )
            )
    return rows


def render(doc: dict[str, Any]) -> str:
    """Markdown table of a speed.json document."""
    body = []
    for r in doc["rows"]:
        spread = "–".join(f"{v:.2f}" for v in (min(r["run_ratios"]), max(r["run_ratios"])))
        body.append(
            [
                r["size"],
                f"{r['ours']} paths".replace("ours-", "ours ").replace("g paths", " paths guided"),
                r["opencv"].replace("opencv-", "OpenCV MODE_").upper().replace("OPENCV", "OpenCV"),
                f"{r['ours_ms']:.1f}",
                f"{r['opencv_ms']:.1f}",
                f"**{r['ratio']:.2f}**",
                spread + (" (noisy)" if r["noisy"] else ""),
            ]
        )
    m = doc["machine"]
    head = ["W x H x D", "ours", "OpenCV", "ours ms", "OpenCV ms", "ours/OpenCV", "ratio range"]
    note = (
        f"Medians of {doc['calls']} timed calls after {doc['warmup']} warm-up calls, interleaved; "
        f"median of {doc['n_runs']} runs. Threads: Numba {m['numba_threads']} "
        f"({m['numba_threading_layer']}), OpenCV {m['cv2_threads']}."
    )
    return md_table(head, body, "lllrrrr") + "\n\n" + note


def _size(text: str) -> tuple[int, int, int]:
    w, h, d = (int(v) for v in text.lower().split("x"))
    return w, h, d


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--calls", type=int, default=7, help="timed calls per method and run")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--numba-threads", type=int, default=None, help="default: all cores")
    ap.add_argument("--cv-threads", type=int, default=None, help="default: OpenCV's own")
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/speed.json")
    ap.add_argument(
        "--size",
        action="append",
        type=_size,
        help="WxHxD instead of the default sizes (repeatable; e.g. 320x240x64 as a smoke test)",
    )
    args = ap.parse_args(argv)
    sizes = args.size or list(SIZES)
    if args.numba_threads:
        numba.set_num_threads(args.numba_threads)
    if args.cv_threads:
        cv2.setNumThreads(args.cv_threads)

    info = machine()
    print(f"load average {info['load_avg']}; numba {info['numba_threads']} threads, "
          f"cv2 {info['cv2_threads']} threads", flush=True)  # fmt: skip
    t_start = time.perf_counter()
    matchers = {f"{w}x{h}x{d}": build_all(w, h, d) for w, h, d in sizes}
    runs: list[dict[str, Any]] = []
    for k in range(args.runs):
        load0 = load_average()
        t0 = time.perf_counter()
        sizes = {}
        for size, fns in matchers.items():
            times = measure(fns, args.warmup, args.calls)
            sizes[size] = {
                name: {**_stats(ts), "times_ms": [round(1e3 * t, 3) for t in ts]}
                for name, ts in times.items()
            }
            line = ", ".join(f"{n} {sizes[size][n]['median_ms']:.1f}" for n in METHODS)
            print(f"run {k + 1}/{args.runs} {size}: {line} ms", flush=True)
        runs.append(
            {
                "load_before": [round(v, 2) for v in load0],
                "load_after": [round(v, 2) for v in load_average()],
                "seconds": round(time.perf_counter() - t0, 1),
                "sizes": sizes,
            }
        )
    rows = summarise(runs)
    info["numba_threading_layer"] = numba.threading_layer()  # known once a kernel ran
    doc = {
        "machine": info,
        "settings": {
            "pair": "middlebury2014/Adirondack, grey, INTER_AREA to 640x480, INTER_LINEAR to "
            "1024x768",
            "ours": "StereoMatcher(paths=8|4, params=SGMParams(), workspace_mb=160), compute(); "
            "ours-8g: params=SGMParams(penalties='guided')",
            "opencv": {m: best_params(m).to_json() for m in ("hh", "sgbm")},  # type: ignore[arg-type]
            "opencv_call": "StereoSGBM created once, compute() on unpadded images (pad_left "
            "not applied), int16 output",
            "order": list(METHODS),
        },
        "warmup": args.warmup,
        "calls": args.calls,
        "n_runs": args.runs,
        "wall_seconds": round(time.perf_counter() - t_start, 1),
        "runs": runs,
        "rows": [asdict(r) for r in rows],
    }
    path = write_json("speed", doc, args.json)
    print()
    print(render(doc))
    print(f"\nwrote {path} ({doc['wall_seconds']:.0f}s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
