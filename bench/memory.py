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
    .venv/bin/python bench/memory.py --components [--json bench/results/memory_components.json]

``--components`` (issue 16): the runtime's parts at its size (640x480x128, the default
config), one fresh process per ORT setting, VmRSS after each step: imports, the U-Net
session and 3 runs, the feature net's session and 3 whole-frame runs (the arena), the target
window's fixed tile shapes warmed up, the matcher (workspace) and 3 CNN computes, the slot
pool, and the recorder writing 20 frames; the ORT settings are the arena on / off and the
memory pattern on / off.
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


def _hwm() -> int:
    """Peak resident set size in bytes (VmHWM)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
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


COMPONENT_VARIANTS = ("arena+pattern", "arena", "pattern", "plain")


def _components(variant: str) -> dict[str, Any]:
    """One process: VmRSS after each part of the runtime is built and run (module docstring)."""
    steps: list[tuple[str, int, int]] = []

    def mark(name: str) -> None:
        steps.append((name, _rss_now(), _hwm()))

    mark("python")
    import numpy as np

    from edge.core.config import Config
    from edge.infer import FeatureExtractor, SessionConfig, load_model
    from edge.infer.segment import Segmenter
    from edge.pipeline import FEATURE_SCALE, default_params
    from edge.runtime.pool import SlotPool
    from edge.runtime.sink import open_sink
    from edge.sim.rig import SimRig
    from edge.stereo import StereoMatcher

    cfg = Config()
    st = cfg.stereo
    h, w = cfg.camera.height, cfg.camera.width
    rig = SimRig((h, w), seed=0)
    f = rig.frame(0)
    left, right = (v if v.ndim == 2 else np.ascontiguousarray(v[..., 1]) for v in (f.left, f.right))
    mark("imports + one rendered frame")
    sc = SessionConfig(st.threads, arena="arena" in variant, mem_pattern="pattern" in variant)
    seg = Segmenter(load_model(st.seg_model), (h, w), sc)
    for _ in range(3):
        seg(left)
    mark("U-Net session + 3 runs")
    ext = FeatureExtractor(load_model(st.model), (h, w), st.tile_rows, sc)
    mark("feature session (built)")
    for _ in range(3):
        ext(left, right)
    mark("feature net: 3 whole-frame runs")
    ext.warm_up()
    for _ in range(3):
        ext.crop(left, right, 100, 300, 50, 400)
    mark("window tiles warmed up + 3 crops")
    m = StereoMatcher(
        (h, w), st.max_disp, st.min_disp, params=default_params(st.cost, st.penalties),
        workspace_mb=st.workspace_mb, feature_dim=ext.feature_dim, feature_scale=FEATURE_SCALE,
    )  # fmt: skip
    for _ in range(3):
        m.compute(left, right, features=ext(left, right))
    mark("matcher workspace + 3 CNN computes")
    rt = cfg.runtime
    pool = SlotPool(rt.queue_frames + rt.record_queue_frames + 2, (h, w), (h // 2) * (w // 2))
    mark("slot pool")
    tmp = tempfile.TemporaryDirectory(prefix="auv-edge-mem-")
    sink = open_sink(cfg, Path(tmp.name) / "m.mcap")
    slot = pool.slots[0]
    np.copyto(slot.left, left)
    np.copyto(slot.right, right)
    from edge.camera import FrameInfo

    for i in range(20):
        slot.seq, slot.info = i, FrameInfo(i * 500_000_000, i)
        sink.write_frame(slot, rig_calibration(rig))
    mark("recorder: 20 frames")
    sink.close()
    tmp.cleanup()
    return {
        "variant": variant,
        "steps": [{"step": n, "rss": r, "hwm": p} for n, r, p in steps],
        "matcher_workspace_bytes": m.workspace_bytes,
        "extractor_buffer_bytes": ext.buffer_bytes,
        "tile_shapes": ext.tile_shapes,
    }


def rig_calibration(rig: Any) -> Any:
    from edge.camera import PinholeRig

    h, w = rig.size
    return PinholeRig(rig.focal_px, w / 2 - 0.5, h / 2 - 0.5, rig.baseline_m, (h, w))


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


def _run_components(path: Path | None) -> int:
    from bench._common import load_average, machine, write_json

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    doc: dict[str, Any] = {"machine": machine(), "load_before": load_average(), "variants": {}}
    for v in COMPONENT_VARIANTS:
        proc = subprocess.run(
            [sys.executable, __file__, "--child-components", v],
            capture_output=True, text=True, env=env, cwd=REPO, check=False,
        )  # fmt: skip
        if proc.returncode:
            raise RuntimeError(f"{v} failed:\n{proc.stderr}")
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        doc["variants"][v] = r
        prev = 0
        print(f"ORT {v}:")
        for s in r["steps"]:
            print(f"  {s['step']:<40} {s['rss'] / MB:7.1f} MB ({(s['rss'] - prev) / MB:+6.1f}),"
                  f" peak {s['hwm'] / MB:7.1f}")  # fmt: skip
            prev = s["rss"]
    out = write_json("memory_components", doc, path)
    print(f"wrote {out}")
    return 0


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
    ap.add_argument("--child-components", choices=COMPONENT_VARIANTS, help=argparse.SUPPRESS)
    ap.add_argument("--components", action="store_true", help="the runtime's parts (issue 16)")
    ap.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/memory.json")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child)))
        return 0
    if args.child_components:
        print(json.dumps(_components(args.child_components)))
        return 0
    if args.components:
        return _run_components(args.json)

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
