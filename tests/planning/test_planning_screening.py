"""The greedy planner's float32 screen: cheap bounds that rule candidates out, never a different choice.

``ExpectedDetection.bounds_many`` brackets the exact (float64) scores from eq. 20 evaluated in
float32; ``greedy.best_candidate`` scores exactly only the candidates the bounds cannot rule out.
The properties: the bracket always holds, and the choice is that of scoring every candidate exactly.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from planning_helpers import platforms
from strategies import grids_and_beliefs, sensors

from sarplanner.core import Grid, gaussian_prior
from sarplanner.core.belief import Belief
from sarplanner.core.sensor import RangeDetectionSensor
from sarplanner.planning.greedy import best_candidate, best_index
from sarplanner.planning.reward import ExpectedDetection


def _positions(draw, grid: Grid, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k candidate positions close together (as one step's candidates are), on or near the grid."""
    e0 = draw(st.floats(grid.west_m - 200.0, grid.west_m + grid.nx * grid.cell_m + 200.0))
    n0 = draw(st.floats(grid.south_m - 200.0, grid.south_m + grid.ny * grid.cell_m + 200.0))
    spread = draw(st.sampled_from([0.0, 1e-3, 1.0, 30.0]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return e0 + spread * rng.standard_normal(k), n0 + spread * rng.standard_normal(k)


def _case(data, max_positions: int) -> tuple[ExpectedDetection, np.ndarray, np.ndarray]:
    """A belief, a sensor at an altitude, and up to ``max_positions`` candidate positions."""
    grid, belief = data.draw(grids_and_beliefs(max_cells=40))
    sensor = data.draw(sensors())
    alt = data.draw(st.floats(0.0, 1500.0))
    east, north = _positions(data.draw, grid, data.draw(st.integers(1, max_positions)))
    return ExpectedDetection(belief, sensor, alt), east, north


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_the_float32_bounds_bracket_the_exact_scores(data):
    reward, east, north = _case(data, 40)
    bounds = reward.bounds_many(east, north)
    exact = reward.at_many(east, north)
    if bounds is None:  # float32 could underflow for this sensor: the planner scores exactly
        return
    lo, hi = bounds
    assert np.all(lo <= exact) and np.all(exact <= hi)


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_the_screened_choice_is_the_exact_choice(data):
    reward, east, north = _case(data, 30)
    exact = reward.at_many(east, north)
    assert best_candidate(reward, east, north) == best_index(exact)


def test_cells_exactly_on_the_footprint_edge_widen_the_bounds():
    """A hard 100 m cut on 10 m cells, the sensor over a cell centre: cells at exactly 100 m lie on
    the edge, where float32 and float64 may keep different cells. They are counted and bounded."""
    grid = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=41, ny=41)
    belief = Belief(grid=grid, pdf=np.full(grid.shape, 1.0 / grid.nx / grid.ny))
    sensor = RangeDetectionSensor(max_ground_range_m=100.0)
    centre = 205.0  # the centre of cell (20, 20)
    w, _ = sensor.window_p_detect_many(grid, [centre], [centre], 250.0)
    assert sensor._edge_cells(grid, w, np.array([centre]), np.array([centre]), 250.0)[0] >= 4
    reward = ExpectedDetection(belief, sensor, 250.0)
    lo, hi = reward.bounds_many([centre, centre + 3.3], [centre, centre])
    exact = reward.at_many([centre, centre + 3.3], [centre, centre])
    assert np.all(lo <= exact) and np.all(exact <= hi)
    # the edge's slack is there (about P_D at 100 m times the belief per cell, per edge cell) ...
    assert hi[0] - lo[0] > 4 * 0.9 * float(sensor.p_detect(100.0, 250.0)) * belief.pdf.max()
    # ... and only where a cell lies on the edge: off the cell centre the bracket is relative alone
    assert hi[1] - lo[1] < 1e-4 * exact[1]


def test_candidates_are_ruled_out_on_the_paper_sensor_so_few_are_scored_exactly(monkeypatch):
    """On a Gaussian prior the bounds are tight (about 4e-5 relative): of a step's 21 candidates the
    exact score is computed for a handful, and the choice is the exact one."""
    sensor = platforms(1)[0].sensor
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=6000, height_m=6000, cell_m=10.0)
    belief = gaussian_prior(grid, east_m=0, north_m=0, sigma_m=500)
    reward = ExpectedDetection(belief, sensor, 250.0)
    angles = np.linspace(-0.6, 0.6, 21)
    east, north = -900.0 + 50.0 * np.cos(angles), 300.0 + 50.0 * np.sin(angles)
    scored: list[int] = []
    at_many = ExpectedDetection.at_many

    def counting(self, e, n):
        scored.append(len(np.atleast_1d(e)))
        return at_many(self, e, n)

    monkeypatch.setattr(ExpectedDetection, "at_many", counting)
    index = best_candidate(reward, east, north)
    assert len(scored) <= 1 and sum(scored) <= 5
    monkeypatch.undo()
    assert index == best_index(reward.at_many(east, north))


def test_a_sensor_without_bounds_is_scored_exactly():
    """A sensor model that offers no cheaper bound (a mission's own model) is scored exactly."""
    from roles.models import DiscSensor

    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=2000, height_m=2000, cell_m=20.0)
    belief = gaussian_prior(grid, east_m=0, north_m=0, sigma_m=300)
    reward = ExpectedDetection(belief, DiscSensor(radius_m=300.0, p_inside=0.5), 100.0)
    assert reward.bounds_many([0.0], [0.0]) is None
    east, north = np.array([0.0, 200.0, -400.0]), np.array([0.0, 100.0, 50.0])
    assert best_candidate(reward, east, north) == best_index(reward.at_many(east, north))


def test_the_bounds_evaluate_eq20_only_where_the_belief_holds_mass(monkeypatch):
    """A belief that is zero west of x = 0 and south of y = 0 (the edge of its support): the float32
    bracket evaluates eq. 20 on the window's quarter that holds mass, and still holds the exact score."""
    sensor = RangeDetectionSensor()
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=4000, cell_m=10.0)
    pdf = gaussian_prior(grid, east_m=300, north_m=300, sigma_m=500).pdf.copy()
    pdf[:, : grid.nx // 2] = 0.0
    pdf[: grid.ny // 2, :] = 0.0
    belief = Belief(grid=grid, pdf=pdf / pdf.sum())
    east, north = np.linspace(-30.0, 30.0, 7), np.full(7, 5.0)
    boxes = []
    many = RangeDetectionSensor.window_p_detect_many

    def recording(self, *args, **kwargs):
        w, p = many(self, *args, **kwargs)
        boxes.append(p.shape[1:])
        return w, p

    monkeypatch.setattr(RangeDetectionSensor, "window_p_detect_many", recording)
    lo, hi = ExpectedDetection(belief, sensor, 250.0).bounds_many(east, north)
    full = grid.box(east, north, sensor.footprint_radius_m(250.0))
    assert boxes[0][0] * boxes[0][1] < 0.3 * (full[0].stop - full[0].start) * (full[1].stop - full[1].start)
    monkeypatch.undo()
    exact = ExpectedDetection(belief, sensor, 250.0).at_many(east, north)
    assert np.all(lo <= exact) and np.all(exact <= hi) and np.all(exact > 0)
    assert np.all(hi - lo < 1e-4 * exact)
