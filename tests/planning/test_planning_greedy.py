"""Greedy coordinated planner and the one-step rewards."""

import math

import numpy as np
from planning_helpers import platforms, request_for

from sarplanner.core import Pose, gaussian_prior
from sarplanner.planning import GreedyPlanner
from sarplanner.planning.greedy import candidate_rates
from sarplanner.planning.reward import ExpectedDetection, joint_expected_detection


def test_turns_toward_the_mass(grid):
    north = gaussian_prior(grid, east_m=0, north_m=900, sigma_m=300)
    south = gaussian_prior(grid, east_m=0, north_m=-900, sigma_m=300)
    pose = Pose(east_m=-300, north_m=0, heading_rad=0.0, alt_m=250)  # flying east
    assert GreedyPlanner().plan(request_for(north, [pose]))[0] > 0  # left, CCW
    assert GreedyPlanner().plan(request_for(south, [pose]))[0] < 0


def test_candidates_span_the_bounds_straight_first():
    u = candidate_rates(1.0, 5)
    assert u[0] == 0 and set(np.round(u, 12)) == {-1.0, -0.5, 0.0, 0.5, 1.0}


def test_joint_reward_counts_overlap_once(prior):
    sensor = platforms(1)[0].sensor
    one = joint_expected_detection(prior, [(sensor, 0.0, 0.0, 250.0)])
    two = joint_expected_detection(prior, [(sensor, 0.0, 0.0, 250.0)] * 2)
    apart = joint_expected_detection(prior, [(sensor, -600.0, 0.0, 250.0), (sensor, 600.0, 0.0, 250.0)])
    reward = ExpectedDetection(prior, sensor, 250.0)
    assert math.isclose(one, reward.at(0.0, 0.0), rel_tol=1e-2)
    assert one < two < 2 * one
    assert math.isclose(apart, reward.at(-600.0, 0.0) + reward.at(600.0, 0.0), rel_tol=1e-2)
