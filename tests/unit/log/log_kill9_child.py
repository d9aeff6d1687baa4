"""Child process of test_log_kill9: records frames until it is killed.

    python log_kill9_child.py DIR [FPS]

Stamps are wall-clock ns (time.time_ns) so the parent can compare them with the kill time.
Prints "ready" once the first frame is written.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from edge.core.config import RecorderConfig
from edge.log import schemas
from edge.log.recorder import Recorder
from edge.log.records import CalibrationRecord, FrameRecord


def main() -> None:
    directory = Path(sys.argv[1])
    period_s = 1.0 / float(sys.argv[2]) if len(sys.argv) > 2 else 0.05
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    disp = rng.random((48, 64), dtype=np.float32)
    pts = rng.normal(size=(100, 3)).astype(np.float32)
    cal = CalibrationRecord(np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]]), 64, 48, 0.1)
    rec = Recorder(RecorderConfig(min_free_mb=0, chunk_flush_s=1.0, fsync="off"), directory, "k")
    rec.write_json(schemas.RUN_CONFIG, time.time_ns(), {"child": True})
    seq = 0
    while True:
        now = time.time_ns()
        rec.write_frame(FrameRecord(seq, now, left, left, disp, pts, None, cal))
        rec.write_json(schemas.HEALTH, now, {"fps": 1 / period_s})
        if seq == 0:
            print("ready", flush=True)
        seq += 1
        time.sleep(period_s)


if __name__ == "__main__":
    main()
