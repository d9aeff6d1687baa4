"""Vehicle state: autopilot discovery, armed, depth, nearest pose, link lost, clocks."""

from __future__ import annotations

import math

import pytest

from firmware_interface.mavlink import messages as M
from firmware_interface.mavlink.vehicle import VehicleTracker

S = 1_000_000_000
SUB_HB = M.Heartbeat(1, 1, 12, 3, M.MAV_MODE_FLAG_SAFETY_ARMED, 19, 4)


def test_learns_the_autopilot_not_a_gcs_or_camera() -> None:
    t = VehicleTracker()
    t.feed(M.Heartbeat(255, 190, M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4), 0)
    t.feed(M.Heartbeat(1, 100, M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0, 4), 0)
    assert t.autopilot_sysid == 0
    t.feed(SUB_HB, 1 * S)
    assert t.autopilot_sysid == 1 and t.state(1 * S).armed and t.link_ok(1 * S)
    t.feed(M.Heartbeat(2, 1, 12, 3, 0, 0, 4), 1 * S)  # another vehicle: ignored
    assert t.autopilot_sysid == 1 and t.state(1 * S).armed


def test_link_lost_after_five_seconds() -> None:
    t = VehicleTracker()
    t.feed(SUB_HB, 0)
    assert t.link_ok(5 * S)
    assert not t.link_ok(5 * S + 1) and not t.state(6 * S).armed


def test_depth_from_scaled_pressure2() -> None:
    t = VehicleTracker(autopilot_sysid=1)
    press = 1013.25 + 10.0 * 1025 * 9.80665 / 100
    t.feed(M.ScaledPressure2(1, 1, 0, press, 1234), 1 * S)
    st = t.state(1 * S)
    assert st.pose.depth_m == pytest.approx(10.0) and st.water_temp_c == pytest.approx(12.34)
    t.feed(M.GlobalPositionInt(1, 1, 0, 475000000, 85000000, -3000, -3000, 0), 2 * S)
    assert t.state(2 * S).pose.depth_m == pytest.approx(10.0)  # the pressure sensor wins
    u = VehicleTracker(autopilot_sysid=1)
    u.feed(M.GlobalPositionInt(1, 1, 0, 475000000, 85000000, -3000, -3000, 0), 2 * S)
    assert u.state(2 * S).pose.depth_m == pytest.approx(3.0)


def test_pose_at_is_nearest_in_a_fixed_ring() -> None:
    t = VehicleTracker(autopilot_sysid=1, ring_size=4)
    assert t.pose_at(0) is None
    for k in range(10):
        t.feed(M.Attitude(1, 1, 0, 0.0, 0.0, float(k)), k * S)
    assert t.pose_at(int(7.4 * S)).yaw_rad == 7.0  # type: ignore[union-attr]
    assert t.pose_at(int(7.6 * S)).yaw_rad == 8.0  # type: ignore[union-attr]
    assert t.pose_at(0).yaw_rad == 6.0  # type: ignore[union-attr]  # only the last 4 kept
    t.feed(M.Attitude(9, 1, 0, 0.0, 0.0, 99.0), 20 * S)  # not the autopilot
    assert t.pose_at(20 * S).yaw_rad == 9.0  # type: ignore[union-attr]


def test_boot_times_map_onto_the_local_clock() -> None:
    t = VehicleTracker(autopilot_sysid=1)
    # SYSTEM_TIME: autopilot booted 100 s before our clock's zero... roughly
    t.feed(M.SystemTime(1, 1, 1_700_000_000_000_000, 150_000), 50 * S)
    t.feed(M.Attitude(1, 1, 149_500, 0.0, 0.0, 1.0), 50 * S + 10)
    assert t.pose_at(0).stamp_ns == 49_500_000_000  # type: ignore[union-attr]
    # TIMESYNC reply: our request at 60 s, reply at 60.2 s, autopilot said 160.1 s
    t.timesync_reply(M.Timesync(1, 1, tc1=160_100_000_000, ts1=60 * S), 60 * S + 200_000_000)
    assert t.state(61 * S).clock_offset_ns == 100 * S
    t.feed(M.SystemTime(1, 1, 0, 999_000), 61 * S)  # TIMESYNC is preferred from now on
    assert t.state(61 * S).clock_offset_ns == 100 * S
    t.feed(M.Attitude(1, 1, 160_500, 0.0, 0.0, 2.0), 61 * S)
    assert t.pose_at(61 * S).stamp_ns == 60_500_000_000  # type: ignore[union-attr]


def test_quaternion_and_validation() -> None:
    t = VehicleTracker(autopilot_sysid=1)
    t.feed(M.Attitude(1, 1, 0, 0.0, 0.0, math.pi), 0)
    w, _x, _y, z = t.pose_at(0).quaternion()  # type: ignore[union-attr]
    assert w == pytest.approx(0.0, abs=1e-9) and z == pytest.approx(1.0)
    with pytest.raises(ValueError):
        VehicleTracker(ring_size=0)
