"""Eq. 20 detection likelihood, its footprint truncation and its windowed likelihoods."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import grids, poses_on, sensors

from sarplanner.core import Grid, RangeDetectionSensor

PAPER = RangeDetectionSensor()  # P_std = 0.8, d_std = 250 m, alpha = alpha_std = 1/250


def eq20(d, p_std=0.8, d_std=250.0, alpha=1 / 250, alpha_std=1 / 250):
    """Eq. 20 written out independently, without clipping."""
    return p_std * d_std**4 / d**4 * math.exp(-2.0 * (alpha * d - alpha_std * d_std))


def test_paper_parameters():
    assert (PAPER.p_std, PAPER.d_std_m, PAPER.alpha_per_m, PAPER.alpha_std_per_m) == (0.8, 250.0, 0.004,
                                                                                      0.004)


def test_eq20_at_the_standard_distance_is_p_std():
    # d = d_std: (d_std/d)^4 = 1 and the exponent is 0
    assert float(PAPER.p_detect_at_distance(250.0)) == pytest.approx(0.8, abs=1e-15)
    # a sensor at h = 250 m straight above the target: d = h = 250 m
    assert float(PAPER.p_detect(0.0, 250.0)) == pytest.approx(0.8, abs=1e-15)


@pytest.mark.parametrize("d,expected", [
    (500.0, 0.8 / 16 * math.exp(-2.0)),            # (1/2)^4, exp(-2 (2 - 1))
    (1000.0, 0.8 / 256 * math.exp(-6.0)),          # (1/4)^4, exp(-2 (4 - 1))
    (250.0 * math.sqrt(2), 0.8 / 4 * math.exp(-2 * (math.sqrt(2) - 1))),  # h = r = 250
])
def test_eq20_hand_computed(d, expected):
    assert float(PAPER.p_detect_at_distance(d)) == pytest.approx(expected, rel=1e-13)


def test_ground_range_and_altitude_combine_into_slant_distance():
    assert float(PAPER.p_detect(250.0, 250.0)) == pytest.approx(0.8 / 4 * math.exp(-2 * (math.sqrt(2) - 1)),
                                                                 rel=1e-13)
    assert float(PAPER.p_detect(300.0, 400.0)) == pytest.approx(eq20(500.0), rel=1e-13)


def test_values_above_one_are_clipped():
    # closer than d_std the formula exceeds 1: at d = 100 m it is 0.8 * 39.0625 * e^1.2
    assert eq20(100.0) > 1.0
    assert float(PAPER.p_detect_at_distance(100.0)) == 1.0
    assert float(PAPER.p_detect(0.0, 100.0)) == 1.0


def test_the_paper_footprint_at_250_m():
    # P_D falls below 1e-6 at about 1150 m of ground range (module docstring)
    r = PAPER.footprint_radius_m(250.0)
    assert 1100.0 < r < 1200.0
    assert eq20(math.hypot(250.0, r)) == pytest.approx(1e-6, rel=1e-6)
    assert float(PAPER.p_detect(r * (1 - 1e-9), 250.0)) > 0.0
    assert float(PAPER.p_detect(r * (1 + 1e-6), 250.0)) == 0.0
    # higher flight, same threshold in slant distance, so a smaller ground radius
    r600 = PAPER.footprint_radius_m(600.0)
    assert math.hypot(600.0, r600) == pytest.approx(math.hypot(250.0, r), rel=1e-6)


def test_max_ground_range_truncates():
    s = RangeDetectionSensor(max_ground_range_m=400.0)
    assert s.footprint_radius_m(250.0) == 400.0
    assert float(s.p_detect(399.0, 250.0)) == pytest.approx(eq20(math.hypot(250.0, 399.0)), rel=1e-13)
    assert float(s.p_detect(401.0, 250.0)) == 0.0
    # a max range larger than the natural footprint changes nothing
    big = RangeDetectionSensor(max_ground_range_m=1e5)
    assert big.footprint_radius_m(250.0) == PAPER.footprint_radius_m(250.0)


@pytest.mark.parametrize("kwargs", [dict(p_std=0.0), dict(p_std=1.5), dict(d_std_m=0.0),
                                    dict(alpha_per_m=-1.0), dict(alpha_std_per_m=-1.0),
                                    dict(min_p_detect=0.0), dict(min_p_detect=1.0)])
def test_invalid_parameters(kwargs):
    with pytest.raises(ValueError):
        RangeDetectionSensor(**kwargs)


@settings(max_examples=50, deadline=None)
@given(sensors(), st.floats(20.0, 1000.0), st.lists(st.floats(0.0, 5000.0), min_size=2, max_size=20))
def test_p_detect_is_a_probability_decreasing_with_range(sensor, alt, ranges):
    r = np.sort(np.asarray(ranges))
    p = sensor.p_detect(r, alt)
    assert ((p >= 0) & (p <= 1)).all()
    assert (np.diff(p) <= 1e-15).all()
    radius = sensor.footprint_radius_m(alt)
    if sensor.max_ground_range_m is not None:
        assert radius <= sensor.max_ground_range_m
    assert (p[r > radius] == 0.0).all()
    inside = r <= radius
    expected = np.minimum([eq20(math.hypot(alt, x), sensor.p_std, sensor.d_std_m, sensor.alpha_per_m,
                                sensor.alpha_std_per_m) for x in r[inside]], 1.0)
    np.testing.assert_allclose(p[inside], expected, rtol=1e-12, atol=0)


@settings(max_examples=50, deadline=None)
@given(sensors(), st.floats(20.0, 1000.0))
def test_footprint_radius_is_where_p_detect_crosses_the_threshold(sensor, alt):
    natural = RangeDetectionSensor(p_std=sensor.p_std, d_std_m=sensor.d_std_m,
                                   alpha_per_m=sensor.alpha_per_m, alpha_std_per_m=sensor.alpha_std_per_m,
                                   min_p_detect=sensor.min_p_detect)
    r = natural.footprint_radius_m(alt)
    assert r >= 0.0
    p_at = float(natural.p_detect_at_distance(math.hypot(alt, r)))
    if float(natural.p_detect_at_distance(alt)) > natural.min_p_detect:
        assert p_at == pytest.approx(natural.min_p_detect, rel=1e-6)
    else:  # the sensor is too high to see anything above the threshold
        assert r < 1e-6
    if sensor.max_ground_range_m is not None:
        assert sensor.footprint_radius_m(alt) == min(r, sensor.max_ground_range_m)


def brute_force_p_detect(sensor, grid, east, north, alt):
    """Eq. 20 on every cell centre of the grid, truncated at the footprint radius."""
    de = grid.centers_east()[None, :] - east
    dn = grid.centers_north()[:, None] - north
    return sensor.p_detect(np.hypot(de, dn), alt)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_window_likelihoods_match_brute_force_on_the_whole_grid(data):
    grid = data.draw(grids(max_cell_m=200.0))
    sensor = data.draw(sensors())
    pose = data.draw(poses_on(grid, margin_m=1500.0))
    full = brute_force_p_detect(sensor, grid, pose.east_m, pose.north_m, pose.alt_m)
    tol = dict(rtol=1e-9, atol=1e-12)

    w, p = sensor.window_p_detect(grid, pose.east_m, pose.north_m, pose.alt_m)
    assert p.shape == w.shape
    dense = np.zeros(grid.shape)
    dense[w.rows, w.cols] = p
    # cells exactly on the footprint circle may fall either side by round-off
    r = np.hypot(grid.centers_east()[None, :] - pose.east_m, grid.centers_north()[:, None] - pose.north_m)
    radius = sensor.footprint_radius_m(pose.alt_m)
    ambiguous = np.abs(r - radius) <= 1e-9 * max(1.0, radius)
    np.testing.assert_allclose(dense[~ambiguous], full[~ambiguous], **tol)

    for detected, outside in ((True, 0.0), (False, 1.0)):
        lk = sensor.likelihood(grid, pose.east_m, pose.north_m, pose.alt_m, detected)
        assert lk.outside == outside
        dense = np.full(grid.shape, outside)
        dense[lk.window.rows, lk.window.cols] = lk.values
        expected = full if detected else 1.0 - full
        np.testing.assert_allclose(dense[~ambiguous], expected[~ambiguous], **tol)
        assert ((lk.values >= 0) & (lk.values <= 1)).all()


def test_likelihood_on_a_hand_computed_tiny_grid():
    # 3 x 3 cells of 250 m, sensor at 250 m over the centre cell centre (0, 0)
    grid = Grid(west_m=-375.0, south_m=-375.0, cell_m=250.0, nx=3, ny=3)
    lk = PAPER.likelihood(grid, 0.0, 0.0, 250.0, detected=True)
    centre, edge, corner = 0.8, eq20(250 * math.sqrt(2)), eq20(250 * math.sqrt(3))
    expected = np.array([[corner, edge, corner], [edge, centre, edge], [corner, edge, corner]])
    dense = np.zeros(grid.shape)
    dense[lk.window.rows, lk.window.cols] = lk.values
    np.testing.assert_allclose(dense, expected, rtol=1e-12)
    miss = PAPER.likelihood(grid, 0.0, 0.0, 250.0, detected=False)
    dense = np.ones(grid.shape)
    dense[miss.window.rows, miss.window.cols] = miss.values
    np.testing.assert_allclose(dense, 1.0 - expected, rtol=1e-12)


def test_sensor_far_from_the_grid_has_an_empty_window():
    grid = Grid(west_m=0.0, south_m=0.0, cell_m=50.0, nx=10, ny=10)
    lk = PAPER.likelihood(grid, 50_000.0, 0.0, 250.0, detected=False)
    assert lk.window.empty and lk.values.size == 0 and lk.outside == 1.0


def test_a_sensor_on_the_target_at_zero_altitude_detects_with_certainty():
    # d = 0: eq. 20 diverges, the clipped probability is 1 (and no divide-by-zero warning)
    grid = Grid(west_m=-5.0, south_m=-5.0, cell_m=10.0, nx=3, ny=3)
    assert float(PAPER.p_detect_at_distance(0.0)) == 1.0
    assert float(PAPER.p_detect(0.0, 0.0)) == 1.0
    w, p = PAPER.window_p_detect(grid, 0.0, 0.0, 0.0)
    assert p[w.shape[0] // 2, w.shape[1] // 2] == 1.0
    assert np.isfinite(p).all()
