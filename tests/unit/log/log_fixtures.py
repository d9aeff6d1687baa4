"""Helpers for the edge.log tests: synthetic frames (arrays built here) and a small tmpfs.

The settable clock is the suite's one ``FakeClock`` (tests/fakeclock.py).

A uniquely named module (not ``conftest``) so tests import it without clashing with the
conftest.py files of other test folders.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from edge.log.records import CalibrationRecord, FrameRecord, TransformRecord

K = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])


FrameFactory = Callable[..., FrameRecord]


def synthetic_frame(
    seq: int, stamp_ns: int, h: int = 48, w: int = 64, colour: bool = False, n_points: int = 50
) -> FrameRecord:
    """A frame with random images, a disparity with NaN holes, points and colours."""
    rng = np.random.default_rng(seq)
    shape = (h, w, 3) if colour else (h, w)
    left = rng.integers(0, 256, shape, dtype=np.uint8)
    right = rng.integers(0, 256, shape, dtype=np.uint8)
    disp = (rng.random((h, w), dtype=np.float32) * 40).astype(np.float32)
    disp[rng.random((h, w)) < 0.2] = np.nan
    pts = rng.normal(size=(n_points, 3)).astype(np.float32)
    cols = rng.integers(0, 256, (n_points, 3), dtype=np.uint8)
    cal = CalibrationRecord(K=K, width=w, height=h, baseline_m=0.12)
    tf = (TransformRecord("base_link", "stereo_left", (0.1, 0.0, -0.2), (0.0, 0.0, 0.0, 1.0)),)
    return FrameRecord(seq, stamp_ns, left, right, disp, pts, cols, cal, tf)


@contextmanager
def small_tmpfs(where: Path, size_mb: int) -> Iterator[Path]:
    """A tmpfs of ``size_mb`` MiB mounted on ``where`` (unmounted after); skip if not allowed."""
    where.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(where)],
        capture_output=True, timeout=20, check=False,
    )  # fmt: skip
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], capture_output=True, timeout=20, check=False)
