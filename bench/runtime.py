"""`auv-edge run` throughput and memory: frames per second, per-stage latency, peak RSS.

    .venv/bin/python -m bench.runtime [--frames 300] [--cost cnn] [--model msnet1_trans]
                                       [--width 640 --height 480 --max-disp 128]
                                       [--levels 2]
                                       [--clip 60] [--opencv-frames 20]
                                       [--realtime] [--set K=V ...] [--json OUT]

Runs the real runtime in this process (sim source, the configured pipeline, the MCAP
recorder into a temporary folder) and reports: frames per second over the steady state
(after the first 10 frames, which include JIT and ONNX warm-up), the median latency of each
stage (the runtime's own and every field of the pipeline's ``StageTimes``, so a level's parts
show as the pipeline adds them), the peak RSS (VmHWM) after 30 frames and after the last one
(the fixed-memory claim: they should agree within a few MB), the recorder's bytes per frame,
and how many steady frames ran on the target window or the whole frame. ``--set K=V`` is
any config override, as the CLI's (``--set stereo.workspace_mb=800``). By default the sim
is pulled as fast as the pipeline takes frames (``realtime = false``), so the rate is the
pipeline's; ``--realtime`` paces the camera at ``--fps`` as on a vehicle. The sim plays a
pre-rendered clip of ``--clip`` frames in a loop (``camera.sim.clip``; 0 renders every frame
beside the pipeline, ~0.13 s of a core each), so the rate is the runtime's, not the renderer's.

Beside it, in the same process and on the same clip frames: OpenCV StereoSGBM MODE_HH at the
same size and range (``bench/speed.py``'s settings), ``--opencv-frames`` frames before the
runtime's run and as many after it (the machine's load is bracketed), one thread as
cv2.setNumThreads(2) gives it; its rate and the ratio ours / OpenCV.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

import numpy as np

from bench._common import RESULTS, load_average, machine
from edge.core.config import Config, StereoConfig, with_overrides
from edge.runtime.compose import open_run
from edge.runtime.health import rss_mb
from edge.runtime.pool import FrameSlot

REPO = Path(__file__).resolve().parents[1]


def measure(args: argparse.Namespace) -> dict:
    over = {
        "camera.width": args.width,
        "camera.height": args.height,
        "stereo.max_disp": args.max_disp,
        "stereo.cost": args.cost,
        "stereo.segment": not args.no_segment,
        "stereo.window": not args.no_window,
        "camera.sim.realtime": args.realtime,
        "camera.fps": args.fps,
        "recorder.fsync": "off",  # the pipeline's speed, not the disk's (BENCHMARKS: fsync)
        "camera.sim.clip": args.clip,
        "stereo.levels": args.levels,
    }
    if args.model:
        over["stereo.model"] = args.model
    from edge.core.overrides import parse_overrides

    over |= parse_overrides(args.set)  # as the CLI's --set (e.g. stereo.workspace_mb=800)
    cfg = with_overrides(Config(), over)
    tmp = Path(tempfile.mkdtemp(prefix="auv-edge-bench-"))
    run = open_run(cfg, output=tmp / "bench.mcap", frames=args.frames, live=False)
    rt, sink = run.runtime, run.sink
    assert sink is not None
    marks: dict[int, float] = {}
    times: list[float] = []
    windows: dict[str, int] = {}

    def on_frame(slot: FrameSlot) -> None:
        n = rt.summary.frames_processed + 1
        times.append(time.monotonic())
        if n > 10:  # the steady state's frames: target window or whole frame
            w = str(slot.stats.get("window"))
            windows[w] = windows.get(w, 0) + 1
        if n in (10, 30, 100, args.frames):
            marks[n] = rss_mb()[1] or 0.0

    rt.on_frame.append(on_frame)
    cv_times = opencv_hh(cfg, args, 0)
    reset_peak_rss()  # the runtime's peak, not OpenCV's buffers (freed, unmapped)
    t0 = time.monotonic()
    s = rt.run(threading.Event())
    wall = time.monotonic() - t0
    cv_times += opencv_hh(cfg, args, args.opencv_frames)
    steady = times[10:]
    fps = (len(steady) - 1) / (steady[-1] - steady[0]) if len(steady) > 2 else 0.0
    # every stage the runtime timed: its own, then each field of the pipeline's StageTimes
    # (per level with coarse-to-fine) in their order, whatever fields it has
    order = ["rectify", *(f.name for f in fields(rt.pipeline.timings)), "points", "total"]
    order += [k for k in rt.frame.lat if k not in order]
    lat = {
        k: round(1e3 * statistics.median(list(v)[10:] or list(v)), 1)
        for k in order
        if (v := rt.frame.lat.get(k))
    }
    st = sink.status()
    cv_s = statistics.median(cv_times) if cv_times else 0.0
    return {
        "config": over,
        "frames": s.frames_processed,
        "recorded": s.frames_recorded,
        "dropped_capture": s.dropped_capture,
        "wall_s": round(wall, 1),
        "fps_steady": round(fps, 3),
        "latency_ms_median": lat,
        "stages": [k for k in order if k in lat],
        "windows_steady": windows,
        "peak_rss_mb_at": {str(k): round(v, 1) for k, v in sorted(marks.items())},
        "bytes_per_frame": round(st["bytes"] / max(1, s.frames_recorded)),
        "faults": s.faults,
        "files": st["files"],
        "opencv_hh": {
            "frames": len(cv_times),
            "ms_median": round(1e3 * cv_s, 1) if cv_times else None,
            "fps": round(1 / cv_s, 3) if cv_times else None,
            "ours_over_opencv_fps": round(fps * cv_s, 3) if cv_times else None,
        },
    }


def reset_peak_rss() -> None:
    """OpenCV's freed heap back to the system (glibc's malloc_trim: its SGBM buffers would
    stay in the RSS otherwise) and the library pages the bench's own renderer and OpenCV
    faulted in released as the runtime releases its own (edge.core.memory), then VmHWM back to
    the current RSS (Linux's clear_refs "5"); nothing where unsupported."""
    import gc

    from edge.core.memory import release_library_pages, trim

    gc.collect()
    trim()
    release_library_pages()
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


def opencv_hh(cfg: Config, args: argparse.Namespace, first: int) -> list[float]:
    """Seconds per frame of OpenCV MODE_HH on ``args.opencv_frames`` of the sim's frames from
    ``first`` (the clip's, when the run plays one, as the runtime sees them)."""
    if args.opencv_frames < 1:
        return []
    import cv2

    from bench.speed import build_opencv
    from edge.camera.sources import rig_params
    from edge.eval.baselines import best_params
    from edge.sim.rig import SimRig

    sim = cfg.camera.sim
    h, w = cfg.camera.height, cfg.camera.width
    params = rig_params(sim, cfg.camera.fps)
    rig = SimRig((h, w), **params)  # type: ignore[arg-type]
    frames = []
    if sim.clip:
        from edge.sim.clip import Clip

        clip = Clip.open_or_render(rig, sim.clip, params)
        for i in range(first, first + args.opencv_frames):
            frames.append(tuple(np.ascontiguousarray(v) for v in clip.pair(i % clip.frames)))
    else:
        for i in range(first, first + args.opencv_frames):
            f = rig.frame(i)
            frames.append((f.left, f.right))
    cv2.setNumThreads(cfg.stereo.threads)
    sgbm = build_opencv("hh", best_params("hh"), cfg.stereo.max_disp)
    sgbm.compute(*frames[0])  # warm-up
    out = []
    for left, right in frames:
        t = time.perf_counter()
        sgbm.compute(left, right)
        out.append(time.perf_counter() - t)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--cost", choices=("census", "cnn", "fused"), default=StereoConfig().cost,
                    help="stereo.cost (default: the config's)")  # fmt: skip
    ap.add_argument("--no-segment", action="store_true")
    ap.add_argument("--no-window", action="store_true", help="stereo.window = false")
    ap.add_argument("--model", default=None, help="stereo.model (default: the config's)")
    ap.add_argument("--levels", type=int, choices=(0, 1, 2, 3), default=StereoConfig().levels,
                    help="stereo.levels (2, 3: coarse-to-fine; 0: by the frame)")  # fmt: skip
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--max-disp", type=int, default=128)
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--fps", type=float, default=2.0)
    ap.add_argument("--clip", type=int, default=60, help="camera.sim.clip (0: render live)")
    ap.add_argument("--opencv-frames", type=int, default=20,
                    help="OpenCV MODE_HH frames before and after the run (0: none)")  # fmt: skip
    ap.add_argument("--set", action="append", default=[], metavar="K=V",
                    help="a config override, as the CLI's (repeatable)")  # fmt: skip
    ap.add_argument("--json", type=Path, default=RESULTS / "runtime.json")
    args = ap.parse_args(argv)
    load = load_average()
    res = measure(args)
    res["machine"] = machine()
    res["load_before"] = load
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=1))
    lat = res["latency_ms_median"]
    print(
        f"auv-edge run, {args.width}x{args.height}x{args.max_disp}, cost {args.cost}, "
        f"segment {not args.no_segment}, window {not args.no_window}, levels {args.levels}, "
        f"{res['frames']} frames in {res['wall_s']} s, load before {res['load_before']}"
    )
    print(f"  steady rate      {res['fps_steady']:.2f} frames/s (windows {res['windows_steady']})")
    print("  latency (median) " + ", ".join(f"{k} {v} ms" for k, v in lat.items()))
    print(f"  peak RSS         {res['peak_rss_mb_at']} MB (after N frames)")
    print(f"  recorded         {res['bytes_per_frame'] / 1e6:.2f} MB per frame")
    cv = res["opencv_hh"]
    if cv["frames"]:
        print(
            f"  OpenCV MODE_HH   {cv['fps']:.2f} frames/s ({cv['ms_median']} ms median, "
            f"{cv['frames']} frames); ours / OpenCV {cv['ours_over_opencv_fps']:.2f}x"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
