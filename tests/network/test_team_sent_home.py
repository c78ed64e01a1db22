"""A vehicle sent home (``planning`` False in ``SearchTeam.decide``) is out of every plan: it gets no rate,
and no planner that models the team counts its footprint any more, so the others plan as the team that
is really left (they would otherwise leave to it cells nobody searches)."""

from __future__ import annotations

import dataclasses

import pytest

from sarplanner.network.team import SearchTeam
from sarplanner.planning import CooperativePlanner, HorizonPlanner, make_planner
from sarplanner.planning.base import PlanRequest, team_request
from tests.scenarios import small_scenario


def two_on_one_spot():
    """Two identical vehicles on the same pose: planned together they split up, alone one flies on."""
    sc = small_scenario(vehicles=2)
    return dataclasses.replace(sc, platforms=(sc.platforms[0], dataclasses.replace(sc.platforms[0], name="uav2")),
                               start_poses=(sc.start_poses[0], sc.start_poses[0]))


def team_of(sc, make_planner):
    return SearchTeam(grid=sc.grid, prior=sc.prior, motion=sc.motion, dt_s=sc.dt_s, platforms=sc.platforms,
                      make_planner=make_planner)


def alone(sc, planner, belief):
    """Vehicle 0's rate from a request that holds vehicle 0 only."""
    req = PlanRequest(belief=belief, step=0, dt_s=sc.dt_s, poses=sc.start_poses[:1], platforms=sc.platforms[:1],
                      controlled=(0,), motion=sc.motion)
    return planner.plan(req)[0]


@pytest.mark.parametrize("make_planner", [CooperativePlanner, lambda: HorizonPlanner(n_pieces=3, budget_fraction=0.05)],
                         ids=["cooperative", "horizon"])
def test_the_vehicle_left_plans_as_if_it_were_alone(make_planner):
    sc = two_on_one_spot()
    both = team_of(sc, make_planner).decide(0, sc.start_poses)
    team = team_of(sc, make_planner)
    predicted = team.predict()
    rates = team.plan(0, sc.start_poses, predicted, planning=[True, False])
    assert rates[1] == 0.0
    assert rates[0] == alone(sc, make_planner(), predicted[1])
    assert both[0] != rates[0] or both[1] != rates[0]  # together they would not both fly the lone choice


def test_nobody_left_searching_gets_no_plan():
    sc = two_on_one_spot()
    calls = []

    class Counted(CooperativePlanner):
        def plan(self, request):
            calls.append(request)
            return CooperativePlanner.plan(self, request)
    assert team_of(sc, Counted).decide(0, sc.start_poses, [False, False]) == [0.0, 0.0] and not calls


@pytest.mark.parametrize("pattern", ["formation", "parallel_track", "expanding_square"])
def test_a_pattern_keeps_its_lanes_when_one_vehicle_leaves(pattern):
    """Lanes and sub-areas are dealt once: the others fly on theirs, the one that left is left unflown."""
    sc = small_scenario(vehicles=3)
    team, same = team_of(sc, lambda: make_planner(pattern)), team_of(sc, lambda: make_planner(pattern))
    poses = list(sc.start_poses)
    for k in range(3):
        team.decide(k, poses)
        same.decide(k, poses)
    left = team.decide(3, poses, [True, False, True])
    kept = same.decide(3, poses)
    assert left == [kept[0], 0.0, kept[2]]


def test_team_request_renumbers_the_vehicles_still_searching():
    sc = small_scenario(vehicles=3)
    req = PlanRequest(belief=sc.prior, step=0, dt_s=1.0, poses=sc.start_poses, platforms=sc.platforms,
                      controlled=(2,), searching=(0, 2))
    sub, original = team_request(req)
    assert original == (0, 2) and sub.platforms == (sc.platforms[0], sc.platforms[2]) and sub.controlled == (1,)
    assert sub.poses == (sc.start_poses[0], sc.start_poses[2]) and sub.searching is None
    with pytest.raises(ValueError, match="controlled but not searching"):
        team_request(dataclasses.replace(req, controlled=(1,)))
