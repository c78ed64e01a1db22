"""Quasi-optimal piecewise-constant plans (eqs. 12-13) optimised with SLSQP."""

import math
from dataclasses import replace

import numpy as np
import pytest
from planning_helpers import fig7_poses, platforms, request_for

from sarplanner.core import Belief, Pose, Predictor, WindDriftMotion, update
from sarplanner.planning import QuasiOptimalPlanner
from sarplanner.planning.quasi_optimal import coarsen, track

SMALL = {"n_pieces": 3, "piece_s": 5.0, "plan_cell_m": None, "maxiter": 30}


def test_track_matches_the_vehicle_model():
    veh = platforms(1)[0].vehicle
    pose = Pose(east_m=10, north_m=-20, heading_rad=0.3, alt_m=250)
    rates = [0.0, 0.5, -1.1607, 2.0, 1e-9, -0.2]
    east, north, heading = track(veh, pose, rates, 1.0)
    for k, p in enumerate(veh.rollout(pose, rates, 1.0)):
        expected = (p.east_m, p.north_m, p.heading_rad)
        assert (east[k], north[k], heading[k]) == pytest.approx(expected, abs=1e-9)


def test_coarsen_keeps_mass_and_bounds(prior):
    c = coarsen(prior, 3)
    assert c.grid.cell_m == 3 * prior.grid.cell_m and c.grid.shape == (34, 34)
    assert c.pdf.sum() == pytest.approx(prior.pdf.sum(), rel=1e-12)
    assert (c.grid.west_m, c.grid.south_m) == (prior.grid.west_m, prior.grid.south_m)


def test_objective_is_P_gain_of_the_rollout(prior):
    """J(u) equals 1 - prod q from the belief update applied step by step."""
    planner = QuasiOptimalPlanner(**SMALL)
    req = request_for(prior, fig7_poses(2))
    J = planner.objective(req)
    x = np.array([0.1, -0.3, 0.2, -0.1, 0.0, 0.4])
    rates = J.step_rates(x)
    belief, Q = prior, 1.0
    poses = list(req.poses)
    for t in range(rates.shape[1]):
        lks = []
        for i, plat in enumerate(req.platforms):
            poses[i] = plat.vehicle.step(poses[i], rates[i, t], 1.0)
            lks.append(plat.sensor.likelihood(prior.grid, poses[i].east_m, poses[i].north_m, 250.0, False))
        belief, q = update(belief, lks)
        Q *= q
    assert J(x) == pytest.approx(1 - Q, rel=1e-9)


def test_slsqp_plan_beats_both_starts(prior):
    planner = QuasiOptimalPlanner(**SMALL)
    plan = planner.optimise(request_for(prior, fig7_poses(2)))
    assert set(plan.starts) == {"zero", "greedy", "fan"}
    for j_start, j_end in plan.starts.values():
        assert j_end >= j_start
    assert plan.objective == max(j for _, j in plan.starts.values())
    assert plan.objective > plan.starts["zero"][0]
    assert np.all(np.abs(plan.rates) <= 1.1607 + 1e-12)


def test_plan_is_held_then_replanned(prior):
    planner = QuasiOptimalPlanner(**SMALL)
    req = request_for(prior, fig7_poses(2))
    first = planner.plan(req)
    plan = planner.plan_held
    poses = list(req.poses)
    for k in range(1, 4):
        poses = [req.platforms[i].vehicle.step(poses[i], plan.rates[i, k - 1], 1.0) for i in range(2)]
        out = planner.plan(replace(req, step=k, poses=tuple(poses)))
        assert planner.plan_held is plan and out == {i: plan.rates[i, k] for i in range(2)}
    assert first == {i: plan.rates[i, 0] for i in range(2)}
    moved = (replace(poses[0], east_m=poses[0].east_m + 30.0), poses[1])  # not where the plan put it
    planner.plan(replace(req, step=4, poses=moved))
    assert planner.plan_held is not plan and planner.plan_held.start_step == 4


def test_receding_horizon_replans_every_replan_s(prior):
    planner = QuasiOptimalPlanner(**SMALL, replan_s=2.0)
    req = request_for(prior, fig7_poses(1))
    planner.plan(req)
    plan = planner.plan_held
    pose = req.platforms[0].vehicle.step(req.poses[0], plan.rates[0, 0], 1.0)
    planner.plan(replace(req, step=1, poses=(pose,)))
    assert planner.plan_held is plan
    pose = req.platforms[0].vehicle.step(pose, plan.rates[0, 1], 1.0)
    planner.plan(replace(req, step=2, poses=(pose,)))
    assert planner.plan_held is not plan


def test_two_vehicles_plan_apart(prior):
    """Started on one spot, the joint plan does not fly the two sensors over the same cells."""
    pose = Pose(east_m=0, north_m=-1250, heading_rad=math.pi / 2, alt_m=250)
    planner = QuasiOptimalPlanner(**SMALL)
    plan = planner.optimise(request_for(prior, [pose, pose]))
    J = planner.objective(request_for(prior, [pose, pose]))
    (e0, n0, _), (e1, n1, _) = J.tracks(plan.pieces.ravel())
    assert math.hypot(e0[-1] - e1[-1], n0[-1] - n1[-1]) > 200.0
    single = planner.optimise(request_for(prior, [pose]))
    duplicate = J(np.concatenate([single.pieces.ravel()] * 2))  # both fly the best solo plan
    assert plan.objective > duplicate + 0.01


def test_drifting_target_is_predicted_inside_the_rollout(prior):
    drift = WindDriftMotion(drift_factor=1.0, mean_direction_rad=math.pi / 2, n_speed=8, n_direction=8)
    planner = QuasiOptimalPlanner(**SMALL)
    still = planner.objective(request_for(prior, fig7_poses(2)))
    moving = planner.objective(request_for(prior, fig7_poses(2), motion=drift))
    x = np.zeros(6)
    assert moving.predictor is not None and moving(x) != still(x)
    # the rollout with prediction equals predict/update by hand
    pred = Predictor(prior.grid, drift.kernel(prior.grid.cell_m, 1.0))
    belief, Q = prior, 1.0
    poses = list(fig7_poses(2))
    for t in range(15):
        if t:
            belief = pred.predict(belief)
        plats = platforms(2)
        poses = [plats[i].vehicle.step(poses[i], 0.0, 1.0) for i in range(2)]
        belief, q = update(belief, [plats[i].sensor.likelihood(prior.grid, p.east_m, p.north_m, 250.0, False)
                                    for i, p in enumerate(poses)])
        Q *= q
    assert moving(x) == pytest.approx(1 - Q, rel=1e-9)


def test_coarse_planning_grid_is_close(prior):
    fine = QuasiOptimalPlanner(**SMALL).objective(request_for(prior, fig7_poses(2)))
    coarse_planner = QuasiOptimalPlanner(**{**SMALL, "plan_cell_m": 80.0})
    coarse = coarse_planner.objective(request_for(prior, fig7_poses(2)))
    assert coarse.belief.grid.cell_m == 80.0
    x = np.array([0.1, -0.3, 0.2, -0.1, 0.0, 0.4])
    assert coarse(x) == pytest.approx(fine(x), rel=0.01)


def test_unnormalised_belief_is_fine(prior):
    """J is relative to the belief's mass (a predicted belief may have lost mass off the grid)."""
    half = Belief(grid=prior.grid, pdf=prior.pdf * 0.5, outside_mass=0.5)
    J = QuasiOptimalPlanner(**SMALL).objective(request_for(half, fig7_poses(2)))
    J1 = QuasiOptimalPlanner(**SMALL).objective(request_for(prior, fig7_poses(2)))
    assert J(np.zeros(6)) == pytest.approx(0.5 * J1(np.zeros(6)), rel=1e-9)
