"""Cooperative one-step planner: joint reward never below the coordinated (greedy) one."""

import math

import numpy as np
import pytest
from planning_helpers import fig7_poses, request_for

from sarplanner.core import Belief, Pose
from sarplanner.planning import CooperativePlanner, GreedyPlanner
from sarplanner.planning.reward import joint_expected_detection


def _joint(req, decision):
    legs = []
    for i, u in decision.items():
        p = req.platforms[i].vehicle.step(req.poses[i], u, req.dt_s)
        legs.append((req.platforms[i].sensor, p.east_m, p.north_m, p.alt_m))
    return joint_expected_detection(req.belief, legs)


@pytest.mark.parametrize("seed", range(4))
def test_joint_reward_at_least_the_coordinated_one(prior, seed):
    rng = np.random.default_rng(seed)
    poses = [Pose(east_m=float(e), north_m=float(n), heading_rad=float(h), alt_m=250)
             for e, n, h in zip(rng.uniform(-600, 600, 3), rng.uniform(-600, 600, 3),
                                rng.uniform(-math.pi, math.pi, 3), strict=True)]
    req = request_for(prior, poses)
    decision, j_coop, j_start = CooperativePlanner().solve(req)
    greedy = {i: GreedyPlanner().plan(request_for(prior, poses, controlled=(i,)))[i] for i in range(3)}
    assert math.isclose(j_start, _joint(req, greedy), rel_tol=1e-12)
    assert math.isclose(j_coop, _joint(req, decision), rel_tol=1e-12)
    assert j_coop >= j_start


def test_two_vehicles_on_one_spot_split_up(grid):
    """On a flat belief every heading scores the same for one vehicle: the coordinated vehicles
    both fly straight over the same cells, the cooperative pair splits up. (On a steep belief
    the joint optimum of a single 50 m step can be to share the footprint.)"""
    flat = Belief.from_density(grid, np.ones(grid.shape))
    pose = Pose(east_m=0, north_m=0, heading_rad=math.pi / 4, alt_m=250)
    req = request_for(flat, [pose, pose])
    greedy = GreedyPlanner().plan(request_for(flat, [pose, pose], controlled=(0,)))[0]
    decision, j_coop, j_start = CooperativePlanner().solve(req)
    assert greedy == 0.0
    assert decision[0] != decision[1]
    assert j_coop > j_start == pytest.approx(_joint(req, {0: greedy, 1: greedy}), rel=1e-12)


def test_single_vehicle_is_greedy(prior):
    poses = fig7_poses(1)
    req = request_for(prior, poses)
    assert CooperativePlanner().plan(req) == GreedyPlanner().plan(req)
