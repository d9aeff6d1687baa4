"""RangeWorker: one range of a recording through the replay path, with a kept pipeline.

The worker builds the stereo pipeline once (edge.runtime.compose.build_pipeline: the ONNX
sessions, the matcher's workspace) and reuses it for every range with the same ``[stereo]``
and frame size; a range is a replay of its frames (edge.runtime.replay: the recording's
config made offline, then the job's ``--set``), so a range's output equals the same frames of
``auv-edge replay`` of the whole file, numbered from 0.

Output: ``parts_dir/<range>.tmp-<pid>-<random>/part.mcap`` (rotations beside it), renamed to
``parts_dir/<range>/`` once the recorder closed it with every frame in it. A worker killed
mid-range leaves only a ``.tmp-`` folder (the job removes those); a retry writes its own.
When the final folder is already there (an earlier attempt finished but its answer was
lost), the new copy is dropped: the range is in the output once.
"""

from __future__ import annotations

import os
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edge.core.errors import FleetError
from edge.fleet.plan import Range
from firmware_interface.common.files import fsync_dir


@dataclass(frozen=True, slots=True)
class RangeTask:
    range: Range
    overrides: dict[str, Any]
    parts_dir: str  # this recording's parts folder
    # SGM strips of the machine whose replay the output must equal (the driver's Numba
    # thread count): the disparity depends on the strips, not on the worker's threads
    strips: int | None = None


@dataclass(slots=True)
class RangeResult:
    key: str
    frames: int
    counts: dict[str, int]
    valid_ratio: list[float] = field(default_factory=list)
    target_range_m: list[float] = field(default_factory=list)
    output: str = ""  # the part's folder, relative to parts_dir's parent's parent (OUTDIR)
    wall_s: float = 0.0
    peak_rss_mb: float | None = None
    pid: int = 0
    built: bool = False  # this range built the worker's pipeline


class RangeWorker:
    """Processes :class:`RangeTask` s one at a time; holds one pipeline between them."""

    def __init__(self) -> None:
        self._pipeline: Any = None
        self._key: Any = None

    def pid(self) -> int:
        """The worker's process id (the tests SIGKILL it)."""
        return os.getpid()

    def numba_threads(self) -> int:
        """The Numba kernels' thread count in this process."""
        import numba

        return int(numba.get_num_threads())

    def _pipeline_for(
        self, cfg: Any, shape: tuple[int, int], strips: int | None
    ) -> tuple[Any, bool]:
        from edge.runtime.compose import build_pipeline

        key = (cfg.stereo, tuple(shape), strips, cfg.measure.live)
        if self._key != key:
            self._pipeline = None  # free the old buffers before the new ones are taken
            # a recording's own strips (stereo.strips, recorded since it exists) win: the
            # driver's count stands in only for older recordings, as a replay there does;
            # a measured recording (measure.live) searches as it did (the grown mask)
            self._pipeline = build_pipeline(
                cfg.stereo, shape, cfg.stereo.strips or strips, measured=cfg.measure.live
            )
            self._key = key
            return self._pipeline, True
        return self._pipeline, False

    def process(self, task: RangeTask) -> RangeResult:
        from edge.camera.mcap_source import McapSource
        from edge.runtime.compose import open_run
        from edge.runtime.health import rss_mb
        from edge.runtime.replay import DisparityCheck, replay_config

        t0 = time.monotonic()
        rng = task.range
        parts = Path(task.parts_dir)
        parts.mkdir(parents=True, exist_ok=True)
        final = parts / f"{rng.index:05d}"
        tmp = parts / f"{rng.index:05d}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        files = [Path(p) for p in rng.files]
        src = McapSource(files, window=rng.window)
        try:
            cfg = replay_config(src, files[0], tmp / "part.mcap", task.overrides)
            pipeline, built = self._pipeline_for(cfg, src.size, task.strips)
            # the composition root of every run (edge.runtime.compose); a worker has no
            # live view; on failure it closes the sink and the source
            run = open_run(cfg, output=tmp / "part.mcap", source=src, pipeline=pipeline,
                           live=False)  # fmt: skip
        except BaseException:
            src.close()
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        check = DisparityCheck(src)
        run.runtime.on_frame.append(check)
        try:
            summary = run.run()
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        if summary.frames_recorded != rng.frames or summary.frames_processed != rng.frames:
            shutil.rmtree(tmp, ignore_errors=True)
            raise FleetError(
                rng.key,
                f"{summary.frames_recorded} frames recorded of {summary.frames_processed} "
                f"processed, {rng.frames} planned ({'; '.join(summary.faults) or 'no fault'})",
            )
        try:
            os.rename(tmp, final)  # a folder: fails when an earlier attempt got there first
        except OSError:
            if not final.is_dir():
                raise
            shutil.rmtree(tmp, ignore_errors=True)
        fsync_dir(parts)
        return RangeResult(
            key=rng.key,
            frames=summary.frames_recorded,
            counts=dict(check.counts),
            valid_ratio=check.valid_ratio,
            target_range_m=check.target_range_m,
            output=str(final.relative_to(parts.parent.parent)),
            wall_s=time.monotonic() - t0,
            peak_rss_mb=rss_mb()[1],
            pid=os.getpid(),
            built=built,
        )


__all__ = ["RangeResult", "RangeTask", "RangeWorker"]
