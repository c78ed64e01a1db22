"""Planning some vehicles in other processes (service/plan_pool.py) decides exactly as the team
does in one process, and leaves no process behind."""

from __future__ import annotations

import functools

import pytest

from sarplanner.mission import load_mission
from sarplanner.network.team import SearchTeam
from sarplanner.service.plan_pool import PlanProcesses, TeamSetup
from tests.service.test_run_e2e import FIG7

NO_FLY = FIG7.with_name("demo-no-fly.toml")   # two copters, a geofence and a no-fly zone
FIG9 = FIG7.with_name("paper-fig9-ten-uav.toml")


def team_for(m) -> SearchTeam:
    sc = m.scenario()
    return SearchTeam(grid=sc.grid, prior=sc.prior, motion=sc.motion, dt_s=sc.dt_s, platforms=sc.platforms,
                      make_planner=m.make_planner, fence=sc.fence, end_step=sc.steps)


def fly(team: SearchTeam, m, steps: int) -> list[list[float]]:
    sc = m.scenario()
    poses, decided = list(sc.start_poses), []
    for k in range(1, steps + 1):
        rates = team.decide(k - 1, poses)
        decided.append(rates)
        for i, plat in enumerate(sc.platforms):
            poses[i] = plat.vehicle.step(poses[i], rates[i], sc.dt_s)
        team.observe([team.report(p.name, k, poses[i], False) for i, p in enumerate(sc.platforms)], now_s=k * sc.dt_s)
    return decided


@pytest.mark.parametrize(("path", "processes"), [(FIG7, 1), (NO_FLY, 1), (FIG9, 2)])
def test_vehicles_planned_in_other_processes_get_the_same_rates_to_the_bit(path, processes):
    m = load_mission(path)
    steps = 12
    alone = team_for(m)
    expected = fly(alone, m, steps)
    sc = m.scenario()
    setup = TeamSetup(grid=sc.grid, platforms=tuple(sc.platforms), dt_s=sc.dt_s, motion=sc.motion, fence=sc.fence,
                      end_step=sc.steps, make_planner=functools.partial(m.make_planner, None))
    team = team_for(m)
    with PlanProcesses(setup, processes) as pool:
        assert pool.indices and 0 not in pool.indices   # vehicle 0 stays with the team: both paths are used
        assert len(pool._procs) == processes
        team.remote = pool
        got = fly(team, m, steps)
        procs = list(pool._procs)
    assert got == expected
    assert team.fence_summary() == alone.fence_summary()
    assert all(not p.is_alive() for p in procs)


def test_a_planning_process_that_fails_is_an_error_naming_what_failed():
    m = load_mission(FIG7)
    sc = m.scenario()
    setup = TeamSetup(grid=sc.grid, platforms=tuple(sc.platforms), dt_s=sc.dt_s, motion=sc.motion, fence=None,
                      end_step=sc.steps, make_planner=functools.partial(m.make_planner, "no-such-planner"))
    with pytest.raises(RuntimeError, match="planning process failed.*no-such-planner"):
        PlanProcesses(setup, 1)


def test_the_service_with_a_planning_process_flies_the_search_it_flies_without():
    from sarplanner.events import LogMessage
    from tests.service.test_service_runtime import fleet, run, small_mission

    m = small_mission(15)
    results = []
    for processes in (0, 1):
        clock, links = fleet(m, speedup=40.0)
        events = []
        results.append(run(m, links, clock, on_event=events.append, options={"plan_processes": processes}))
        said = [e.text for e in events if isinstance(e, LogMessage)]
        assert any("1 of 2 vehicles planned in 1 other process" in t for t in said) == (processes == 1)
    without, with_one = results
    assert with_one.steps == without.steps == 15
    assert with_one.P == without.P
