"""Camera Protocol v2 state machine: every command, resends, NaN, index, failures."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from mavlink_kit import DirBackend

from firmware_interface.mavlink import messages as M
from firmware_interface.mavlink.camera import CameraConfig, CameraProtocol, CaptureRefused
from firmware_interface.mavlink.vehicle import Pose

NAN = math.nan


def cmd(
    command: int, *params: float, sysid: int = 255, compid: int = 190, target: int = 100
) -> M.CommandLong:
    p = tuple(params) + (0.0,) * (7 - len(params))
    return M.CommandLong(sysid, compid, 1, target, command, p)  # type: ignore[arg-type]


def acks(out: list[M.Outbound]) -> list[int]:
    return [o.result for o in out if isinstance(o, M.CommandAck)]


def photos(out: list[M.Outbound]) -> list[M.CameraImageCaptured]:
    return [o for o in out if isinstance(o, M.CameraImageCaptured)]


@pytest.fixture
def backend(tmp_path: Path) -> DirBackend:
    return DirBackend(tmp_path / "rec", stamp_ns=lambda: 5_000_000_000)


@pytest.fixture
def cam(backend: DirBackend) -> CameraProtocol:
    pose = Pose(5_000_000_000, 0.0, 0.0, math.pi / 2, 47.5, 8.5, -12.0, -12.0, 12.0)
    return CameraProtocol(backend, next_index=7, pose_at=lambda _t: pose)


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


def test_storage_is_the_real_disk(cam: CameraProtocol, backend: DirBackend) -> None:
    out = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_STORAGE_INFORMATION, NAN), 1.0)
    s = out[1]
    assert isinstance(s, M.StorageInformation)
    real = backend.storage()
    assert s.total_mib == pytest.approx(real.total_mib)
    assert s.available_mib == pytest.approx(real.available_mib, rel=0.01)
    assert acks(cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_STORAGE_INFORMATION, 5), 1.0)) == [
        M.RESULT_FAILED
    ]


def test_single_shot_ack_first_then_capture(cam: CameraProtocol, backend: DirBackend) -> None:
    out = cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1), 2.0)
    assert acks(out) == [M.RESULT_ACCEPTED] and not photos(out)
    assert backend.photos() == []  # not yet: the ACK goes out first
    shot = photos(cam.tick(2.01))
    assert len(shot) == 1 and len(backend.photos()) == 1
    p = shot[0]
    assert p.image_index == 7 and p.capture_result == 1 and cam.next_index == 8
    assert p.file_url.endswith("rec.mcap#seq=1")
    assert (p.lat, p.lon, p.alt) == (475000000, 85000000, -12000)
    assert p.q[0] == pytest.approx(math.cos(math.pi / 4)) and p.q[3] == pytest.approx(
        math.sin(math.pi / 4)
    )


def test_resend_of_a_single_shot_is_one_photo(cam: CameraProtocol, backend: DirBackend) -> None:
    first = cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 4)
    cam.handle(first, 1.0)
    cam.tick(1.0)
    again = cam.handle(first, 1.5)  # the GCS missed our ACK and sends it again
    assert acks(again) == [M.RESULT_ACCEPTED]
    cam.tick(1.6)
    assert len(backend.photos()) == 1 and cam.counters.duplicates == 1
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 5), 1.7)  # the next sequence number
    cam.tick(1.8)
    assert len(backend.photos()) == 2
    # same sequence from another sender is another request
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 5, compid=191), 1.9)
    cam.tick(1.9)
    assert len(backend.photos()) == 3
    # and the same sequence long after the resend window is a new request
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 5), 10.0)
    cam.tick(10.0)
    assert len(backend.photos()) == 4


def test_interval_count_and_stop(cam: CameraProtocol, backend: DirBackend) -> None:
    assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 1.0, 3), 0.0)) == [M.RESULT_ACCEPTED]
    shots = []
    for k in range(50):
        shots += photos(cam.tick(k * 0.1))
    assert [p.image_index for p in shots] == [7, 8, 9]  # then it stopped by itself
    assert not cam.interval_active
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0.5, 0), 10.0)  # until stopped
    n = sum(len(photos(cam.tick(10.0 + k * 0.1))) for k in range(21))
    assert n == 5
    assert (
        cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_CAPTURE_STATUS), 12.1)[1].image_status
        == 2
    )  # type: ignore[union-attr]
    assert acks(cam.handle(cmd(M.CMD_IMAGE_STOP_CAPTURE), 12.1)) == [M.RESULT_ACCEPTED]
    assert photos(cam.tick(20.0)) == []
    assert len(backend.photos()) == 8


def test_nan_parameters_mean_not_set(cam: CameraProtocol, backend: DirBackend) -> None:
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, NAN, NAN, NAN, NAN), 0.0)  # -> one shot
    assert len(photos(cam.tick(0.0))) == 1 and not cam.interval_active
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, NAN, 0.01, NAN), 1.0)  # interval, count unset
    assert cam.interval_active and cam.capture_status(1.0).image_interval_s == 0.2  # min
    assert acks(cam.handle(cmd(M.CMD_VIDEO_START_CAPTURE, NAN, NAN), 1.0)) == [M.RESULT_ACCEPTED]
    assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, -1, 2), 1.0)) == [M.RESULT_DENIED]
    assert acks(cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 42, 0, 1, 9), 1.0)) == [
        M.RESULT_DENIED
    ]  # other camera


def test_video_start_stop(cam: CameraProtocol, backend: DirBackend) -> None:
    assert acks(cam.handle(cmd(M.CMD_VIDEO_START_CAPTURE, 0, 1), 0.0)) == [M.RESULT_ACCEPTED]
    assert backend.recording()
    st = [o for o in cam.tick(1.5) if isinstance(o, M.CameraCaptureStatus)]
    assert st and st[0].video_status == 1 and st[0].recording_time_ms == 1500
    assert acks(cam.handle(cmd(M.CMD_VIDEO_STOP_CAPTURE, 0), 2.0)) == [M.RESULT_ACCEPTED]
    assert not backend.recording() and backend.video_starts == backend.video_stops == 1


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


def test_image_captured_resent_on_request(cam: CameraProtocol) -> None:
    for k in range(3):
        cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, k + 1), float(k))
        cam.tick(float(k))
    out = cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_IMAGE_CAPTURED, 8), 5.0)
    assert acks(out) == [0] and photos(out)[0].image_index == 8
    assert (
        photos(cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_IMAGE_CAPTURED, -1), 5.0))[
            0
        ].image_index
        == 9
    )
    assert acks(cam.handle(cmd(M.CMD_REQUEST_MESSAGE, M.MSG_CAMERA_IMAGE_CAPTURED, 3), 5.0)) == [
        M.RESULT_FAILED
    ]


def test_failed_photos_spend_the_index(cam: CameraProtocol, backend: DirBackend) -> None:
    backend.fail_photos = True
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1), 0.0)
    p = photos(cam.tick(0.0))[0]
    assert (p.image_index, p.capture_result, p.file_url) == (7, 0, "")
    backend.fail_photos = False
    cam.handle(cmd(M.CMD_IMAGE_START_CAPTURE, 0, 0, 1, 2), 1.0)
    assert photos(cam.tick(1.0))[0].image_index == 8


class _Broken(DirBackend):
    def start_video(self) -> None:
        raise OSError("disk gone")

    def stop_video(self) -> None:
        raise CaptureRefused("policy")


def test_device_errors_become_acks(tmp_path: Path) -> None:
    cam = CameraProtocol(_Broken(tmp_path))
    assert acks(cam.handle(cmd(M.CMD_VIDEO_START_CAPTURE), 0.0)) == [M.RESULT_FAILED]
    assert cam.counters.device_errors == 1
    assert acks(cam.handle(cmd(M.CMD_VIDEO_STOP_CAPTURE), 0.0)) == [M.RESULT_FAILED]


def test_config_and_index_validation(backend: DirBackend) -> None:
    with pytest.raises(ValueError):
        CameraConfig(component_id=0)
    with pytest.raises(ValueError):
        CameraProtocol(backend, next_index=-1)
