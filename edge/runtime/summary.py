"""The summary of one run (``auv-edge run``'s last lines, ``--json``'s object)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from edge.runtime.health import rss_mb


@dataclass
class RunSummary:
    frames_captured: int = 0
    frames_processed: int = 0
    frames_recorded: int = 0
    dropped_capture: int = 0
    dropped_record: int = 0
    frames_skipped: int = 0  # frames the source could not deliver (FrameError), each a fault
    wall_s: float = 0.0
    fps: float = 0.0
    latency_ms: dict[str, float] = field(default_factory=dict)  # median per stage and total
    peak_rss_mb: float | None = None
    files: list[str] = field(default_factory=list)
    faults: list[str] = field(default_factory=list)
    recorder: dict[str, Any] = field(default_factory=dict)
    recording: list[str] = field(default_factory=list)  # on/off changes, when and why

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def finish(
        self,
        wall_s: float,
        dropped_capture: int,
        dropped_record: int,
        latency_ms: dict[str, float],
        recording: list[str],
        recorder: dict[str, Any] | None,
    ) -> None:
        """The end of the run's figures (the supervisor's, once every loop ended); the peak
        RSS is read now. ``recorder``: the sink's status (None: nothing recorded)."""
        self.wall_s = wall_s
        self.dropped_capture = dropped_capture
        self.dropped_record = dropped_record
        self.fps = self.frames_processed / wall_s if wall_s > 0 else 0.0
        self.latency_ms = latency_ms
        self.peak_rss_mb = rss_mb()[1]
        self.recording = recording
        if recorder is not None:
            self.recorder = recorder
            self.files = list(recorder.get("files", []))


__all__ = ["RunSummary"]
