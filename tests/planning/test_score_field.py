"""The score field: the greedy score of every position of a shared belief from one FFT convolution,
bracketed; the bracket always holds, and greedy decides the same with it as without it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from planning_helpers import platforms
from strategies import sensors

from sarplanner.core import Grid, gaussian_prior
from sarplanner.core.belief import Belief, update
from sarplanner.core.sensor import RangeDetectionSensor
from sarplanner.core.vehicle import Pose
from sarplanner.planning.base import PlanRequest
from sarplanner.planning.greedy import GreedyPlanner, best_index, candidate_rates
from sarplanner.planning.reward import ExpectedDetection
from sarplanner.planning.score_field import LOCAL_NODES, ScoreField, ScoreFields, kernels_for

PAPER = RangeDetectionSensor()


def _searched_belief(grid: Grid, sensor, alt: float, seed: int, looks: int = 25) -> Belief:
    """A Gaussian prior with a trail of no-detections through it: structure at the footprint's scale."""
    rng = np.random.default_rng(seed)
    half = 0.5 * grid.nx * grid.cell_m
    b = gaussian_prior(grid, east_m=rng.uniform(-0.3, 0.3) * half, north_m=rng.uniform(-0.3, 0.3) * half,
                       sigma_m=rng.uniform(0.1, 0.4) * half)
    e, n = rng.uniform(-half, half, 2)
    heading = rng.uniform(0, 2 * np.pi)
    for _ in range(looks):
        b, _ = update(b, [sensor.likelihood(grid, e, n, alt, False)])
        heading += rng.uniform(-0.3, 0.3)
        e, n = e + 0.04 * half * np.cos(heading), n + 0.04 * half * np.sin(heading)
    return b


def _random_case(data, min_cells: int):
    """A searched belief on a random grid, a random sensor and altitude the field can bracket, an rng, and
    the field's reach (half a cell past the grid); None when that footprint gets no field."""
    cell = data.draw(st.sampled_from([10.0, 20.0, 40.0]))
    cells = data.draw(st.integers(min_cells, 160))
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=cells * cell, height_m=cells * cell, cell_m=cell)
    sensor = data.draw(st.one_of(st.just(PAPER), sensors()))
    alt = data.draw(st.floats(50.0, 1200.0))
    kernels = kernels_for(sensor, alt, cell)
    if kernels is None:  # a footprint too sharp for the cells, or clipped at 1: scored directly
        return None
    belief = _searched_belief(grid, sensor, alt, data.draw(st.integers(0, 2**31)))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    half = 0.5 * cells * cell
    return belief, sensor, alt, kernels, rng, (-half - 0.5 * cell, half + 0.49 * cell)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_the_field_brackets_the_exact_scores(data):
    case = _random_case(data, 60)
    if case is None:
        return
    belief, sensor, alt, kernels, rng, reach = case
    east, north = rng.uniform(*reach, 64), rng.uniform(*reach, 64)
    lo, hi = ScoreField(belief, kernels).bounds(east, north)
    exact = ExpectedDetection(belief, sensor, alt).at_many(east, north)
    assert np.all(lo <= exact) and np.all(exact <= hi)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_a_field_around_one_vehicle_brackets_its_candidates_as_the_grids_does(data):
    """A local field (the belief within the footprint of a box of nodes around the candidates) anywhere on
    the grid, its edges included: the bracket holds, and its centre is the grid field's to round-off."""
    case = _random_case(data, 30)
    if case is None:
        return
    belief, sensor, alt, kernels, rng, reach = case
    spread = data.draw(st.floats(0.0, 25.0)) * belief.grid.cell_m
    e0, n0 = rng.uniform(*reach, 2)
    east = np.clip(e0 + rng.uniform(-spread, spread, 21), *reach)
    north = np.clip(n0 + rng.uniform(-spread, spread, 21), *reach)
    local = ScoreField.around(belief, kernels, east, north)
    assert local is not None
    lo, hi = local.bounds(east, north)
    exact = ExpectedDetection(belief, sensor, alt).at_many(east, north)
    assert np.all(lo <= exact) and np.all(exact <= hi)
    whole = ScoreField(belief, kernels)
    g_lo, g_hi = whole.bounds(east, north)
    # the same convolution by two FFTs: equal within their round-off bounds
    assert np.all(np.abs((lo + hi) - (g_lo + g_hi)) / 2 <= 1e-9 * np.abs(g_hi) + local._round_off + whole._round_off)


def test_the_bracket_is_narrow_where_the_mass_is():
    """The paper's sensor at 250 m on 10 m cells: within 1e-4 of the score near the mass (else the
    field rules nothing out and only costs)."""
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=4000, cell_m=10)
    belief = _searched_belief(grid, PAPER, 250.0, seed=3)
    rng = np.random.default_rng(0)
    east, north = rng.uniform(-600, 600, 200), rng.uniform(-600, 600, 200)
    lo, hi = ScoreField(belief, kernels_for(PAPER, 250.0, 10.0)).bounds(east, north)
    exact = ExpectedDetection(belief, PAPER, 250.0).at_many(east, north)
    assert np.median((hi - lo) / exact) < 1e-4


def test_positions_beyond_the_field_get_no_bounds():
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=2000, height_m=2000, cell_m=10)
    field = ScoreField(gaussian_prior(grid, east_m=0, north_m=0, sigma_m=300), kernels_for(PAPER, 250.0, 10.0))
    assert field.bounds([0.0, 1006.0], [0.0, 0.0]) is None
    assert field.bounds([0.0, 1004.0], [0.0, -1004.0]) is not None


def test_sensors_the_field_cannot_bracket_get_none():
    assert kernels_for(PAPER, 20.0, 10.0) is None            # P_D >= 1 at the nadir: clipped
    assert kernels_for(PAPER, 250.0, 100.0) is None          # the footprint is sharp against 100 m cells
    assert kernels_for(RangeDetectionSensor(alpha_per_m=0.1, alpha_std_per_m=0.1), 250.0, 10.0) is None
    assert kernels_for(PAPER, 250.0, 10.0) is not None
    # a footprint thousands of cells wide gets none (and allocates nothing: no gigabyte envelope)
    wide = RangeDetectionSensor(alpha_per_m=0.0, alpha_std_per_m=0.0, min_p_detect=1e-6)
    assert wide.footprint_radius_m(250.0) > 256 * 10.0 and kernels_for(wide, 250.0, 10.0) is None


def test_a_field_is_built_only_where_it_costs_less_than_scoring_directly():
    """Many vehicles on one footprint: one field of the grid, built once; a few: one around each
    vehicle's candidates; too few candidates to pay for one, or candidates off the grid: none."""
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=4000, cell_m=10)
    belief = gaussian_prior(grid, east_m=0, north_m=0, sigma_m=500)
    east, north = np.linspace(0.0, 40.0, 21), np.linspace(0.0, 15.0, 21)
    alt = 301.25   # an altitude no other test asks for
    many = ScoreFields(belief, [(PAPER, 250.0)] * 10 + [(PAPER, alt)])
    whole = many.get(PAPER, 250.0, east, north)
    assert whole is not None and whole.box == ((-2, grid.ny + 2), (-2, grid.nx + 2))
    assert many.get(PAPER, 250.0, east + 500.0, north) is whole  # built once
    # one vehicle at that altitude: no field while the altitude is new (its kernels would cost more
    # than they save, as for a real vehicle's telemetry altitude), then one of its own
    assert many.get(PAPER, alt, east, north) is None
    alone = ScoreFields(belief, [(PAPER, 250.0)] * 10 + [(PAPER, alt)]).get(PAPER, alt, east, north)
    assert alone is not None and all(b - a == LOCAL_NODES for a, b in alone.box)
    two = ScoreFields(belief, [(PAPER, 250.0)] * 2)
    first, second = two.get(PAPER, 250.0, east, north), two.get(PAPER, 250.0, east - 900.0, north + 300.0)
    assert first is not None and second is not None and first.box != second.box
    assert ScoreFields(belief, [(PAPER, 250.0)]).get(PAPER, 250.0, east[:3], north[:3]) is None  # 3 candidates
    off_first = ScoreFields(belief, [(PAPER, 250.0)] * 2)
    assert off_first.get(PAPER, 250.0, east + 2100.0, north) is None  # off the grid
    assert off_first.get(PAPER, 250.0, east, north) is not None       # the other vehicle still gets its own


@pytest.mark.parametrize(("seed", "vehicles"), [(0, 10), (1, 10), (2, 10), (3, 2), (4, 2)])
def test_greedy_decides_the_same_with_and_without_the_field(seed, vehicles):
    """Vehicles on one searched belief (ten: the grid's field; two: one around each): every decision
    with the field equals the one from scoring every candidate directly, and the field alone settles
    most of them."""
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=4000, cell_m=10)
    belief = _searched_belief(grid, PAPER, 250.0, seed=seed)
    rng = np.random.default_rng(seed)
    plats = platforms(vehicles)
    poses = tuple(Pose(east_m=float(e), north_m=float(n), heading_rad=float(h), alt_m=250.0)
                  for e, n, h in zip(rng.uniform(-900, 900, vehicles), rng.uniform(-900, 900, vehicles),
                                     rng.uniform(0, 2 * np.pi, vehicles), strict=True))
    fields = ScoreFields(belief, [(p.sensor, 250.0) for p in plats])
    planner = GreedyPlanner()
    decided_by_field = 0
    for i in range(vehicles):
        rates = candidate_rates(plats[i].vehicle.max_turn_rate_rad_s, planner.n_candidates)
        east, north, _ = plats[i].vehicle.step_many(poses[i], rates, 1.0)
        exact = ExpectedDetection(belief, plats[i].sensor, 250.0).at_many(east, north)
        request = PlanRequest(belief=belief, step=1, dt_s=1.0, poses=poses, platforms=plats, controlled=(i,),
                              fields=fields)
        assert planner.plan(request) == {i: float(rates[best_index(exact)])}
        field = fields.get(plats[i].sensor, 250.0, east, north)
        assert field is not None and (field.box[0][1] - field.box[0][0] < grid.ny) == (vehicles == 2)
        lo, hi = ExpectedDetection(belief, plats[i].sensor, 250.0, field).field_bounds_many(east, north)
        decided_by_field += int(np.sum(hi >= lo.max() - 1e-6 * abs(lo.max())) == 1)
    assert decided_by_field >= vehicles // 2
