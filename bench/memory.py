"""Memory: peak RSS of a fresh process per case at 1024x768x256, and allocation per compute().

Every case runs in its own subprocess (``--child CASE``) and reports its peak RSS
(``getrusage(RUSAGE_SELF).ru_maxrss``) after: the imports and loading the pair (``baseline``),
then building the matcher and 3 computes (``ours-8``, ``ours-4``, ``opencv-hh``, ``opencv-sgbm``;
OpenCV as in ``bench/speed.py``: StereoSGBM on the unpadded images; ``opencv-hh-padded``: via
``edge.eval.baselines.opencv_disparity``, which pads D columns on the left as the evaluation
does). ``ours-8-cold-jit`` repeats ``ours-8`` with an empty Numba cache (compilation included,
as on a first boot). A warm-up child fills the Numba cache first, so the other cases load it.

``ours-alloc`` measures what one ``compute()`` allocates after 2 warm-up calls: tracemalloc
(Python objects and NumPy buffers; started after the warm-up, 10 calls: largest per-call peak
above the pre-call level, and net growth), Numba NRT allocations inside the kernels
(``NUMBA_NRT_STATS=1``: allocation count per call, bytes unknown), and the RSS growth over 50
calls (``/proc/self/status`` VmRSS).

    .venv/bin/python bench/memory.py [--json bench/results/memory.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

W, H, D = 1024, 768, 256
CASES = (
    "baseline",
    "ours-8",
    "ours-4",
    "opencv-hh",
    "opencv-hh-padded",
    "opencv-sgbm",
    "ours-8-cold-jit",
    "ours-alloc",
)
TARGET_PEAK_MB = 400.0
TARGET_ALLOC_MB = 1.0
MB = 2**20


def _rss_now() -> int:
    """Current resident set size in bytes (VmRSS)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return -1


def _peak() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


# --- child side --------------------------------------------------------------------------


def _child(case: str) -> dict[str, Any]:
    import cv2
    import numpy as np

    from bench._common import load_pair
    from bench.speed import build_opencv
    from edge.eval.baselines import best_params, opencv_disparity
    from edge.stereo import StereoMatcher

    left, right = load_pair(W, H)
    out: dict[str, Any] = {"case": case, "rss_after_imports": _rss_now()}
    if case == "baseline":
        return {**out, "peak_rss": _peak()}
    if case.startswith("opencv"):
        mode = "sgbm" if case == "opencv-sgbm" else "hh"
        params = best_params(mode)
        if case == "opencv-hh-padded":

            def run() -> object:
                return opencv_disparity(left, right, D, "hh", params)
        else:
            cv = build_opencv(mode, params, D)

            def run() -> object:
                return cv.compute(left, right)
    else:
        m = StereoMatcher(shape=(H, W), max_disp=D, paths=4 if case == "ours-4" else 8)
        out |= {"workspace_bytes": m.workspace_bytes, "strips": len(m.strips)}
        out |= {"workers": m.n_workers, "rss_after_build": _rss_now()}

        def run() -> object:
            return m.compute(left, right)

    t0 = time.perf_counter()
    run()
    out["first_call_s"] = round(time.perf_counter() - t0, 3)
    if case != "ours-alloc":
        for _ in range(2):
            run()
        return {
            **out,
            "peak_rss": _peak(),
            "rss_end": _rss_now(),
            "cv2_threads": cv2.getNumThreads(),
        }
    return {**out, **_alloc(run), "peak_rss": _peak(), "np": np.__version__}


def _alloc(run: Any) -> dict[str, Any]:
    import tracemalloc

    from numba.core.runtime import rtsys

    run()  # second warm-up call
    tracemalloc.start()
    start = tracemalloc.get_traced_memory()[0]
    peaks = []
    for _ in range(10):
        tracemalloc.reset_peak()
        before = tracemalloc.get_traced_memory()[0]
        run()
        peaks.append(tracemalloc.get_traced_memory()[1] - before)
    growth = tracemalloc.get_traced_memory()[0] - start
    tracemalloc.stop()
    s0 = rtsys.get_allocation_stats()
    rss0 = _rss_now()
    for _ in range(50):
        run()
    rss1 = _rss_now()
    s1 = rtsys.get_allocation_stats()
    return {
        "traced_peak_per_call_bytes": max(peaks),
        "traced_peak_per_call_median_bytes": sorted(peaks)[len(peaks) // 2],
        "traced_net_growth_10_calls_bytes": growth,
        "nrt_allocs_per_call": (s1.alloc - s0.alloc) / 50,
        "nrt_frees_per_call": (s1.free - s0.free) / 50,
        "rss_delta_50_calls_bytes": rss1 - rss0,
    }


# --- parent side -------------------------------------------------------------------------


def run_case(case: str) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    tmp = None
    if case == "ours-8-cold-jit":
        tmp = tempfile.TemporaryDirectory(prefix="numba-cold-")
        env["NUMBA_CACHE_DIR"] = tmp.name
    if case == "ours-alloc":
        env["NUMBA_NRT_STATS"] = "1"
    try:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, __file__, "--child", case],
            capture_output=True,
            text=True,
            env=env,
            cwd=REPO,
            check=False,
        )
        if proc.returncode:
            raise RuntimeError(f"{case} failed:\n{proc.stderr}")
        doc: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
        doc["process_s"] = round(time.perf_counter() - t0, 1)
        return doc
    finally:
        if tmp is not None:
            tmp.cleanup()


def render(doc: dict[str, Any]) -> str:
    """Markdown tables of a memory.json document."""
    from bench._common import md_table

    c = doc["cases"]
    base = c["baseline"]["peak_rss"]
    what = {
        "baseline": "imports + load the pair only",
        "ours-8": "ours, 8 paths: build + 3 computes",
        "ours-4": "ours, 4 paths: build + 3 computes",
        "ours-8-cold-jit": "ours, 8 paths, empty Numba cache (JIT compile included)",
        "opencv-hh": "OpenCV MODE_HH: 3 computes (unpadded, as in speed.py)",
        "opencv-hh-padded": "OpenCV MODE_HH via opencv_disparity (pad_left: 1280 wide)",
        "opencv-sgbm": "OpenCV MODE_SGBM: 3 computes (unpadded)",
    }
    rows = []
    for name, text in what.items():
        if name not in c:
            continue
        r = c[name]
        ws = f"{r['workspace_bytes'] / MB:.0f}" if "workspace_bytes" in r else "–"
        rows.append(
            [
                f"`{name}`",
                text,
                f"**{r['peak_rss'] / MB:.0f}**",
                f"{(r['peak_rss'] - base) / MB:+.0f}" if name != "baseline" else "–",
                ws,
            ]
        )
    t1 = md_table(
        ["case", "process does", "peak RSS MB", "vs baseline MB", "workspace MB"], rows, "llrrr"
    )
    a = c["ours-alloc"]
    t2 = md_table(
        ["per compute() after warm-up (ours, 8 paths, 1024x768x256)", "value"],
        [
            ["tracemalloc peak per call (max of 10)", f"{a['traced_peak_per_call_bytes']:,} B"],
            [
                "tracemalloc net growth over 10 calls",
                f"{a['traced_net_growth_10_calls_bytes']:,} B",
            ],
            ["Numba NRT allocations per call", f"{a['nrt_allocs_per_call']:g}"],
            ["RSS growth over 50 calls", f"{a['rss_delta_50_calls_bytes'] / 1024:,.0f} KiB"],
        ],
        "lr",
    )
    return t1 + "\n\n" + t2


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", choices=CASES, help=argparse.SUPPRESS)
    ap.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/memory.json")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child)))
        return 0

    from bench._common import machine, write_json

    info = machine()
    t0 = time.perf_counter()
    warm = run_case("ours-8")  # fills the Numba cache if the kernels changed
    print(f"warm-up child: first call {warm['first_call_s']} s", flush=True)
    cases = {}
    for case in args.cases:
        cases[case] = run_case(case)
        r = cases[case]
        print(
            f"{case:<18} peak RSS {r['peak_rss'] / MB:7.1f} MB"
            + (f", first call {r['first_call_s']} s" if "first_call_s" in r else ""),
            flush=True,
        )
    doc: dict[str, Any] = {
        "machine": info,
        "size": f"{W}x{H}x{D}",
        "targets": {"peak_rss_mb": TARGET_PEAK_MB, "alloc_per_call_mb": TARGET_ALLOC_MB},
        "warmup_child": warm,
        "cases": cases,
        "wall_seconds": round(time.perf_counter() - t0, 1),
    }
    if "baseline" in cases and "ours-alloc" in cases:
        path = write_json("memory", doc, args.json)
        print()
        print(render(doc))
        print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
