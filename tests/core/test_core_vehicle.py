"""Constant-speed heading-rate kinematics, eqs. 14-18."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import poses, turn_rates, vehicles

from sarplanner.core import ConstantSpeedVehicle, Pose
from sarplanner.core.vehicle import arc, measured_heading_rad

UAV = ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=1.1607)  # the paper's UAV
dts = st.floats(0.01, 10.0)


def eq14_16(x, y, theta, v, u, dt):
    """Eqs. 14-16 as printed (u != 0)."""
    return (x + 2 * v / u * math.sin(u * dt / 2) * math.cos(theta + u * dt / 2),
            y + 2 * v / u * math.sin(u * dt / 2) * math.sin(theta + u * dt / 2),
            theta + u * dt)


def eq17_18(x, y, theta, v, dt):
    """Eqs. 17-18 (u = 0) and eq. 16 with u = 0."""
    return (x + v * dt * math.cos(theta), y + v * dt * math.sin(theta), theta)


def as_tuple(p: Pose):
    return (p.east_m, p.north_m, p.heading_rad)


def test_quarter_turn_hand_computed():
    # V = 10 m/s, u = pi/2 rad/s for 1 s from heading east: a quarter circle of radius 20/pi
    # m to the left, ending at (R, R) heading north.
    v = ConstantSpeedVehicle(speed_m_s=10.0, max_turn_rate_rad_s=2.0)
    p = v.step(Pose(east_m=0.0, north_m=0.0, heading_rad=0.0, alt_m=100.0), math.pi / 2, 1.0)
    r = 20.0 / math.pi
    assert p.east_m == pytest.approx(r, rel=1e-14)
    assert p.north_m == pytest.approx(r, rel=1e-14)
    assert p.heading_rad == pytest.approx(math.pi / 2, rel=1e-15)
    assert p.alt_m == 100.0


def test_straight_hand_computed():
    p = UAV.step(Pose(east_m=10.0, north_m=-5.0, heading_rad=math.pi / 3, alt_m=250.0), 0.0, 2.0)
    assert p.east_m == pytest.approx(10.0 + 100.0 * 0.5, rel=1e-15)
    assert p.north_m == pytest.approx(-5.0 + 100.0 * math.sqrt(3) / 2, rel=1e-15)
    assert p.heading_rad == math.pi / 3


@settings(max_examples=50, deadline=None)
@given(poses(), vehicles(), turn_rates(), dts)
def test_step_is_eqs_14_to_16(pose, vehicle, u, dt):
    uc = float(np.clip(u, -vehicle.max_turn_rate_rad_s, vehicle.max_turn_rate_rad_s))
    got = as_tuple(vehicle.step(pose, u, dt))
    if abs(uc * dt) > 1e-6:
        expected = eq14_16(pose.east_m, pose.north_m, pose.heading_rad, vehicle.speed_m_s, uc, dt)
    else:  # eq. 14-15 lose digits here; eq. 17-18 plus the first-order heading change
        expected = eq17_18(pose.east_m, pose.north_m, pose.heading_rad + uc * dt / 2, vehicle.speed_m_s, dt)
        expected = (expected[0], expected[1], pose.heading_rad + uc * dt)
    assert got[0] == pytest.approx(expected[0], abs=1e-9 * (1 + abs(pose.east_m)) + 1e-6)
    assert got[1] == pytest.approx(expected[1], abs=1e-9 * (1 + abs(pose.north_m)) + 1e-6)
    assert got[2] == pytest.approx(pose.heading_rad + uc * dt, rel=1e-15, abs=1e-15)  # eq. 16


@pytest.mark.parametrize("u", [1e-3, 1e-6, 1e-9, 1e-12, -1e-9, 0.0])
def test_small_turn_rates_reduce_to_eqs_17_18(u):
    pose = Pose(east_m=100.0, north_m=200.0, heading_rad=2.0, alt_m=250.0)
    got = as_tuple(UAV.step(pose, u, 1.0))
    straight = eq17_18(100.0, 200.0, 2.0, 50.0, 1.0)
    # the difference from the straight line is V dt^2 u / 2 to first order
    bound = 50.0 * abs(u) / 2 * 1.01 + 1e-12
    assert math.hypot(got[0] - straight[0], got[1] - straight[1]) <= bound
    assert got[2] == 2.0 + u
    if u == 0.0:
        assert got == pytest.approx(straight, rel=1e-15)
    for v in got:
        assert math.isfinite(v)


@pytest.mark.parametrize("u", [0.5, 1e-2, 1e-4])
def test_sinc_form_equals_the_printed_form(u):
    pose = Pose(east_m=-30.0, north_m=7.0, heading_rad=-1.0, alt_m=250.0)
    got = as_tuple(UAV.step(pose, u, 1.0))
    assert got == pytest.approx(eq14_16(-30.0, 7.0, -1.0, 50.0, u, 1.0), rel=1e-12)


@settings(max_examples=50, deadline=None)
@given(poses(), vehicles(), turn_rates(), dts)
def test_steps_keep_speed(pose, vehicle, u, dt):
    p = vehicle.step(pose, u, dt)
    chord = math.hypot(p.east_m - pose.east_m, p.north_m - pose.north_m)
    vdt = vehicle.speed_m_s * dt
    assert chord <= vdt * (1 + 1e-12) + 1e-9
    uc = float(np.clip(u, -vehicle.max_turn_rate_rad_s, vehicle.max_turn_rate_rad_s))
    # the chord of an arc of length V dt and turning angle uc dt: V dt |sinc(uc dt / 2)|
    half = uc * dt / 2
    expected = vdt * (abs(math.sin(half) / half) if half != 0 else 1.0)
    assert chord == pytest.approx(expected, rel=1e-9, abs=1e-6)
    if uc == 0.0:  # straight: exact but for the round-off of the positions (at 8 km, 1.8e-12 m)
        far = max(abs(pose.east_m), abs(pose.north_m), abs(p.east_m), abs(p.north_m))
        assert chord == pytest.approx(vdt, rel=1e-12, abs=4 * math.ulp(far))


@settings(max_examples=50, deadline=None)
@given(poses(), vehicles(), st.floats(1e-3, 3.0), st.floats(0.05, 2.0))
def test_positive_turn_rates_turn_left(pose, vehicle, u, dt):
    uc = min(u, vehicle.max_turn_rate_rad_s)
    if uc * dt < 1e-3 or uc * dt > math.pi:  # within half a turn "left" is unambiguous
        return
    p = vehicle.step(pose, u, dt)
    hx, hy = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    dx, dy = p.east_m - pose.east_m, p.north_m - pose.north_m
    assert hx * dy - hy * dx > 0  # the displacement is to the left of the initial heading (CCW)
    assert p.heading_rad > pose.heading_rad
    # and the vehicle stays on the circle of radius V/u centred to its left
    radius = vehicle.speed_m_s / uc
    ce, cn = pose.east_m - radius * hy, pose.north_m + radius * hx
    assert math.hypot(p.east_m - ce, p.north_m - cn) == pytest.approx(radius, rel=1e-9, abs=1e-6)
    # mirror image: -u turns right by the same amount
    q = vehicle.step(pose, -u, dt)
    assert hx * (q.north_m - pose.north_m) - hy * (q.east_m - pose.east_m) < 0
    assert q.heading_rad == pytest.approx(2 * pose.heading_rad - p.heading_rad, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(poses(), vehicles(), st.floats(0.0, 100.0), dts)
def test_turn_rates_are_clamped_at_u_max(pose, vehicle, excess, dt):
    umax = vehicle.max_turn_rate_rad_s
    for sign in (1.0, -1.0):
        beyond = vehicle.step(pose, sign * (umax + excess), dt)
        at = vehicle.step(pose, sign * umax, dt)
        assert as_tuple(beyond) == as_tuple(at)
        assert beyond.heading_rad == pytest.approx(pose.heading_rad + sign * umax * dt, abs=1e-12)
    assert float(vehicle.clamp(umax + excess)) == umax
    assert float(vehicle.clamp(-umax - excess)) == -umax


def test_paper_u_max_is_a_6g_turn_at_50_m_s():
    # lateral acceleration V u = 50 * 1.1607 = 58.0 m/s^2 = 5.9 g
    assert UAV.speed_m_s * UAV.max_turn_rate_rad_s / 9.80665 == pytest.approx(5.92, abs=0.01)


@settings(max_examples=50, deadline=None)
@given(poses(), vehicles(), st.lists(turn_rates(), min_size=1, max_size=8), dts)
def test_step_many_and_rollout_agree_with_step(pose, vehicle, us, dt):
    e, n, h = vehicle.step_many(pose, np.asarray(us), dt)
    for i, u in enumerate(us):
        p = vehicle.step(pose, u, dt)
        assert (e[i], n[i], h[i]) == (p.east_m, p.north_m, p.heading_rad)
    poses_ = vehicle.rollout(pose, us, dt)
    assert len(poses_) == len(us)
    cur = pose
    for u, p in zip(us, poses_, strict=True):
        cur = vehicle.step(cur, u, dt)
        assert p == cur
        assert p.alt_m == pose.alt_m


def test_full_circle_returns_home():
    v = ConstantSpeedVehicle(speed_m_s=20.0, max_turn_rate_rad_s=1.0)
    start = Pose(east_m=5.0, north_m=5.0, heading_rad=0.3, alt_m=50.0)
    n = 64
    end = v.rollout(start, [2 * math.pi / n] * n, 1.0)[-1]
    assert end.east_m == pytest.approx(5.0, abs=1e-9) and end.north_m == pytest.approx(5.0, abs=1e-9)
    assert end.heading_rad == pytest.approx(0.3 + 2 * math.pi, abs=1e-12)


@pytest.mark.parametrize("kwargs", [dict(speed_m_s=0.0, max_turn_rate_rad_s=1.0),
                                    dict(speed_m_s=-1.0, max_turn_rate_rad_s=1.0),
                                    dict(speed_m_s=1.0, max_turn_rate_rad_s=-0.1)])
def test_invalid_vehicles(kwargs):
    with pytest.raises(ValueError):
        ConstantSpeedVehicle(**kwargs)


# -- the one copy of the arc and of the measured heading ----------------------------------------------
@pytest.mark.parametrize("u", [-0.3, -1e-9, 0.0, 1e-7, 0.05, 1.1607])
@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5])
def test_arc_is_eqs_14_to_18_and_broadcasts(theta, u):
    de, dn, h = arc(theta, u, 50.0, 2.0)
    x, y, h_ref = eq14_16(0.0, 0.0, theta, 50.0, u, 2.0) if u else eq17_18(0.0, 0.0, theta, 50.0, 2.0)
    assert (float(de), float(dn), float(h)) == pytest.approx((x, y, h_ref), abs=1e-9)
    many = arc(np.full(3, theta), np.array([u, 0.0, -u]), 50.0, 2.0)
    assert [float(a[0]) for a in many] == pytest.approx([float(de), float(dn), float(h)], abs=1e-12)


@given(theta=st.floats(-10.0, 10.0), u=st.floats(-2.0, 2.0), dt=dts)
@settings(max_examples=300, deadline=None)
def test_arc_of_two_floats_is_the_array_arc_in_floats(theta, u, dt):
    # Python floats take math's functions (the bundled fleet's physics), arrays numpy's: same numbers
    scalar = arc(theta, u, 50.0, dt)
    assert all(type(x) is float for x in scalar)
    array = arc(np.array([theta]), np.array([u]), 50.0, dt)
    assert list(scalar) == pytest.approx([float(a[0]) for a in array], rel=1e-12, abs=1e-12)


def test_the_vehicle_model_steps_along_the_arc():
    pose = Pose(east_m=3.0, north_m=-4.0, heading_rad=0.7, alt_m=100.0)
    de, dn, h = arc(np.float64(pose.heading_rad), 0.4, UAV.speed_m_s, 1.5)   # the array path, as step's
    assert as_tuple(UAV.step(pose, 0.4, 1.5)) == (3.0 + float(de), -4.0 + float(dn), float(h))


@pytest.mark.parametrize(("vn", "ve", "hdg", "theta"), [
    (0.0, 10.0, 0.0, 0.0),                  # flying east: the course, whatever the nose says
    (-10.0, 0.0, None, -math.pi / 2),       # flying south
    (0.0, 1.0, 180.0, 0.0),                 # just fast enough for a course
    (0.1, 0.0, 90.0, 0.0),                  # hovering, nose east: the compass
    (0.0, 0.0, 0.0, math.pi / 2),           # hovering, nose north
    (0.0, 0.0, None, 0.0),                  # no compass
    (0.0, 0.0, float("nan"), 0.0),
])
def test_measured_heading_is_the_course_when_moving_else_the_compass(vn, ve, hdg, theta):
    assert measured_heading_rad(vn, ve, hdg) == pytest.approx(theta, abs=1e-12)
