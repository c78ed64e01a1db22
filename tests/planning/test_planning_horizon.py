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
    assert p.last["sweeps"] <= 2  # 10 readings: stopped by the clock long before the cell budget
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
    assert "greedy" not in p.last["starts"] and p.last["sweeps"] == 0 and p.last["searched"] == []
    assert set(p.last["starts"]) == {"straight", "fan", "mirror"}
    late = itertools.chain([0.0], itertools.repeat(1e9))
    only_greedy = HorizonPlanner(starts=("greedy",)).use_clock(lambda: next(late))
    only_greedy.plan(req)
    assert set(only_greedy.last["starts"]) == {"straight"}
