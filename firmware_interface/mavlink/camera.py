"""MAVLink Camera Protocol v2 as a state machine, fed decoded commands.

``CameraProtocol.handle(msg, now_s) -> list[Outbound]`` answers one message;
``tick(now_s) -> list[Outbound]`` runs what is due (photo results, photo timeouts, queued
shots, interval shots, capture status while capturing); ``photo_done(token, ...)`` takes a
photo's result. No sockets, no pymavlink, no waiting: the device (storage, continuous
recording) sits behind ``CameraDevice`` and the photos behind ``PhotoService`` (the
runtime's photo desk, asked directly: a photo request crosses two objects), whose calls all
return at once, and the vehicle pose behind a ``pose_at`` callable.

A shot's timeout has one owner, this class (``CameraConfig.photo_timeout_s``): the photo
service keeps a request until a frame serves it or the camera cancels it
(``cancel_photo``, when its time is up); it never times one out itself.

Contract, per command (anything else addressed to us gets ``UNSUPPORTED``):

- ``REQUEST_MESSAGE`` for CAMERA_INFORMATION, CAMERA_SETTINGS, STORAGE_INFORMATION,
  CAMERA_CAPTURE_STATUS, CAMERA_IMAGE_CAPTURED (param2 = image index; a recent one is re-sent,
  ``FAILED`` if it is no longer kept); the superseded ``REQUEST_CAMERA_*`` commands too.
- ``IMAGE_START_CAPTURE`` (param2 interval s, param3 count, param4 sequence): one shot when
  count is 1, else every interval until count shots (0: until stopped). ACCEPTED goes out
  at once (as Camera Protocol v2 does for photos; never IN_PROGRESS, after which MAVSDK
  would wait for a final ACK); the shot is a ``photos.request_photo(token)`` in ``tick``
  and CAMERA_IMAGE_CAPTURED follows when its result comes (``photos.poll_photos`` in a
  later ``tick``, then ``photo_done``). One shot is in
  flight at a time: single shots queue (``max_queued_shots``, then TEMPORARILY_REJECTED);
  an interval shot due while one is in flight is skipped and counted
  (``counters.skipped_shots``). No result within ``photo_timeout_s``: failed, "no frame"
  (and ``photos.cancel_photo(token)``: no frame after that serves it).
- ``IMAGE_STOP_CAPTURE``; ``VIDEO_START_CAPTURE`` / ``VIDEO_STOP_CAPTURE`` switch continuous
  recording; ``SET_CAMERA_MODE`` is accepted (both modes capture both).
- A resend (same sender and command, and for a single shot the same sequence number, or
  otherwise the same parameters, within ``resend_window_s``) gets the first answer again
  and does nothing: ground stations resend commands whose ACK they missed.
- NaN parameters mean "not set".

Image indices only grow and count photos that are in the file: the first is
``next_index`` (persisted by the caller), and only a successful shot takes one, so
CAMERA_CAPTURE_STATUS.image_count (= ``next_index``) counts successes. A failed shot is
CAMERA_IMAGE_CAPTURED with ``capture_result`` 0, ``image_index`` -1 and no URL, plus a
STATUSTEXT with the reason. Why -1: MAVSDK announces an image only when its index is
above the last one it announced and asks again (REQUEST_MESSAGE) for every index it
skipped, so a failure carrying the next index would hide the next real photo, and one
carrying an index nobody fills would be asked for as a gap; -1 is neither (QGC only
looks at ``capture_result``). A failed shot is not kept for re-sending.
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
    RESULT_TEMPORARILY_REJECTED,
    RESULT_UNSUPPORTED,
    SEVERITY_WARNING,
    STATUSTEXT_MAX_CHARS,
    STORAGE_STATUS_READY,
    CameraCaptureStatus,
    CameraImageCaptured,
    CameraInformation,
    CameraSettings,
    CommandAck,
    CommandLong,
    Inbound,
    Outbound,
    StatusText,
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
    def start_video(self) -> None:
        """Ask for continuous recording (raise ``CaptureRefused`` to refuse); at once."""
        ...

    def stop_video(self) -> None: ...


@dataclass(frozen=True, slots=True)
class PhotoResult:
    """How a ``request_photo(token)`` ended.

    ``ok`` is True only when the frame is durably in the recording file; then ``file_url``
    names it (``file:///abs/run.mcap#seq=N``), ``stamp_ns`` is its capture time (Unix ns,
    the clock of ``CameraProtocol``'s ``pose_at``) and ``time_utc_us`` the same in µs (0:
    take it from ``stamp_ns``). When not ``ok``, ``reason`` says why, short enough for a
    STATUSTEXT (e.g. "recorder stopped: disk full").
    """

    token: int
    ok: bool
    file_url: str = ""
    stamp_ns: int = 0
    time_utc_us: int = 0
    reason: str = ""


class PhotoService(Protocol):
    """Where the camera asks for photos (the runtime's photo desk,
    ``edge.runtime.channels.PhotoDesk``). Thread-safe; every call returns at once."""

    def request_photo(self, token: int) -> None:
        """Ask for the next frame captured from now on to be recorded durably, with its
        disparity and points; its ``PhotoResult`` (same ``token``) comes out of
        ``poll_photos`` when known (a request beyond capacity fails at once, "busy")."""
        ...

    def poll_photos(self) -> list[PhotoResult]:
        """The photo results finished since the last call (each one once)."""
        ...

    def cancel_photo(self, token: int) -> None:
        """The camera gave up on ``token`` (its timeout): no frame serves it from now on. A
        frame already being written for it still reports its result."""
        ...


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Identity and timing of the camera component.

    ``component_id``: ours (the runtime passes ``mavlink.component_id``, whose default is
    MAV_COMP_ID_CAMERA). BlueOS's camera manager claims 100-105 by default: on BlueOS pick
    another free id or move the camera manager.
    """

    component_id: int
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
    # no result by then: the shot failed ("no frame") and the photo service drops it; the one
    # timeout of a photo request (the runtime's photo desk has none of its own)
    photo_timeout_s: float = 5.0
    max_queued_shots: int = 4  # single shots waiting behind the one in flight

    def __post_init__(self) -> None:
        if not 1 <= self.component_id <= 255:
            raise ValueError(f"component_id must be 1..255, got {self.component_id}")
        if self.min_interval_s <= 0 or self.resend_window_s < 0 or self.history < 1:
            raise ValueError(f"bad camera timing: {self}")
        if self.photo_timeout_s <= 0 or self.max_queued_shots < 0:
            raise ValueError(f"bad photo timeout or queue: {self}")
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
    photos: int = 0  # in the file
    photo_failures: int = 0
    skipped_shots: int = 0  # interval shots due while one was in flight
    late_results: int = 0  # results after their shot timed out
    unknown_results: int = 0  # results for no shot of ours
    device_errors: int = 0


@dataclass(slots=True)
class _InFlight:
    token: int
    since_s: float


class CameraProtocol:
    """The camera component's Camera Protocol v2 state (see the module docstring)."""

    def __init__(
        self,
        device: CameraDevice,
        *,
        photos: PhotoService,
        config: CameraConfig,
        next_index: int = 0,
        pose_at: Callable[[int], Pose | None] = lambda _stamp_ns: None,
        boot_s: float = 0.0,
    ) -> None:
        if next_index < 0:
            raise ValueError(f"next_index must be >= 0, got {next_index}")
        self.config = config
        self.device = device
        self.photos = photos
        self.next_index = next_index
        self.counters = CameraCounters()
        self.system_id: int | None = None  # our system; None: accept any target_system
        self._pose_at = pose_at
        self._boot_s = boot_s
        self._mode = CAMERA_MODE_IMAGE
        self._queued_shots = 0
        self._in_flight: _InFlight | None = None
        self._next_token = 1
        self._timed_out: deque[int] = deque(maxlen=16)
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
        """Take the photo results, time out the shot in flight, start the next one, send
        periodic capture status."""
        out: list[Outbound] = []
        try:
            results = self.photos.poll_photos()
        except Exception:  # a broken service costs this round's results, never the link
            self.counters.device_errors += 1
            results = []
        for r in results:
            out += self.photo_done(
                r.token, ok=r.ok, now_s=now_s, file_url=r.file_url, stamp_ns=r.stamp_ns,
                time_utc_us=r.time_utc_us or r.stamp_ns // 1000, reason=r.reason,
            )  # fmt: skip
        fl = self._in_flight
        if fl is not None and now_s - fl.since_s >= self.config.photo_timeout_s:
            self._in_flight = None
            self._timed_out.append(fl.token)
            try:
                self.photos.cancel_photo(fl.token)
            except Exception:
                self.counters.device_errors += 1
            out += self._failed("no frame", now_s)
        if self._in_flight is None and self._queued_shots > 0:
            self._queued_shots -= 1
            out += self._request(now_s)
        iv = self._interval
        if iv is not None and now_s >= iv.next_due_s:
            # skip, do not burst, if we fell behind
            iv.next_due_s = max(iv.next_due_s + iv.interval_s, now_s)
            if self._in_flight is not None:
                self.counters.skipped_shots += 1  # not taken: does not use up the count
            else:
                out += self._request(now_s)
                if iv.remaining == 1:
                    self._interval = None
                elif iv.remaining:
                    iv.remaining -= 1
        if self.config.status_period_s > 0 and self.capturing and now_s >= self._next_status_s:
            out.append(self.capture_status(now_s))
            self._next_status_s = now_s + self.config.status_period_s
        return out

    def photo_done(
        self,
        token: int,
        *,
        ok: bool,
        now_s: float,
        file_url: str = "",
        stamp_ns: int = 0,
        time_utc_us: int = 0,
        reason: str = "",
    ) -> list[Outbound]:
        """The result of ``request_photo(token)`` (``tick`` passes each polled one here):
        CAMERA_IMAGE_CAPTURED (and a STATUSTEXT when it failed). ``stamp_ns``: the frame's
        capture time on ``pose_at``'s clock.
        A success after its shot timed out is still a photo in the file and is announced;
        a late failure was already reported; a token that is not ours is ignored."""
        fl = self._in_flight
        if fl is not None and fl.token == token:
            self._in_flight = None
        elif token in self._timed_out:
            self._timed_out.remove(token)
            self.counters.late_results += 1
            if not ok:
                return []
        else:
            self.counters.unknown_results += 1
            return []
        if not ok:
            return self._failed(reason or "not recorded", now_s)
        return [self._captured(now_s, file_url, stamp_ns, time_utc_us)]

    @property
    def photo_pending(self) -> bool:
        return self._in_flight is not None or self._queued_shots > 0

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
        image_status = (2 if iv else 0) | (1 if self.photo_pending else 0)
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
                if self._queued_shots >= self.config.max_queued_shots:
                    return RESULT_TEMPORARILY_REJECTED
                self._queued_shots += 1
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

    def _request(self, now_s: float) -> list[Outbound]:
        token = self._next_token
        self._next_token += 1
        self._in_flight = _InFlight(token, now_s)
        try:
            self.photos.request_photo(token)
        except Exception:  # the recorder refused at once: this shot failed, the link goes on
            self.counters.device_errors += 1
            self._in_flight = None
            return self._failed("camera error", now_s)
        return []

    def _failed(self, reason: str, now_s: float) -> list[Outbound]:
        self.counters.photo_failures += 1
        nan4 = (math.nan, math.nan, math.nan, math.nan)
        text = f"{self.config.vendor_name} photo failed: {reason}"[:STATUSTEXT_MAX_CHARS]
        return [
            CameraImageCaptured(
                time_boot_ms=self._boot_ms(now_s),
                time_utc_us=0,
                lat=0,
                lon=0,
                alt=0,
                relative_alt=0,
                q=nan4,
                image_index=-1,
                capture_result=0,
                file_url="",
            ),
            StatusText(SEVERITY_WARNING, text),
        ]

    def _captured(
        self, now_s: float, file_url: str, stamp_ns: int, time_utc_us: int
    ) -> CameraImageCaptured:
        index = self.next_index
        self.next_index += 1
        self.counters.photos += 1
        pose = self._pose_at(stamp_ns)
        q = pose.quaternion() if pose is not None else (math.nan,) * 4
        if any(math.isnan(v) for v in q):
            q = (math.nan, math.nan, math.nan, math.nan)

        def _e7(deg: float) -> int:
            return 0 if math.isnan(deg) else round(deg * 1e7)

        def _mm(m: float) -> int:
            return 0 if math.isnan(m) else round(m * 1000)

        captured = CameraImageCaptured(
            time_boot_ms=self._boot_ms(now_s),
            time_utc_us=time_utc_us,
            lat=_e7(pose.lat_deg) if pose else 0,
            lon=_e7(pose.lon_deg) if pose else 0,
            alt=_mm(pose.alt_m) if pose else 0,
            relative_alt=_mm(pose.relative_alt_m) if pose else 0,
            q=(q[0], q[1], q[2], q[3]),
            image_index=index,
            capture_result=1,
            file_url=file_url[:FILE_URL_MAX_CHARS],
        )
        self._history.append(captured)
        return captured
