"""Camera Protocol v2 state machine: every command, resends, NaN, index, failures,
photos as requests answered later (one in flight, timeouts, skipped interval shots)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from edge.core.config import MavlinkConfig
from firmware_interface.mavlink import messages as M
from firmware_interface.mavlink.camera import (
    CameraConfig,
    CameraProtocol,
    CaptureRefused,
    PhotoResult,
)
from firmware_interface.mavlink.vehicle import Pose

NAN = math.nan


CONFIG = CameraConfig(component_id=MavlinkConfig().component_id)  # the runtime's


def cmd(
    command: int, *params: float, sysid: int = 255, compid: int = 190, target: int = 100
) -> M.CommandLong:
    p = tuple(params) + (0.0,) * (7 - len(params))
    return M.CommandLong(sysid, compid, 1, target, command, p)  # type: ignore[arg-type]


def acks(out: list[M.Outbound]) -> list[int]:
    return [o.result for o in out if isinstance(o, M.CommandAck)]


def photos(out: list[M.Outbound]) -> list[M.CameraImageCaptured]:
    return [o for o in out if isinstance(o, M.CameraImageCaptured)]


class Device:
    """A real CameraDevice and PhotoService: storage of a real folder, video flags, photo
    requests kept until the test answers them through ``CameraProtocol.photo_done`` (or
    queues results for ``poll_photos``, the camera's own way), cancelled ones counted."""

    def __init__(self, root: Path) -> None:
        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        self.requests: list[int] = []
        self.results: list[PhotoResult] = []  # what poll_photos hands the camera next
        self.cancelled: list[int] = []
        self.video = False
        self.video_starts = self.video_stops = 0
        self.photos = 0

    def storage(self) -> M.StorageInfo:
        du = shutil.disk_usage(self.root)
        mib = 2**20
        return M.StorageInfo(du.total / mib, du.used / mib, du.free / mib)

    def start_video(self) -> None:
        self.video_starts += not self.video
        self.video = True

    def stop_video(self) -> None:
        self.video_stops += self.video
        self.video = False

    def request_photo(self, token: int) -> None:
        self.requests.append(token)

    def poll_photos(self) -> list[PhotoResult]:
        out, self.results = self.results, []
        return out

    def cancel_photo(self, token: int) -> None:
        self.cancelled.append(token)  # kept in ``requests``: a frame may be on its way

    def answer(
        self, cam: CameraProtocol, now_s: float, ok: bool = True, reason: str = ""
    ) -> list[M.Outbound]:
        """Resolve every pending request (the recorder finished them)."""
        out: list[M.Outbound] = []
        for token in self.requests:
            if ok:
                self.photos += 1
            url = f"file:///rec/a.mcap#seq={self.photos}" if ok else ""
            out += cam.photo_done(
                token, ok=ok, now_s=now_s, file_url=url, stamp_ns=5_000_000_000,
                time_utc_us=123, reason=reason,
            )  # fmt: skip
        self.requests.clear()
        return out


@pytest.fixture
def dev(tmp_path: Path) -> Device:
    return Device(tmp_path / "rec")


@pytest.fixture
def cam(dev: Device) -> CameraProtocol:
    pose = Pose(5_000_000_000, 0.0, 0.0, math.pi / 2, 47.5, 8.5, -12.0, -12.0, 12.0)
    return CameraProtocol(dev, photos=dev, config=CONFIG, next_index=7, pose_at=lambda _t: pose)


def shoot(cam: CameraProtocol, dev: Device, now_s: float, ok: bool = True) -> list[M.Outbound]:
    """One tick, then the device answers what was asked."""
    return cam.tick(now_s) + dev.answer(cam, now_s, ok)


def test_request_information_settings_status(cam: CameraProtocol) -> None:
    out = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_INFORMATION), 1.0)
    assert isinstance(out[0], M.CommandAck) and out[0].result == M.RESULT_ACCEPTED
    assert (out[0].target_system, out[0].target_component) == (255, 190)
    info = out[1]
    assert isinstance(info, M.CameraInformation)
    assert (
        info.flags & M.CAMERA_CAP_FLAGS_CAPTURE_IMAGE
        and info.flags & M.CAMERA_CAP_FLAGS_CAPTURE_VIDEO
    )
    out = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_SETTINGS), 1.0)
    assert isinstance(out[1], M.CameraSettings) and out[1].mode_id == M.CAMERA_MODE_IMAGE
    out = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_CAPTURE_STATUS), 1.0)
    assert isinstance(out[1], M.CameraCaptureStatus) and out[1].image_count == 7
    # the superseded request commands still work
    out = cam.handle(cmd(M.CMD_REQUEST_CAMERA_INFORMATION, 1), 1.0)
    assert isinstance(out[1], M.CameraInformation)


def test_storage_is_the_real_disk(cam: CameraProtocol, dev: Device) -> None:
    out = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_STORAGE_INFORMATION, NAN), 1.0)
    s = out[1]
    assert isinstance(s, M.StorageInformation)
    real = dev.storage()
    assert s.total_mib == pytest.approx(real.total_mib)
    assert s.available_mib == pytest.approx(real.available_mib, rel=0.01)
    assert acks(cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_STORAGE_INFORMATION, 5), 1.0)) == [
        M.RESULT_FAILED
    ]


def test_single_shot_ack_at_once_photo_when_recorded(cam: CameraProtocol, dev: Device) -> None:
    out = cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1), 2.0)
    assert acks(out) == [M.RESULT_ACCEPTED] and not photos(out)
    assert dev.requests == []  # not yet: the ACK goes out first
    assert photos(cam.tick(2.01)) == [] and dev.requests == [1]  # asked, not yet recorded
    assert cam.capture_status(2.5).image_status == 1  # a shot in progress
    shot = photos(dev.answer(cam, 3.0))
    assert len(shot) == 1
    p = shot[0]
    assert p.image_index == 7 and p.capture_result == 1 and cam.next_index == 8
    assert p.file_url == "file:///rec/a.mcap#seq=1" and p.time_utc_us == 123
    assert (p.lat, p.lon, p.alt) == (475000000, 85000000, -12000)
    assert p.q[0] == pytest.approx(math.cos(math.pi / 4)) and p.q[3] == pytest.approx(
        math.sin(math.pi / 4)
    )
    assert cam.capture_status(3.0).image_count == 8


def test_resend_of_a_single_shot_is_one_photo(cam: CameraProtocol, dev: Device) -> None:
    first = cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 4)
    cam.handle(first, 1.0)
    shoot(cam, dev, 1.0)
    again = cam.handle(first, 1.5)  # the GCS missed our ACK and sends it again
    assert acks(again) == [M.RESULT_ACCEPTED]
    shoot(cam, dev, 1.6)
    assert dev.photos == 1 and cam.counters.duplicates == 1
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 5), 1.7)  # the next sequence number
    shoot(cam, dev, 1.8)
    assert dev.photos == 2
    # same sequence from another sender is another request
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 5, compid=191), 1.9)
    shoot(cam, dev, 1.9)
    assert dev.photos == 3
    # and the same sequence long after the resend window is a new request
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 5), 10.0)
    shoot(cam, dev, 10.0)
    assert dev.photos == 4


def test_single_shots_queue_behind_the_one_in_flight(cam: CameraProtocol, dev: Device) -> None:
    for k in range(3):
        assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, k + 1), 0.0)) == [0]
    cam.tick(0.0)
    assert dev.requests == [1]  # one at a time
    cam.tick(0.1)
    assert dev.requests == [1]
    out = dev.answer(cam, 0.2) + cam.tick(0.2) + dev.answer(cam, 0.3)
    out += cam.tick(0.3) + dev.answer(cam, 0.4)
    assert [p.image_index for p in photos(out)] == [7, 8, 9]
    # a full queue is refused for now, not silently dropped
    for k in range(6):
        cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 20 + k), 1.0)
    res = acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 30), 1.0))
    assert res == [M.RESULT_TEMPORARILY_REJECTED]


def test_interval_count_and_stop(cam: CameraProtocol, dev: Device) -> None:
    assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 1.0, 3), 0.0)) == [M.RESULT_ACCEPTED]
    shots = []
    for k in range(50):
        shots += photos(shoot(cam, dev, k * 0.1))
    assert [p.image_index for p in shots] == [7, 8, 9]  # then it stopped by itself
    assert not cam.interval_active
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0.5, 0), 10.0)  # until stopped
    n = sum(len(photos(shoot(cam, dev, 10.0 + k * 0.1))) for k in range(21))
    assert n == 5
    st = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_CAPTURE_STATUS), 12.1)[1]
    assert isinstance(st, M.CameraCaptureStatus) and st.image_status == 2
    assert acks(cam.handle(cmd(M.CMD_IMAGE_STOP_CAPTURE), 12.1)) == [M.RESULT_ACCEPTED]
    assert photos(shoot(cam, dev, 20.0)) == []
    assert dev.photos == 8


def test_interval_skips_a_due_shot_while_one_is_in_flight(cam: CameraProtocol, dev: Device) -> None:
    """The recorder takes 1.2 s per photo, the interval is 0.5 s: shots are skipped and
    counted, never queued up behind a slow recorder; the count is of shots taken."""
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0.5, 3), 0.0)
    out: list[M.Outbound] = []
    answered_at = 0.0
    for k in range(100):
        now = k * 0.1
        out += cam.tick(now)
        if dev.requests and now - answered_at >= 1.2:
            out += dev.answer(cam, now)
            answered_at = now
    assert [p.image_index for p in photos(out)] == [7, 8, 9]
    assert cam.counters.skipped_shots >= 3 and not cam.interval_active


def test_failed_photo_keeps_the_index_and_says_why(cam: CameraProtocol, dev: Device) -> None:
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1), 0.0)
    cam.tick(0.0)
    out = dev.answer(cam, 0.5, ok=False, reason="recorder stopped: disk full")
    p = photos(out)[0]
    assert (p.image_index, p.capture_result, p.file_url) == (-1, 0, "")
    texts = [o for o in out if isinstance(o, M.StatusText)]
    assert [t.text for t in texts] == ["auv-edge photo failed: recorder stopped: disk full"]
    assert texts[0].severity == M.SEVERITY_WARNING
    assert cam.next_index == 7 and cam.capture_status(0.5).image_count == 7  # successes only
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 2), 1.0)
    assert photos(shoot(cam, dev, 1.0))[0].image_index == 7  # the next photo: no gap
    # a failure is not kept for re-sending (-1 names no image)
    assert acks(cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_IMAGE_CAPTURED, 7), 2.0)) == [0]


def test_no_result_in_time_is_no_frame(cam: CameraProtocol, dev: Device) -> None:
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1), 0.0)
    cam.tick(0.0)
    assert photos(cam.tick(4.9)) == [] and dev.cancelled == []
    out = cam.tick(5.0)
    assert photos(out)[0].capture_result == 0
    assert dev.cancelled == [1]  # the one timeout is the camera's: the desk is told to drop it
    assert [o.text for o in out if isinstance(o, M.StatusText)] == [
        "auv-edge photo failed: no frame"
    ]
    # the frame lands after all: it is in the file, so it is a photo (late, counted)
    late = photos(dev.answer(cam, 6.0))
    assert [(p.image_index, p.capture_result) for p in late] == [(7, 1)]
    assert cam.counters.late_results == 1
    assert cam.photo_done(999, ok=True, now_s=7.0) == [] and cam.counters.unknown_results == 1


def test_results_come_from_the_photo_service_in_tick(cam: CameraProtocol, dev: Device) -> None:
    """The camera polls the service itself (two hops: camera -> desk), in the tick that also
    starts the next queued shot; the UTC time defaults to the capture stamp's."""
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1), 0.0)
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 2), 0.0)
    assert photos(cam.tick(0.0)) == [] and dev.requests == [1]
    dev.requests.clear()
    dev.results = [PhotoResult(1, True, file_url="file:///r.mcap#seq=3", stamp_ns=7_000_000_000)]
    out = cam.tick(0.5)
    (p,) = photos(out)
    assert (p.image_index, p.capture_result, p.file_url) == (7, 1, "file:///r.mcap#seq=3")
    assert p.time_utc_us == 7_000_000 and dev.requests == [2]  # the queued shot, same tick
    dev.results = [PhotoResult(2, False, reason="not written")]
    texts = [o.text for o in cam.tick(1.0) if isinstance(o, M.StatusText)]
    assert texts == ["auv-edge photo failed: not written"] and not cam.photo_pending


def test_nan_parameters_mean_not_set(cam: CameraProtocol, dev: Device) -> None:
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, NAN, NAN, NAN, NAN), 0.0)  # -> one shot
    assert len(photos(shoot(cam, dev, 0.0))) == 1 and not cam.interval_active
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, NAN, 0.01, NAN), 1.0)  # interval, count unset
    assert cam.interval_active and cam.capture_status(1.0).image_interval_s == 0.2  # min
    assert acks(cam.handle(cmd(M.CMD_VIDEO_START_CAPTURE, NAN, NAN), 1.0)) == [M.RESULT_ACCEPTED]
    assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, -1, 2), 1.0)) == [M.RESULT_DENIED]
    assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 42, 0, 1, 9), 1.0)) == [
        M.RESULT_DENIED
    ]  # other camera


def test_video_start_stop(cam: CameraProtocol, dev: Device) -> None:
    assert acks(cam.handle(cmd(M.CMD_VIDEO_START_CAPTURE, 0, 1), 0.0)) == [M.RESULT_ACCEPTED]
    assert dev.video
    st = [o for o in cam.tick(1.5) if isinstance(o, M.CameraCaptureStatus)]
    assert st and st[0].video_status == 1 and st[0].recording_time_ms == 1500
    assert acks(cam.handle(cmd(M.CMD_VIDEO_STOP_CAPTURE, 0), 2.0)) == [M.RESULT_ACCEPTED]
    assert not dev.video and dev.video_starts == dev.video_stops == 1


def test_unsupported_and_addressing(cam: CameraProtocol) -> None:
    assert acks(cam.handle(cmd(400, 1), 0.0)) == [M.RESULT_UNSUPPORTED]  # arm: not ours
    assert acks(cam.handle(cmd(M.CMD_REQUEST_MESSAGE, 33), 0.0)) == [M.RESULT_UNSUPPORTED]
    assert cam.handle(cmd(400, 1, target=0), 0.0) == []  # a broadcast for the autopilot
    assert cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, target=101), 0.0) == []
    assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1, target=0), 0.0)) == [0]
    assert acks(cam.handle(cmd(M.CMD_STORAGE_FORMAT, 1, 1), 0.0)) == [M.RESULT_DENIED]
    assert acks(cam.handle(cmd(M.CMD_SET_CAMERA_MODE, 0, 1), 0.0)) == [M.RESULT_ACCEPTED]
    assert cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_SETTINGS), 0.0)[1].mode_id == 1  # type: ignore[union-attr]
    assert acks(cam.handle(cmd(M.CMD_SET_CAMERA_MODE, 0, 7), 0.0)) == [M.RESULT_DENIED]
    assert cam.handle(M.Heartbeat(1, 1, 12, 3, 0, 0, 4), 0.0) == []


def test_image_captured_resent_on_request(cam: CameraProtocol, dev: Device) -> None:
    for k in range(3):
        cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, k + 1), float(k))
        shoot(cam, dev, float(k))
    out = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_IMAGE_CAPTURED, 8), 5.0)
    assert acks(out) == [0] and photos(out)[0].image_index == 8
    last = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_IMAGE_CAPTURED, -1), 5.0)
    assert photos(last)[0].image_index == 9
    assert acks(cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_IMAGE_CAPTURED, 3), 5.0)) == [
        M.RESULT_FAILED
    ]


class _Broken(Device):
    def start_video(self) -> None:
        raise OSError("disk gone")

    def stop_video(self) -> None:
        raise CaptureRefused("policy")

    def request_photo(self, token: int) -> None:
        raise OSError("recorder gone")


def test_device_errors_become_acks_and_failed_photos(tmp_path: Path) -> None:
    broken = _Broken(tmp_path)
    cam = CameraProtocol(broken, photos=broken, config=CONFIG)
    assert acks(cam.handle(cmd(M.CMD_VIDEO_START_CAPTURE), 0.0)) == [M.RESULT_FAILED]
    assert cam.counters.device_errors == 1
    assert acks(cam.handle(cmd(M.CMD_VIDEO_STOP_CAPTURE), 0.0)) == [M.RESULT_FAILED]
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1), 0.0)
    p = photos(cam.tick(0.0))
    assert [(x.image_index, x.capture_result) for x in p] == [(-1, 0)] and cam.next_index == 0


def test_config_and_index_validation(dev: Device) -> None:
    with pytest.raises(ValueError):
        CameraConfig(component_id=0)
    with pytest.raises(ValueError):
        CameraConfig(component_id=100, photo_timeout_s=0)
    with pytest.raises(ValueError):
        CameraProtocol(dev, photos=dev, config=CONFIG, next_index=-1)
