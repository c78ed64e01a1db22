"""The MAVLink service keeps to the geofence as the simulator does (the same planners, through the
same planning.base.decide): the no-fly demo flown by in-memory vehicles on a virtual clock, every
position they flew (their own 0.05 s integration steps) checked with shapely."""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path

import numpy as np
import shapely

from sarplanner.events import LogMessage, SearchStarted
from sarplanner.mission import load_mission
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.observations import VirtualSensor
from sarplanner.service.runtime import run_search
from tests.service.fakes import VirtualClock, fakes_for

MISSION = Path(__file__).resolve().parents[2] / "missions" / "demo-no-fly.toml"


class _Recording:
    """A fake vehicle's kinematics that keep every pose they produce."""

    def __init__(self, model):
        self.model, self.poses = model, []
        self.speed_m_s = model.speed_m_s

    def step(self, pose, u, dt_s):
        pose = self.model.step(pose, u, dt_s)
        self.poses.append(pose)
        return pose


def _fly(mission):
    clock = VirtualClock()
    links = fakes_for(mission, clock, speedup=40.0)
    for link in links:
        link._model = _Recording(link._model)
    events = []
    r = asyncio.run(run_search(mission, links, observations=VirtualSensor(mission, expected=True),
                               options=ServiceOptions(clock=clock, transit=False), on_event=events.append))
    xy = np.array([(p.east_m, p.north_m) for link in links for p in link._model.poses])
    return r, xy, events


def test_the_service_flies_the_no_fly_demo_clear_of_the_zone_and_inside_the_fence():
    full = load_mission(MISSION)  # 120 s: unfenced, copter2 enters the zone at about 40 s
    m = dataclasses.replace(full, duration_s=80.0)
    f = m.geofence
    assert f is not None and f.inclusion is not None
    zone, fence = shapely.Polygon(f.no_fly[0]), shapely.Polygon(f.inclusion)
    r, xy, events = _fly(m)
    assert r.steps == 80 and len(xy) > 80 * 2 * 15  # dense: every 0.05 s of two vehicles
    assert not shapely.intersects_xy(zone, xy[:, 0], xy[:, 1]).any()
    assert shapely.contains_xy(fence, xy[:, 0], xy[:, 1]).all()
    started = next(e for e in events if isinstance(e, SearchStarted))
    assert np.allclose(started.no_fly_east_north_m[0], f.no_fly[0])  # what Rerun draws
    # the same vehicles without the fence fly into the zone: the check above can fail
    _, free_xy, _ = _fly(dataclasses.replace(full, geofence=None))
    assert shapely.intersects_xy(zone, free_xy[:, 0], free_xy[:, 1]).any()


def _transit_across_the_zone(mission):
    """copter1 launched north of the wind farm, its start south of it: the straight way crosses the zone."""
    clock = VirtualClock()
    links = fakes_for(mission, clock, speedup=40.0)
    launch = dataclasses.replace(mission.vehicles[0].start, east_m=160.0, north_m=400.0, heading_rad=-np.pi / 2)
    links[0]._pose = launch
    for link in links:
        link._model = _Recording(link._model)
    said = []
    r = asyncio.run(run_search(mission, links, observations=VirtualSensor(mission, expected=True),
                               options=ServiceOptions(clock=clock),
                               on_event=lambda e: said.append(e.text) if isinstance(e, LogMessage) else None))
    xy = np.array([(p.east_m, p.north_m) for p in links[0]._model.poses])
    return r, xy, said


def test_the_way_to_the_start_goes_round_a_no_fly_zone():
    m = dataclasses.replace(load_mission(MISSION), duration_s=10.0)
    zone = shapely.Polygon(m.geofence.no_fly[0])
    r, xy, said = _transit_across_the_zone(m)
    assert r.steps == 10 and len(xy) > 100
    assert not shapely.intersects_xy(zone, xy[:, 0], xy[:, 1]).any()
    assert any("copter1: at the start of its search" in text for text in said), said[-5:]
    # unfenced, the same transit flies through it: the check above can fail
    _, free_xy, _ = _transit_across_the_zone(dataclasses.replace(m, geofence=None))
    assert shapely.intersects_xy(zone, free_xy[:, 0], free_xy[:, 1]).any()
    moved = r.vehicles[0].summary()["fence_overruled"]["transit"]["moved"]
    assert moved > 0  # the way round is the fence moving the guidance's rates, and the summary says so


def test_simulate_counts_the_rates_the_fence_changed_per_vehicle():
    """The formation flies straight lanes whatever the fence: in the no-fly demo the fence moves some of
    its rates, and the summary's count is exactly the steps where the flown rate is not the planned one."""
    from sarplanner.planning import make_planner
    from sarplanner.sim import simulate

    m = dataclasses.replace(load_mission(MISSION), duration_s=120.0)
    planned: dict[int, list[float]] = {0: [], 1: []}

    class Recorded:
        def __init__(self):
            self.inner = make_planner("formation")
            self.name, self.centralised, self.runs_on_node = "formation", True, False

        def plan(self, request):
            out = self.inner.plan(request)
            for i, u in out.items():
                planned[i].append(float(request.platforms[i].vehicle.clamp(u)))
            return out

    r = simulate(m.scenario(), Recorded)
    counts = r.summary()["fence_overruled"]
    changed = {v.name: sum(a != b for a, b in zip(planned[i], r.turn_rates[v.name], strict=True))
               for i, v in enumerate(m.vehicles)}
    assert {n: c["moved"] + c["turned_away"] for n, c in counts.items()} == changed
    assert sum(changed.values()) > 0
    assert "fence_overruled" not in simulate(dataclasses.replace(m, geofence=None).scenario(), Recorded).summary()
