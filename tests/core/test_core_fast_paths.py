"""The fast paths of the filter and the greedy score give the straightforward numbers (to 1e-12)."""

from __future__ import annotations

import numpy as np
import pytest

from sarplanner.core import Belief, Grid, RangeDetectionSensor, gaussian_prior
from sarplanner.core.belief import update
from sarplanner.core.sensor import Likelihood


def straightforward_update(belief: Belief, likelihoods: list[Likelihood]) -> tuple[np.ndarray, float, float]:
    """Eqs. 3-4 on the whole grid: every likelihood as a dense array, multiplied in, then normalised."""
    pdf, outside = belief.pdf.copy(), belief.outside_mass
    before = pdf.sum() + outside
    for lk in likelihoods:
        dense = np.full(pdf.shape, lk.outside)
        dense[lk.window.rows, lk.window.cols] = lk.values
        pdf = pdf * dense
        outside *= lk.outside
    after = pdf.sum() + outside
    return pdf / after, outside / after, after / before


def brute_p_detect(sensor: RangeDetectionSensor, grid: Grid, east: float, north: float, alt: float) -> np.ndarray:
    r = np.hypot(grid.centers_east()[None, :] - east, grid.centers_north()[:, None] - north)
    return sensor.p_detect(r, alt)


GRID = Grid.centered(center_east_m=0, center_north_m=0, width_m=6000, height_m=6000, cell_m=20.0)
PRIOR = gaussian_prior(GRID, east_m=100.0, north_m=-50.0, sigma_m=700.0)
SENSOR = RangeDetectionSensor()


@pytest.mark.parametrize("n_obs", [1, 3, 40])  # few windows (running mass sum) and many (one sum of the grid)
@pytest.mark.parametrize("detection_at", [None, 0, 1])
def test_the_one_pass_update_gives_the_dense_update(n_obs, detection_at):
    rng = np.random.default_rng(n_obs)
    lks = [SENSOR.likelihood(GRID, *rng.uniform(-2500, 2500, 2), 250.0, i == detection_at) for i in range(n_obs)]
    belief = Belief(grid=GRID, pdf=PRIOR.pdf * 0.97, outside_mass=0.03)
    post, q = update(belief, lks)
    pdf, outside, q_ref = straightforward_update(belief, lks)
    np.testing.assert_allclose(post.pdf, pdf, rtol=1e-12, atol=1e-300)
    assert abs(post.outside_mass - outside) <= 1e-12 * max(outside, 1e-300)
    assert abs(q - q_ref) <= 1e-12 * q_ref
    assert abs(post.pdf.sum() + post.outside_mass - 1.0) < 1e-12


def test_a_partial_likelihood_outside_its_window_is_applied_everywhere():
    window, values = GRID.window(0.0, 0.0, 300.0), None
    values = np.full(window.shape, 0.25)
    lks = [Likelihood(window=window, values=values, outside=0.5), SENSOR.likelihood(GRID, 10.0, 20.0, 250.0, False)]
    belief = Belief(grid=GRID, pdf=PRIOR.pdf * 0.9, outside_mass=0.1)
    post, q = update(belief, lks)
    pdf, outside, q_ref = straightforward_update(belief, lks)
    np.testing.assert_allclose(post.pdf, pdf, rtol=1e-12, atol=1e-300)
    assert abs(post.outside_mass - outside) <= 1e-12 * outside and abs(q - q_ref) <= 1e-12 * q_ref


def test_a_detection_where_there_is_no_mass_is_refused():
    pdf = np.zeros(GRID.shape)
    pdf[:5, :5] = 1.0
    belief = Belief.from_density(GRID, pdf)
    with pytest.raises(ValueError, match="zero likelihood"):
        update(belief, [SENSOR.likelihood(GRID, 2000.0, 2000.0, 250.0, True)])


@pytest.mark.parametrize("sensor,alt", [
    (SENSOR, 250.0),
    (SENSOR, 0.0),                                     # d = 0 on a cell centre: clipped to 1
    (RangeDetectionSensor(alpha_per_m=0.0, alpha_std_per_m=0.0), 300.0),   # no absorption
    (RangeDetectionSensor(max_ground_range_m=400.0), 120.0),              # clipped near, cut at 400 m
])
def test_eq20_windows_give_eq20_at_every_cell(sensor, alt):
    g = Grid(west_m=-2000.0, south_m=-2000.0, cell_m=10.0, nx=400, ny=400)
    radius = sensor.footprint_radius_m(alt)
    for east, north in ((5.0, 5.0), (13.7, -241.3), (1950.0, -1990.0)):
        full = brute_p_detect(sensor, g, east, north, alt)
        r = np.hypot(g.centers_east()[None, :] - east, g.centers_north()[:, None] - north)
        clear = np.abs(r - radius) > 1e-9 * radius  # cells on the footprint circle may fall either way
        w, p = sensor.window_p_detect(g, east, north, alt)
        dense = np.zeros(g.shape)
        dense[w.rows, w.cols] = p
        np.testing.assert_allclose(dense[clear], full[clear], rtol=1e-12, atol=0)
        east_k, north_k = east + np.array([0.0, 3.1, -40.0]), north + np.array([0.0, 25.0, 11.0])
        wm, pm = sensor.window_p_detect_many(g, east_k, north_k, alt)
        for k in range(3):
            full_k = brute_p_detect(sensor, g, east_k[k], north_k[k], alt)
            rk = np.hypot(g.centers_east()[None, :] - east_k[k], g.centers_north()[:, None] - north_k[k])
            dense = np.zeros(g.shape)
            dense[wm.rows, wm.cols] = pm[k]
            ok = np.abs(rk - radius) > 1e-9 * radius
            np.testing.assert_allclose(dense[ok], full_k[ok], rtol=1e-12, atol=0)
        assert (pm >= 0).all() and (pm <= 1).all() and np.isfinite(pm).all()


def test_an_evidence_of_round_off_is_refused_like_zero():
    """Every cell seen with certainty, only a subnormal mass off the grid left: no posterior."""
    g = Grid(west_m=0.0, south_m=0.0, cell_m=5.0, nx=4, ny=17)
    belief = Belief(grid=g, pdf=np.full(g.shape, 1 / 68), outside_mass=2.2250738585e-313)
    sure = RangeDetectionSensor(p_std=0.5, d_std_m=106.0, alpha_per_m=0.0283, alpha_std_per_m=0.0283)
    lk = sure.likelihood(g, 0.0, 0.0, 50.0, False)
    assert lk.values.max() == 0.0  # P_D clipped to 1 on every cell
    with pytest.raises(ValueError, match="zero likelihood"):
        update(belief, [lk])
