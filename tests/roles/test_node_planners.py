"""Which planners run on a node (``sarplanner node``) is a capability each planner declares."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import pytest

from sarplanner.errors import MissionError
from sarplanner.mission import load_mission
from sarplanner.planning.base import PlanRequest
from sarplanner.planning.registry import PLANNERS
from sarplanner.service.node_runtime import node_planner, node_planners

FIG7 = Path(__file__).parents[2] / "missions" / "paper-fig7-two-uav.toml"


@dataclass(slots=True)
class StraightPlanner:
    """Test-only: every vehicle it controls flies straight on."""

    name: str = "test_straight"
    centralised: bool = False
    runs_on_node: ClassVar[bool] = True

    def plan(self, request: PlanRequest) -> Mapping[int, float]:
        return {i: 0.0 for i in request.controlled}


@dataclass(slots=True)
class ConsolePlanner(StraightPlanner):
    name: str = "test_console"
    runs_on_node: ClassVar[bool] = False


def test_the_shipped_node_planners_are_those_that_declare_it():
    assert node_planners() == ("greedy", "formation", "horizon")
    assert all(PLANNERS[n].runs_on_node for n in node_planners())


def test_a_planner_that_declares_it_runs_on_a_node_and_one_that_does_not_is_refused(monkeypatch):
    monkeypatch.setitem(PLANNERS, "test_straight", StraightPlanner)
    monkeypatch.setitem(PLANNERS, "test_console", ConsolePlanner)
    assert node_planners() == ("greedy", "formation", "horizon", "test_straight")
    m = load_mission(FIG7)
    name, plan = node_planner(m, "test_straight", 1)
    assert name == "test_straight" and plan(0, tuple(v.start for v in m.vehicles), m.prior) == 0.0
    for refused in ("test_console", "quasi_optimal"):
        with pytest.raises(MissionError, match=f"planner '{refused}' decides .* choose one of greedy, formation, "
                                               "horizon, test_straight") as info:
            node_planner(m, refused, 0)
        assert info.value.key == "mission.planner"


def test_horizon_nodes_on_the_same_belief_fly_their_own_pieces_of_one_joint_plan():
    # no plans are exchanged: each node plans the team on its belief; with the budget counted in cell
    # evaluations (no wall clock) the search is deterministic, so nodes holding one belief agree
    import dataclasses

    from sarplanner.planning import HorizonPlanner

    m = load_mission(FIG7)
    m = dataclasses.replace(m, planner_options={**m.planner_options, "horizon": {"n_pieces": 4}})
    poses = tuple(v.start for v in m.vehicles)
    rates = [node_planner(m, "horizon", i)[1](0, poses, m.prior) for i in range(len(m.vehicles))]
    platforms = tuple(v.platform for v in m.vehicles)
    joint = HorizonPlanner(n_pieces=4).plan(PlanRequest(
        belief=m.prior, step=0, dt_s=m.dt_s, poses=poses, platforms=platforms, controlled=(0, 1), motion=m.motion,
        fence=m.geofence, end_step=m.steps))
    assert rates == [joint[0], joint[1]]
    assert rates[0] != rates[1]   # not one rate given to both: each flies its own piece
