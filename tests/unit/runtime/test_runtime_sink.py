"""edge.runtime.sink: -o naming, the bool of write_frame, the /tf tree read back from a file."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from edge import cli
from edge.camera import FrameInfo, PinholeRig
from edge.core.config import Config, RecorderConfig, with_overrides
from edge.core.errors import ConfigError
from edge.log import codec
from edge.log.reader import open_recording
from edge.log.records import TransformRecord
from edge.log.schemas import TF
from edge.log.tf import quat_mul
from edge.runtime.pool import SlotPool
from edge.runtime.sink import open_sink, recording_target
from firmware_interface.mavlink.vehicle import Pose

RIG = PinholeRig(focal_px=100.0, cx=32.0, cy=24.0, baseline_m=0.12, size=(48, 64))


def _slot(seq: int) -> object:
    slot = SlotPool(1, (48, 64), 100).slots[0]
    slot.seq, slot.info, slot.n_points = seq, FrameInfo(stamp_ns=10**9 * (seq + 1), index=seq), 10
    slot.disparity[:] = 5.0
    return slot


def _rotate(tf: TransformRecord, v: tuple[float, float, float]) -> np.ndarray:
    x, y, z, w = tf.rotation_xyzw
    r = quat_mul(quat_mul((x, y, z, w), (*v, 0.0)), (-x, -y, -z, w))
    return np.round(np.array(r[:3]), 9)


def _cfg(tmp_path: Path, **over: object) -> Config:
    return with_overrides(
        Config(), {"recorder.directory": str(tmp_path), "recorder.fsync": "off",
                   "recorder.min_free_mb": 0.0, **over},
    )  # fmt: skip


def test_tf_tree_read_back_from_the_file(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, **{"camera.mount_xyz_m": [0.4, -0.05, -0.2],
                            "camera.mount_rpy_deg": [0.0, 90.0, 0.0]})  # fmt: skip
    sink = open_sink(cfg, tmp_path / "tf.mcap")
    # ArduSub: heading east (yaw 90 deg in NED), nose 10 deg up, 12.5 m deep
    pose = Pose(0, roll_rad=0.0, pitch_rad=math.radians(10), yaw_rad=math.pi / 2, depth_m=12.5)
    try:
        assert sink.write_frame(_slot(0), RIG, pose)  # type: ignore[arg-type]
        assert sink.write_frame(_slot(1), RIG)  # type: ignore[arg-type]
    finally:
        sink.close()
    r = open_recording(tmp_path / "tf.mcap")
    by_stamp: dict[int, dict[tuple[str, str], TransformRecord]] = {}
    for _, _, msg in r.messages((TF,)):
        tf, stamp = codec.decode_transform(msg.data)
        by_stamp.setdefault(stamp, {})[(tf.parent_frame_id, tf.child_frame_id)] = tf
    first, second = by_stamp[10**9], by_stamp[2 * 10**9]
    chain = [("base_link", "stereo_left"), ("stereo_left", "stereo_right"), ("odom", "base_link")]
    assert sorted(first) == sorted(chain)
    assert sorted(second) == sorted(chain[:2])  # no pose, no odom -> base_link
    mount = first[chain[0]]
    assert mount.translation_m == pytest.approx((0.4, -0.05, -0.2))
    # a forward camera pitched 90 deg looks down: its optical axis (z) is base_link's -z
    # (FLU), the image's x (right) is the vehicle's right (-y), the image's top is the bow
    # (image y, down the picture, points aft: -x)
    assert _rotate(mount, (0, 0, 1)).tolist() == [0, 0, -1]
    assert _rotate(mount, (1, 0, 0)).tolist() == [0, -1, 0]
    assert _rotate(mount, (0, 1, 0)).tolist() == [-1, 0, 0]
    assert first[chain[1]].translation_m == pytest.approx((0.12, 0.0, 0.0))
    odom = first[chain[2]]
    assert odom.translation_m == pytest.approx((0.0, 0.0, -12.5))  # ENU: z up, so -depth
    fwd = _rotate(odom, (1, 0, 0))  # base_link x in odom (ENU): east, tipped 10 deg up
    assert fwd == pytest.approx([math.cos(math.radians(10)), 0, math.sin(math.radians(10))])
    assert _rotate(odom, (0, 0, 1))[2] > 0.98  # base_link's z stays up (FLU, not FRD)


def test_default_mount_looks_forward(tmp_path: Path) -> None:
    sink = open_sink(_cfg(tmp_path), tmp_path / "m.mcap")
    try:
        assert sink.write_frame(_slot(0), RIG)  # type: ignore[arg-type]
    finally:
        sink.close()
    (msg,) = [m for _, _, m in open_recording(tmp_path / "m.mcap").messages((TF,))
              if codec.decode_transform(m.data)[0].parent_frame_id == "base_link"]  # fmt: skip
    tf, _ = codec.decode_transform(msg.data)
    assert tf.translation_m == (0.0, 0.0, 0.0)
    assert _rotate(tf, (0, 0, 1)).tolist() == [1, 0, 0]  # optical axis along base_link x


def test_write_frame_is_false_once_stopped_and_durable_writes_the_chunk(tmp_path: Path) -> None:
    free = [10**12]
    sink = open_sink(_cfg(tmp_path, **{"recorder.min_free_mb": 1.0}), tmp_path / "d.mcap",
                     free_space=lambda _d: free[0])  # fmt: skip
    try:
        assert sink.write_frame(_slot(0), RIG) is True  # type: ignore[arg-type]
        assert sink.write_frame(_slot(1), RIG, durable=True) is True  # type: ignore[arg-type]
        live = open_recording(tmp_path / "d.mcap", stream=True)  # still open, not indexed
        assert [f.seq for f in live.frames(())] == [0, 1]
        free[0] = 0
        assert sink.write_frame(_slot(2), RIG, durable=True) is False  # type: ignore[arg-type]
        st = sink.status()
        assert st["state"] == "stopped_low_disk" and "min_free_mb" in st["reason"]
        assert st["frames"] == 2 and st["frames_lost"] == 0
    finally:
        sink.close()
    assert [f.seq for f in open_recording(tmp_path / "d.mcap").frames(())] == [0, 1]


def test_output_names(tmp_path: Path) -> None:
    sec = RecorderConfig(directory=str(tmp_path / "recordings"))
    assert recording_target(sec, tmp_path / "run.mcap") == (tmp_path, "run")
    utc = time.strftime("%Y%m%dT%H", time.gmtime())
    d, stem = recording_target(sec, None)
    assert d == tmp_path / "recordings" and stem.startswith(utc) and stem.endswith("Z")
    (tmp_path / "recordings").mkdir()
    (tmp_path / "recordings" / f"{stem}.mcap").write_bytes(b"")  # a run in the same second
    d2, stem2 = recording_target(sec, None)
    assert stem2 != stem and not (d2 / f"{stem2}.mcap").exists()
    assert stem2 == f"{stem}_2" or not stem2.startswith(stem)  # (or the clock moved on)
    assert recording_target(sec, tmp_path)[0] == tmp_path  # -o DIR: <UTC>.mcap in it
    with pytest.raises(ConfigError, match=r"an \.mcap file"):
        recording_target(sec, tmp_path / "run.bag")


@pytest.mark.parametrize("existing", ["run.mcap", "run-0001.mcap"])
def test_an_existing_output_is_a_clear_error(
    tmp_path: Path, existing: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / existing).write_bytes(b"earlier")
    with pytest.raises(ConfigError, match="never overwritten"):
        recording_target(RecorderConfig(), tmp_path / "run.mcap")
    assert cli.main(["run", "--frames", "1", "-o", str(tmp_path / "run.mcap"), "--quiet"]) == 2
    assert f"{existing} exists; recordings are never overwritten" in capsys.readouterr().err
    assert (tmp_path / existing).read_bytes() == b"earlier"
