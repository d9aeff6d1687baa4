"""Protocol numbers against pymavlink's ardupilotmega dialect; codec round trips."""

from __future__ import annotations

import math
import os

os.environ["MAVLINK20"] = "1"
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from firmware_interface.mavlink import codec
from firmware_interface.mavlink import messages as M


class _Sink:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += b


def roundtrip(out: M.Outbound) -> object:
    tx = apm.MAVLink(_Sink(), 1, 100)
    tx.send(codec.encode(out, tx))
    rx = apm.MAVLink(None, 2, 2)
    return rx.parse_char(tx.file.data)


def test_numbers_match_pymavlink() -> None:
    names = {
        "MSG_HEARTBEAT": "MAVLINK_MSG_ID_HEARTBEAT",
        "MSG_CAMERA_INFORMATION": "MAVLINK_MSG_ID_CAMERA_INFORMATION",
        "MSG_CAMERA_IMAGE_CAPTURED": "MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED",
        "MSG_STORAGE_INFORMATION": "MAVLINK_MSG_ID_STORAGE_INFORMATION",
        "MSG_CAMERA_CAPTURE_STATUS": "MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS",
        "MSG_CAMERA_SETTINGS": "MAVLINK_MSG_ID_CAMERA_SETTINGS",
        "MSG_SCALED_PRESSURE2": "MAVLINK_MSG_ID_SCALED_PRESSURE2",
        "MSG_ONBOARD_COMPUTER_STATUS": "MAVLINK_MSG_ID_ONBOARD_COMPUTER_STATUS",
        "MSG_TIMESYNC": "MAVLINK_MSG_ID_TIMESYNC",
        "MSG_COMMAND_INT": "MAVLINK_MSG_ID_COMMAND_INT",
        "CMD_REQUEST_MESSAGE": "MAV_CMD_REQUEST_MESSAGE",
        "CMD_IMAGE_START_CAPTURE": "MAV_CMD_IMAGE_START_CAPTURE",
        "CMD_IMAGE_STOP_CAPTURE": "MAV_CMD_IMAGE_STOP_CAPTURE",
        "CMD_VIDEO_START_CAPTURE": "MAV_CMD_VIDEO_START_CAPTURE",
        "CMD_VIDEO_STOP_CAPTURE": "MAV_CMD_VIDEO_STOP_CAPTURE",
        "CMD_SET_CAMERA_MODE": "MAV_CMD_SET_CAMERA_MODE",
        "CMD_STORAGE_FORMAT": "MAV_CMD_STORAGE_FORMAT",
        "CMD_REQUEST_CAMERA_INFORMATION": "MAV_CMD_REQUEST_CAMERA_INFORMATION",
        "CMD_REQUEST_STORAGE_INFORMATION": "MAV_CMD_REQUEST_STORAGE_INFORMATION",
        "CMD_REQUEST_CAMERA_CAPTURE_STATUS": "MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS",
        "RESULT_UNSUPPORTED": "MAV_RESULT_UNSUPPORTED",
        "RESULT_DENIED": "MAV_RESULT_DENIED",
        "RESULT_FAILED": "MAV_RESULT_FAILED",
        "MAV_TYPE_CAMERA": "MAV_TYPE_CAMERA",
        "MAV_AUTOPILOT_INVALID": "MAV_AUTOPILOT_INVALID",
        "MAV_COMP_ID_CAMERA": "MAV_COMP_ID_CAMERA",
        "STORAGE_STATUS_READY": "STORAGE_STATUS_READY",
        "STORAGE_TYPE_OTHER": "STORAGE_TYPE_OTHER",
        "CAMERA_CAP_FLAGS_CAPTURE_IMAGE": "CAMERA_CAP_FLAGS_CAPTURE_IMAGE",
        "CAMERA_CAP_FLAGS_CAPTURE_VIDEO": "CAMERA_CAP_FLAGS_CAPTURE_VIDEO",
        "SEVERITY_WARNING": "MAV_SEVERITY_WARNING",
        "SEVERITY_CRITICAL": "MAV_SEVERITY_CRITICAL",
    }
    for ours, theirs in names.items():
        assert getattr(M, ours) == getattr(apm, theirs), ours


@pytest.mark.parametrize(
    "out",
    [
        M.CommandAck(2000, M.RESULT_ACCEPTED, 255, 190),
        M.HeartbeatOut(),
        M.CameraInformation(5, "auv-edge", "stereo", 1, 4.0, 6.0, 4.5, 1280, 960, 27),
        M.CameraSettings(5, M.CAMERA_MODE_VIDEO),
        M.StorageInformation(5, 1, 1, M.STORAGE_STATUS_READY, 100.0, 40.0, 60.0, name="rec"),
        M.CameraCaptureStatus(5, 2, 1, 0.5, 1500, 60.0, 7),
        M.CameraImageCaptured(
            5, 123, 473977419, 85455938, -5000, -5000, (1.0, 0, 0, 0), 7, 1, "file:///a.mcap#seq=3"
        ),
        M.StatusText(M.SEVERITY_WARNING, "x" * 80),
        M.NamedValueFloat(5, "latency_ms_long", 12.5),
        M.OnboardComputerStatus(10, 20, (37, 40), 55, 1500, 3900, 400, 1000),
        M.TimesyncOut(0, 99),
    ],
)
def test_encode_roundtrip(out: M.Outbound) -> None:
    m = roundtrip(out)
    assert m is not None and m.get_type() != "BAD_DATA"
    assert m.get_srcComponent() == 100
    if isinstance(out, M.CameraImageCaptured):
        assert (m.image_index, m.lat, m.capture_result) == (7, 473977419, 1)
        assert m.file_url == b"file:///a.mcap#seq=3" or m.file_url == "file:///a.mcap#seq=3"
    if isinstance(out, M.StatusText):
        assert len(m.text) == M.STATUSTEXT_MAX_CHARS  # cut to the field
    if isinstance(out, M.NamedValueFloat):
        assert m.name in (b"latency_ms", "latency_ms")
    if isinstance(out, M.StorageInformation):
        assert (m.total_capacity, m.available_capacity) == (100.0, 60.0)
    if isinstance(out, M.OnboardComputerStatus):
        assert list(m.cpu_combined) == [37, 40] + [255] * 8  # newest first, rest unknown
        assert list(m.cpu_cores) == [255] * 8  # per-core load is not measured
        assert (m.ram_usage, m.ram_total, m.temperature_board) == (1500, 3900, 55)
        assert (m.storage_usage[0], m.storage_total[0]) == (400, 1000)


def test_decode_command_int_and_nan() -> None:
    tx = apm.MAVLink(_Sink(), 255, 190)
    tx.command_int_send(1, 100, 0, 2000, 0, 0, math.nan, 0.0, 1.0, 4.0, 7, 8, 9.0)
    m = apm.MAVLink(None, 1, 1).parse_char(tx.file.data)
    rec = codec.decode(m)
    assert isinstance(rec, M.CommandLong)
    assert rec.command == 2000 and (rec.sysid, rec.compid) == (255, 190)
    assert math.isnan(rec.params[0]) and rec.param(1, 0.0) == 0.0
    assert rec.params[4:] == (7.0, 8.0, 9.0)


def test_decode_ignores_other_types_and_encode_refuses_unknown() -> None:
    tx = apm.MAVLink(_Sink(), 1, 1)
    tx.sys_status_send(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert codec.decode(apm.MAVLink(None, 2, 2).parse_char(tx.file.data)) is None
    with pytest.raises(TypeError):
        codec.encode(object(), tx)  # type: ignore[arg-type]
