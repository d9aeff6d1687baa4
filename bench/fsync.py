"""What ``[recorder] fsync = "chunk"`` costs per chunk: the Recorder writing realistic frames
with fsync on and off, interleaved, on a folder of this machine's disk and on a tmpfs.

A frame is what the runtime records at 640x480: grey left and right images (raw), the float32
disparity and a point cloud of 38,400 points (stride 2, ~half valid) with colours, 2.4 MB
of arrays. Every write is ``durable=True``, so each one ends exactly one chunk
(the runtime's chunks end every ``chunk_flush_s`` or ``chunk_mb``; a photo ends one at once).
Rounds alternate fsync on / off so that disk caches and load drift hit both alike; the figure
is the median time of one ``write_frame`` (encode + zstd + write + fsync or not).

    .venv/bin/python -m bench.fsync --frames 40 --rounds 5 [--dir DIR] [--tmpfs]

``--tmpfs`` mounts a 512 MiB tmpfs for the second location (needs root; skipped otherwise).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench._common import machine, md_table, write_json
from edge.core.config import RecorderConfig
from edge.log.recorder import Recorder
from edge.log.records import CalibrationRecord, FrameRecord, TransformRecord

H, W = 480, 640


def frames(n: int) -> list[FrameRecord]:
    """``n`` distinct frames: textured images (compress like camera images, not like noise)."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W]
    base = (128 + 60 * np.sin(xx / 17.0) * np.cos(yy / 23.0)).astype(np.float32)
    k = np.array([[500.0, 0, W / 2], [0, 500.0, H / 2], [0, 0, 1]])
    cal = CalibrationRecord(K=k, width=W, height=H, baseline_m=0.1)
    tf = (TransformRecord("stereo_left", "stereo_right", (0.1, 0.0, 0.0)),)
    out = []
    for i in range(n):
        noise = rng.normal(0, 8, (H, W)).astype(np.float32)
        left = np.clip(base + noise, 0, 255).astype(np.uint8)
        right = np.roll(left, -20, axis=1)
        disp = np.full((H, W), 20.0, np.float32) + rng.normal(0, 0.3, (H, W)).astype(np.float32)
        disp[rng.random((H, W)) < 0.3] = np.nan
        pts = rng.normal(0, 1, (H * W // 8, 3)).astype(np.float32)
        cols = rng.integers(0, 256, (len(pts), 3), dtype=np.uint8)
        out.append(FrameRecord(i, 10**9 * (i + 1), left, right, disp, pts, cols, cal, tf))
    return out


def one_round(fr: list[FrameRecord], directory: Path, fsync: str) -> list[float]:
    """Per-frame seconds of ``write_frame(durable=True)`` into a new file in ``directory``."""
    cfg = RecorderConfig(min_free_mb=0, fsync=fsync)
    rec = Recorder(cfg, directory, f"bench-{fsync}-{time.monotonic_ns()}")
    times = []
    try:
        for f in fr:
            t0 = time.perf_counter()
            ok = rec.write_frame(f, durable=True)
            times.append(time.perf_counter() - t0)
            if not ok:
                raise RuntimeError(f"recording stopped: {rec.reason}")
    finally:
        rec.close()
        for p in rec.files:
            p.unlink()
    return times


def measure(fr: list[FrameRecord], directory: Path, rounds: int) -> dict[str, Any]:
    t: dict[str, list[float]] = {"chunk": [], "off": []}
    one_round(fr[:3], directory, "chunk")  # warm up: imports, zstd context, page cache
    for r in range(rounds):
        order = ("chunk", "off") if r % 2 == 0 else ("off", "chunk")
        for mode in order:
            t[mode] += one_round(fr, directory, mode)
    med = {m: statistics.median(v) * 1e3 for m, v in t.items()}
    p90 = {m: float(np.percentile(v, 90)) * 1e3 for m, v in t.items()}
    return {"median_ms": med, "p90_ms": p90, "writes": {m: len(v) for m, v in t.items()}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames (= chunks) per round")
    ap.add_argument("--rounds", type=int, default=5, help="rounds per mode, interleaved")
    ap.add_argument("--dir", type=Path, default=None, help="disk folder (default: a temp dir)")
    ap.add_argument("--tmpfs", action="store_true", help="also measure a tmpfs (needs root)")
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/fsync.json")
    args = ap.parse_args()
    fr = frames(args.frames)
    size = sum(
        f.left.nbytes + f.right.nbytes + f.disparity.nbytes + f.points.nbytes + f.colours.nbytes
        for f in fr[:1]
        if f.disparity is not None and f.points is not None and f.colours is not None
    )
    places: list[tuple[str, Path, bool]] = []
    disk = args.dir or Path(tempfile.mkdtemp(prefix="auv-edge-fsync-", dir=os.getcwd()))
    places.append(("disk", disk, args.dir is None))
    mnt: Path | None = None
    if args.tmpfs:
        mnt = Path(tempfile.mkdtemp(prefix="auv-edge-fsync-tmpfs-"))
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512m", "tmpfs", str(mnt)],
                             capture_output=True, text=True, check=False)  # fmt: skip
        if res.returncode == 0:
            places.append(("tmpfs", mnt, False))
        else:
            print(f"tmpfs skipped: {res.stderr.strip()}")
            mnt.rmdir()
            mnt = None
    results: dict[str, Any] = {}
    try:
        for name, where, _ in places:
            results[name] = measure(fr, where, args.rounds)
            fs = subprocess.run(["df", "--output=fstype,source", str(where)], capture_output=True,
                                text=True, check=False).stdout.split()[-2:]  # fmt: skip
            results[name]["fs"] = " ".join(fs)
    finally:
        for _, where, remove in places:
            if remove:
                shutil.rmtree(where, ignore_errors=True)
        if mnt is not None:
            subprocess.run(["umount", str(mnt)], check=False)
            mnt.rmdir()
    rows = []
    for name, r in results.items():
        on, off = r["median_ms"]["chunk"], r["median_ms"]["off"]
        rows.append([f"{name} ({r['fs']})", f"{off:.1f}", f"{on:.1f}", f"{on - off:+.1f}",
                     f"{r['p90_ms']['off']:.1f}", f"{r['p90_ms']['chunk']:.1f}",
                     str(r["writes"]["chunk"])])  # fmt: skip
    print(f"frame: {size / 1e6:.2f} MB of arrays, one chunk per write")
    print(md_table(["where", "off ms", "chunk ms", "fsync cost ms", "off p90", "chunk p90",
                    "writes each"], rows))  # fmt: skip
    doc = {"machine": machine(), "frame_bytes": size, "results": results}
    path = write_json("fsync", doc, args.json)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
