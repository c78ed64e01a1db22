"""Local ENU frame (WGS-84) and compass <-> ENU heading conversions."""

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sarplanner.core import LocalFrame, compass_deg_to_enu_rad, enu_rad_to_compass_deg
from sarplanner.core.geodesy import wrap_pi

# Datums away from the poles (the ENU frame is fine there, the conversion back is not tested)
lats = st.floats(-85.0, 85.0)
lons = st.floats(-180.0, 180.0)
alts = st.floats(-100.0, 3000.0)
offsets_m = st.floats(-20_000.0, 20_000.0)
frames = st.builds(lambda la, lo, al: LocalFrame(lat_deg=la, lon_deg=lo, alt_m=al), lats, lons, alts)


def test_datum_is_the_origin():
    f = LocalFrame(lat_deg=-33.9, lon_deg=151.2, alt_m=42.0)
    e, n, u = f.to_local(-33.9, 151.2, 42.0)
    assert abs(e) < 1e-6 and abs(n) < 1e-6 and abs(u) < 1e-6
    la, lo, al = f.to_geodetic(0.0, 0.0, 0.0)
    assert la == pytest.approx(-33.9, abs=1e-12) and lo == pytest.approx(151.2, abs=1e-12)
    assert al == pytest.approx(42.0, abs=1e-6)


def test_hand_computed_small_offsets_on_the_equator():
    # On the equator one degree of longitude is a * pi / 180 (to first order); one arc-second of
    # latitude is M * pi / 648000 with the meridional radius M = a (1 - e^2) at the equator.
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    frame = LocalFrame(lat_deg=0.0, lon_deg=0.0)
    e, n, _ = frame.to_local(0.0, 1.0 / 3600.0)
    assert e == pytest.approx(a * math.pi / 648000.0, abs=1e-6)
    assert abs(n) < 1e-9
    e, n, _ = frame.to_local(1.0 / 3600.0, 0.0)
    assert n == pytest.approx(a * (1 - e2) * math.pi / 648000.0, abs=1e-3)
    assert abs(e) < 1e-9
    # straight up is up
    e, n, u = frame.to_local(0.0, 0.0, 100.0)
    assert (abs(e), abs(n), u) == (0.0, 0.0, pytest.approx(100.0, abs=1e-9))


@settings(max_examples=50, deadline=None)
@given(frames, offsets_m, offsets_m, st.floats(-200.0, 2000.0))
def test_round_trip_local_geodetic_local(frame, east, north, up):
    lat, lon, alt = frame.to_geodetic(east, north, up)
    e, n, u = frame.to_local(lat, lon, alt)
    assert abs(e - east) < 1e-3 and abs(n - north) < 1e-3 and abs(u - up) < 1e-3


@settings(max_examples=50, deadline=None)
@given(frames, st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-100.0, 2000.0))
def test_round_trip_geodetic_local_geodetic(frame, dlat, dlon, alt):
    lat = float(np.clip(frame.lat_deg + dlat, -89.0, 89.0))
    lon = frame.lon_deg + dlon
    e, n, u = frame.to_local(lat, lon, alt)
    la, lo, al = frame.to_geodetic(e, n, u)
    assert la == pytest.approx(lat, abs=1e-9)  # 1e-9 deg ~ 0.1 mm
    assert math.remainder(lo - lon, 360.0) == pytest.approx(0.0, abs=1e-9)
    assert al == pytest.approx(alt, abs=1e-3)


@settings(max_examples=50, deadline=None)
@given(frames, st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-100.0, 2000.0))
def test_agrees_with_pymap3d(frame, dlat, dlon, alt):
    lat = float(np.clip(frame.lat_deg + dlat, -89.0, 89.0))
    lon = frame.lon_deg + dlon
    ours = frame.to_local(lat, lon, alt)
    ref = pymap3d.geodetic2enu(lat, lon, alt, frame.lat_deg, frame.lon_deg, frame.alt_m)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-3)
    back = frame.to_geodetic(*ref)
    ref_back = pymap3d.enu2geodetic(*ref, frame.lat_deg, frame.lon_deg, frame.alt_m)
    assert back[0] == pytest.approx(ref_back[0], abs=1e-9)
    assert math.remainder(back[1] - ref_back[1], 360.0) == pytest.approx(0.0, abs=1e-9)
    assert back[2] == pytest.approx(ref_back[2], abs=1e-3)


def test_arrays_in_arrays_out():
    frame = LocalFrame(lat_deg=50.1, lon_deg=-5.7)
    lat = np.array([50.1, 50.11, 50.09])
    lon = np.array([-5.7, -5.69, -5.71])
    e, n, u = frame.to_local(lat, lon, np.array([0.0, 10.0, 20.0]))
    assert e.shape == n.shape == u.shape == (3,)
    for i in range(3):
        es, ns, us = frame.to_local(float(lat[i]), float(lon[i]), float([0.0, 10.0, 20.0][i]))
        assert (e[i], n[i], u[i]) == (pytest.approx(es), pytest.approx(ns), pytest.approx(us))
    la, lo, al = frame.to_geodetic(e, n, u)
    np.testing.assert_allclose(la, lat, atol=1e-10)
    np.testing.assert_allclose(lo, lon, atol=1e-10)
    np.testing.assert_allclose(al, [0.0, 10.0, 20.0], atol=1e-4)
    # scalars come back as Python floats
    assert all(type(x) is float for x in frame.to_local(50.1, -5.7))


@pytest.mark.parametrize("lat,lon", [(90.5, 0.0), (-91.0, 0.0), (0.0, 180.5), (float("nan"), 0.0)])
def test_invalid_datum(lat, lon):
    with pytest.raises(ValueError):
        LocalFrame(lat_deg=lat, lon_deg=lon)


@pytest.mark.parametrize("course_deg,heading_rad", [
    (0.0, math.pi / 2),     # north
    (90.0, 0.0),            # east
    (180.0, -math.pi / 2),  # south
    (270.0, math.pi),       # west (remainder gives +-pi)
    (45.0, math.pi / 4),    # north-east
    (315.0, 3 * math.pi / 4),
])
def test_compass_to_enu_hand_computed(course_deg, heading_rad):
    got = compass_deg_to_enu_rad(course_deg)
    assert abs(math.remainder(got - heading_rad, 2 * math.pi)) < 1e-12
    assert -math.pi <= got <= math.pi
    assert enu_rad_to_compass_deg(heading_rad) == pytest.approx(course_deg % 360.0, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(-1e4, 1e4))
def test_compass_round_trip(course_deg):
    back = enu_rad_to_compass_deg(compass_deg_to_enu_rad(course_deg))
    assert 0.0 <= back < 360.0
    assert abs(math.remainder(back - course_deg, 360.0)) < 1e-9


@settings(max_examples=50, deadline=None)
@given(st.floats(-100.0, 100.0))
def test_enu_to_compass_is_in_range_and_consistent(heading_rad):
    c = enu_rad_to_compass_deg(heading_rad)
    assert 0.0 <= c < 360.0
    # same direction: compare unit vectors (compass: east = sin c, north = cos c)
    assert math.sin(math.radians(c)) == pytest.approx(math.cos(heading_rad), abs=1e-9)
    assert math.cos(math.radians(c)) == pytest.approx(math.sin(heading_rad), abs=1e-9)


@pytest.mark.parametrize("heading_rad", [math.nextafter(math.pi / 2, 4.0), math.pi / 2 + 2 * math.pi,
                                         math.nextafter(math.pi / 2 + 2 * math.pi, 10.0)])
def test_enu_to_compass_never_returns_360(heading_rad):
    # a heading a hair past north: (90 - 90.00000000000001) % 360 rounds to 360.0 in floats
    c = enu_rad_to_compass_deg(heading_rad)
    assert 0.0 <= c < 360.0


@settings(max_examples=50, deadline=None)
@given(st.floats(-100.0, 100.0))
def test_wrap_pi(angle):
    w = wrap_pi(angle)
    assert -math.pi <= w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(angle), abs=1e-9)
