"""Grid geometry: cell indexing, centres and local windows."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import grids, points_on

from sarplanner.core import Grid
from sarplanner.errors import GridError, SarplannerError


def test_hand_computed_geometry():
    g = Grid(west_m=-100.0, south_m=50.0, cell_m=10.0, nx=4, ny=3)
    assert g.shape == (3, 4)
    assert g.east_m == -60.0 and g.north_m == 80.0
    assert g.cell_area_m2 == 100.0
    np.testing.assert_array_equal(g.centers_east(), [-95.0, -85.0, -75.0, -65.0])
    np.testing.assert_array_equal(g.centers_north(), [55.0, 65.0, 75.0])
    assert g.cell_of(-100.0, 50.0) == (0, 0)
    assert g.cell_of(-61.0, 79.9) == (2, 3)
    assert g.cell_of(-85.0, 65.0) == (1, 1)


def test_centered_grid_is_symmetric_about_its_centre():
    g = Grid.centered(center_east_m=100.0, center_north_m=-200.0, width_m=4000.0, height_m=2000.0,
                      cell_m=20.0)
    assert (g.nx, g.ny) == (200, 100)
    assert g.west_m == pytest.approx(-1900.0) and g.east_m == pytest.approx(2100.0)
    assert g.south_m == pytest.approx(-1200.0) and g.north_m == pytest.approx(800.0)


@pytest.mark.parametrize("kwargs", [dict(cell_m=0.0, nx=3, ny=3), dict(cell_m=-1.0, nx=3, ny=3),
                                    dict(cell_m=1.0, nx=0, ny=3), dict(cell_m=1.0, nx=3, ny=0)])
def test_invalid_grids_raise_grid_error(kwargs):
    with pytest.raises(GridError):
        Grid(west_m=0.0, south_m=0.0, **kwargs)
    assert issubclass(GridError, SarplannerError)


def test_half_open_bounds():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=2, ny=2)
    assert g.contains(0.0, 0.0)
    assert not g.contains(2.0, 1.0) and not g.contains(1.0, 2.0) and not g.contains(-1e-9, 1.0)
    with pytest.raises(GridError, match="outside the grid"):
        g.cell_of(2.0, 0.5)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_cell_of_contains_the_point(data):
    g = data.draw(grids())
    e, n = data.draw(points_on(g))
    if not g.contains(e, n):
        with pytest.raises(GridError):
            g.cell_of(e, n)
        return
    iy, ix = g.cell_of(e, n)
    assert 0 <= iy < g.ny and 0 <= ix < g.nx
    ce, cn = g.centers_east()[ix], g.centers_north()[iy]
    tol = 1e-9 * max(1.0, abs(e), abs(n))
    assert abs(e - ce) <= g.cell_m / 2 + tol
    assert abs(n - cn) <= g.cell_m / 2 + tol


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_window_is_exactly_the_cells_whose_centres_are_in_the_square(data):
    g = data.draw(grids())
    e, n = data.draw(points_on(g, margin_m=3 * g.cell_m * max(g.nx, g.ny)))
    radius = data.draw(st.floats(0.0, 2.0 * g.cell_m * max(g.nx, g.ny)))
    w = g.window(e, n, radius)
    dx_all = g.centers_east() - e
    dy_all = g.centers_north() - n
    # membership, away from the boundary where round-off may decide either way
    eps = 1e-9 * max(1.0, abs(e), abs(n), radius)
    cols = np.arange(g.nx)[w.cols]
    rows = np.arange(g.ny)[w.rows]
    assert (np.abs(dx_all[cols]) <= radius + eps).all()
    assert (np.abs(dy_all[rows]) <= radius + eps).all()
    outside_c = np.setdiff1d(np.arange(g.nx), cols)
    outside_r = np.setdiff1d(np.arange(g.ny), rows)
    assert (np.abs(dx_all[outside_c]) >= radius - eps).all()
    assert (np.abs(dy_all[outside_r]) >= radius - eps).all()
    # offsets are the cell centres relative to the point
    assert w.shape == (len(rows), len(cols))
    np.testing.assert_allclose(w.dx_m, dx_all[cols], rtol=0, atol=eps)
    np.testing.assert_allclose(w.dy_m, dy_all[rows], rtol=0, atol=eps)
    assert w.empty == (len(rows) == 0 or len(cols) == 0)


def test_window_far_off_grid_is_empty_and_slices_cleanly():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=5, ny=5)
    for e, n in [(-1000.0, 25.0), (1000.0, 25.0), (25.0, -1000.0), (25.0, 1000.0)]:
        w = g.window(e, n, 100.0)
        assert w.empty
        assert np.zeros(g.shape)[w.rows, w.cols].size == 0


def test_window_hand_computed():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=10, ny=10)
    # centres at 5, 15, ..., 95; |c - 47| <= 11 -> 45, 55 ; |c - 52| <= 11 -> 45, 55
    w = g.window(47.0, 52.0, 11.0)
    assert (w.cols.start, w.cols.stop) == (4, 6)
    assert (w.rows.start, w.rows.stop) == (4, 6)
    np.testing.assert_allclose(w.dx_m, [-2.0, 8.0], atol=1e-12)
    np.testing.assert_allclose(w.dy_m, [-7.0, 3.0], atol=1e-12)
    assert w.shape == (2, 2) and not w.empty


def test_cell_of_a_point_a_hair_inside_the_east_and_north_edges():
    # found by Hypothesis: east_m = west_m + nx * cell_m rounds so that a point just inside
    # divides to index nx
    g = Grid(west_m=-2965.0937119095515, south_m=0.0, cell_m=69.38807361343677, nx=33, ny=4)
    e = -675.2872826661379
    assert g.contains(e, 0.0)
    assert g.cell_of(e, 0.0) == (0, 32)
    g = Grid(west_m=0.0, south_m=-2965.0937119095515, cell_m=69.38807361343677, nx=4, ny=33)
    assert g.contains(0.0, e)
    assert g.cell_of(0.0, e) == (32, 0)
