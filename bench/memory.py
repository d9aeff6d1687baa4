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

    .venv/bin/python -m bench.memory [--json bench/results/memory.json]
    .venv/bin/python -m bench.memory --components [--variants arena] [--set K=V]
                                     [--json bench/results/memory_components.json]

``--components`` (issue 16): the runtime's parts at its size (640x480x128, the default
config; ``--set camera.width=1280 --set camera.height=960 --set stereo.max_disp=256`` for
another), one fresh process per ORT setting (``--variants``), VmRSS (and its anonymous and
file-backed parts) after each step: imports, the U-Net session and 3 runs, the feature
net's session and 3 whole-frame runs (the arena), the target window's fixed tile shapes
warmed up, the matcher built (workspace), its first compute (the Numba kernels loaded) and
2 more, the slot pool, and the recorder writing 20 frames; the ORT settings are the arena
on / off and the memory pattern on / off.

``--run`` (issue 25): ``auv-edge run --frames N -o F`` as the CLI runs it (the plain defaults:
the live renderer in its own process, paced at ``camera.fps``, recording on), with
``--burners`` CPU-bound processes (``python -c "while 1: pass"``) beside it. At frames 10, 30,
100 and the last, the main process's and the renderer's ``/proc/PID/status`` (VmRSS, VmHWM,
RssAnon, RssFile). Diagnosis, between frame 30 and the last: ``--smaps``, the mappings of
each process whose RSS changed (``/proc/PID/smaps``; in the runtime's process named by the
NumPy buffers in them); ``--trace``, tracemalloc's largest growths in the runtime's process.
Both cost the measured process MB of transient Python objects after frame 30 (reading
smaps every 10 frames made a flat run look +3.6-4.5 MB), so the figures of record are taken
without them. ``--set KEY=VALUE`` as the CLI's (``--set camera.sim.clip=60``).

    .venv/bin/python -m bench.memory --run [--frames 300] [--burners 2] [--smaps] [--trace]
                                           [--set K=V]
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


def _components(variant: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """One process: VmRSS after each part of the runtime is built and run (module docstring);
    ``overrides``: config keys (``camera.width`` ...), as the CLI's --set."""
    steps: list[tuple[str, int, int, int, int]] = []

    def mark(name: str) -> None:
        st = _status()
        steps.append((name, st["VmRSS"], st["VmHWM"], st["RssAnon"], st["RssFile"]))

    mark("python")
    import numpy as np

    from edge.core.config import Config, with_overrides
    from edge.infer import FeatureExtractor, SessionConfig, load_model
    from edge.infer.segment import Segmenter
    from edge.pipeline import FEATURE_SCALE, default_params
    from edge.runtime.pool import SlotPool
    from edge.runtime.sink import open_sink
    from edge.sim.rig import SimRig
    from edge.stereo import StereoMatcher

    cfg = with_overrides(Config(), overrides or {})
    st = cfg.stereo
    h, w = cfg.camera.height, cfg.camera.width
    mark("imports")
    rig = SimRig((h, w), seed=0)
    f = rig.frame(0)
    left, right = (v if v.ndim == 2 else np.ascontiguousarray(v[..., 1]) for v in (f.left, f.right))
    mark("one rendered frame (the sim worker's)")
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
    mark("matcher built (workspace committed)")
    feats = ext(left, right)
    m.compute(left, right, features=feats)
    mark("matcher: first compute (Numba kernels)")
    for _ in range(2):
        m.compute(left, right, features=ext(left, right))
    mark("matcher: 2 more computes")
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
        "size": [h, w, st.max_disp],
        "steps": [{"step": n, "rss": r, "hwm": p, "anon": a, "file": f} for n, r, p, a, f in steps],
        "matcher_workspace_bytes": m.workspace_bytes,
        "extractor_buffer_bytes": ext.buffer_bytes,
        "tile_shapes": ext.tile_shapes,
    }


def rig_calibration(rig: Any) -> Any:
    from edge.camera import PinholeRig

    h, w = rig.size
    return PinholeRig(rig.focal_px, w / 2 - 0.5, h / 2 - 0.5, rig.baseline_m, (h, w))


RUN_MARKS = (10, 30, 100)
STATUS_KEYS = ("VmRSS", "VmHWM", "RssAnon", "RssFile", "RssShmem")


def _status(pid: int | str = "self") -> dict[str, int]:
    """``STATUS_KEYS`` of ``/proc/PID/status``, bytes."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in STATUS_KEYS:
            out[key] = int(rest.split()[0]) * 1024
    return out


def _smaps(pid: int | str = "self") -> dict[str, dict[str, int]]:
    """Each mapping of ``/proc/PID/smaps`` ("start-end name") -> its Rss and Anonymous, bytes."""
    maps: dict[str, dict[str, int]] = {}
    cur: dict[str, int] = {}
    with open(f"/proc/{pid}/smaps") as f:  # line by line: the measured process reads it
        for line in f:
            head = line.split(maxsplit=5)
            if "-" in head[0] and not head[0].endswith(":"):  # a mapping's first line
                name = head[5].strip() if len(head) > 5 else "[anon]"
                cur = maps.setdefault(f"{head[0]} {name}", {"Rss": 0, "Anonymous": 0})
            elif head[0] in ("Rss:", "Anonymous:"):
                cur[head[0][:-1]] = int(head[1]) * 1024
    return maps


def _rollup(pid: int | str = "self") -> dict[str, int]:
    """``/proc/PID/smaps_rollup``'s totals (Rss, Pss, Anonymous, ...), bytes."""
    out = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        key, _, rest = line.partition(":")
        if rest.strip().endswith("kB"):
            out[key] = int(rest.split()[0]) * 1024
    return out


def _largest(maps: dict[str, dict[str, int]], min_bytes: int) -> list[list[Any]]:
    """The mappings of ``_smaps`` with at least ``min_bytes`` resident, largest first:
    [mapping, rss, anonymous]; the file-backed ones summed per file (a library's text, data
    and relro segments are one item)."""
    rows: dict[str, list[Any]] = {}
    for key, v in maps.items():
        name = key.split(" ", 1)[1]
        k = name if name.startswith("/") else key  # anonymous ones stay apart
        row = rows.setdefault(k, [k, 0, 0])
        row[1] += v["Rss"]
        row[2] += v["Anonymous"]
    return sorted((r for r in rows.values() if r[1] >= min_bytes), key=lambda r: -r[1])


def _smaps_growth(a: dict[str, dict[str, int]], b: dict[str, dict[str, int]]) -> list[Any]:
    """The mappings whose RSS changed from ``a`` to ``b`` (new and gone ones too), largest
    change first: [mapping, rss before, rss after, anonymous after]."""
    rows: list[list[Any]] = []
    for key in a.keys() | b.keys():
        r0, r1 = a.get(key, {}).get("Rss", 0), b.get(key, {}).get("Rss", 0)
        if r0 != r1:
            rows.append([key, r0, r1, b.get(key, {}).get("Anonymous", 0)])
    return sorted(rows, key=lambda r: -abs(r[2] - r[1]))[:25]


def _named_buffers(root: Any, depth: int = 4) -> dict[str, tuple[int, int]]:
    """NumPy buffers of >= 64 KiB reachable from ``root``'s attributes (``depth`` levels, lists
    and dicts included): dotted name -> (address, bytes) of the array that owns the memory."""
    import numpy as np

    out: dict[str, tuple[int, int]] = {}
    seen: set[int] = set()

    def walk(obj: Any, name: str, d: int) -> None:
        if id(obj) in seen or d < 0:
            return
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            base = obj
            while isinstance(base.base, np.ndarray):
                base = base.base
            if base.nbytes >= 64 * 1024 and base.ctypes.data not in {a for a, _ in out.values()}:
                out[name] = (base.ctypes.data, base.nbytes)
            return
        if isinstance(obj, (list, tuple)):
            items: Any = enumerate(obj)
        elif isinstance(obj, dict):
            items = obj.items()
        elif hasattr(obj, "__dict__") or hasattr(obj, "__slots__"):
            if type(obj).__module__.split(".")[0] not in ("edge", "bench"):
                return
            names = list(getattr(obj, "__dict__", {})) + list(getattr(obj, "__slots__", ()))
            items = ((k, getattr(obj, k, None)) for k in names)
        else:
            return
        for k, v in items:
            walk(v, f"{name}.{k}", d - 1)

    walk(root, "rt", depth)
    return out


def _label(rows: list[Any], bufs: dict[str, tuple[int, int]]) -> None:
    """Append to each smaps row the buffers that lie in its mapping."""
    for row in rows:
        if row[0].startswith("/"):  # a file's mappings summed: no buffers of ours
            row.append([])
            continue
        lo, hi = (int(x, 16) for x in row[0].split()[0].split("-"))
        row.append([n for n, (a, b) in bufs.items() if lo <= a < hi or lo < a + b <= hi])


def _run_child(
    frames: int, overrides: dict[str, Any], trace: bool, maps: bool, largest_mb: float = 0.0
) -> dict[str, Any]:
    """``auv-edge run --frames N -o F`` through the CLI's own path, measured (``--run``)."""
    import multiprocessing as mp
    import tracemalloc

    from edge.commands.runtime import _build_and_run
    from edge.core.config import load_config, with_overrides

    cfg = with_overrides(load_config(None), overrides) if overrides else load_config(None)
    tmp = tempfile.TemporaryDirectory(prefix="auv-edge-mem-run-")
    marks: dict[str, dict[str, Any]] = {}
    state: dict[str, Any] = {"n": 0, "sim": None}
    snaps: dict[str, Any] = {}

    def sample() -> dict[str, Any]:
        doc: dict[str, Any] = {"main": _status()}
        if state["sim"] is not None:
            try:
                doc["renderer"] = _status(state["sim"])
            except OSError:  # the renderer ended
                pass
        return doc

    def on_frame(slot: object) -> None:
        n = state["n"] = state["n"] + 1
        if state["sim"] is None:
            sims = [p.pid for p in mp.active_children() if p.name == "auv-edge-sim"]
            state["sim"] = sims[0] if sims else -1
        doc = sample()
        state["last"] = {"frame": n, **doc}
        if n in RUN_MARKS:
            marks[str(n)] = doc
        # after the marks: reading smaps, and tracemalloc, cost the process memory themselves
        # (MB of transient Python objects), so they are off for the figures of record
        end = "30" if n == 30 else "" if n == frames else None  # a live run ends at N
        if largest_mb and n == frames:  # where the memory is, at the end (``--largest``)
            snaps["largest"] = _largest(_smaps(), int(largest_mb * MB))
            snaps["rollup"] = _rollup()
        if maps and end is not None:
            snaps[f"main{end}"] = _smaps()
            if state["sim"] > 0:
                snaps[f"renderer{end}"] = _smaps(state["sim"])
        if trace and n == 30:
            tracemalloc.start(8)
        elif trace and n == frames:
            snaps["trace"] = tracemalloc.take_snapshot()

    t0 = time.monotonic()
    rt, summary = _build_and_run(
        cfg, argparse.Namespace(quiet=True), frames=frames, duration=None,
        output=Path(tmp.name) / "run.mcap", record=cfg.recorder.enabled, on_frame=on_frame,
    )  # fmt: skip
    wall = time.monotonic() - t0
    last = state.get("last", {})
    marks["last"] = last
    growth = {}
    for who in ("main", "renderer"):
        if f"{who}30" in snaps and who in snaps:
            growth[who] = _smaps_growth(snaps[f"{who}30"], snaps[who])
    bufs = _named_buffers(rt)
    _label(growth.get("main", []), bufs)
    _label(snaps.get("largest", []), bufs)
    traced = []
    if "trace" in snaps:
        stats = snaps["trace"].statistics("traceback")
        for st in stats[:8]:
            where = [f"{f.filename}:{f.lineno}" for f in st.traceback]
            traced.append({"bytes": st.size, "count": st.count, "traceback": where})
        tracemalloc.stop()
    tmp.cleanup()
    return {
        "overrides": overrides,
        "frames_arg": frames,
        "frames_processed": summary.frames_processed,
        "frames_recorded": summary.frames_recorded,
        "fps": summary.fps,
        "wall_s": round(wall, 1),
        "peak_rss_mb_summary": summary.peak_rss_mb,
        "marks": marks,
        "smaps_growth_from_30": growth,
        "largest_at_end": snaps.get("largest", []),
        "rollup_at_end": snaps.get("rollup", {}),
        "traced_growth_from_30": traced,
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
            [sys.executable, "-m", "bench.memory", "--child", case],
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


def _run(
    frames: int,
    burners: int,
    sets: list[str],
    trace: bool,
    maps: bool,
    path: Path | None,
    largest_mb: float = 0.0,
) -> int:
    """``--run``: CPU burners beside one measured child (module docstring); they end with it."""
    from bench._common import load_average, machine, write_json
    from edge.core.overrides import parse_overrides

    overrides = parse_overrides(sets)  # as the CLI's --set
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "bench.memory", "--child-run", str(frames), json.dumps(overrides)]
    cmd += ["--largest", str(largest_mb)]
    busy = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(burners)]
    try:
        load0 = load_average()
        proc = subprocess.run(
            [*cmd, *(["--trace"] if trace else []), *(["--smaps"] if maps else [])],
            capture_output=True, text=True, env=env, cwd=REPO, check=False,
        )  # fmt: skip
        load1 = load_average()
    finally:
        for b in busy:
            b.kill()
            b.wait()
    if proc.returncode:
        raise RuntimeError(f"the run failed:\n{proc.stderr}")
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    doc = {"machine": machine(), "burners": burners, "load_before": load0, "load_after": load1}
    doc |= r
    print(
        f"{r['frames_processed']} frames processed ({r['frames_recorded']} recorded),"
        f" {r['fps']:.2f} fps, {r['wall_s']} s, {burners} burners,"
        f" 1-min load {load0[0]:.1f} -> {load1[0]:.1f}"
    )
    m = r["marks"]
    for who in ("main", "renderer"):
        print(f"{who} (MB):")
        for k in (*map(str, RUN_MARKS), "last"):
            if k in m and who in m[k]:
                st = m[k][who]
                at = f"frame {m[k]['frame'] if k == 'last' else k}"
                print(f"  {at:<10} " + "  ".join(f"{x} {st[x] / MB:7.2f}" for x in STATUS_KEYS))
        if "30" in m and who in m["30"] and who in m["last"]:
            a, b = m["30"][who], m["last"][who]
            print(
                "  30 -> last " + "  ".join(f"{x} {(b[x] - a[x]) / MB:+.2f}" for x in STATUS_KEYS)
            )
        for row in r["smaps_growth_from_30"].get(who, [])[:8]:
            names = f": {', '.join(row[4])}" if len(row) > 4 and row[4] else ""
            print(f"    {(row[2] - row[1]) / 1024:+8.0f} KiB {row[0][:60]}{names[:200]}")
    if r["rollup_at_end"]:
        ru = r["rollup_at_end"]
        print("main at the end (smaps_rollup, MB): " + "  ".join(
            f"{k} {ru[k] / MB:.1f}" for k in ("Rss", "Anonymous", "Shared_Clean", "Private_Clean",
                                              "Private_Dirty") if k in ru))  # fmt: skip
        for row in r["largest_at_end"]:
            names = f": {', '.join(row[3])}" if len(row) > 3 and row[3] else ""
            print(f"  {row[1] / MB:7.1f} MB (anon {row[2] / MB:6.1f}) {row[0][:70]}{names[:160]}")
    for t in r["traced_growth_from_30"][:5]:
        print(f"  traced {t['bytes']:,} B in {t['count']}: " + " <- ".join(t["traceback"][-3:]))
    out = write_json("memory_run", doc, path)
    print(f"wrote {out}")
    return 0


def _run_components(path: Path | None, variants: Sequence[str], sets: list[str]) -> int:
    from bench._common import load_average, machine, write_json
    from edge.core.overrides import parse_overrides

    over = parse_overrides(sets)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    doc: dict[str, Any] = {"machine": machine(), "load_before": load_average(), "variants": {}}
    doc["overrides"] = over
    for v in variants:
        proc = subprocess.run(
            [sys.executable, "-m", "bench.memory", "--child-components", v,
             "--overrides", json.dumps(over)],
            capture_output=True, text=True, env=env, cwd=REPO, check=False,
        )  # fmt: skip
        if proc.returncode:
            raise RuntimeError(f"{v} failed:\n{proc.stderr}")
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        doc["variants"][v] = r
        prev = 0
        print(f"ORT {v}:")
        prev_a = prev_f = 0
        for s in r["steps"]:
            da, df = (s["anon"] - prev_a) / MB, (s["file"] - prev_f) / MB
            print(f"  {s['step']:<40} {s['rss'] / MB:7.1f} MB ({(s['rss'] - prev) / MB:+6.1f}:"
                  f" anon {da:+6.1f}, file {df:+6.1f}), peak {s['hwm'] / MB:7.1f}")  # fmt: skip
            prev, prev_a, prev_f = s["rss"], s["anon"], s["file"]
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
    ap.add_argument("--overrides", default="{}", help=argparse.SUPPRESS)
    ap.add_argument(
        "--variants",
        nargs="+",
        choices=COMPONENT_VARIANTS,
        default=list(COMPONENT_VARIANTS),
        help="--components: ORT settings",
    )
    ap.add_argument("--components", action="store_true", help="the runtime's parts (issue 16)")
    ap.add_argument("--child-run", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--run", action="store_true", help="auv-edge run's RSS at 30 / N (issue 25)")
    ap.add_argument("--frames", type=int, default=300, help="--run: frames (default 300)")
    ap.add_argument("--burners", type=int, default=2, help="--run: CPU-bound processes beside")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="K=V",
        help="--run, --components: a config override (camera.width=1280 ...)",
    )
    ap.add_argument("--trace", action="store_true", help="--run: tracemalloc from frame 30")
    ap.add_argument("--smaps", action="store_true", help="--run: smaps growth from frame 30")
    ap.add_argument("--largest", type=float, default=0.0, metavar="MB",
                    help="--run: the main process's mappings of >= MB at the end")  # fmt: skip
    ap.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/memory.json")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child)))
        return 0
    if args.child_components:
        print(json.dumps(_components(args.child_components, json.loads(args.overrides))))
        return 0
    if args.child_run:
        frames, over = args.child_run
        doc = _run_child(int(frames), json.loads(over), args.trace, args.smaps, args.largest)
        print(json.dumps(doc))
        return 0
    if args.components:
        return _run_components(args.json, args.variants, args.set)
    if args.run:
        return _run(
            args.frames, args.burners, args.set, args.trace, args.smaps, args.json, args.largest
        )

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
