"""The operator's reports as belief updates (core/reports.py), against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sarplanner.core.belief import Belief
from sarplanner.core.grid import Grid
from sarplanner.core.priors import gaussian_prior
from sarplanner.core.reports import MAX_POLYGON_VERTICES, ClearedArea, Datum, Sighting, polygon_mask

# 1-D masses of N(0, 1) in [-1, 1] and in [1, 3]: Phi(1) - Phi(-1), Phi(3) - Phi(1); in [-0.5, 0.5] and [0.5, 1.5]
MID, SIDE = 0.6826894921370859, 0.15730535589982697
HALF, NEXT = 0.38292492254802624, 0.24173033745712885


def uniform(grid: Grid) -> Belief:
    return Belief.from_density(grid, np.ones(grid.shape))


def test_a_sighting_is_r_n_gaussian_cell_mass_plus_one_minus_r():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=3, ny=3)  # sighting at the middle cell's centre, sigma 10
    s = Sighting(east_m=15.0, north_m=15.0, sigma_m=10.0, reliability=0.5)
    axis = np.array([NEXT, HALF, NEXT])  # cell edges at -1.5, -0.5, 0.5, 1.5 sigma
    L = 0.5 * 9 * np.outer(axis, axis) + 0.5
    lk = s.likelihood(g)
    assert lk.outside == 0.5
    full = np.full(g.shape, lk.outside)
    full[lk.window.rows, lk.window.cols] = lk.values
    np.testing.assert_allclose(full, L, rtol=1e-12)
    post = s.apply(uniform(g))
    np.testing.assert_allclose(post.pdf, L / L.sum(), rtol=1e-12)
    assert post.pdf[1, 1] == post.pdf.max()


def test_a_tight_sighting_uses_the_exact_cell_mass_not_the_density():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=5, ny=5)
    s = Sighting(east_m=25.0, north_m=25.0, sigma_m=5.0, reliability=0.9)  # cell +-1 sigma
    lk = s.likelihood(g)
    centre = lk.values[2 - lk.window.rows.start, 2 - lk.window.cols.start]
    assert centre == pytest.approx(0.9 * 25 * MID * MID + 0.1, rel=1e-12)
    side = lk.values[2 - lk.window.rows.start, 3 - lk.window.cols.start]
    assert side == pytest.approx(0.9 * 25 * MID * SIDE + 0.1, rel=1e-12)


def test_a_cleared_area_scales_its_cells_by_one_minus_pod():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=2, ny=2)
    west_column = ClearedArea(vertices_east_north_m=((-1.0, -1.0), (10.0, -1.0), (10.0, 21.0), (-1.0, 21.0)), pod=0.5)
    post = west_column.apply(uniform(g))
    np.testing.assert_allclose(post.pdf, [[1 / 6, 1 / 3], [1 / 6, 1 / 3]], rtol=1e-12)
    # an area holding no cell centre changes nothing
    tiny = ClearedArea(vertices_east_north_m=((1.0, 1.0), (2.0, 1.0), (2.0, 2.0)), pod=0.9)
    assert np.array_equal(tiny.apply(uniform(g)).pdf, uniform(g).pdf)


def test_polygon_mask_even_odd_on_cell_centres():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=4, ny=4)
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert polygon_mask(g, square).sum() == 4 and polygon_mask(g, square)[:2, :2].all()
    ell = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]], dtype=float)  # an L: concave
    m = polygon_mask(g, ell)
    assert m.sum() == 7 and m[0].all() and m[:, 0].all() and not m[1:, 1:].any()
    tri = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])  # centres strictly below e + n = 4
    expected = np.add.outer(g.centers_north(), g.centers_east()) < 4
    assert np.array_equal(polygon_mask(g, tri), expected)


def test_a_datum_mixes_its_gaussian_cell_masses_and_keeps_what_falls_off():
    g = Grid(west_m=-15.0, south_m=-15.0, cell_m=10.0, nx=3, ny=3)
    d = Datum(east_m=0.0, north_m=0.0, sigma_m=10.0, weight=1.0)  # reset: the Gaussian's own cell masses
    axis = np.array([NEXT, HALF, NEXT])
    b = d.apply(uniform(g))
    np.testing.assert_allclose(b.pdf, np.outer(axis, axis), rtol=1e-12)
    assert b.outside_mass == pytest.approx(1 - axis.sum() ** 2, rel=1e-12)
    half = Datum(east_m=0.0, north_m=0.0, sigma_m=10.0, weight=0.25).apply(uniform(g))
    np.testing.assert_allclose(half.pdf, 0.75 / 9 + 0.25 * np.outer(axis, axis), rtol=1e-12)


@pytest.mark.parametrize(("make", "message"), [
    (lambda: Sighting(east_m=0, north_m=0, sigma_m=10, reliability=1.0), "reliability"),
    (lambda: Sighting(east_m=0, north_m=0, sigma_m=0.0, reliability=0.5), "sigma_m"),
    (lambda: Sighting(east_m=math.nan, north_m=0, sigma_m=1, reliability=0.5), "finite"),
    (lambda: ClearedArea(vertices_east_north_m=((0, 0), (1, 0)), pod=0.5), "3 to"),
    (lambda: ClearedArea(vertices_east_north_m=((0, 0),) * (MAX_POLYGON_VERTICES + 1), pod=0.5), "3 to"),
    (lambda: ClearedArea(vertices_east_north_m=((0, 0), (1, 0), (0, 1)), pod=1.0), "pod"),
    (lambda: Datum(east_m=0, north_m=0, sigma_m=10, weight=0.0), "weight"),
])
def test_reports_that_mean_nothing_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()


GRID = Grid(west_m=-500.0, south_m=-500.0, cell_m=50.0, nx=20, ny=20)
coord = st.floats(-900.0, 900.0)
sightings = st.builds(Sighting, east_m=coord, north_m=coord, sigma_m=st.floats(1.0, 2000.0),
                      reliability=st.floats(0.0, 0.999))
areas = st.builds(lambda pts, pod: ClearedArea.rounded(pts, pod),
                  st.lists(st.tuples(coord, coord), min_size=3, max_size=MAX_POLYGON_VERTICES), st.floats(0.0, 0.999))
datums = st.builds(Datum, east_m=st.floats(-500.0, 499.0), north_m=st.floats(-500.0, 499.0),
                   sigma_m=st.floats(1.0, 2000.0), weight=st.floats(0.01, 1.0))
reports = st.one_of(sightings, areas, datums)
priors = st.builds(lambda e, n, s: gaussian_prior(GRID, east_m=e, north_m=n, sigma_m=s),
                   st.floats(-400.0, 400.0), st.floats(-400.0, 400.0), st.floats(50.0, 1000.0))


@settings(max_examples=60, deadline=None)
@given(priors, st.lists(reports, min_size=1, max_size=4))
def test_every_report_keeps_the_mass_one_and_non_negative(prior, rs):
    b = prior
    for r in rs:
        b = r.apply(b)
        assert (b.pdf >= 0).all() and b.outside_mass >= 0
        assert b.pdf.sum() + b.outside_mass == pytest.approx(1.0, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(priors, sightings, areas)
def test_likelihood_reports_commute(prior, s, a):
    one, two = a.apply(s.apply(prior)), s.apply(a.apply(prior))
    np.testing.assert_allclose(one.pdf, two.pdf, rtol=1e-9, atol=1e-300)


@settings(max_examples=30, deadline=None)
@given(priors, coord, coord)
def test_a_report_of_no_weight_changes_nothing(prior, e, n):
    b = Sighting(east_m=e, north_m=n, sigma_m=100.0, reliability=0.0).apply(prior)
    np.testing.assert_allclose(b.pdf, prior.pdf, rtol=1e-12)
    b = ClearedArea.rounded([(e, n), (e + 300, n), (e, n + 300)], 0.0).apply(prior)
    np.testing.assert_allclose(b.pdf, prior.pdf, rtol=1e-12)
