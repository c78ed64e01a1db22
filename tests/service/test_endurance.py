"""Endurance (service/endurance.py): the drain-rate estimator and the go-home decision on made-up time
series, the mission's [endurance] keys, battery telemetry validation, and the runtime sending a vehicle home
on in-memory vehicles and a virtual clock (nothing here depends on how busy the machine is)."""

from __future__ import annotations

import asyncio
import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as L

from sarplanner.adapters.mavlink.protocol import VehicleProtocol, battery_percent
from sarplanner.errors import MissionError
from sarplanner.events import StepRecorded, VehicleSentHome
from sarplanner.mission import EnduranceSettings, EnduranceSpec, load_mission, parse_mission_bytes
from sarplanner.service.endurance import (
    DrainEstimator,
    EnduranceWatch,
    TimeLeft,
    battery_time_left,
    least,
    mission_time_left,
    must_go_home,
    time_home_s,
)
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.observations import VirtualSensor
from sarplanner.service.runtime import run_search
from tests.service.fakes import VirtualClock, fakes_for

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"


# -- the estimator ------------------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(rate=st.floats(0.02, 2.0), start=st.floats(60.0, 100.0), period=st.floats(0.2, 2.0),
       t0=st.floats(0.0, 1e5))
def test_the_drain_rate_of_whole_percent_reports_is_within_the_quantisation_bound(rate, start, period, t0):
    window = 60.0
    est = DrainEstimator(window_s=window)
    t = 0.0
    while t <= window and start - rate * t >= 0.5:
        est.add(t0 + t, float(round(start - rate * t)))   # as MAVLink reports it: whole percent
        t += period
    samples = list(est.samples)
    span = samples[-1][0] - samples[0][0]
    got = est.rate_pct_s()
    if span < 10.0 or len(samples) < 3:
        assert got is None
        return
    # least squares on errors within +-0.5 %: slope error <= 0.5 sum|t - mt| / sum (t - mt)^2
    ts = [s[0] for s in samples]
    mt = sum(ts) / len(ts)
    bound = 0.5 * sum(abs(x - mt) for x in ts) / sum((x - mt) ** 2 for x in ts)
    if got is None:   # rounding can make a short, slow series look flat: only then no estimate
        assert rate <= bound + 1e-9
    else:
        assert abs(got - rate) <= bound + 1e-9


def test_the_estimator_keeps_only_its_window_and_starts_afresh_when_the_clock_goes_back():
    est = DrainEstimator(window_s=30.0)
    for t in range(100):
        est.add(float(t), 100.0 - 0.5 * t)
    assert est.samples[0][0] == 69.0 and est.rate_pct_s() == pytest.approx(0.5)
    est.add(5.0, 40.0)   # the autopilot rebooted: its time_boot_ms starts again
    assert list(est.samples) == [(5.0, 40.0)] and est.rate_pct_s() is None
    for t in range(6, 30):
        est.add(float(t), 40.0)   # a battery that does not drain (or a charging one): no estimate
    assert est.rate_pct_s() is None
    est.add(math.nan, 10.0)
    assert est.latest_pct == 40.0


# -- the decision -----------------------------------------------------------------------------------------
left_st = st.builds(TimeLeft, source=st.sampled_from(["battery", "endurance_s"]), time_left_s=st.floats(-100, 1e4),
                    reserve_s=st.floats(0, 1e3))


@given(left=left_st, distance=st.floats(0, 5e4), speed=st.floats(1, 100), climb=st.floats(0, 300),
       more=st.floats(0, 1e4))
def test_home_exactly_when_what_is_left_only_covers_the_way_home_plus_the_reserve(left, distance, speed, climb, more):
    home = time_home_s(distance, speed, climb)
    assert home == pytest.approx(distance / speed + climb)
    assert must_go_home(left, home) == (left.time_left_s <= home + left.reserve_s)
    # farther from home never un-decides it; more time left never decides it
    if must_go_home(left, home):
        assert must_go_home(left, time_home_s(distance + more, speed, climb))
    else:
        assert not must_go_home(dataclasses.replace(left, time_left_s=left.time_left_s + more), home)


def test_the_estimate_that_leaves_less_usable_time_wins_and_says_which_it_is():
    spec = EnduranceSpec(endurance_s=600.0, reserve_s=10.0, reserve_fraction=0.1, climb_land_s=30.0)
    battery = battery_time_left(spec, pct=50.0, drain_pct_s=0.1)   # 500 s left, full 1000 s: reserve 110 s
    assert (battery.time_left_s, battery.reserve_s) == pytest.approx((500.0, 110.0))
    mission = mission_time_left(spec, flown_s=200.0)                # 400 s left, reserve 10 + 60 s
    assert mission is not None and (mission.time_left_s, mission.reserve_s) == pytest.approx((400.0, 70.0))
    assert least(battery, mission) is mission                       # 330 s usable against 390 s
    assert least(battery_time_left(spec, 30.0, 0.1), mission).source == "battery"
    assert least(None, None) is None
    assert mission_time_left(EnduranceSpec(), 100.0) is None


def test_the_watch_sends_a_draining_vehicle_home_in_time_and_gives_the_numbers():
    settings_ = EnduranceSettings(default=EnduranceSpec(reserve_fraction=0.2, climb_land_s=20.0), drain_window_s=30.0)
    watch = EnduranceWatch(settings_)
    watch.launched("uav1", 0.0, 0.0, 0.0)
    decided = None
    t = 0.0
    while decided is None and t < 400:   # 0.25 %/s (400 s battery), flying 1000 m out at 10 m/s
        t += 1.0
        east = min(10.0 * t, 1000.0)
        decided = watch.check("uav1", vehicle_time_s=t, battery_pct=float(round(100 - 0.25 * t)), east_m=east,
                              north_m=0.0, speed_m_s=10.0, search_time_s=t)
    assert decided is not None
    s = decided.summary()
    # home 1000 m / 10 m/s + 20 s = 120 s, reserve 0.2 x 400 s = 80 s: home at about 200 s left (50 %)
    assert s["source"] == "battery" and s["time_home_s"] == pytest.approx(120.0)
    assert s["reserve_s"] == pytest.approx(80.0, rel=0.1)
    assert s["time_left_s"] <= s["time_home_s"] + s["reserve_s"]
    assert 195 <= t <= 210 and 45 <= s["battery_pct"] <= 52
    assert "sent home for endurance" in decided.text() and "battery" in decided.text()


def test_without_a_battery_the_missions_endurance_decides():
    watch = EnduranceWatch(EnduranceSettings(default=EnduranceSpec(endurance_s=300.0, reserve_s=30.0,
                                                                   reserve_fraction=0.0, climb_land_s=10.0)))
    watch.launched("uav1", 100.0, 0.0, 0.0)   # took off at vehicle time 100 s
    kw = dict(battery_pct=None, east_m=500.0, north_m=0.0, speed_m_s=10.0)
    assert watch.check("uav1", vehicle_time_s=309.0, search_time_s=1.0, **kw) is None   # 91 s left > 50 + 10 + 30
    d = watch.check("uav1", vehicle_time_s=310.0, search_time_s=2.0, **kw)
    assert d is not None and d.left.source == "endurance_s" and d.left.time_left_s == pytest.approx(90.0)


# -- the mission's keys ----------------------------------------------------------------------------------------
def fig7_with(extra: str):
    return parse_mission_bytes(FIG7.read_bytes() + extra.encode(), source="m.toml")


def test_the_endurance_table_gives_defaults_and_each_vehicle_its_own():
    m = fig7_with("\n[endurance]\nreserve_fraction = 0.3\nclimb_land_s = 40\ndrain_window_s = 90\n"
                  "[endurance.vehicles.uav2]\nendurance_s = 900\n"
                  "[sitl]\nbattery_full_s = 1200\n[sitl.vehicles.uav2]\nbattery_full_s = 150\n")
    e = m.endurance
    assert e is not None and e.drain_window_s == 90.0
    assert e.of("uav1") == EnduranceSpec(reserve_fraction=0.3, climb_land_s=40.0)
    assert e.of("uav2") == EnduranceSpec(endurance_s=900.0, reserve_fraction=0.3, climb_land_s=40.0)
    assert (m.sitl.battery_of("uav1"), m.sitl.battery_of("uav2")) == (1200.0, 150.0)
    assert load_mission(FIG7).endurance is None   # no table: nobody is sent home for endurance


@pytest.mark.parametrize(("extra", "key", "says"), [
    ("[endurance]\nreserve_fraction = 1.5\n", "endurance.reserve_fraction", "<= 0.95"),
    ("[endurance]\nresrve_s = 10\n", "endurance.resrve_s", "did you mean 'reserve_s'"),
    ("[endurance.vehicles.uva1]\nendurance_s = 10\n", "endurance.vehicles.uva1", "did you mean 'uav1'"),
    ("[endurance.vehicles.uav1]\nendurance_s = -5\n", "endurance.vehicles.uav1.endurance_s", "> 0"),
    ("[sitl.vehicles.uav9]\nbattery_full_s = 100\n", "sitl.vehicles.uav9", "no vehicle of that name"),
    ("[sitl.vehicles.uav1]\nbattery_full_s = 0.5\n", "sitl.vehicles.uav1.battery_full_s", ">= 1.0"),
])
def test_a_bad_endurance_key_is_refused_naming_it(extra, key, says):
    with pytest.raises(MissionError) as e:
        fig7_with("\n" + extra)
    assert e.value.key == key and says in str(e.value)


# -- battery telemetry ------------------------------------------------------------------------------------------
def frame(msg):
    return L.MAVLink(None).decode(bytearray(msg.pack(L.MAVLink(None, srcSystem=1, srcComponent=1))))


def sys_status(pct: int):
    return frame(L.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, pct, 0, 0, 0, 0, 0, 0))


def battery_status(pct: int, battery_id: int = 0):
    return frame(L.MAVLink_battery_status_message(battery_id, 0, 1, 32767, [12000] + [65535] * 9, 1800, 100, -1, pct))


def test_battery_reports_are_validated_and_battery_status_wins_over_sys_status():
    p = VehicleProtocol()
    assert p.receive(frame(L.MAVLink_heartbeat_message(2, 12, 1, 0, 4, 3)), 0.0)
    p.receive(sys_status(-1), 0.1)
    assert p.battery_pct is None                 # -1: the autopilot does not know
    p.receive(sys_status(80), 0.2)
    p.receive(sys_status(79), 0.3)
    assert p.battery_pct == 79.0                 # SYS_STATUS until a BATTERY_STATUS comes
    p.receive(sys_status(120), 0.4)              # forged: refused and counted, the last good value stays
    p.receive(battery_status(-100), 0.5)
    assert p.battery_pct == 79.0 and p.battery_invalid == 2
    p.receive(battery_status(60), 0.6)
    p.receive(sys_status(75), 0.7)               # then SYS_STATUS's battery is not used
    p.receive(battery_status(10, battery_id=1), 0.8)   # a second battery: not the one we read
    assert p.battery_pct == 60.0
    assert battery_percent(math.nan) is None and battery_percent(55.5) == 55.5
    for bad in (100.5, -0.5, math.inf, True, "50"):
        with pytest.raises(ValueError):
            battery_percent(bad)   # type: ignore[arg-type]


def test_the_battery_stream_is_asked_for_with_the_rest_of_the_telemetry():
    p = VehicleProtocol()
    p.receive(frame(L.MAVLink_heartbeat_message(2, 3, 1, 0, 4, 3)), 0.0)   # ArduCopter
    asked = {int(m.param1): m.param2 for m in p.telemetry_requests() if m.get_type() == "COMMAND_LONG"}
    assert asked[L.MAVLINK_MSG_ID_BATTERY_STATUS] == pytest.approx(1e6)   # 1 Hz


# -- the runtime, on in-memory vehicles ----------------------------------------------------------------------------
def test_the_runtime_sends_a_low_vehicle_home_and_the_other_searches_on():
    m = dataclasses.replace(fig7_with("\n[endurance]\nreserve_fraction = 0.2\nclimb_land_s = 20\n"), duration_s=60.0)
    clock = VirtualClock()
    links = fakes_for(m, clock, speedup=40.0)
    links[1].battery_full_s = 150.0   # uav2: a small battery
    events, said = [], []
    r = asyncio.run(run_search(m, links, observations=VirtualSensor(m, expected=True),
                               options=ServiceOptions(clock=clock, transit=False), on_event=events.append,
                               on_status=said.append))
    uav1, uav2 = r.summary()["vehicles"]
    assert r.steps == 60 and uav1["returned"] is None and uav1["observations"] == 60
    assert uav2["returned"] == "endurance" and uav2["status"] == "returning" and links[1].commands[-1] == "rtl"
    e = uav2["endurance"]
    assert e["source"] == "battery" and e["time_left_s"] <= e["time_home_s"] + e["reserve_s"]
    assert e["battery_pct"] > 20 and 10 < uav2["observations"] < 60 and uav2["lost_count"] == 0
    sent = [ev for ev in events if isinstance(ev, VehicleSentHome)]
    assert len(sent) == 1 and sent[0].vehicle == "uav2" and sent[0].numbers == e
    assert any("uav2: sent home for endurance" in s for s in said)
    assert any("uav2 RETURNING (ENDURANCE)" in s for s in said)   # the status line
    last = [ev for ev in events if isinstance(ev, StepRecorded)][-1]
    assert [v.status for v in last.vehicles] == ["searching", "returning (endurance)"]
    assert links[1].mode == "RTL" and links[0].commands.count("rtl") == 1   # uav1 home only at the end


def test_a_vehicle_low_on_battery_is_sent_home_from_its_transit_and_the_other_searches():
    # before: endurance was watched from the first search step only, so a long transit on a small battery
    # was flown to the end (and the search begun) whatever was left
    m = dataclasses.replace(fig7_with("\n[endurance]\nreserve_fraction = 0.2\nclimb_land_s = 20\n"), duration_s=20.0)
    clock = VirtualClock()
    links = fakes_for(m, clock, speedup=40.0)
    for link in links:  # both 3 km east of their starts: about a minute of transit
        link._pose = type(link._pose)(east_m=link._pose.east_m + 3000.0, north_m=link._pose.north_m,
                                      heading_rad=-1.5707963, alt_m=250.0)
    links[1].battery_full_s = 90.0   # uav2: a battery that cannot fly the transit and come back
    events, said = [], []
    r = asyncio.run(run_search(m, links, observations=VirtualSensor(m, expected=True),
                               options=ServiceOptions(clock=clock, transit=True), on_event=events.append,
                               on_status=said.append))
    uav1, uav2 = r.summary()["vehicles"]
    assert uav2["returned"] == "endurance" and uav2["observations"] == 0 and links[1].commands[-1] == "rtl"
    assert uav1["returned"] is None and uav1["observations"] == 20 and r.steps == 20
    sent = [ev for ev in events if isinstance(ev, VehicleSentHome)]
    assert [ev.vehicle for ev in sent] == ["uav2"] and sent[0].time_s == 0.0   # before the search
    assert any("uav2: sent home for endurance" in s for s in said)


def test_a_search_with_every_vehicle_sent_home_ends_cleanly():
    m = dataclasses.replace(fig7_with("\n[endurance]\nendurance_s = 40\nreserve_fraction = 0\nclimb_land_s = 5\n"),
                            duration_s=60.0)
    clock = VirtualClock()
    links = fakes_for(m, clock, speedup=40.0)   # no battery model: 90 % steady; the mission's 40 s decides
    r = asyncio.run(run_search(m, links, observations=VirtualSensor(m, expected=True),
                               options=ServiceOptions(clock=clock, transit=False)))
    assert r.steps < 40 and not r.interrupted
    assert all(v.returned == "endurance" and v.endurance["source"] == "endurance_s" for v in r.vehicles)


def test_a_node_whose_vehicle_is_sent_home_stops_planning_and_says_why():
    from sarplanner.service.node_runtime import NodeOptions, run_node
    from tests.service.test_journal_node import LatePeer

    m = dataclasses.replace(fig7_with("\n[endurance.vehicles.uav1]\nendurance_s = 30\nreserve_fraction = 0\n"
                                      "climb_land_s = 5\n"), duration_s=60.0)
    clock = VirtualClock()
    link = fakes_for(m, clock, speedup=40.0)[0]
    said: list[str] = []
    opts = NodeOptions(service=ServiceOptions(clock=clock, transit=False), quiet_s=0.0, max_quiet_s=0.0)
    r = asyncio.run(run_node(m, "uav1", link, LatePeer(m), source=VirtualSensor(m, expected=True), options=opts,
                             on_status=said.append))
    state = r.state()
    assert state["returned"] == "endurance" and state["endurance"]["source"] == "endurance_s"
    assert 0 < r.made < 30 and r.steps < 30 and link.commands.count("rtl") == 1 and r.final_mode == "RTL"
    assert any("sent home for endurance" in s for s in said)


def test_mavsdk_battery_reports_are_validated_as_the_pymavlink_ones():
    from types import SimpleNamespace

    from sarplanner.adapters.mavsdk import MavsdkVehicle

    v = MavsdkVehicle("uav1", "udpin://127.0.0.1:0")   # not connected: only the battery handler is used
    v._on_battery(SimpleNamespace(id=0, remaining_percent=64.0))
    assert v._battery_pct == 64.0
    v._on_battery(SimpleNamespace(id=0, remaining_percent=0.64e3))   # out of range: refused, counted
    v._on_battery(SimpleNamespace(id=1, remaining_percent=5.0))      # another battery: not read
    assert v._battery_pct == 64.0 and v.rejected_frames == {"battery_invalid": 1}
    v._on_battery(SimpleNamespace(id=0, remaining_percent=math.nan))  # unknown
    assert v._battery_pct is None


def test_the_fake_fleet_gives_each_vehicle_its_own_battery(tmp_path):
    from sitl.fleet import FleetConfig
    from sitl.scenario import ScenarioError, load_scenario

    path = tmp_path / "m.toml"
    path.write_bytes(FIG7.read_bytes() + b"\n[sitl]\nbattery_full_s = 900\n"
                     b"[sitl.vehicles.uav2]\nbattery_full_s = 120\n")
    sc = load_scenario(path)
    assert sc.battery_full_s_per_vehicle == (None, 120.0)
    cfg = FleetConfig(vehicles=2, battery_full_s=sc.battery_full_s,
                      battery_full_s_per_vehicle=sc.battery_full_s_per_vehicle)
    assert [cfg.vehicle_config(i).battery_full_s for i in range(2)] == [900.0, 120.0]
    path.write_bytes(FIG7.read_bytes() + b"\n[sitl.vehicles.uav7]\nbattery_full_s = 120\n")
    with pytest.raises(ScenarioError, match="sitl.vehicles.uav7"):
        load_scenario(path)


def test_the_recording_says_who_was_sent_home_and_with_what_numbers(tmp_path):
    from rerun.chunk import RrdReader

    from sarplanner.adapters.rerun import make_recorder
    from sarplanner.planning import GreedyPlanner
    from sarplanner.sim import simulate
    from tests.adapters.test_rerun_recorder import entity_table, scalars, small_scenario

    path = tmp_path / "run.rrd"
    numbers = {"time_left_s": 61.5, "time_home_s": 30.0, "reserve_s": 40.0, "source": "battery"}
    with make_recorder(rrd_path=str(path), recording_id="endurance") as rec:
        def sink(event):
            rec(event)
            if isinstance(event, StepRecorded) and event.step == 5:
                rec(VehicleSentHome(time_s=event.time_s, vehicle="uav1", reason="endurance",
                                    text="uav1: sent home for endurance (test)", numbers=numbers))

        simulate(small_scenario(), lambda: GreedyPlanner(), on_event=sink)
    store = RrdReader(path).store()
    texts = [t[0] for t in entity_table(store, "/events").column("TextLog:text").to_pylist()]
    assert "uav1: sent home for endurance (test)" in texts
    for key in ("time_left_s", "time_home_s", "reserve_s"):
        steps, values = scalars(store, f"/metrics/sent_home/uav1/{key}")
        assert steps == [5] and values.tolist() == [numbers[key]]


def test_a_vehicle_sent_home_is_not_planned_for_and_the_others_plans_do_not_change():
    from sarplanner.network.team import SearchTeam

    m = load_mission(FIG7)
    team = SearchTeam(grid=m.grid, prior=m.prior, motion=m.motion, dt_s=m.dt_s,
                      platforms=[v.platform for v in m.vehicles], make_planner=m.make_planner)
    poses = [v.start for v in m.vehicles]
    predictions = team.predict()
    both = team.plan(0, poses, predictions)
    one = team.plan(0, poses, predictions, planning=[True, False])
    assert one == [both[0], 0.0] and both[1] != 0.0


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_fake_battery_reports_as_the_real_autopilots_do(autopilot):
    from sarplanner.core.geodesy import LocalFrame
    from sitl.telemetry import TelemetryBuilder
    from tests.sitl.test_sitl_units import make_ap

    ap = make_ap(autopilot, "copter", battery_full_s=100.0)
    b = TelemetryBuilder(home=LocalFrame(lat_deg=50.0, lon_deg=-6.0, alt_m=0.0), sysid=1)
    full = frame(b.battery_status(ap))
    assert (full.id, full.battery_remaining, full.temperature, full.voltages[1]) == (0, 100, 32767, 65535)
    assert full.charge_state == L.MAV_BATTERY_CHARGE_STATE_OK
    if autopilot == "ardupilot":   # measured on ArduCopter V4.6 SITL: function, type unknown; no current disarmed
        assert (full.battery_function, full.type, full.current_battery, full.energy_consumed) == (0, 0, 0, 0)
    else:
        assert (full.battery_function, full.type, full.energy_consumed) == (1, 1, -1)
    ap.armed = True
    ap.step(88.0, 88.0)   # 12 % left: below the 15 % low threshold
    low = frame(b.battery_status(ap))
    assert low.battery_remaining == 12 and low.charge_state == L.MAV_BATTERY_CHARGE_STATE_LOW
    assert frame(b.sys_status(ap)).battery_remaining == 12   # SYS_STATUS says the same
