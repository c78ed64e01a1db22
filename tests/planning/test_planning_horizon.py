"""Receding-horizon planner: budgeted, deterministic, never worse than its starts, drift-aware."""

import itertools
import math

import numpy as np
from planning_helpers import fig7_poses, request_for

from sarplanner.core import WindDriftMotion
from sarplanner.planning import HorizonPlanner, make_planner


def test_registered_and_decentralised():
    p = make_planner("horizon")
    assert isinstance(p, HorizonPlanner) and not p.centralised


def test_best_plan_is_at_least_every_start_and_deterministic(prior):
    req = request_for(prior, fig7_poses(2), controlled=(0,))
    a, b = HorizonPlanner(budget_fraction=0.05), HorizonPlanner(budget_fraction=0.05)
    xa, xb = a.optimise(req), b.optimise(req)
    np.testing.assert_array_equal(xa, xb)  # same belief, same budget: the same joint plan on every node
    assert a.last["J"] >= max(a.last["starts"].values()) - 1e-12
    assert set(a.last["starts"]) == {"greedy", "straight", "fan", "mirror"}  # no warm start at the first call
    assert a.last["searched"][0] == max(a.last["starts"], key=a.last["starts"].get)  # best start searched first
    assert a.plan(req).keys() == {0}


def test_budget_bounds_the_work(prior):
    req = request_for(prior, fig7_poses(2))
    small = HorizonPlanner(budget_fraction=0.01)
    large = HorizonPlanner(budget_fraction=0.2)
    small.optimise(req)
    large.optimise(req)
    # the starts are always scored; past them the search stops at the budget (one move of overshoot)
    assert small.last["cells"] < large.last["cells"]
    assert large.last["cells"] <= large.last["budget_cells"] * 1.1
    assert large.last["J"] >= small.last["J"] - 1e-12
    assert math.isclose(HorizonPlanner(budget_fraction=0.5, speedup=4).budget_s(1.0), 0.125)


def test_injected_clock_stops_at_the_deadline(prior):
    req = request_for(prior, fig7_poses(2))
    ticks = itertools.count()
    p = HorizonPlanner(budget_fraction=10.0).use_clock(lambda: float(next(ticks)))  # 1 s per reading
    p.optimise(req)
    assert p.last["iterations"] <= 10  # one reading per objective evaluation: stopped by the clock ...
    assert p.last["iterations"] >= 1
    assert p.last["cells"] < p.last["budget_cells"] / 10


def test_warm_start_is_the_previous_plan_shifted(prior):
    req = request_for(prior, fig7_poses(2))
    p = HorizonPlanner(budget_fraction=0.05)
    first = p.optimise(req)
    shifted = HorizonPlanner._shifted(first, 5)
    np.testing.assert_allclose(shifted[:, :-1], (4 * first[:, :-1] + first[:, 1:]) / 5)
    p.optimise(req)
    assert "warm" in p.last["starts"]


def test_drift_is_scored_in_the_frame_moving_with_the_target(prior):
    """Glimpse t is scored at its position minus t mean drifts (the belief is not re-predicted)."""
    from sarplanner.planning.horizon import StepBudget, _Objective
    from sarplanner.planning.quasi_optimal import track
    poses = fig7_poses(1, north_m=-300.0)
    drift = WindDriftMotion(mean_direction_rad=0.0, drift_factor=1.0)
    req = request_for(prior, poses, motion=drift)
    J = _Objective(prior, req, 4, 5, StepBudget(max_cells=1e9))
    pieces = np.array([0.1, -0.2, 0.0, 0.3])
    e, n = J.positions(0, pieces)
    te, tn, _ = track(req.platforms[0].vehicle, poses[0], np.repeat(pieces, 5), 1.0)
    de, dn = drift.mean_displacement_m(1.0)
    np.testing.assert_allclose(e, te - np.arange(20) * de)
    np.testing.assert_allclose(n, tn - np.arange(20) * dn)
    assert de > 15.0  # about 19.6 m/s to the east


def test_out_of_time_before_the_greedy_start_still_returns_a_plan(prior):
    """A step whose deadline has passed by the first check skips the costly greedy rollout and flies
    the best of the cheap starts: the planner never blocks the step on its starts."""
    req = request_for(prior, fig7_poses(2), controlled=(0,))
    readings = itertools.chain([0.0], itertools.repeat(1e9))  # the deadline is gone at the first check
    p = HorizonPlanner(budget_fraction=0.5).use_clock(lambda: next(readings))
    decision = p.plan(req)
    assert decision.keys() == {0} and math.isfinite(decision[0])
    assert "greedy" not in p.last["starts"] and p.last["iterations"] == 0 and p.last["searched"] == []
    assert set(p.last["starts"]) == {"straight", "fan", "mirror"}
    late = itertools.chain([0.0], itertools.repeat(1e9))
    only_greedy = HorizonPlanner(starts=("greedy",)).use_clock(lambda: next(late))
    only_greedy.plan(req)
    assert set(only_greedy.last["starts"]) == {"straight"}


def test_footprint_table_is_eq20_out_to_the_planning_cut():
    """The planner's table of log(1 - P_D) over r^2: eq. 20 (lifted to reach 0 at the cut) where P_D is at
    least plan_min_p_detect, zero beyond; the cut is where eq. 20 falls to it."""
    from sarplanner.core import RangeDetectionSensor
    from sarplanner.planning.horizon import _Footprint
    sensor = RangeDetectionSensor()
    fp = _Footprint(sensor, 250.0, 1e-3)
    assert 550.0 < fp.radius_m < 650.0 < sensor.footprint_radius_m(250.0)
    assert float(sensor.p_detect(fp.radius_m, 250.0)) >= 1e-3 > float(sensor.p_detect(fp.radius_m + 1.0, 250.0))
    r = np.linspace(0.0, fp.radius_m, 200)
    index = np.minimum((r * r * fp.per_r2 + 0.5).astype(int), len(fp.table) - 1)
    exact = np.log1p(-sensor.p_detect(r, 250.0)) - math.log1p(-float(sensor.p_detect(fp.radius_m, 250.0)))
    np.testing.assert_allclose(fp.table[index], exact, atol=1e-2)  # the nearest of 4096 samples in r^2
    assert fp.table[-1] == 0.0


def test_gradient_is_the_derivative_of_the_objective(prior):
    """The analytic gradient the L-BFGS-B search climbs agrees with central differences of J."""
    from sarplanner.planning.horizon import StepBudget, _Objective
    req = request_for(prior, fig7_poses(2))
    J = _Objective(prior, req, 4, 5, StepBudget(max_cells=math.inf))
    x = np.random.default_rng(3).uniform(-0.8, 0.8, (2, 4))

    def j(x):
        return J.full([J.miss(i, x[i:i + 1])[0] for i in range(2)])
    tracks = [J.track(i, x[i]) for i in range(2)]
    misses = [(t.rows, t.cols, t.q) for t in tracks]
    grad = np.stack([J.gradient(i, x[i], tracks[i], HorizonPlanner._weights(J.pdf, misses, i))
                     for i in range(2)]) / J.mass0
    central = np.zeros_like(x)
    for i, k in itertools.product(range(2), range(4)):
        up, down = x.copy(), x.copy()
        up[i, k] += 1e-3
        down[i, k] -= 1e-3
        central[i, k] = (j(up) - j(down)) / 2e-3
    assert np.abs(central).max() > 1e-3  # a gradient worth comparing
    np.testing.assert_allclose(grad, central, atol=0.02 * np.abs(central).max())


def test_glimpses_after_the_search_ends_are_not_scored(prior):
    """With three steps left, a plan is scored on three glimpses: pieces after them change nothing."""
    from sarplanner.planning.horizon import StepBudget, _Objective
    req = request_for(prior, fig7_poses(2, north_m=-600.0), step=57, end_step=60)
    J = _Objective(prior, req, 4, 5, StepBudget(max_cells=math.inf))
    assert J.T == 3 and len(J.positions(0, np.zeros(4))[0]) == 3
    a, b = np.zeros((2, 4)), np.zeros((2, 4))
    b[:, 1:] = 1.0
    score = [J.full([J.miss(i, x[i:i + 1])[0] for i in range(2)]) for x in (a, b)]
    assert score[0] == score[1] > 0
    assert _Objective(prior, request_for(prior, fig7_poses(2)), 4, 5, StepBudget(max_cells=math.inf)).T == 20


def test_gradient_and_pattern_search_both_improve_on_their_starts(prior):
    req = request_for(prior, fig7_poses(2))
    for search in ("gradient", "pattern"):
        p = HorizonPlanner(n_pieces=6, budget_fraction=0.5, search=search)
        p.optimise(req)
        assert p.last["J"] > max(p.last["starts"].values()) + 1e-4, search
