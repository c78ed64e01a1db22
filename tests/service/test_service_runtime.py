"""The service runtime against in-memory vehicles: same search as offline, failsafes, shutdown."""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sarplanner.errors import ConnectionLostError
from sarplanner.events import LogMessage, SearchEnded, StepRecorded
from sarplanner.mission import load_mission
from sarplanner.service.observations import VirtualSensor
from sarplanner.service.runtime import ServiceOptions, run_search
from sarplanner.sim import simulate
from tests.service.fakes import fakes_for

ROOT = Path(__file__).resolve().parents[2]


def small_mission(steps: int = 30):
    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    return dataclasses.replace(m, duration_s=float(steps))


NO_TRANSIT = ServiceOptions(transit=False)  # the fakes start on their start poses


def run(mission, links, options=NO_TRANSIT, **kw):
    return asyncio.run(run_search(mission, links, observations=VirtualSensor(mission, expected=True),
                                  options=options, **kw))


def test_the_service_flies_the_same_search_as_the_offline_simulator():
    m = small_mission(30)
    links = fakes_for(m, speedup=40.0)
    events = []
    r = run(m, links, on_event=events.append)
    assert r.steps == 30 and not r.detected and r.nodes_identical
    assert all(v.took_off and v.flew_guided and v.final_mode == "RTL" for v in r.vehicles)
    # offline, from where the vehicles actually were when the search began
    sc = dataclasses.replace(m.scenario(), start_poses=tuple(r.start_poses[v.name] for v in m.vehicles))
    offline = simulate(sc, m.make_planner)
    assert r.P[-1] == pytest.approx(offline.stats.P[-1], rel=0.05)
    assert [e.step for e in events if isinstance(e, StepRecorded)] == list(range(1, 31))
    assert isinstance(events[-1], SearchEnded)
    assert len(r.latencies_ms) == 29 and all(x >= 0 for x in r.latencies_ms)


def test_a_vehicle_that_never_connects_fails_clearly_within_the_timeout():
    m = small_mission(5)
    links = fakes_for(m)
    links[1].answers = False
    with pytest.raises(ConnectionLostError, match="uav2: no heartbeat within 0.5 s"):
        run(m, links, options=ServiceOptions(connect_timeout_s=0.5, transit=False))


def test_a_vehicle_that_goes_silent_is_marked_lost_and_the_search_goes_on():
    m = small_mission(40)
    links = fakes_for(m, speedup=20.0)
    events = []

    def kill_then_revive(event):
        events.append(event)
        if isinstance(event, StepRecorded) and event.step == 5:
            links[1].answers = False
        if isinstance(event, StepRecorded) and event.step == 25:
            links[1].answers = True

    r = run(m, links, on_event=kill_then_revive, options=ServiceOptions(lost_after_s=0.3, transit=False))
    assert r.steps == 40
    uav2 = r.vehicles[1]
    assert uav2.lost_count == 1 and uav2.status in ("searching", "returning")
    texts = [e.text for e in events if isinstance(e, LogMessage)]
    assert any("uav2: no telemetry" in t and "marked lost" in t for t in texts)
    assert any("uav2: back in contact" in t for t in texts)
    assert r.vehicles[0].observations == 40 and r.vehicles[1].observations < 40
    lost_steps = [e.step for e in events if isinstance(e, StepRecorded)
                  and next(v for v in e.vehicles if v.name == "uav2").status == "lost"]
    assert lost_steps and 5 < min(lost_steps) and max(lost_steps) < 40


def test_cancelling_the_service_still_sends_every_vehicle_home():
    m = small_mission(1000)
    links = fakes_for(m, speedup=5.0)

    async def main():
        task = asyncio.create_task(run_search(m, links, observations=VirtualSensor(m, expected=True),
                                               options=NO_TRANSIT))
        await asyncio.sleep(1.0)
        task.cancel()
        return await task

    r = asyncio.run(main())
    assert r.interrupted and 0 < r.steps < 1000
    assert all(link.commands[-1] == "rtl" for link in links)


def test_truth_mode_ends_at_the_first_detection():
    m = dataclasses.replace(small_mission(60), truth_east_north_m=(0.0, -1000.0))
    links = fakes_for(m, speedup=40.0)
    r = asyncio.run(run_search(m, links, observations=VirtualSensor(m, seed=0), options=NO_TRANSIT))
    assert r.detected and r.detection_step is not None and r.steps == r.detection_step < 60
    assert np.all(np.diff(r.P) >= 0)


def test_transit_brings_the_vehicles_to_their_start_poses_first():
    m = small_mission(5)
    links = fakes_for(m, speedup=40.0)
    for link in links:  # both start 2 km east of their start, flying south
        link._pose = type(link._pose)(east_m=link._pose.east_m + 2000.0, north_m=link._pose.north_m,
                                      heading_rad=-1.5707963, alt_m=250.0)
    r = run(m, links, options=ServiceOptions())
    for v in m.vehicles:
        p = r.start_poses[v.name]
        assert abs(p.east_m - v.start.east_m) < 150 and abs(p.north_m - v.start.north_m) < 150
