"""The runtime's frame sink: its slots and health into the MCAP Recorder (edge.log)."""

from __future__ import annotations

import glob
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from edge.camera import PinholeRig
from edge.core.config import Config, RecorderConfig
from edge.core.errors import ConfigError
from edge.log.recorder import Recorder, file_name
from edge.log.records import CalibrationRecord, FrameRecord, TransformRecord
from edge.log.tf import base_link_to_stereo_left, odom_to_base_link, stereo_left_to_right
from edge.runtime.pool import FrameSlot


def _utc_stem() -> str:
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


def _taken(directory: Path, stem: str) -> Path | None:
    """The first file of a run named ``stem`` that already exists in ``directory``."""
    first = directory / file_name(stem, 0)
    if first.exists():
        return first
    rotations = directory.glob(f"{glob.escape(stem)}-[0-9][0-9][0-9][0-9]*.mcap")
    return next(iter(sorted(rotations)), None)


def recording_target(section: RecorderConfig, output: Path | None) -> tuple[Path, str]:
    """Where ``-o`` puts a recording: (directory, stem) for :class:`Recorder`.

    ``-o FILE.mcap``: exactly that file (rotations ``FILE-0001.mcap``, ...); ConfigError if
    it, or a rotation of it, exists (a recording is never overwritten). ``-o DIR`` (an
    existing folder) or None (the ``[recorder] directory``): ``<UTC time>.mcap`` there, e.g.
    ``recordings/20261213T081500Z.mcap``; a second run started within the same second gets
    ``20261213T081500Z_2.mcap``.
    """
    if output is not None and not output.is_dir():
        if output.suffix != ".mcap":
            raise ConfigError("-o", f"a recording is an .mcap file; got {str(output)!r}")
        directory, stem = output.parent, output.stem
        taken = _taken(directory, stem)
        if taken is not None:
            raise ConfigError(
                "-o", f"{taken} exists; recordings are never overwritten (choose another name)"
            )
        return directory, stem
    directory = Path(section.directory) if output is None else output
    base = stem = _utc_stem()
    n = 1
    while _taken(directory, stem) is not None:
        n += 1
        stem = f"{base}_{n}"
    return directory, stem


class McapSink:
    """FrameSink over :class:`edge.log.recorder.Recorder` (called from the record thread).

    Every frame carries /tf ``base_link -> stereo_left`` (the camera mount, ``[camera]
    mount_xyz_m`` / ``mount_rpy_deg``), ``stereo_left -> stereo_right`` (the baseline) and,
    with a vehicle pose, ``odom -> base_link``; frame conventions in :mod:`edge.log.tf`.
    ``measured`` (``measure.live``): every frame carries /stereo/measurement too.
    """

    def __init__(
        self,
        recorder: Recorder,
        *,
        mount_xyz_m: Sequence[float],
        mount_rpy_deg: Sequence[float],
        measured: bool = False,
    ) -> None:
        self.recorder, self.measured = recorder, measured
        self._cal: tuple[PinholeRig, CalibrationRecord] | None = None
        self._mount = base_link_to_stereo_left(mount_xyz_m, mount_rpy_deg)
        self._tf: tuple[TransformRecord, ...] = (self._mount, stereo_left_to_right(0.0))

    def _calibration(self, cal: PinholeRig) -> CalibrationRecord:
        if self._cal is None or self._cal[0] != cal:
            h, w = cal.size
            rec = CalibrationRecord(K=cal.K, width=w, height=h, baseline_m=cal.baseline_m)
            self._cal = (cal, rec)
            self._tf = (self._mount, stereo_left_to_right(cal.baseline_m))
        return self._cal[1]

    def write_frame(
        self,
        slot: FrameSlot,
        calibration: PinholeRig | None,
        pose: Any = None,
        *,
        durable: bool = False,
    ) -> bool:
        """True only if the frame is in the file (:meth:`Recorder.write_frame`); ``durable``
        (photos) ends the chunk first. ``calibration`` None: an uncalibrated rig (no
        calibration topic, no baseline in /tf). ``pose``: the vehicle pose nearest in time
        (firmware_interface.mavlink ``Pose``), for /tf odom -> base_link."""
        assert slot.info is not None
        n = slot.n_points
        if calibration is not None:
            rig: CalibrationRecord | None = self._calibration(calibration)
            tf = self._tf
        else:
            rig, tf = None, (self._mount,)
        if pose is not None:
            q = pose.quaternion()
            if all(math.isfinite(v) for v in q):
                depth = pose.depth_m if math.isfinite(pose.depth_m) else 0.0
                tf = (*tf, odom_to_base_link(q, depth))
        return self.recorder.write_frame(
            FrameRecord(
                seq=slot.seq,
                stamp_ns=slot.info.stamp_ns,
                left=slot.colour if slot.info.colour else slot.left,
                right=slot.right,
                disparity=slot.disparity,
                points=slot.xyz[:n],
                colours=slot.rgb[:n],
                calibration=rig,
                tf=tf,
                restored=slot.restored if slot.has_restored else None,
                hint=None if slot.hint is None else slot.hint.as_json(),
                measurement=self._scene(slot),
            ),
            durable=durable,
        )

    def _scene(self, slot: FrameSlot) -> bytes | None:
        """measure.live: the frame's /stereo/measurement (a SceneUpdate, one entity per
        target, ids 1.. in the frame's order; an empty update for a frame without one, so the
        3-D panel clears), else None (the topic is not recorded)."""
        if not self.measured:
            return None
        assert slot.info is not None
        return measurement_bytes(slot, slot.info.stamp_ns)

    def write_json(self, topic: str, stamp_ns: int, obj: dict[str, Any]) -> None:
        self.recorder.write_json(topic, stamp_ns, obj)

    def poll(self) -> None:
        self.recorder.poll()

    def status(self) -> dict[str, Any]:
        r = self.recorder
        st = r.stats
        return {
            "state": r.state,
            "reason": r.reason,
            "file": str(r.current_path) if r.current_path else None,
            "files": [str(p) for p in r.files],
            "messages": st.messages,
            "bytes": st.bytes,
            "dropped": st.dropped,
            "frames": st.frames,
            "frames_lost": st.frames_lost,
        }

    def close(self) -> None:
        self.recorder.close()

    def remove_if_empty(self) -> list[Path]:
        """Close; no frame recorded: remove the files (:meth:`Recorder.remove_if_empty`)."""
        return self.recorder.remove_if_empty()


def open_sink(cfg: Config, output: Path | None, **seams: Any) -> McapSink:
    """The runtime's sink from the config: ``[recorder]`` and the ``[camera]`` mount, files
    where :func:`recording_target` says. ``seams``: passed to :class:`Recorder` (tests)."""
    directory, stem = recording_target(cfg.recorder, output)
    return McapSink(
        Recorder(cfg.recorder, directory, stem, **seams),
        mount_xyz_m=cfg.camera.mount_xyz_m,
        mount_rpy_deg=cfg.camera.mount_rpy_deg,
        measured=cfg.measure.live,
    )


def measurement_bytes(slot: FrameSlot, stamp_ns: int) -> bytes:
    """A measured frame's /stereo/measurement, encoded (a SceneUpdate, one entity per target,
    ids 1.. in the frame's order; an empty update for a frame without one): the recording's
    and the live view's."""
    from edge.measure.scene import measurement_scene

    return measurement_scene(stamp_ns, enumerate(slot.measurements, start=1)).SerializeToString()


__all__ = ["McapSink", "measurement_bytes", "open_sink", "recording_target"]
