"""Measure the Recorder on 640x480 frames (not a test; run by hand).

    .venv/bin/python tests/unit/log/log_measure.py [N_FRAMES]

Frames: a smooth synthetic scene with sensor noise (grey), a disparity with 20 % NaN, and
~150k points (half the pixels) with colours. Prints bytes per frame and write time per frame
for raw and png images, and the cost of fsync per chunk.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from edge.core.config import RecorderConfig
from edge.log.recorder import Recorder
from edge.log.records import CalibrationRecord, FrameRecord

H, W = 480, 640


def frames(n: int, points: bool) -> list[FrameRecord]:
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W]
    cal = CalibrationRecord(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), W, H, 0.1)
    out = []
    for i in range(n):
        base = 128 + 60 * np.sin((xx + 7 * i) / 23.0) * np.cos(yy / 31.0)
        left = np.clip(base + rng.normal(0, 4, (H, W)), 0, 255).astype(np.uint8)
        right = np.roll(left, -12, axis=1)
        disp = (12 + 3 * np.sin(xx / 50.0) + rng.normal(0, 0.2, (H, W))).astype(np.float32)
        disp[rng.random((H, W)) < 0.2] = np.nan
        pts = cols = None
        if points:
            m = 150_000
            pts = rng.normal(0, 1, (m, 3)).astype(np.float32)
            cols = rng.integers(0, 256, (m, 3), dtype=np.uint8)
        out.append(FrameRecord(i, i * 10**8, left, right, disp, pts, cols, cal))
    return out


def run(fr: list[FrameRecord], directory: Path, **kw: object) -> tuple[float, float, int, int]:
    cfg = RecorderConfig(min_free_mb=0, chunk_mb=4.0, fsync="off", **kw)
    rec = Recorder(cfg, directory, "auv-edge")
    times = []
    for f in fr:
        t0 = time.perf_counter()
        rec.write_frame(f)
        times.append(time.perf_counter() - t0)
    rec.close()
    size = sum(p.stat().st_size for p in rec.files)
    return statistics.mean(times) * 1e3, max(times) * 1e3, size // len(fr), rec.stats.chunks


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    for points in (False, True):
        fr = frames(n, points)
        label = "images+disparity+150k points" if points else "images+disparity"
        for kw in ({"image_encoding": "raw"}, {"image_encoding": "png"},
                   {"image_encoding": "raw", "fsync": True}):  # fmt: skip
            with tempfile.TemporaryDirectory(dir=Path.home()) as d:
                mean, worst, per, chunks = run(fr, Path(d), **kw)
            print(f"{label:28s} {kw!s:40s} {per / 1e6:6.3f} MB/frame  write mean {mean:6.1f} ms"
                  f"  max {worst:6.1f} ms  {chunks} chunks")  # fmt: skip


if __name__ == "__main__":
    main()
