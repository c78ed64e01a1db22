"""The pure heading-rate -> setpoint module: fields, masks, sign conventions, arc geometry."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from sarplanner.adapters.mavlink import setpoints as sp
from sarplanner.core.geodesy import LocalFrame

POS = sp.Position(lat_deg=47.4, lon_deg=8.55, rel_alt_m=100.0)
EAST, NORTH = 0.0, math.pi / 2          # ENU headings


def test_module_is_pure():
    code = ("import sys, sarplanner.adapters.mavlink.setpoints; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('pymavlink', 'asyncio', 'mavsdk')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_angle_conversion_is_compass_and_clockwise():
    assert sp.to_mavlink_course(NORTH, 0.0) == (0.0, -0.0)
    course, rate = sp.to_mavlink_course(EAST, 0.2)   # CCW +0.2 rad/s in ENU
    assert course == pytest.approx(90.0) and rate == pytest.approx(-0.2)
    assert sp.to_mavlink_course(-math.pi / 2)[0] == pytest.approx(180.0)
    assert sp.to_mavlink_course(math.pi)[0] == pytest.approx(270.0)
    assert 0.0 <= sp.to_mavlink_course(NORTH + 1e-15)[0] < 360.0


def test_measured_heading_from_velocity_or_compass():
    assert sp.measured_heading_rad(0.0, 10.0, 0.0) == pytest.approx(EAST)          # flying east
    assert sp.measured_heading_rad(-10.0, 0.0, None) == pytest.approx(-math.pi / 2)  # south
    assert sp.measured_heading_rad(0.1, 0.0, 90.0) == pytest.approx(EAST)          # hovering, nose east
    assert sp.measured_heading_rad(0.0, 0.0, None) == 0.0


def test_integrator_turns_ccw_on_vehicle_time_and_reanchors():
    it = sp.CourseIntegrator(max_lag_rad=0.0)
    it.reset(EAST, 100.0, 0.1)
    assert it.heading_at(100.0) == pytest.approx(EAST)
    assert it.heading_at(105.0) == pytest.approx(0.5)        # CCW: heading grows
    assert it.heading_at(99.0) == pytest.approx(EAST)        # never integrates backwards
    it.decide(-0.2, 0.3, 105.0)                               # re-anchor on the measured 0.3 rad
    assert it.heading_at(106.0) == pytest.approx(0.1)
    with pytest.raises(ValueError):
        it.decide(math.nan, 0.0, 107.0)


def test_integrator_keeps_a_bounded_lag():
    it = sp.CourseIntegrator(max_lag_rad=math.radians(20))
    it.reset(0.0, 0.0, 0.1)
    it.decide(0.1, 0.9, 10.0)                # command at 1.0, vehicle at 0.9: lag 0.1 kept
    assert it.heading_at(10.0) == pytest.approx(1.0)
    it.decide(0.1, -1.0, 20.0)               # command at 2.0, vehicle far behind: capped at 20 deg
    assert it.heading_at(20.0) == pytest.approx(-1.0 + math.radians(20))


@pytest.mark.parametrize("u", [-0.3, -0.05, 0.0, 1e-9, 0.05, 0.3])
@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5])
def test_arc_offset_matches_integrated_motion(theta, u):
    v, t, n = 20.0, 6.0, 6000
    e = nth = 0.0
    for i in range(n):
        h = theta + u * (i + 0.5) * t / n
        e += v * math.cos(h) * t / n
        nth += v * math.sin(h) * t / n
    de, dn = sp.arc_offset(theta, u, v, t)
    assert de == pytest.approx(e, abs=1e-3) and dn == pytest.approx(nth, abs=1e-3)


def test_px4_copter_velocity_along_course_with_yaw():
    s = sp.px4_copter_setpoint(EAST, 8.0, 30.0, sp.Position(lat_deg=47.4, lon_deg=8.55, rel_alt_m=30.0))
    assert isinstance(s, sp.LocalNedTarget)
    assert s.coordinate_frame == 1 and s.type_mask == 2503
    assert s.vx == pytest.approx(0.0, abs=1e-9) and s.vy == pytest.approx(8.0)   # NED: east is vy
    assert s.vz == pytest.approx(0.0) and s.yaw == pytest.approx(math.pi / 2)
    low = sp.px4_copter_setpoint(NORTH, 8.0, 30.0, sp.Position(lat_deg=47.4, lon_deg=8.55, rel_alt_m=20.0))
    assert low.vx == pytest.approx(8.0) and low.vz < 0       # below the search altitude: climb (NED up < 0)
    assert low.vz >= -sp.MAX_CLIMB_M_S


def test_ardupilot_copter_velocity_and_clockwise_yaw_rate():
    s = sp.ardupilot_copter_setpoint(NORTH, 0.2, 6.0, 30.0, sp.Position(lat_deg=0, lon_deg=0, rel_alt_m=31.0))
    assert s.coordinate_frame == 1 and s.type_mask == 1479
    assert s.vx == pytest.approx(6.0) and s.vy == pytest.approx(0.0, abs=1e-9)
    assert s.yaw_rate == pytest.approx(-0.2)                  # CCW planner rate -> negative on the wire
    assert s.vz > 0                                           # above: descend (NED down > 0)


def _carrot_local(s):
    return LocalFrame(lat_deg=POS.lat_deg, lon_deg=POS.lon_deg).to_local(s.lat_int / 1e7, s.lon_int / 1e7)[:2]


def test_px4_plane_carrot_on_the_arc_ahead():
    straight = sp.px4_plane_setpoint(NORTH, 0.0, 20.0, 120.0, POS, lookahead_s=8.0)
    assert isinstance(straight, sp.GlobalIntTarget)
    assert straight.coordinate_frame == 6 and straight.type_mask == 3576 and straight.alt == 120.0
    e, n = _carrot_local(straight)
    assert e == pytest.approx(0.0, abs=0.05) and n == pytest.approx(160.0, abs=0.05)
    left = sp.px4_plane_setpoint(NORTH, 0.1, 20.0, 120.0, POS, lookahead_s=8.0)
    e, n = _carrot_local(left)
    # on the arc of radius V/u = 200 m, 0.8 rad round, with its chord along the commanded course
    r, d = 200.0, 0.8
    ce, cn = sp.arc_offset(NORTH - d / 2, 0.1, 20.0, 8.0)
    assert (e, n) == pytest.approx((ce, cn), abs=0.05)
    assert math.hypot(e, n) == pytest.approx(2 * r * math.sin(d / 2), abs=0.05)
    assert math.atan2(n, e) == pytest.approx(NORTH, abs=1e-3)      # bearing = commanded course
    # the carrot lies on a circle of radius R through the vehicle (centre left of the start tangent)
    h0 = NORTH - d / 2
    cx, cy = -r * math.sin(h0), r * math.cos(h0)
    assert math.hypot(e - cx, n - cy) == pytest.approx(r, abs=0.05)


def test_carrot_is_capped_at_a_quarter_turn():
    e, n = sp.carrot_offset(EAST, 0.5, 20.0, 10.0)   # 5 rad asked for: capped at pi/2 of arc
    r = 20.0 / 0.5
    assert math.hypot(e, n) == pytest.approx(2 * r * math.sin(math.pi / 4))


def test_ardupilot_plane_heading_command_wrap_and_accel_limit():
    c = sp.ardupilot_plane_heading(NORTH, 0.1, 25.0, lead_s=3.0)
    assert c.command == 43002 and c.frame is None
    p1, p2, p3 = c.params[:3]
    assert p1 == 0.0                                   # course over ground
    assert p2 == pytest.approx((360.0 - math.degrees(0.3)) % 360.0)   # left of north, wrapped
    assert 0.0 <= p2 < 360.0
    assert p3 == pytest.approx(2.5)                   # V |u|
    assert sp.ardupilot_plane_heading(NORTH, 0.0, 25.0).params[2] == sp.MIN_LAT_ACCEL_M_S2
    assert sp.ardupilot_plane_heading(NORTH, 0.0, 25.0).params[1] == 0.0
    right = sp.ardupilot_plane_heading(NORTH, -0.05, 25.0, lead_s=3.0)
    assert right.params[1] == pytest.approx(math.degrees(0.15))
    big = sp.ardupilot_plane_heading(NORTH, 0.5, 25.0, lead_s=10.0)   # lead capped at 60 deg
    assert big.params[1] == pytest.approx(300.0) and big.params[2] == pytest.approx(12.5)


def test_ardupilot_plane_speed_altitude_and_reposition():
    s = sp.ardupilot_plane_speed(30.0)
    assert s.command == 43000 and s.params[:2] == (0.0, 30.0)
    a = sp.ardupilot_plane_altitude(150.0)
    assert a.command == 43001 and a.frame == 3 and a.params[6] == 150.0  # frame 3: every ArduPlane takes it
    r = sp.ardupilot_plane_reposition(NORTH, 0.0, 20.0, 150.0, POS, lookahead_s=8.0)
    assert r.command == 192 and r.frame == 6 and r.params[1] == 1.0 and r.params[6] == 150.0
    e, n = LocalFrame(lat_deg=POS.lat_deg, lon_deg=POS.lon_deg).to_local(r.params[4] / 1e7, r.params[5] / 1e7)[:2]
    assert (e, n) == pytest.approx((0.0, 160.0), abs=0.05)


@pytest.mark.parametrize("autopilot,airframe,kind,period", [
    ("px4", "copter", sp.LocalNedTarget, 0.1), ("ardupilot", "copter", sp.LocalNedTarget, 0.1),
    ("px4", "plane", sp.GlobalIntTarget, 0.2), ("ardupilot", "plane", sp.GuidedCommand, 0.5)])
def test_dispatch_per_family(autopilot, airframe, kind, period):
    cfg = sp.SetpointConfig(autopilot=autopilot, airframe=airframe, speed_m_s=20.0, alt_m=100.0)
    s = sp.guided_setpoint(cfg, EAST, 0.1, POS)
    assert isinstance(s, kind) and cfg.stream_period_s == period
    assert 1.0 / cfg.stream_period_s >= 2.0


def test_config_rejects_bad_values():
    with pytest.raises(ValueError):
        sp.SetpointConfig(autopilot="inav", airframe="copter", speed_m_s=5.0, alt_m=10.0)
    with pytest.raises(ValueError):
        sp.SetpointConfig(autopilot="px4", airframe="copter", speed_m_s=0.0, alt_m=10.0)
    with pytest.raises(ValueError):
        sp.SetpointConfig(autopilot="px4", airframe="plane", speed_m_s=5.0, alt_m=10.0, plane_steering="roll")


def test_the_integrator_drops_a_lag_left_from_turning_the_other_way():
    from sarplanner.adapters.mavlink.setpoints import CourseIntegrator

    c = CourseIntegrator(max_lag_rad=math.radians(45))
    c.decide(0.5, 0.0, 0.0)
    # one second later the vehicle has turned only 0.2 rad of the commanded 0.5: lag 0.3 rad
    c.decide(0.5, 0.2, 1.0)
    assert c.heading_at(1.0) == pytest.approx(0.5)      # same way: the lag is kept
    c.decide(-0.5, 0.4, 2.0)
    assert c.heading_at(2.0) == pytest.approx(0.4)      # reversed: anchored on the measured course


def test_arc_offset_is_the_vehicle_models_step():
    # one copy of eqs. 14-18: the carrot's arc is the arc the planner plans with
    from sarplanner.core.vehicle import ConstantSpeedVehicle, Pose

    vehicle = ConstantSpeedVehicle(speed_m_s=20.0, max_turn_rate_rad_s=1.0)
    for theta, u in [(0.3, 0.0), (1.0, 0.25), (-2.5, -0.7)]:
        p = vehicle.step(Pose(east_m=0.0, north_m=0.0, heading_rad=theta, alt_m=0.0), u, 6.0)
        assert sp.arc_offset(theta, u, 20.0, 6.0) == (p.east_m, p.north_m)
