"""The service runtime against in-memory vehicles on a virtual clock (nothing here depends on how busy
the machine is): same search as offline, failsafes in vehicle time, launch failures, shutdown."""

from __future__ import annotations

import asyncio
import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from sarplanner.core.vehicle import ConstantSpeedVehicle
from sarplanner.errors import CommandError, ConnectionLostError, VehicleError
from sarplanner.events import LogMessage, SearchEnded, StepRecorded
from sarplanner.mission import load_mission
from sarplanner.service.flights import ServiceOptions, pose_from_telemetry
from sarplanner.service.observations import VirtualSensor
from sarplanner.service.runtime import run_search
from sarplanner.sim import simulate
from tests.service.fakes import VirtualClock, fakes_for

ROOT = Path(__file__).resolve().parents[2]


def small_mission(steps: int = 30):
    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    return dataclasses.replace(m, duration_s=float(steps))


def fleet(mission, **kw):
    clock = VirtualClock()
    return clock, fakes_for(mission, clock, **kw)


def run(mission, links, clock, transit=False, **kw):
    opts = ServiceOptions(clock=clock, transit=transit, **kw.pop("options", {}))
    return asyncio.run(run_search(mission, links, observations=VirtualSensor(mission, expected=True),
                                  options=opts, **kw))


def test_the_service_flies_the_same_search_as_the_offline_simulator():
    m = small_mission(30)
    clock, links = fleet(m, speedup=40.0)
    events = []
    r = run(m, links, clock, on_event=events.append)
    assert r.steps == 30 and not r.detected and r.nodes_identical
    assert all(v.took_off and v.flew_guided and v.final_mode == "RTL" for v in r.vehicles)
    # offline, from where the vehicles actually were when the search began
    sc = dataclasses.replace(m.scenario(), start_poses=tuple(r.start_poses[v.name] for v in m.vehicles))
    offline = simulate(sc, m.make_planner)
    assert r.P[-1] == pytest.approx(offline.stats.P[-1], rel=0.05)
    assert [e.step for e in events if isinstance(e, StepRecorded)] == list(range(1, 31))
    assert isinstance(events[-1], SearchEnded)
    assert len(r.latencies_ms) == 29 and all(x >= 0 for x in r.latencies_ms)
    # eq. 10 over the horizon, by hand: sum_k t_k (P_k - P_{k-1})
    mttd = sum((k + 1) * m.dt_s * (p - before) for k, (p, before) in enumerate(zip(r.P, [0.0, *r.P[:-1]], strict=True)))
    assert r.summary()["mttd_s"] == pytest.approx(mttd, rel=1e-9) and mttd > 0


def test_a_vehicle_that_never_connects_fails_clearly_within_the_timeout():
    m = small_mission(5)
    clock, links = fleet(m)
    links[1].answers = False
    with pytest.raises(ConnectionLostError, match="uav2: no heartbeat within 0.5 s"):
        run(m, links, clock, options={"connect_timeout_s": 0.5})


def test_a_vehicle_that_goes_silent_is_marked_lost_after_vehicle_seconds_and_the_search_goes_on():
    m = small_mission(40)
    clock, links = fleet(m, speedup=20.0)
    events = []

    def kill_then_revive(event):
        events.append(event)
        if isinstance(event, StepRecorded) and event.step == 5:
            links[1].answers = False
        if isinstance(event, StepRecorded) and event.step == 25:
            links[1].answers = True

    r = run(m, links, clock, on_event=kill_then_revive, options={"lost_after_s": 2.0, "lost_min_wall_s": 0.0})
    assert r.steps == 40
    uav2 = r.vehicles[1]
    assert uav2.lost_count == 1 and uav2.status in ("searching", "returning")
    texts = [e.text for e in events if isinstance(e, LogMessage)]
    assert any("uav2: no telemetry for 2 s of vehicle time" in t and "marked lost" in t for t in texts)
    assert any("uav2: back in contact" in t for t in texts)
    assert r.vehicles[0].observations == 40 and r.vehicles[1].observations < 40
    lost_steps = [e.step for e in events if isinstance(e, StepRecorded)
                  and next(v for v in e.vehicles if v.name == "uav2").status == "lost"]
    # silent from step 5 (1 s steps): lost within 2 s of vehicle time, back from step 25
    assert lost_steps and min(lost_steps) in (6, 7, 8) and max(lost_steps) in (24, 25, 26)


def test_cancelling_the_service_still_sends_every_vehicle_home():
    m = small_mission(1000)
    clock, links = fleet(m, speedup=5.0)

    async def main():
        def cancel_at_step_5(event):
            if isinstance(event, StepRecorded) and event.step == 5:
                task.cancel()

        task = asyncio.create_task(run_search(m, links, observations=VirtualSensor(m, expected=True),
                                              options=ServiceOptions(clock=clock, transit=False),
                                              on_event=cancel_at_step_5))
        return await task

    r = asyncio.run(main())
    assert r.interrupted and 5 <= r.steps < 10
    assert all(link.commands[-1] == "rtl" for link in links)


def test_truth_mode_ends_at_the_first_detection():
    m = dataclasses.replace(small_mission(60), truth_east_north_m=(0.0, -1000.0))
    clock, links = fleet(m, speedup=40.0)
    r = asyncio.run(run_search(m, links, observations=VirtualSensor(m, seed=0),
                               options=ServiceOptions(clock=clock, transit=False)))
    assert r.detected and r.detection_step is not None and r.steps == r.detection_step < 60
    assert np.all(np.diff(r.P) >= 0)


def test_transit_brings_the_vehicles_to_their_start_poses_first():
    m = small_mission(5)
    clock, links = fleet(m, speedup=40.0)
    for link in links:  # both start 2 km east of their start, flying south
        link._pose = type(link._pose)(east_m=link._pose.east_m + 2000.0, north_m=link._pose.north_m,
                                      heading_rad=-1.5707963, alt_m=250.0)
    r = run(m, links, clock, transit=True)
    for v in m.vehicles:
        p = r.start_poses[v.name]
        # on the start pose: within half a step of flight, on the start heading
        half_step = 0.5 * v.platform.vehicle.speed_m_s * m.dt_s
        assert math.hypot(p.east_m - v.start.east_m, p.north_m - v.start.north_m) < 1.2 * half_step
        assert abs(math.remainder(p.heading_rad - v.start.heading_rad, math.tau)) < math.radians(20)


def _mode_taken_in_transit(links, at_call: int = 5):
    """uav1's mode is switched to HOLD from outside (a failsafe) at its at_call-th transit command."""
    link, calls = links[0], []
    original = link.set_heading_rate

    def set_heading_rate(u: float) -> None:
        calls.append(u)
        if len(calls) == at_call:
            link.mode = "HOLD"
        original(u)

    link.set_heading_rate = set_heading_rate
    for lk in links:  # both start 2 km east of their start: a transit of a minute or more
        lk._pose = type(lk._pose)(east_m=lk._pose.east_m + 2000.0, north_m=lk._pose.north_m,
                                  heading_rad=-1.5707963, alt_m=250.0)


def test_a_mode_taken_during_transit_is_taken_back_there_as_in_the_search():
    m = small_mission(5)
    clock, links = fleet(m, speedup=40.0)
    _mode_taken_in_transit(links)
    log: list[str] = []
    r = run(m, links, clock, transit=True, on_event=lambda e: log.append(e.text) if isinstance(e, LogMessage) else None)
    uav1 = r.vehicles[0]
    assert uav1.take_backs == 1 and uav1.lost_count == 0 and links[0].commands.count("guided") == 2
    assert any("uav1: mode changed to HOLD, not by the planner: taking it back" in t for t in log)
    p, start = r.start_poses["uav1"], m.vehicles[0].start   # and it still flew on to its start
    assert math.hypot(p.east_m - start.east_m, p.north_m - start.north_m) < m.vehicles[0].platform.vehicle.speed_m_s


def test_a_vehicle_lost_during_transit_is_not_waited_for():
    # before: the transit waited for it until transit_timeout_s (600 s of vehicle time) and the search began late
    m = small_mission(5)
    clock, links = fleet(m, speedup=40.0)
    _mode_taken_in_transit(links)
    log: list[str] = []
    r = run(m, links, clock, transit=True, options={"on_mode_change": "lost"},
            on_event=lambda e: log.append(e.text) if isinstance(e, LogMessage) else None)
    assert r.vehicles[0].status == "lost" and r.vehicles[0].take_backs == 0 and r.steps == 5
    assert not any("not at the start after" in t for t in log)
    assert any("uav2: at the start of its search" in t for t in log)
    assert any(t.startswith("transit 30 s: uav1 lost, uav2 ") and "m from its start" in t for t in log)  # progress
    assert clock.now() < 300.0 / 40.0   # vehicle seconds at 40x: well short of the 600 s timeout


def test_a_vehicle_that_arrives_long_before_the_other_circles_near_its_start_instead_of_flying_on():
    m = small_mission(5)
    clock, links = fleet(m, speedup=40.0)
    far = links[1]._pose  # uav2 starts 4 km further from its start: uav1 waits about 80 s for it
    links[1]._pose = type(far)(east_m=far.east_m + 4000.0, north_m=far.north_m, heading_rad=-1.5707963,
                               alt_m=250.0)
    r = run(m, links, clock, transit=True)
    v = m.vehicles[0].platform.vehicle
    radius = v.speed_m_s / v.max_turn_rate_rad_s
    p, start = r.start_poses["uav1"], m.vehicles[0].start
    # within its holding circle (diameter 2R) of the start, plus the half step it may have flown on
    assert math.hypot(p.east_m - start.east_m, p.north_m - start.north_m) < 2.0 * radius + v.speed_m_s * m.dt_s
    for spec in m.vehicles:  # and no one flies on past its start for as long as a circle takes (before: 305 m)
        q = r.start_poses[spec.name]
        assert math.hypot(q.east_m - spec.start.east_m, q.north_m - spec.start.north_m) < math.tau * radius


def test_the_holding_circle_is_a_whole_number_of_steps_no_longer_than_the_delay_and_within_the_turn_rate():
    from sarplanner.core.vehicle import ConstantSpeedVehicle
    from sarplanner.planning.transit import TransitGuidance

    circle = TransitGuidance.holding_circle
    for u_max, dt, delay in [(1.1607, 1.0, 8.0), (1.1607, 1.0, 37.5), (0.2, 1.0, 50.0), (0.5, 2.0, 20.0)]:
        steps, rate = circle(ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=u_max), dt, delay)
        assert rate <= 0.7 * u_max + 1e-12 and steps * dt * rate == pytest.approx(math.tau)
        assert steps * dt <= delay < (steps + 1) * dt
    v = ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=1.1607)
    assert circle(v, 1.0, 7.0) is None          # the tightest it may fly (0.7 of its turn rate) takes 7.7 s
    assert circle(v, 1.0, float("nan")) is None and circle(v, 1.0, -3.0) is None
    assert circle(ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=0.0), 1.0, 100.0) is None


def test_a_launch_failure_sends_every_vehicle_that_was_told_to_take_off_home():
    m = small_mission(5)
    clock, links = fleet(m)
    links[1].refuse_guided = True
    links[1].status_texts.append((2, "Offboard refused: no setpoints"))
    events = []
    with pytest.raises(CommandError, match="uav2: offboard refused"):
        run(m, links, clock, on_event=events.append)
    assert all(link.commands[-1] == "rtl" for link in links)


def test_the_vehicles_status_text_reaches_the_event_log():
    m = small_mission(5)
    clock, links = fleet(m)
    links[0].status_texts.append((4, "EKF variance"))
    events = []
    run(m, links, clock, on_event=events.append)
    assert any(isinstance(e, LogMessage) and e.text == "uav1 says: EKF variance" and e.level == "warning"
               for e in events)


def test_a_take_off_that_fails_is_a_vehicle_error_not_a_traceback():
    m = small_mission(5)
    clock, links = fleet(m)

    async def never(alt_m):
        raise VehicleError("timed out after 120 s waiting for take-off to 250 m", vehicle="uav1")

    links[0].take_off = never
    with pytest.raises(VehicleError, match="take-off to 250 m"):
        run(m, links, clock)
    assert links[1].commands[-1] == "rtl"


def test_a_copter_slower_than_its_parameters_is_planned_at_the_speed_it_held_on_its_approach():
    m = dataclasses.replace(load_mission(ROOT / "missions" / "demo-two-copters.toml"), duration_s=20.0)
    clock, links = fleet(m, speedup=40.0, identity=("px4", "copter"))
    asked = m.vehicles[0].platform.vehicle
    slow = dataclasses.replace(asked, speed_m_s=0.8 * asked.speed_m_s)  # like the SIH quad: 9.7 of 12 m/s
    links[0]._model = slow
    for link in links:  # start 1.5 km from their starts, so the approach is long enough to measure
        link._pose = type(link._pose)(east_m=link._pose.east_m + 1500.0, north_m=link._pose.north_m,
                                      heading_rad=0.0, alt_m=link._pose.alt_m)
    events = []
    r = run(m, links, clock, transit=True, on_event=events.append)
    assert r.planned["copter1"].planned.speed_m_s == pytest.approx(slow.speed_m_s, rel=0.02)
    assert r.planned["copter1"].summary()["source"]["speed"] == "flown on the approach"
    assert r.planned["copter2"].planned.speed_m_s == asked.speed_m_s and r.planned["copter2"].flown_speed_m_s is None
    assert any(isinstance(e, LogMessage) and e.text.startswith("copter1: held") for e in events)
    # the search is the offline one of the vehicles as they fly
    flown = dataclasses.replace(m.scenario(), start_poses=tuple(r.start_poses[v.name] for v in m.vehicles),
                                platforms=tuple(dataclasses.replace(v.platform, vehicle=r.planned[v.name].planned)
                                                for v in m.vehicles))
    assert r.P[-1] == pytest.approx(simulate(flown, m.make_planner).stats.P[-1], rel=0.05)


def test_a_plane_is_never_replanned_from_its_ground_speed():
    from sarplanner.service.flown_speed import FlownSpeeds, replan_with_flown_speed
    from sarplanner.service.limits import plan_vehicle

    p = plan_vehicle("uav1", ConstantSpeedVehicle(speed_m_s=20.0, max_turn_rate_rad_s=0.3), None)
    speeds = FlownSpeeds()
    for _ in range(10):
        speeds.sample("uav1", 12.0, 0.0)
    assert speeds.held_m_s("uav1") == 12.0 and speeds.held_m_s("uav2") is None
    assert replan_with_flown_speed(p, "plane", 12.0) is None          # a headwind, not the aircraft
    assert replan_with_flown_speed(p, "copter", 19.0) is None         # within 7 %: as planned
    assert replan_with_flown_speed(p, "copter", 12.0).planned.speed_m_s == 12.0


def test_the_pose_flown_from_takes_the_measured_course_of_the_links():
    # one measured heading (core.vehicle.measured_heading_rad): the course when moving, else the compass
    m = small_mission(1)
    lat, lon, _ = m.datum.to_geodetic(100.0, -50.0, 0.0)
    fast = SimpleNamespace(lat_deg=lat, lon_deg=lon, rel_alt_m=80.0, vn_m_s=-20.0, ve_m_s=0.0, heading_deg=0.0)
    pose = pose_from_telemetry(m, fast)
    assert (pose.east_m, pose.north_m, pose.alt_m) == pytest.approx((100.0, -50.0, 80.0), abs=1e-6)
    assert pose.heading_rad == pytest.approx(-math.pi / 2)         # flying south, nose north
    hover = SimpleNamespace(**{**vars(fast), "vn_m_s": 0.0, "heading_deg": 90.0})
    assert pose_from_telemetry(m, hover).heading_rad == pytest.approx(0.0)    # the compass: east
    no_compass = SimpleNamespace(**{**vars(hover), "heading_deg": float("nan")})
    assert pose_from_telemetry(m, no_compass).heading_rad == 0.0


def test_each_look_at_the_vehicles_reads_each_ones_telemetry_once():
    # the service looks every poll_s (2 ms) at every vehicle: with a hundred of them a look must stay
    # O(vehicles); it read each one's telemetry three times and compared each with all the others
    from sarplanner.service.flights import Flight, wait_for_step

    m = small_mission(5)
    clock, links = fleet(m, speedup=40.0)
    reads: dict[str, int] = dict.fromkeys((v.name for v in links), 0)
    looks = [0]

    def counted(link):
        read = link.telemetry

        def telemetry():
            reads[link.name] += 1
            return read()
        return telemetry

    flights = [Flight(spec, link) for spec, link in zip(m.vehicles, links, strict=True)]
    for f in flights:
        f.clock0 = f.link.telemetry().time_s
        f.link.telemetry = counted(f.link)
    sleep = clock.sleep

    async def sleep_counted(seconds):
        looks[0] += 1
        await sleep(seconds)

    clock.sleep = sleep_counted
    asyncio.run(wait_for_step(flights, 2.0, ServiceOptions(clock=clock), lambda *a: None))
    assert looks[0] > 10 and reads == dict.fromkeys(reads, looks[0] + 1)
