"""Failsafes over the wire (pymavlink, speedup 10): offboard setpoint loss, battery low -> RTL."""

from __future__ import annotations

import math
import time

from tests.sitl.conftest import M

PX4_HOLD, PX4_OFFBOARD, PX4_RTL = 50593792, 393216, 84148224


def _airborne(gcs, alt_amsl=488.0 + 10.0):
    assert gcs.heartbeat() is not None
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, *[math.nan] * 6) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, alt_amsl) == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT", 30, lambda m: m.custom_mode == PX4_HOLD and m.base_mode & 128) is not None


def _stream(gcs, seconds, vn=2.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3527,
                                                        0, 0, 0, vn, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(0.05)


def test_offboard_setpoint_loss_switches_to_hold(px4_fleet_factory, gcs_factory):
    fleet, port = px4_fleet_factory(speedup=10.0)
    gcs = gcs_factory(f"udpin:127.0.0.1:{port}")
    _airborne(gcs)
    _stream(gcs, 0.3)
    gcs.conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 129, 6, 0, 0, 0, 0, 0)
    _stream(gcs, 1.0)
    assert fleet.vehicles[0].ap.mode.name == "OFFBOARD"     # streaming at 20 Hz keeps it there
    assert fleet.vehicles[0].ap.state.vn_m_s > 1.5
    # stop streaming: > COM_OF_LOSS_T of vehicle time (and > 0.5 s wall) later it holds
    text = gcs.wait("STATUSTEXT", 10, lambda m: "signal lost" in m.text.lower())
    assert text is not None and text.severity <= M.MAV_SEVERITY_CRITICAL
    assert gcs.wait("HEARTBEAT", 5, lambda m: m.custom_mode == PX4_HOLD) is not None
    assert gcs.wait("LOCAL_POSITION_NED", 10, lambda m: abs(m.vx) < 0.1) is not None  # stopped


def test_low_battery_returns_to_launch(px4_fleet_factory, gcs_factory):
    fleet, port = px4_fleet_factory(speedup=10.0, battery_full_s=120.0)
    gcs = gcs_factory(f"udpin:127.0.0.1:{port}")
    _airborne(gcs)
    first = gcs.wait("BATTERY_STATUS", 5)
    text = gcs.wait("STATUSTEXT", 30, lambda m: "battery" in m.text.lower())
    assert text is not None
    assert gcs.wait("HEARTBEAT", 5, lambda m: m.custom_mode == PX4_RTL) is not None
    low = gcs.wait("BATTERY_STATUS", 5)
    assert low.battery_remaining <= 16 < first.battery_remaining
    assert low.voltages[0] < first.voltages[0]
    # RTL lands at home and disarms
    landed = gcs.wait("HEARTBEAT", 60, lambda m: not m.base_mode & 128)
    assert landed is not None and fleet.vehicles[0].ap.state.on_ground
