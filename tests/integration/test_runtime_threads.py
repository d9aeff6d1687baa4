"""The runtime's threads share nothing unguarded: health read at a high rate against a
running pipeline (capture, compute and record threads writing what health reads)."""

from __future__ import annotations

import sys
import threading
from pathlib import Path
from typing import Any

from edge.core.config import Config, with_overrides
from edge.runtime.compose import build_runtime
from edge.runtime.sink import open_sink


def _cfg(tmp_path: Path, **extra: Any) -> Config:
    over = {
        "stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 16,
        "stereo.median": 0, "camera.width": 64, "camera.height": 64,
        "camera.sim.realtime": False, "camera.sim.bubbles": False,
        "projector.port": "", "recorder.directory": str(tmp_path),
        "runtime.health_period_s": 0.1,
    }  # fmt: skip
    over.update(extra)
    return with_overrides(Config(), over)


def test_health_read_hard_against_a_running_pipeline(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path)
    sink = open_sink(cfg, tmp_path / "s.mcap")
    rt = build_runtime(cfg, sink=sink, frames=400)
    errors: list[BaseException] = []
    done = threading.Event()
    reads = 0

    def hammer() -> None:
        nonlocal reads
        while not done.is_set():
            try:
                h = rt.health_snapshot()
                assert isinstance(h["faults"], dict)
                rt.fault("stress", f"n{reads % 3}")  # faults from another thread too
                rt.fault("stress", None)
                reads += 1
            except BaseException as exc:
                errors.append(exc)
                return

    threads = [threading.Thread(target=hammer, daemon=True) for _ in range(2)]
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as the interpreter can: races show
    for t in threads:
        t.start()
    try:
        summary = rt.run()
    finally:
        done.set()
        for t in threads:
            t.join(timeout=10)
        sys.setswitchinterval(old)
    assert errors == [], errors[:1]
    assert summary.frames_processed == 400
    assert summary.frames_recorded == 400
    assert reads > 1000, reads  # the stress really ran alongside
