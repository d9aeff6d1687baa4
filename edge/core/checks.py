"""What ``auv-edge config check`` warns about: a valid config that is wrong where it runs.

    warnings = check_config(cfg, vehicle=is_vehicle(cfg))   # -> list[ConfigWarning]
    print(warnings[0])  # camera.source: "sim" on a vehicle: ... set camera.source = "opencv"

:mod:`edge.core.config` rejects what cannot run (unknown keys, types, ranges); this module
flags what runs but would mislead: each warning names the dotted key and the fix, in one
line. A config is a vehicle's when it has a vehicle link (``mavlink.url``), or when the
caller says so (``auv-edge config check --vehicle``); on a vehicle the simulated rig, the
in-process projector emulator and a recorder that never fsyncs are warnings. Anywhere, a
live camera without a calibration is one: its ranges and points would be invented.
Warnings never raise; the CLI decides what they do to the exit status.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from edge.core.config import Config


@dataclass(frozen=True, slots=True)
class ConfigWarning:
    key: str  # dotted, as in the file: "projector.port"
    message: str  # what is wrong and the fix

    def __str__(self) -> str:
        return f"{self.key}: {self.message}"


def is_vehicle(cfg: Config) -> bool:
    """A config with a vehicle link is a vehicle's (the simulator needs none)."""
    return bool(cfg.mavlink.url)


def check_config(cfg: Config, *, vehicle: bool) -> list[ConfigWarning]:
    """Warnings for ``cfg``, in file order; empty when nothing is wrong for where it runs.
    Relative paths are taken from the current folder (the service's WorkingDirectory)."""
    out: list[ConfigWarning] = []
    cam, cal = cfg.camera, cfg.calibration.file
    if vehicle and cam.source == "sim":
        out.append(ConfigWarning(
            "camera.source",
            '"sim" on a vehicle: the frames are the simulated rig\'s, not the cameras\'; '
            'set camera.source = "opencv" and [camera.opencv] left/right',
        ))  # fmt: skip
    if cam.source == "opencv" and not cal:
        out.append(ConfigWarning(
            "calibration.file",
            'uncalibrated: a live camera without a calibration gets an invented focal length '
            'and baseline, so ranges and points would be made up; set calibration.file = '
            '"calib.toml" (from `auv-edge calibrate`)',
        ))  # fmt: skip
    if cal and not Path(cal).is_file():
        out.append(ConfigWarning(
            "calibration.file",
            f"{cal!r} does not exist here: the run would stop at start-up; put the "
            "calibration set there (`auv-edge calibrate`) or fix the path",
        ))  # fmt: skip
    if vehicle and cfg.recorder.fsync == "off":
        out.append(ConfigWarning(
            "recorder.fsync",
            '"off" on a vehicle: a power cut can lose every chunk the disk has not written '
            'yet; set recorder.fsync = "chunk"',
        ))  # fmt: skip
    if vehicle and cfg.projector.port == "emulator":
        out.append(ConfigWarning(
            "projector.port",
            '"emulator" on a vehicle: the pattern goes to an in-process emulator, not the '
            'projector; set projector.port = "/dev/serial/by-id/..." (or "" for none)',
        ))  # fmt: skip
    return out


__all__ = ["ConfigWarning", "check_config", "is_vehicle"]
