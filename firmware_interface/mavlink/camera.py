"""MAVLink Camera Protocol v2 as a state machine, fed decoded commands.

``CameraProtocol.handle(msg, now_s) -> list[Outbound]`` answers one message;
``tick(now_s) -> list[Outbound]`` runs what is due (queued shots, interval shots, capture
status while capturing). No sockets, no pymavlink: the device (the recorder) sits behind
``CameraDevice`` and the vehicle pose behind a ``pose_at`` callable.

Contract, per command (anything else addressed to us gets ``UNSUPPORTED``):

- ``REQUEST_MESSAGE`` for CAMERA_INFORMATION, CAMERA_SETTINGS, STORAGE_INFORMATION,
  CAMERA_CAPTURE_STATUS, CAMERA_IMAGE_CAPTURED (param2 = image index; a recent one is re-sent,
  ``FAILED`` if it is no longer kept); the superseded ``REQUEST_CAMERA_*`` commands too.
- ``IMAGE_START_CAPTURE`` (param2 interval s, param3 count, param4 sequence): one shot when
  count is 1, else every interval until count shots (0: until stopped). The ACK goes out
  before the shot is taken (shots run in ``tick``).
- ``IMAGE_STOP_CAPTURE``; ``VIDEO_START_CAPTURE`` / ``VIDEO_STOP_CAPTURE`` switch continuous
  recording; ``SET_CAMERA_MODE`` is accepted (both modes capture both).
- A resend (same sender and command, and for a single shot the same sequence number, or
  otherwise the same parameters, within ``resend_window_s``) gets the first answer again
  and does nothing: ground stations resend commands whose ACK they missed.
- NaN parameters mean "not set".

Image indices only grow: the first is ``next_index`` (persisted by the caller, see
``next_index``), one per shot, failed shots included.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from firmware_interface.mavlink.messages import (
    CAMERA_CAP_FLAGS_CAN_CAPTURE_IMAGE_IN_VIDEO_MODE,
    CAMERA_CAP_FLAGS_CAN_CAPTURE_VIDEO_IN_IMAGE_MODE,
    CAMERA_CAP_FLAGS_CAPTURE_IMAGE,
    CAMERA_CAP_FLAGS_CAPTURE_VIDEO,
    CAMERA_MODE_IMAGE,
    CAMERA_MODE_VIDEO,
    CMD_IMAGE_START_CAPTURE,
    CMD_IMAGE_STOP_CAPTURE,
    CMD_REQUEST_CAMERA_CAPTURE_STATUS,
    CMD_REQUEST_CAMERA_INFORMATION,
    CMD_REQUEST_CAMERA_SETTINGS,
    CMD_REQUEST_MESSAGE,
    CMD_REQUEST_STORAGE_INFORMATION,
    CMD_SET_CAMERA_MODE,
    CMD_STORAGE_FORMAT,
    CMD_VIDEO_START_CAPTURE,
    CMD_VIDEO_STOP_CAPTURE,
    FILE_URL_MAX_CHARS,
    MSG_CAMERA_CAPTURE_STATUS,
    MSG_CAMERA_IMAGE_CAPTURED,
    MSG_CAMERA_INFORMATION,
    MSG_CAMERA_SETTINGS,
    MSG_STORAGE_INFORMATION,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    RESULT_FAILED,
    RESULT_UNSUPPORTED,
    STORAGE_STATUS_READY,
    CameraCaptureStatus,
    CameraImageCaptured,
    CameraInformation,
    CameraSettings,
    CommandAck,
    CommandLong,
    Inbound,
    Outbound,
    PhotoRecord,
    StorageInfo,
    StorageInformation,
)
from firmware_interface.mavlink.vehicle import Pose

STATE_CHANGING = frozenset(
    {
        CMD_IMAGE_START_CAPTURE,
        CMD_IMAGE_STOP_CAPTURE,
        CMD_VIDEO_START_CAPTURE,
        CMD_VIDEO_STOP_CAPTURE,
    }
)
CAMERA_COMMANDS = STATE_CHANGING | {
    CMD_REQUEST_MESSAGE,
    CMD_REQUEST_CAMERA_INFORMATION,
    CMD_REQUEST_CAMERA_SETTINGS,
    CMD_REQUEST_STORAGE_INFORMATION,
    CMD_REQUEST_CAMERA_CAPTURE_STATUS,
    CMD_SET_CAMERA_MODE,
}


class CaptureRefused(Exception):
    """Raised by a device to refuse a capture on purpose (DENIED, not FAILED): e.g. the
    capture policy forbids recording now."""


class CameraDevice(Protocol):
    """What the camera state machine drives (the runtime's recorder)."""

    def storage(self) -> StorageInfo: ...
    def start_video(self) -> None: ...
    def stop_video(self) -> None: ...
    def recording(self) -> bool: ...
    def take_photo(self) -> PhotoRecord | None: ...


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Identity and timing of the camera component.

    ``component_id`` defaults to 100 (MAV_COMP_ID_CAMERA). BlueOS's camera manager claims
    100-105 by default: on BlueOS pick another free id or move the camera manager.
    """

    component_id: int = 100
    vendor_name: str = "auv-edge"
    model_name: str = "stereo"
    firmware_version: int = 0
    focal_length_mm: float = math.nan
    sensor_size_h_mm: float = math.nan
    sensor_size_v_mm: float = math.nan
    resolution_h_px: int = 0
    resolution_v_px: int = 0
    cam_definition_uri: str = ""
    min_interval_s: float = 0.2
    resend_window_s: float = 3.0
    status_period_s: float = 1.0  # CAMERA_CAPTURE_STATUS while capturing; 0: on request only
    history: int = 64  # CAMERA_IMAGE_CAPTURED kept for re-sending

    def __post_init__(self) -> None:
        if not 1 <= self.component_id <= 255:
            raise ValueError(f"component_id must be 1..255, got {self.component_id}")
        if self.min_interval_s <= 0 or self.resend_window_s < 0 or self.history < 1:
            raise ValueError(f"bad camera timing: {self}")
        if self.status_period_s < 0:
            raise ValueError(f"status_period_s must be >= 0, got {self.status_period_s}")


@dataclass(slots=True)
class _Interval:
    interval_s: float
    remaining: int  # 0: until stopped
    next_due_s: float


@dataclass(slots=True)
class CameraCounters:
    commands: int = 0
    duplicates: int = 0
    unsupported: int = 0
    photos: int = 0
    photo_failures: int = 0
    device_errors: int = 0


class CameraProtocol:
    """The camera component's Camera Protocol v2 state (see the module docstring)."""

    def __init__(
        self,
        device: CameraDevice,
        *,
        config: CameraConfig | None = None,
        next_index: int = 0,
        pose_at: Callable[[int], Pose | None] = lambda _stamp_ns: None,
        boot_s: float = 0.0,
    ) -> None:
        if next_index < 0:
            raise ValueError(f"next_index must be >= 0, got {next_index}")
        self.config = config or CameraConfig()
        self.device = device
        self.next_index = next_index
        self.counters = CameraCounters()
        self.system_id: int | None = None  # our system; None: accept any target_system
        self._pose_at = pose_at
        self._boot_s = boot_s
        self._mode = CAMERA_MODE_IMAGE
        self._pending_shots = 0
        self._interval: _Interval | None = None
        self._video_since_s: float | None = None
        self._next_status_s = math.inf
        self._history: deque[CameraImageCaptured] = deque(maxlen=self.config.history)
        # sender -> (dedup key, time, result): the last state-changing command per sender
        self._last: dict[tuple[int, int], tuple[tuple[object, ...], float, int]] = {}

    # --- public ----------------------------------------------------------------------------
    def handle(self, msg: Inbound, now_s: float) -> list[Outbound]:
        """Answer one decoded message; non-commands and commands for others give []."""
        if not isinstance(msg, CommandLong) or not self.addressed(msg):
            return []
        self.counters.commands += 1
        out: list[Outbound] = []
        if msg.command in STATE_CHANGING:
            key = self._dedup_key(msg)
            sender = (msg.sysid, msg.compid)
            last = self._last.get(sender)
            if last and last[0] == key and now_s - last[1] <= self.config.resend_window_s:
                self.counters.duplicates += 1
                return [self._ack(msg, last[2])]
            result = self._state_change(msg, now_s)
            self._last[sender] = (key, now_s, result)
            out.append(self._ack(msg, result))
            return out
        if msg.command == CMD_REQUEST_MESSAGE:
            return self._request_message(msg, int(msg.param(1, -1)), msg.param(2, 0.0), now_s)
        legacy = {
            CMD_REQUEST_CAMERA_INFORMATION: MSG_CAMERA_INFORMATION,
            CMD_REQUEST_CAMERA_SETTINGS: MSG_CAMERA_SETTINGS,
            CMD_REQUEST_STORAGE_INFORMATION: MSG_STORAGE_INFORMATION,
            CMD_REQUEST_CAMERA_CAPTURE_STATUS: MSG_CAMERA_CAPTURE_STATUS,
        }
        if msg.command in legacy:
            # param1 (or param2 for storage) 0 means "stop sending": nothing to stop here
            index = msg.param(1, 0.0) if msg.command == CMD_REQUEST_STORAGE_INFORMATION else 0.0
            return self._request_message(msg, legacy[msg.command], index, now_s)
        if msg.command == CMD_SET_CAMERA_MODE:
            mode = msg.param(2, float(CAMERA_MODE_IMAGE))
            if mode not in (CAMERA_MODE_IMAGE, CAMERA_MODE_VIDEO):
                return [self._ack(msg, RESULT_DENIED)]
            self._mode = int(mode)
            return [self._ack(msg, RESULT_ACCEPTED)]
        if msg.command == CMD_STORAGE_FORMAT:
            return [self._ack(msg, RESULT_DENIED)]  # recordings are never wiped from the air
        self.counters.unsupported += 1
        return [self._ack(msg, RESULT_UNSUPPORTED)]

    def addressed(self, msg: CommandLong) -> bool:
        """Is ``msg`` for this camera? Its component id, or a broadcast of a camera command
        (a broadcast of anything else is for the autopilot: not ours to refuse)."""
        if self.system_id is not None and msg.target_system not in (0, self.system_id):
            return False
        if msg.target_component == self.config.component_id:
            return True
        return msg.target_component == 0 and msg.command in CAMERA_COMMANDS

    def tick(self, now_s: float) -> list[Outbound]:
        """Run due shots and periodic capture status."""
        out: list[Outbound] = []
        while self._pending_shots > 0:
            self._pending_shots -= 1
            out.append(self._shoot(now_s))
        iv = self._interval
        if iv is not None and now_s >= iv.next_due_s:
            out.append(self._shoot(now_s))
            if iv.remaining == 1:
                self._interval = None
            else:
                iv.remaining = max(0, iv.remaining - 1) if iv.remaining else 0
                # skip, do not burst, if we fell behind
                iv.next_due_s = max(iv.next_due_s + iv.interval_s, now_s)
        if self.config.status_period_s > 0 and self.capturing and now_s >= self._next_status_s:
            out.append(self.capture_status(now_s))
            self._next_status_s = now_s + self.config.status_period_s
        return out

    @property
    def capturing(self) -> bool:
        return self._interval is not None or self._video_since_s is not None

    @property
    def interval_active(self) -> bool:
        return self._interval is not None

    def stop_all(self) -> None:
        """Stop interval shots (video is the policy's business)."""
        self._interval = None

    def note_video(self, on: bool, now_s: float) -> None:
        """Tell the camera that recording was switched by someone else (the policy)."""
        if on and self._video_since_s is None:
            self._video_since_s = now_s
            self._next_status_s = now_s
        elif not on:
            self._video_since_s = None

    # --- messages --------------------------------------------------------------------------
    def information(self, now_s: float) -> CameraInformation:
        c = self.config
        return CameraInformation(
            time_boot_ms=self._boot_ms(now_s),
            vendor_name=c.vendor_name,
            model_name=c.model_name,
            firmware_version=c.firmware_version,
            focal_length_mm=c.focal_length_mm,
            sensor_size_h_mm=c.sensor_size_h_mm,
            sensor_size_v_mm=c.sensor_size_v_mm,
            resolution_h_px=c.resolution_h_px,
            resolution_v_px=c.resolution_v_px,
            flags=CAMERA_CAP_FLAGS_CAPTURE_VIDEO
            | CAMERA_CAP_FLAGS_CAPTURE_IMAGE
            | CAMERA_CAP_FLAGS_CAN_CAPTURE_IMAGE_IN_VIDEO_MODE
            | CAMERA_CAP_FLAGS_CAN_CAPTURE_VIDEO_IN_IMAGE_MODE,
            cam_definition_uri=c.cam_definition_uri,
        )

    def storage_information(self, now_s: float) -> StorageInformation:
        s = self.device.storage()
        return StorageInformation(
            time_boot_ms=self._boot_ms(now_s),
            storage_id=1,
            storage_count=1,
            status=STORAGE_STATUS_READY,
            total_mib=s.total_mib,
            used_mib=s.used_mib,
            available_mib=s.available_mib,
            name="recordings",
        )

    def capture_status(self, now_s: float) -> CameraCaptureStatus:
        iv = self._interval
        image_status = (2 if iv else 0) | (1 if self._pending_shots else 0)
        video_on = self._video_since_s is not None
        rec_ms = int((now_s - self._video_since_s) * 1000) if self._video_since_s is not None else 0
        try:
            avail = self.device.storage().available_mib
        except Exception:  # a device fault must not stop the status; report unknown
            self.counters.device_errors += 1
            avail = math.nan
        return CameraCaptureStatus(
            time_boot_ms=self._boot_ms(now_s),
            image_status=image_status,
            video_status=1 if video_on else 0,
            image_interval_s=iv.interval_s if iv else 0.0,
            recording_time_ms=rec_ms,
            available_mib=avail,
            image_count=self.next_index,
        )

    # --- internals -------------------------------------------------------------------------
    def _boot_ms(self, now_s: float) -> int:
        return max(0, int((now_s - self._boot_s) * 1000)) & 0xFFFFFFFF

    def _ack(self, msg: CommandLong, result: int) -> CommandAck:
        return CommandAck(msg.command, result, msg.sysid, msg.compid)

    def _dedup_key(self, msg: CommandLong) -> tuple[object, ...]:
        if msg.command == CMD_IMAGE_START_CAPTURE and self._shot_count(msg) == 1.0:
            return (msg.command, "seq", msg.param(4, 0.0))
        return (msg.command, *(repr(p) for p in msg.params))  # repr: NaN == NaN here

    @staticmethod
    def _shot_count(msg: CommandLong) -> float:
        """param3, or when unset: one shot without an interval, else until stopped."""
        return msg.param(3, 1.0 if msg.param(2, 0.0) <= 0 else 0.0)

    def _camera_id_ok(self, msg: CommandLong) -> bool:
        cam = msg.param(1, 0.0)
        return cam in (0.0, float(self.config.component_id))

    def _state_change(self, msg: CommandLong, now_s: float) -> int:
        if msg.command == CMD_IMAGE_START_CAPTURE:
            if not self._camera_id_ok(msg):
                return RESULT_DENIED
            interval = msg.param(2, 0.0)
            count_f = self._shot_count(msg)
            if interval < 0 or count_f < 0 or count_f != int(count_f):
                return RESULT_DENIED
            count = int(count_f)
            if count == 1:
                self._pending_shots += 1
                return RESULT_ACCEPTED
            interval = max(interval, self.config.min_interval_s)
            self._interval = _Interval(interval, count, now_s)
            self._next_status_s = now_s
            return RESULT_ACCEPTED
        if msg.command == CMD_IMAGE_STOP_CAPTURE:
            self._interval = None
            return RESULT_ACCEPTED
        if msg.command == CMD_VIDEO_START_CAPTURE:
            period = msg.param(2, 0.0)
            try:
                self.device.start_video()
            except CaptureRefused:
                return RESULT_DENIED
            except Exception:  # the recorder failed: tell the GCS, keep the link alive
                self.counters.device_errors += 1
                return RESULT_FAILED
            self.note_video(True, now_s)
            if period > 0:
                self._next_status_s = now_s
            return RESULT_ACCEPTED
        # CMD_VIDEO_STOP_CAPTURE
        try:
            self.device.stop_video()
        except Exception:
            self.counters.device_errors += 1
            return RESULT_FAILED
        self.note_video(False, now_s)
        return RESULT_ACCEPTED

    def _request_message(
        self, msg: CommandLong, msg_id: int, index: float, now_s: float
    ) -> list[Outbound]:
        reply: Outbound
        if msg_id == MSG_CAMERA_INFORMATION:
            reply = self.information(now_s)
        elif msg_id == MSG_CAMERA_SETTINGS:
            reply = CameraSettings(self._boot_ms(now_s), self._mode)
        elif msg_id == MSG_STORAGE_INFORMATION:
            if index not in (0.0, 1.0):
                return [self._ack(msg, RESULT_FAILED)]
            try:
                reply = self.storage_information(now_s)
            except Exception:
                self.counters.device_errors += 1
                return [self._ack(msg, RESULT_FAILED)]
        elif msg_id == MSG_CAMERA_CAPTURE_STATUS:
            reply = self.capture_status(now_s)
        elif msg_id == MSG_CAMERA_IMAGE_CAPTURED:
            want = int(index) if index >= 0 else (self.next_index - 1)
            found = next((m for m in self._history if m.image_index == want), None)
            if found is None:
                return [self._ack(msg, RESULT_FAILED)]
            reply = found
        else:
            self.counters.unsupported += 1
            return [self._ack(msg, RESULT_UNSUPPORTED)]
        return [self._ack(msg, RESULT_ACCEPTED), reply]

    def _shoot(self, now_s: float) -> CameraImageCaptured:
        index = self.next_index
        self.next_index += 1
        try:
            rec = self.device.take_photo()
        except Exception:  # the recorder failed; the index is spent all the same
            self.counters.device_errors += 1
            rec = None
        if rec is None:
            self.counters.photo_failures += 1
        else:
            self.counters.photos += 1
        pose = self._pose_at(rec.stamp_ns) if rec is not None else None
        q = pose.quaternion() if pose is not None else (math.nan,) * 4
        if any(math.isnan(v) for v in q):
            q = (math.nan, math.nan, math.nan, math.nan)

        def _e7(deg: float) -> int:
            return 0 if pose is None or math.isnan(deg) else round(deg * 1e7)

        def _mm(m: float) -> int:
            return 0 if pose is None or math.isnan(m) else round(m * 1000)

        captured = CameraImageCaptured(
            time_boot_ms=self._boot_ms(now_s),
            time_utc_us=rec.time_utc_us if rec else 0,
            lat=_e7(pose.lat_deg) if pose else 0,
            lon=_e7(pose.lon_deg) if pose else 0,
            alt=_mm(pose.alt_m) if pose else 0,
            relative_alt=_mm(pose.relative_alt_m) if pose else 0,
            q=(q[0], q[1], q[2], q[3]),
            image_index=index,
            capture_result=1 if rec is not None else 0,
            file_url=(rec.file_url if rec else "")[:FILE_URL_MAX_CHARS],
        )
        self._history.append(captured)
        return captured
