"""``sarplanner run`` end to end: the bundled fake autopilots over real MAVLink on loopback.

For every autopilot family, airframe and backend the search flies guided and its P_k stays
close to the offline simulation of the same mission from the same start poses (the closed loop
over MAVLink must not cost much search performance). Greedy search is chaotic: a few metres
at the start can change P at the end by 10 %. So the MAVLink run is compared with offline runs
from its start poses give or take GPS-sized errors (15 m, 2 degrees): it must not fall below
their spread by more than 0.05 (the PX4 fixed wing's carrot guidance lags the commanded turn
and has cost up to 0.05 here; the others stay within about 0.02), and, as a sanity check, not
rise above it by more than 0.1 (the closed loop sometimes does better, never much better).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from sarplanner.events import StepRecorded
from sarplanner.mission import load_mission
from sarplanner.service.bundled import bundled_fleet
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.launch import RunRequest, fly, make_link
from sarplanner.service.observations import VirtualSensor
from sarplanner.service.runtime import run_search
from sarplanner.sim.compare import offline_ensemble
from sitl.fleet import PortLayout

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
COPTERS = ROOT / "missions" / "demo-two-copters.toml"


def free_udp_base(n: int = 2) -> int:
    """A base port with n consecutive free UDP ports (the bundled PX4 layout sends to base + i)."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + n >= 65535:
            continue
        socks = []
        try:
            for i in range(n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free UDP ports")


def mission_for(path: Path, autopilot: str, airframe: str, steps: int):
    m = load_mission(path)
    vehicles = tuple(dataclasses.replace(v, autopilot=autopilot, airframe=airframe) for v in m.vehicles)
    return dataclasses.replace(m, vehicles=vehicles, duration_s=float(steps))


def offline_P(m, result) -> list[float]:
    return offline_ensemble(m.scenario(), m.make_planner, result.start_poses, result.steps)


@pytest.mark.parametrize(("autopilot", "airframe", "backend", "path", "steps"), [
    ("px4", "plane", "pymavlink", FIG7, 60),
    ("px4", "copter", "pymavlink", COPTERS, 90),
    ("ardupilot", "plane", "pymavlink", FIG7, 60),
    ("ardupilot", "copter", "pymavlink", COPTERS, 90),
    ("px4", "plane", "mavsdk", FIG7, 60),
    ("px4", "copter", "mavsdk", COPTERS, 90),
])
def test_run_flies_the_search_over_mavlink_close_to_offline(autopilot, airframe, backend, path, steps):
    m = mission_for(path, autopilot, airframe, steps)
    speedup = 10.0 if airframe == "plane" else 20.0  # what this 2-core machine steers cleanly
    r = fly(RunRequest(mission=m, mode="expected", backend=backend, speedup=speedup, api_base=free_udp_base(),
                       tcp_base=0))
    said = [v.summary() for v in r.vehicles], r.pacing, max(r.lateness_s, default=0.0)  # for a failure's message
    assert r.steps == steps and not r.interrupted, said
    for v in r.vehicles:
        assert v.identity.autopilot == autopilot and v.identity.airframe == airframe
        assert v.took_off and v.flew_guided and v.lost_count == 0 and v.observations == steps, said
        assert v.guided_modes == {"OFFBOARD" if autopilot == "px4" else "GUIDED"}, said
        assert v.final_mode == "RTL", said
    for spec in m.vehicles:  # the transit brought them to their start poses
        p = r.start_poses[spec.name]
        assert abs(p.east_m - spec.start.east_m) < 200 and abs(p.north_m - spec.start.north_m) < 200, (p, said)
    offline = offline_P(m, r)
    assert min(offline) - 0.05 <= r.P[-1] <= max(offline) + 0.1, (r.P[-1], offline, said)


def test_the_cli_runs_the_bundled_fleet_and_writes_the_recording(tmp_path):
    rrd = tmp_path / "run.rrd"
    out = subprocess.run([sys.executable, "-m", "sarplanner.cli", "run", str(FIG7), "--speedup", "20", "--json",
                          "--rrd", str(rrd), "--sitl-api-base", str(free_udp_base())],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    s = json.loads(out.stdout)
    assert s["steps"] >= 1 and len(s["P_k"]) == s["steps"] and set(s) >= {"P_k", "mttd_s", "detected", "steps"}
    assert [v["name"] for v in s["vehicles"]] == ["uav1", "uav2"]
    assert all(v["took_off"] and v["flew_guided"] for v in s["vehicles"])
    assert rrd.exists() and rrd.stat().st_size > 10_000
    assert "connected to system 1" in out.stderr and "returning to launch" in out.stderr


def test_a_vehicle_killed_mid_run_is_reported_lost_and_the_others_go_on():
    m = mission_for(FIG7, "px4", "plane", 60)
    bundled = bundled_fleet(m, speedup=20.0, payload=False, ports=PortLayout.free(api_base=free_udp_base()))
    fleet = bundled.fleet.start()
    links = [make_link("pymavlink", e.pymavlink_url, v.name, e.sysid) for e, v in zip(fleet.endpoints(), m.vehicles,
                                                                                      strict=True)]

    def kill_uav2(event):
        if isinstance(event, StepRecorded) and event.step == 15:
            fleet.kill(2)

    async def main():
        try:
            return await run_search(m, links, observations=VirtualSensor(m, expected=True), on_event=kill_uav2,
                                    # paced as `run` paces the bundled fleet: a reader thread starved for
                                    # 0.1 s of wall time (2 s of vehicle time at 20x) on a busy machine made
                                    # uav2 lost and rejoined three times before the kill (CI: lost_count 4)
                                    options=ServiceOptions(lost_after_s=2.0, pacer=fleet))
        finally:
            for link in links:
                await link.close()

    try:
        r = asyncio.run(main())
    finally:
        fleet.stop()
    assert r.steps == 60
    uav1, uav2 = r.vehicles
    assert uav2.lost_count == 1 and uav2.status == "lost" and uav2.observations < 60
    assert uav1.lost_count == 0 and uav1.observations == 60 and uav1.final_mode == "RTL"


def test_run_connects_to_endpoints_given_on_the_command_line():
    m = mission_for(COPTERS, "px4", "copter", 20)
    bundled = bundled_fleet(m, speedup=20.0, payload=False, ports=PortLayout.free(api_base=free_udp_base()))
    fleet = bundled.fleet.start()
    try:
        urls = tuple(e.pymavlink_url for e in fleet.endpoints())
        r = fly(RunRequest(mission=m, connect=urls, mode="truth", observations="virtual", seed=3))
    finally:
        fleet.stop()
    assert r.steps >= 1 and all(v.took_off and v.flew_guided for v in r.vehicles)
    assert [v.identity.sysid for v in r.vehicles] == [1, 2]


def test_a_vehicle_that_never_answers_fails_the_run_clearly():
    base = free_udp_base()
    out = subprocess.run([sys.executable, "-m", "sarplanner.cli", "run", str(COPTERS), "--no-rrd",
                          "--connect", f"udpin:127.0.0.1:{base}", "--connect", f"udpin:127.0.0.1:{base + 1}",
                          "--connect-timeout-s", "1"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 1
    assert "copter1" in out.stderr and "copter2" in out.stderr   # every silent vehicle is named
    assert "heartbeat" in out.stderr and "within 1 s" in out.stderr
