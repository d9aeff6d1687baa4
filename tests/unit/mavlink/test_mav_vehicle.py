"""Vehicle state: autopilot discovery, armed, depth, nearest pose, link lost, clocks."""

from __future__ import annotations

import math

import pytest

from edge.core.config import MavlinkConfig
from firmware_interface.mavlink import messages as M
from firmware_interface.mavlink.vehicle import VehicleTracker

S = 1_000_000_000
SUB_HB = M.Heartbeat(1, 1, 12, 3, M.MAV_MODE_FLAG_SAFETY_ARMED, 19, 4)


def tracker(**kw: object) -> VehicleTracker:
    """A tracker with the runtime's settings (the [mavlink] defaults) unless ``kw`` says."""
    m = MavlinkConfig()
    kw = {"heartbeat_timeout_s": m.heartbeat_timeout_s,
          "water_density_kg_m3": m.water_density_kg_m3, **kw}  # fmt: skip
    return VehicleTracker(**kw)  # type: ignore[arg-type]


def test_learns_the_autopilot_not_a_gcs_or_camera() -> None:
    t = tracker()
    t.feed(M.Heartbeat(255, 190, M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4), 0)
    t.feed(M.Heartbeat(1, 100, M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0, 4), 0)
    assert t.autopilot_sysid == 0
    t.feed(SUB_HB, 1 * S)
    assert t.autopilot_sysid == 1 and t.state(1 * S).armed and t.link_ok(1 * S)
    t.feed(M.Heartbeat(2, 1, 12, 3, 0, 0, 4), 1 * S)  # another vehicle: ignored
    assert t.autopilot_sysid == 1 and t.state(1 * S).armed


def test_link_lost_after_two_and_a_half_seconds() -> None:
    """ArduSub beats at 1 Hz: one lost heartbeat is tolerated, and "lost" is seen within
    3 s of the last one."""
    t = tracker()
    t.feed(SUB_HB, 0)
    assert t.link_ok(2 * S) and t.link_ok(int(2.5 * S))
    assert not t.link_ok(int(2.5 * S) + 1) and not t.state(3 * S).armed


def sp2(press_hpa: float) -> M.ScaledPressure2:
    return M.ScaledPressure2(1, 1, 0, press_hpa, 1234)


def test_depth_from_pressure_learns_the_surface_at_start() -> None:
    """Hand-computed: a 1000.0 hPa day (not 1013.25) and fresh water (997 kg/m^3):
    1097.8 hPa is (97.8 * 100) / (997 * 9.80665) = 1.0003 m."""
    t = tracker(autopilot_sysid=1, water_density_kg_m3=997.0)
    for k, p in enumerate((1000.2, 999.8, 1000.0, 1000.1)):
        assert not t.feed(sp2(p), k * S)  # learning: no depth yet
    assert t.feed(sp2(999.9), 4 * S)  # the fifth: median 1000.0, depth -0.001 m
    assert t.state(4 * S).pose.depth_m == pytest.approx(-10.0 / (997 * 9.80665))  # -0.1 hPa
    assert t.surface_hpa == pytest.approx(1000.0) and not t.surface_assumed
    assert t.feed(sp2(1097.8), 6 * S)
    st = t.state(6 * S)
    assert st.pose.depth_m == pytest.approx(9780.0 / (997.0 * 9.80665))
    assert st.pose.depth_m == pytest.approx(1.0003, abs=1e-4)
    assert st.water_temp_c == pytest.approx(12.34) and t.depth_source == "pressure"
    # salt water, the same pressure: shallower (1025 kg/m^3): 0.9730 m
    u = tracker(autopilot_sysid=1, surface_pressure_hpa=1000.0)
    u.feed(sp2(1097.8), 0)
    assert u.state(0).pose.depth_m == pytest.approx(0.97297, abs=1e-4)


def test_start_under_water_takes_the_standard_atmosphere() -> None:
    """A restart at 10 m: 2018 hPa cannot be air; 1013.25 is taken, not "surfaced"."""
    t = tracker(autopilot_sysid=1)
    for k in range(5):
        t.feed(sp2(2018.0), k * S)
    assert t.surface_assumed and t.surface_hpa == 1013.25
    assert t.state(5 * S).pose.depth_m == pytest.approx((2018.0 - 1013.25) * 100 / (1025 * 9.80665))


def test_ardusubs_own_depth_wins_over_raw_pressure() -> None:
    """GLOBAL_POSITION_INT.relative_alt (ArduSub's depth, from its calibrated sensor) wins;
    raw pressure takes over only when no relative_alt came for 3 s."""
    t = tracker(autopilot_sysid=1, surface_pressure_hpa=1013.25)
    press = 1013.25 + 10.0 * 1025 * 9.80665 / 100
    t.feed(sp2(press), 1 * S)
    assert t.state(1 * S).pose.depth_m == pytest.approx(10.0)
    t.feed(M.GlobalPositionInt(1, 1, 0, 475000000, 85000000, -3000, -3200, 0), 2 * S)
    assert t.state(2 * S).pose.depth_m == pytest.approx(3.2) and t.depth_source == "autopilot"
    t.feed(sp2(press), int(4.9 * S))  # ArduSub's reading is 2.9 s old: it still wins
    assert t.state(5 * S).pose.depth_m == pytest.approx(3.2)
    t.feed(sp2(press), int(5.1 * S))
    assert t.state(6 * S).pose.depth_m == pytest.approx(10.0) and t.depth_source == "pressure"
    with pytest.raises(ValueError, match="density"):
        tracker(water_density_kg_m3=1.0)


def test_pose_at_is_nearest_in_a_fixed_ring() -> None:
    t = tracker(autopilot_sysid=1, ring_size=4)
    assert t.pose_at(0) is None
    for k in range(10):
        t.feed(M.Attitude(1, 1, 0, 0.0, 0.0, float(k)), k * S)
    assert t.pose_at(int(7.4 * S)).yaw_rad == 7.0  # type: ignore[union-attr]
    assert t.pose_at(int(7.6 * S)).yaw_rad == 8.0  # type: ignore[union-attr]
    assert t.pose_at(0).yaw_rad == 6.0  # type: ignore[union-attr]  # only the last 4 kept
    t.feed(M.Attitude(9, 1, 0, 0.0, 0.0, 99.0), 20 * S)  # not the autopilot
    assert t.pose_at(20 * S).yaw_rad == 9.0  # type: ignore[union-attr]


def test_boot_times_map_onto_the_local_clock() -> None:
    t = tracker(autopilot_sysid=1)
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


def reply(t: VehicleTracker, true_offset_ns: int, sent_ns: int, out_ns: int, back_ns: int) -> None:
    """A TIMESYNC round trip: asked at ``sent_ns``, ``out_ns`` to the autopilot (which
    answers with its clock, ``local + true_offset_ns``), ``back_ns`` back."""
    tc1 = sent_ns + out_ns + true_offset_ns
    t.timesync_reply(M.Timesync(1, 1, tc1=tc1, ts1=sent_ns), sent_ns + out_ns + back_ns)


def test_a_reply_that_waited_in_a_queue_does_not_move_the_offset() -> None:
    """The offset is the midpoint of the shortest round trip kept: a reply 2 s late (1.9 s
    of it in the camera's queue) is off by 0.95 s and is not taken over a 20 ms one; a first
    reply that long waits for three; a reboot (intervals that do not overlap) starts again."""
    MS, truth = 1_000_000, 100 * S
    t = tracker(autopilot_sysid=1)
    reply(t, truth, 10 * S, 100 * MS, 1_900 * MS)  # 2 s, most of it on the way back
    assert t.state(13 * S).clock_offset_ns is None and not t.timesync_settled
    reply(t, truth, 11 * S, 1_400 * MS, 300 * MS)  # 1.7 s: +550 ms
    assert t.state(13 * S).clock_offset_ns is None
    reply(t, truth, 12 * S, 1_000 * MS, 1_200 * MS)  # three long ones: the shortest is taken
    got = t.state(15 * S).clock_offset_ns
    assert got is not None and got - truth == 550 * MS and not t.timesync_settled
    reply(t, truth, 20 * S, 15 * MS, 5 * MS)  # a good one: within 10 ms (half of 20)
    assert abs(t.state(21 * S).clock_offset_ns - truth) <= 10 * MS  # type: ignore[operator]
    assert t.timesync_settled
    reply(t, truth, 30 * S, 50 * MS, 1_950 * MS)  # later late ones change nothing
    reply(t, truth, 40 * S, 1_990 * MS, 10 * MS)
    assert abs(t.state(41 * S).clock_offset_ns - truth) <= 10 * MS  # type: ignore[operator]
    rebooted = truth - 95 * S  # the autopilot restarted: its clock is 95 s behind
    reply(t, rebooted, 50 * S, 10 * MS, 10 * MS)
    assert abs(t.state(51 * S).clock_offset_ns - rebooted) <= 10 * MS  # type: ignore[operator]
    # a first reply within the trusted round trip is taken at once
    t2 = tracker(autopilot_sysid=1)
    reply(t2, truth, 10 * S, 100 * MS, 100 * MS)
    assert abs(t2.state(11 * S).clock_offset_ns - truth) <= 100 * MS  # type: ignore[operator]
    assert t2.timesync_settled


def test_quaternion_and_validation() -> None:
    t = tracker(autopilot_sysid=1)
    t.feed(M.Attitude(1, 1, 0, 0.0, 0.0, math.pi), 0)
    w, _x, _y, z = t.pose_at(0).quaternion()  # type: ignore[union-attr]
    assert w == pytest.approx(0.0, abs=1e-9) and z == pytest.approx(1.0)
    with pytest.raises(ValueError):
        tracker(ring_size=0)
