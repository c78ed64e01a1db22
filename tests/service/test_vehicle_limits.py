"""The planner flies the aircraft it has: limits from the vehicle's parameters, clamping, refusal."""

from __future__ import annotations

import asyncio
import dataclasses
import math
from pathlib import Path

import pytest

from sarplanner.core.vehicle import ConstantSpeedVehicle
from sarplanner.errors import MissionError
from sarplanner.events import LogMessage
from sarplanner.mission import load_mission
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.limits import G, derive_limits, plan_vehicle
from sarplanner.service.observations import VirtualSensor
from sarplanner.service.runtime import run_search
from tests.service.fakes import VirtualClock, fakes_for

ROOT = Path(__file__).resolve().parents[2]
# the stock parameters of ../shared/sitl (plane.parm; PX4 defaults)
ARDUPLANE = {"AIRSPEED_CRUISE": 22.0, "AIRSPEED_MIN": 10.0, "AIRSPEED_MAX": 30.0, "ROLL_LIMIT_DEG": 65.0}
PX4_PLANE = {"FW_AIRSPD_TRIM": 15.0, "FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_MAX": 20.0, "FW_R_LIM": 50.0}


def test_plane_limits_from_arduplane_and_px4_parameters_and_older_names():
    lim = derive_limits("ardupilot", "plane", ARDUPLANE)
    assert (lim.speed_min_m_s, lim.cruise_m_s, lim.speed_max_m_s) == (10.0, 22.0, 30.0)
    assert lim.max_turn_rate(22.0) == pytest.approx(G * math.tan(math.radians(65)) / 22.0)
    assert "AIRSPEED_CRUISE=22" in lim.source["speed"] and "ROLL_LIMIT_DEG=65" in lim.source["turn_rate"]
    old = derive_limits("ardupilot", "plane", {"TRIM_ARSPD_CM": 2200, "ARSPD_FBW_MIN": 9, "ARSPD_FBW_MAX": 22,
                                               "LIM_ROLL_CD": 4500})
    assert old.cruise_m_s == 22.0 and old.max_turn_rate(22.0) == pytest.approx(G / 22.0)
    px4 = derive_limits("px4", "plane", PX4_PLANE)
    assert px4.cruise_m_s == 15.0 and px4.max_turn_rate(15.0) == pytest.approx(G * math.tan(math.radians(50)) / 15)
    assert derive_limits("px4", "plane", {"FW_AIRSPD_TRIM": 15.0}) is None      # no bank limit: unknown


def test_copter_limits_take_the_smaller_of_tilt_and_acceleration():
    lim = derive_limits("ardupilot", "copter", {"WPNAV_SPEED": 1000, "WPNAV_ACCEL": 250, "ANGLE_MAX": 3000})
    assert lim.speed_max_m_s == 10.0 and lim.lateral_accel_m_s2 == pytest.approx(2.5)
    px4 = derive_limits("px4", "copter", {"MPC_XY_VEL_MAX": 12.0, "MPC_ACC_HOR": 3.0, "MPC_TILTMAX_AIR": 45.0})
    assert px4.speed_max_m_s == 12.0 and px4.lateral_accel_m_s2 == pytest.approx(3.0)


def test_a_mission_asking_more_is_clamped_and_one_within_is_kept():
    lim = derive_limits("ardupilot", "plane", ARDUPLANE)
    paper = plan_vehicle("uav1", ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=6 * G / 50), lim)
    assert paper.clamped == ("speed", "turn_rate")
    assert paper.planned.speed_m_s == 22.0
    assert paper.planned.max_turn_rate_rad_s == pytest.approx(lim.max_turn_rate(22.0))
    assert "mission asks 50 m/s" in paper.report() and "can fly 10-30 m/s" in paper.report()
    easy = plan_vehicle("uav1", ConstantSpeedVehicle(speed_m_s=20.0, max_turn_rate_rad_s=0.2), lim)
    assert easy.clamped == () and easy.planned == easy.asked
    unknown = plan_vehicle("uav1", easy.asked, None)
    assert unknown.planned == easy.asked and unknown.summary()["source"]["speed"] == "mission"


def small_mission(steps=5):
    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    return dataclasses.replace(m, duration_s=float(steps))


def test_the_service_plans_with_the_vehicle_limits_and_says_so():
    m = small_mission()
    clock = VirtualClock()
    links = fakes_for(m, clock, params=ARDUPLANE, identity=("ardupilot", "plane"))
    events = []
    r = asyncio.run(run_search(m, links, observations=VirtualSensor(m, expected=True), on_event=events.append,
                               options=ServiceOptions(clock=clock, transit=False)))
    s = r.summary()["vehicle_limits"]
    assert s["uav1"]["planned"]["speed_m_s"] == 22.0 and s["uav1"]["clamped"] == ["speed", "turn_rate"]
    assert "AIRSPEED_CRUISE=22" in s["uav2"]["source"]["speed"]
    assert all(link.guided_speed_m_s == 22.0 for link in links)
    warnings = [e.text for e in events if isinstance(e, LogMessage) and e.level == "warning"]
    assert any(t.startswith("uav1: mission asks 50 m/s") and "planning with 22 m/s" in t for t in warnings)


def test_strict_vehicles_refuses_before_anything_flies():
    m = small_mission()
    clock = VirtualClock()
    links = fakes_for(m, clock, params=ARDUPLANE, identity=("ardupilot", "plane"))
    with pytest.raises(MissionError, match=r"vehicles\[0\].speed_m_s.*mission asks 50 m/s.*strict-vehicles"):
        asyncio.run(run_search(m, links, observations=VirtualSensor(m, expected=True),
                               options=ServiceOptions(clock=clock, transit=False, strict_vehicles=True)))
    assert all("takeoff" not in link.commands for link in links)
