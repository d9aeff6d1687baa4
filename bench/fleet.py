"""Fleet reprocessing (issue 20): `auv-edge batch` with 1 and 2 single-threaded Ray workers
against a plain sequential `auv-edge replay` of the same files with the same threads.

    .venv/bin/python -m bench.fleet [--recordings 4] [--frames 16] [--width 320 --height 240]
                                    [--set stereo.cost=cnn ...] [--range-frames 4] [--json OUT]

Makes ``--recordings`` sim recordings (census, no segmentation: cheap to make), then
reprocesses them with ``--set`` (default: the CNN cost and the U-Net, as a new model would)
and ``stereo.threads = 1``: (a) ``auv-edge replay`` of each file in turn, one process each;
(b) ``run_batch`` on a local Ray instance with 1 worker; (c) the same with 2 workers. Each
batch starts from an empty output folder. Reported: the wall time of each job (Ray's start,
the actors' start and pipeline build included), the steady rate (frames after the first
completed range over the time to the last), each worker's peak RSS (VmHWM of the actor's
process, from the manifest) and the load average around each job (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench._common import load_average, machine, md_table, write_json
from edge.fleet.job import run_batch
from edge.fleet.ray_exec import RayExecutor

REPO = Path(__file__).resolve().parents[1]

MAKE = {"camera.sim.realtime": "false", "stereo.cost": "census", "stereo.segment": "false",
        "recorder.fsync": "off"}  # fmt: skip
NEW = {"stereo.cost": "cnn", "stereo.segment": "true"}


def _cli(*args: str) -> str:
    # one Numba thread, as a batch worker with stereo.threads = 1 has (edge.fleet.ray_exec)
    env = {**os.environ, "PYTHONPATH": str(REPO), "NUMBA_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "edge.cli", *args], check=True, env=env,
                          stdout=subprocess.PIPE, text=True).stdout  # fmt: skip


def _sets(over: dict[str, str]) -> list[str]:
    return [x for k, v in over.items() for x in ("--set", f"{k}={v}")]


def sequential(inputs: list[Path], out: Path, over: dict[str, str]) -> dict[str, Any]:
    out.mkdir()
    load0 = load_average()[0]
    t0 = time.monotonic()
    run_s = 0.0  # the runtime's own time (Runtime.run), without process start and set-up
    for p in inputs:
        out_json = _cli("replay", str(p), "-o", str(out / p.name), "--quiet", "--json",
                        *_sets(over))  # fmt: skip
        run_s += float(json.loads(out_json)["wall_s"])
    wall = time.monotonic() - t0
    return {"wall_s": wall, "run_s": run_s, "load_before": load0,
            "load_after": load_average()[0]}  # fmt: skip


def batch(
    inputs: list[Path], out: Path, over: dict[str, Any], workers: int, range_frames: int
) -> dict[str, Any]:
    marks: list[tuple[float, int]] = []

    def progress(rd: int, rn: int, fd: int, fn: int) -> None:
        marks.append((time.monotonic(), fd))

    load0 = load_average()[0]
    t0 = time.monotonic()
    rows = run_batch(
        inputs, out, over, lambda plans: RayExecutor(workers, 1),
        min_frames=range_frames, progress=progress,
    )  # fmt: skip
    wall = time.monotonic() - t0
    frames = sum(int(r["frames"]) for r in rows)
    # steady: from the first completed range to the last one
    (ta, fa), (tb, fb) = marks[1], marks[-1]
    manifest = json.loads((out / "manifest.json").read_text())
    rss: dict[int, float] = {}
    for e in manifest["ranges"].values():
        rss[e["pid"]] = max(rss.get(e["pid"], 0.0), float(e["peak_rss_mb"] or 0.0))
    return {
        "workers": workers, "frames": frames, "wall_s": wall, "fps": frames / wall,
        "steady_fps": (fb - fa) / (tb - ta) if tb > ta else None,
        "ranges": len(manifest["ranges"]), "worker_peak_rss_mb": sorted(rss.values()),
        "load_before": load0, "load_after": load_average()[0],
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--recordings", type=int, default=4)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--max-disp", type=int, default=64)
    ap.add_argument("--range-frames", type=int, default=4)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    size = {"camera.width": str(args.width), "camera.height": str(args.height),
            "stereo.max_disp": str(args.max_disp), "stereo.threads": "1"}  # fmt: skip
    over = {**NEW, **dict(s.split("=", 1) for s in args.set), "stereo.threads": "1"}
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        root = Path(tmp)
        (root / "in").mkdir()
        inputs = []
        for i in range(args.recordings):
            p = root / "in" / f"dive{i}.mcap"
            seed = {"camera.sim.seed": str(20 + i)}
            _cli("run", "--frames", str(args.frames), "-o", str(p), "--quiet",
                 *_sets({**MAKE, **size, **seed}))  # fmt: skip
            inputs.append(p)
        from edge.core.overrides import parse_overrides

        typed = parse_overrides([f"{k}={v}" for k, v in over.items()])
        seq = sequential(inputs, root / "seq", over)
        seq["frames"] = args.recordings * args.frames
        seq["fps"] = seq["frames"] / seq["wall_s"]
        seq["run_fps"] = seq["frames"] / seq["run_s"]
        one = batch(inputs, root / "w1", typed, 1, args.range_frames)
        two = batch(inputs, root / "w2", typed, 2, args.range_frames)
        shutil.rmtree(root / "in")
    doc = {"machine": machine(), "args": vars(args) | {"json": str(args.json)},
           "overrides": over, "sequential": seq, "workers_1": one, "workers_2": two,
           "speedup_2_over_1": two["fps"] / one["fps"],
           "steady_speedup_2_over_1": (two["steady_fps"] or 0) / (one["steady_fps"] or 1),
           "overhead_1_worker_vs_sequential": one["wall_s"] / seq["wall_s"] - 1.0,
           # steady batch rate against the replays' own run time: the per-range cost
           "steady_overhead_1_worker_vs_run": seq["run_fps"] / (one["steady_fps"] or 1) - 1.0,
           }  # fmt: skip
    rows = [
        ["sequential replay", "1 process per file", f"{seq['wall_s']:.1f}", f"{seq['fps']:.3f}",
         f"{seq['run_fps']:.3f} (run only)", "-",
         f"{seq['load_before']:.1f} / {seq['load_after']:.1f}"],
        *[[f"batch, {r['workers']} worker{'s' if r['workers'] > 1 else ''}",
           f"{r['ranges']} ranges", f"{r['wall_s']:.1f}", f"{r['fps']:.3f}",
           f"{r['steady_fps']:.3f}" if r["steady_fps"] else "-",
           ", ".join(f"{v:.0f}" for v in r["worker_peak_rss_mb"]),
           f"{r['load_before']:.1f} / {r['load_after']:.1f}"] for r in (one, two)],
    ]  # fmt: skip
    print(md_table(["job", "", "wall s", "frames/s", "steady frames/s", "peak RSS per worker MB",
                    "load 1-min before / after"], rows))  # fmt: skip
    print(f"2 workers / 1: {doc['speedup_2_over_1']:.2f}x (steady "
          f"{doc['steady_speedup_2_over_1']:.2f}x); 1 worker vs sequential: "
          f"{100 * doc['overhead_1_worker_vs_sequential']:+.1f} % wall, steady "
          f"{100 * doc['steady_overhead_1_worker_vs_run']:+.1f} % per frame")  # fmt: skip
    print(f"wrote {write_json('fleet', doc, args.json)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
