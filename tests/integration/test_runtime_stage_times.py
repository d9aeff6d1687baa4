"""The runtime reports every field of the pipeline's StageTimes (issue 26 item 3): a stage
time the pipeline adds (as a pyramid level's were) reaches the latency stats, the frame's stats and
the run summary that bench/runtime.py prints, with no edit to the runtime."""

from __future__ import annotations

import threading
from dataclasses import dataclass, fields
from typing import Any

from edge.core.config import Config, with_overrides
from edge.pipeline import StageTimes
from edge.runtime.compose import build_pipeline, build_runtime

SMALL = {
    "camera.width": 160, "camera.height": 120, "stereo.max_disp": 48,
    "camera.sim.realtime": False, "stereo.cost": "census", "stereo.segment": False,
    "recorder.enabled": False,
}  # fmt: skip


@dataclass
class _LevelTimes(StageTimes):
    """StageTimes with a part the runtime has never heard of (as a coarse level's were)."""

    new_stage: float = 0.25


def test_a_stage_time_the_pipeline_adds_reaches_the_runtimes_stats() -> None:
    cfg = with_overrides(Config(), SMALL)
    pipe = build_pipeline(cfg.stereo, (cfg.camera.height, cfg.camera.width))
    pipe.timings = _LevelTimes()
    rt = build_runtime(cfg, frames=3, pipeline=pipe)
    stats: list[dict[str, Any]] = []
    rt.on_frame.append(lambda slot: stats.append(dict(slot.stats["timings_ms"])))
    s = rt.run(threading.Event())
    assert s.frames_processed == 3
    names = [f.name for f in fields(_LevelTimes)]
    assert "new_stage" in names
    for k in ("rectify", *names, "points", "total"):
        assert k in s.latency_ms, f"{k} missing from the run's latencies {s.latency_ms}"
    assert s.latency_ms["new_stage"] == 250.0  # the pipeline's own figure, in ms
    assert s.latency_ms["match"] > 0  # the pipeline's real stages still timed
    assert [t["new_stage"] for t in stats] == [250.0] * 3
