"""The replay path shared by ``auv-edge replay`` and fleet workers (edge.fleet).

``replay_config(src, path, output, user)`` is the config a replay runs with: the recording's
``/run/config`` (a key added since it was made at its value from before,
``edge.core.config.from_recorded``) made offline (:data:`OFFLINE`), then the user's
``--set``, then the source's frame size. ``DisparityCheck`` is the runtime's ``on_frame``
listener that counts the frames whose new disparity equals the recorded one bit for bit,
and keeps each frame's figures (valid ratio, target range in m) for summaries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge.core.config import Config, from_recorded, with_overrides
from edge.core.errors import ConfigError, FormatError

# what a replay sets before the user's --set: no vehicle link, no serial line, no image
# index of the vehicle's (a replay's photos are not the vehicle's), recording on
OFFLINE: dict[str, Any] = {
    "mavlink.url": "",
    "mavlink.index_file": "",
    "projector.port": "",
    "recorder.enabled": True,
}


def replay_config(src: Any, path: Path, output: Path, user: dict[str, Any]) -> Config:
    """The recorded config made offline (:data:`OFFLINE`), then the user's ``--set``, then
    the source (an McapSource): the recording's frames at their size. ConfigError when the
    recording needs a file this machine does not have; FormatError without /run/config."""
    recorded = src.recording.config
    if recorded is None:
        raise FormatError(str(path), "no /run/config in the recording: cannot replay it")
    # health's disk figures are the output's disk, not the vehicle's recordings folder
    over = {**OFFLINE, "recorder.directory": str(output.parent), **user}
    over["camera.source"] = "mcap"
    over["camera.path"] = str(path)
    over["camera.width"], over["camera.height"] = src.size[1], src.size[0]
    cfg = with_overrides(from_recorded(recorded), over)
    cal = cfg.calibration.file
    if cal and not Path(cal).is_file():
        # the recording holds the raw frames and only each band's rectified pinhole: the
        # rectification maps (distortion, rotation) come from the calibration set itself
        how = "the recording's /run/config" if "calibration.file" not in user else "--set"
        raise ConfigError(
            "calibration.file",
            f"{cal!r} (from {how}) is not on this machine, and the raw frames need it to be "
            "rectified as they were: pass --set calibration.file=PATH (the same calibration set)",
        )
    return cfg


@dataclass
class DisparityCheck:
    """``on_frame`` listener (compute thread): compares each slot's disparity with the
    source's recorded one (``src.recorded_disparity(seq)``), bit for bit."""

    src: Any
    counts: dict[str, int] = field(
        default_factory=lambda: {"identical": 0, "different": 0, "no_recorded": 0}
    )
    valid_ratio: list[float] = field(default_factory=list)  # per frame, in order
    target_range_m: list[float] = field(default_factory=list)  # frames with a target only

    def __call__(self, slot: Any) -> None:
        ref = self.src.recorded_disparity(slot.info.index)
        if ref is None:
            self.counts["no_recorded"] += 1
        elif ref.shape == slot.disparity.shape and np.array_equal(
            ref.view(np.uint32), slot.disparity.view(np.uint32)
        ):
            self.counts["identical"] += 1
        else:
            self.counts["different"] += 1
        stats = slot.stats or {}
        if stats.get("valid_ratio") is not None:
            self.valid_ratio.append(float(stats["valid_ratio"]))
        if stats.get("target_range_m") is not None:
            self.target_range_m.append(float(stats["target_range_m"]))


__all__ = ["OFFLINE", "DisparityCheck", "replay_config"]
