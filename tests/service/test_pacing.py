"""A planner slower than the vehicles: the bundled fleet is held back to keep it in step, real
vehicles get a warning, and the summary says which happened (issue 11)."""

from __future__ import annotations

import dataclasses
import time

import pytest

from sarplanner.events import StepRecorded
from sarplanner.mission import load_mission
from sarplanner.service.launch import RunRequest, fly
from sarplanner.service.pacing import Pacing
from sitl.fleet import Fleet, FleetConfig, PortLayout
from sitl.fleet_process import FleetProcess
from tests.service.test_run_e2e import FIG7, free_udp_base


class RecordingPacer:
    speedup = 10.0

    def __init__(self):
        self.holds: list[float | None] = []
        self.held_wall_s = 0.0

    def hold_at(self, sim_s):
        self.holds.append(sim_s)


def test_the_vehicles_may_run_half_a_step_past_what_the_service_has_seen_and_are_freed_at_the_end():
    pacer, logs = RecordingPacer(), []
    pacing = Pacing(pacer, dt_s=2.0, log=lambda *a: logs.append(a))
    pacing.follow(None)
    pacing.follow(100.0)
    pacing.follow(100.4)
    pacing.release()
    assert pacer.holds == [101.0, 101.4, None]


def test_a_fleet_flying_well_below_the_asked_speedup_is_said_to_be_slowed_once():
    pacer, logs = RecordingPacer(), []
    pacing = Pacing(pacer, dt_s=1.0, log=lambda *a: logs.append(a))
    for k in range(1, 21):                     # 1 vehicle s per 0.25 wall s: 4x of the asked 10x
        pacing.step(k, 0.3, wall_s=0.25 * k, vehicle_s=float(k))
    s = pacing.summary()
    assert s["paced"] and s["slowed"] and s["speedup_asked"] == 10.0 and s["speedup_flown"] == pytest.approx(4.0)
    warnings = [text for level, text, *_ in logs if level == "warning"]
    assert len(warnings) == 1 and "cannot keep up at 10x" in warnings[0] and "4.0x" in warnings[0]


def test_unpaced_vehicles_get_a_warning_when_a_step_is_late_and_again_when_the_lateness_doubles():
    logs = []
    pacing = Pacing(None, dt_s=1.0, log=lambda *a: logs.append(a))
    for k, late in enumerate([0.2, 0.9, 1.5, 2.0, 2.9, 3.1, 5.0, 7.0], start=1):
        pacing.step(k, late, wall_s=float(k), vehicle_s=float(k) + late)
    warned = [text for level, text, *_ in logs if level == "warning"]
    assert [w.split(" taken ")[1].split(" s ")[0] for w in warned] == ["1.5", "3.1", "7.0"]
    assert not pacing.summary()["paced"] and not pacing.summary()["slowed"]


@pytest.mark.parametrize("kind", [Fleet, FleetProcess])
def test_a_held_fleet_stops_its_clock_keeps_sending_heartbeats_and_runs_on_when_freed(kind):
    """In the ground station's process (``Fleet``) and in its own, as ``run`` starts it (``FleetProcess``)."""
    from pymavlink import mavutil

    cfg = FleetConfig(vehicles=1, autopilot="px4", airframe="copter", speedup=10.0,
                      ports=PortLayout.free(api_base=free_udp_base(1)))
    with kind(cfg) as fleet:
        url = fleet.endpoints()[0].pymavlink_url
        conn = mavutil.mavlink_connection(url, source_system=255)
        try:
            fleet.hold_at(5.0)
            deadline = time.monotonic() + 30.0
            while fleet.sim_s < 5.0 and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.5)                      # 5 vehicle seconds if it were running
            assert fleet.sim_s == pytest.approx(5.0, abs=0.05)
            assert fleet.held_wall_s > 0.4
            heartbeats = 0
            end = time.monotonic() + 2.5
            while time.monotonic() < end:        # held: heartbeats on the wall clock still come
                m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                heartbeats += m is not None
            assert heartbeats >= 2 and fleet.sim_s == pytest.approx(5.0, abs=0.05)
            fleet.hold_at(None)
            time.sleep(0.5)
            assert fleet.sim_s > 6.0
            with pytest.raises(ValueError, match="finite"):
                fleet.hold_at(float("nan"))
        finally:
            conn.close()


@pytest.mark.parametrize("pace", [True, False])
def test_a_planner_slower_than_the_bundled_fleet_holds_it_back_instead_of_falling_behind(pace):
    m = load_mission(FIG7)
    m = dataclasses.replace(m, duration_s=12.0)

    def slow_planner(event):                     # 0.3 wall s per step, where 20x leaves 0.05 s
        if isinstance(event, StepRecorded):
            time.sleep(0.3)

    r = fly(RunRequest(mission=m, mode="expected", speedup=20.0, api_base=free_udp_base(), tcp_base=0, pace=pace),
            on_event=slow_planner)
    assert r.steps == 12 and not r.interrupted
    late = max(r.lateness_s)
    if pace:
        # held half a step past what the service saw, plus one telemetry period and the poll
        assert late < 1.0, r.lateness_s
        assert r.pacing["slowed"] and r.pacing["speedup_flown"] < 10.0, r.pacing
    else:
        assert late > 3.0, r.lateness_s            # ~5 vehicle s of each step's 6 flown unplanned
        assert not r.pacing["paced"]


def test_a_take_back_lets_a_held_fleet_run_while_it_waits_for_setpoints():
    # held half a step past the last look, a fleet's clock could not reach the 1 s of streamed setpoints
    # a take-back waits for: each vehicle a failsafe had taken waited out 10 s and was marked lost
    # (100 bundled planes at 1x, one after another)
    import asyncio

    from sarplanner.service.flights import Flight, ServiceOptions, keep_control
    from tests.service.fakes import VirtualClock, fakes_for

    m = load_mission(FIG7)
    link = fakes_for(m, VirtualClock())[0]
    link.armed = link.in_air = True                 # flying, its mode taken by a failsafe
    pacer = RecordingPacer()
    pacing = Pacing(pacer, dt_s=1.0, log=lambda *a: None)
    pacing.follow(10.0)                             # the fleet is held at 10.5 s
    holds_when_asked = []
    start_guided = link.start_guided

    async def recording_start_guided(speed_m_s, alt_m):
        holds_when_asked.append(pacer.holds[-1])
        await start_guided(speed_m_s, alt_m)

    link.start_guided = recording_start_guided
    f = Flight(m.vehicles[0], link)
    asyncio.run(keep_control(f, link.telemetry(), ServiceOptions(), lambda *a: None, 10.0, pacing))
    assert holds_when_asked == [None] and f.outcome.take_backs == 1 and not f.lost and link.mode == "OFFBOARD"
    pacing.follow(11.0)                             # the next look holds it again
    assert pacer.holds[-1] == 11.5
