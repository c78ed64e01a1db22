"""An endurance RTL end to end: missions/demo-endurance.toml with the bundled fake PX4 fleet over MAVLink on
loopback (paced, 10x), uav2 with a small battery ([sitl.vehicles.uav2] battery_full_s). It is sent home for
endurance from its battery reports, before its autopilot's low-battery failsafe, and uav1 finishes the search;
the JSON says why."""

from __future__ import annotations

import json
from pathlib import Path

from sarplanner.events import LogMessage, VehicleSentHome
from sarplanner.mission import load_mission
from sarplanner.service.launch import RunRequest, fly
from tests.service.test_run_e2e import free_udp_base

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "missions" / "demo-endurance.toml"


def test_a_vehicle_with_a_small_battery_is_sent_home_and_the_other_finishes_the_search():
    m = load_mission(MISSION)
    steps, small_battery_s = m.steps, m.sitl.battery_of("uav2")
    assert small_battery_s is not None and m.sitl.battery_of("uav1") is None   # 15 % failsafe at 0.85 x it
    events, said = [], []
    r = fly(RunRequest(mission=m, mode="expected", speedup=10.0, api_base=free_udp_base()), on_event=events.append,
            on_status=said.append)
    s = json.loads(json.dumps(r.summary()))   # what `run --json` prints
    uav1, uav2 = s["vehicles"]
    assert s["steps"] == steps and not s["interrupted"]
    assert uav2["returned"] == "endurance" and uav2["final_mode"] == "RTL" and uav2["lost_count"] == 0
    e = uav2["endurance"]
    assert e["source"] == "battery" and e["time_left_s"] <= e["time_home_s"] + e["reserve_s"]
    # the drain it measured is the battery's (100 % / battery_full_s, within the 1 % reports' quantisation),
    # and it left well before the autopilot's 15 % failsafe
    assert abs(e["drain_pct_s"] - 100.0 / small_battery_s) < 0.05 and e["battery_pct"] > 20
    # in that order: its own failsafe (a plane loiters at home in RTL until the search ends) only came later
    sent_at = next(i for i, t in enumerate(said) if t.startswith("uav2: sent home for endurance"))
    failsafe = [i for i, t in enumerate(said) if "uav2 says" in t and "battery low" in t]
    assert all(i > sent_at for i in failsafe), said[sent_at:]
    assert 0 < uav2["observations"] < steps
    assert uav1["returned"] is None and uav1["observations"] == steps and uav1["final_mode"] == "RTL"
    sent = [ev for ev in events if isinstance(ev, VehicleSentHome)]
    assert [ev.vehicle for ev in sent] == ["uav2"] and sent[0].numbers == e
    assert not any(isinstance(ev, LogMessage) and "uav1" in ev.text and "endurance" in ev.text for ev in events)
