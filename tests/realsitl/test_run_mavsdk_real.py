"""``sarplanner run --backend mavsdk`` on real PX4 SIH (../shared/sitl): a quad and an airplane
take off, transit to the start, search with virtual observations and return; P at the end is
compared with offline runs of the limits the vehicle was planned with, from the same start pose."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from sarplanner.events import LogMessage
from sarplanner.mission import load_mission
from sarplanner.service.launch import RunRequest, fly
from sarplanner.sim.compare import offline_ensemble
from tests.real_autopilots import launch

# real autopilots on a busy machine: generous wall limits (the checks are in vehicle time)
pytestmark = [pytest.mark.realsitl, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]


def one_vehicle(path: Path, steps: int, alt_m: float, airframe: str):
    m = load_mission(path)
    v = m.vehicles[0]
    v = dataclasses.replace(v, autopilot="px4", airframe=airframe, start=dataclasses.replace(v.start, alt_m=alt_m))
    return dataclasses.replace(m, vehicles=(v,), duration_s=float(steps))


@pytest.mark.parametrize(("kind", "path", "steps", "alt_m"), [
    # the SIH quad holds 9.6-9.8 m/s where MPC_XY_VEL_MAX says 12: planned at 12 it flew ~0.8 of its track
    # (P ratio 0.69-0.73); the service now plans it at the speed it held on its approach (flown_speed.py)
    ("px4_quad", ROOT / "missions" / "demo-two-copters.toml", 30, 30.0),
    ("px4_plane", ROOT / "missions" / "paper-fig7-one-uav.toml", 40, 100.0),
])
def test_mavsdk_flies_the_search_on_real_px4(kind, path, steps, alt_m):
    m = one_vehicle(path, steps, alt_m, "plane" if kind == "px4_plane" else "copter")
    spec = m.vehicles[0]
    log: list[str] = []
    lat, lon, _ = m.datum.to_geodetic(spec.start.east_m, spec.start.north_m, 0.0)
    with launch(kind, home=(lat, lon, m.datum.alt_m, math.degrees(math.pi / 2 - spec.start.heading_rad))) as ap:
        r = fly(RunRequest(mission=m, mode="expected", backend="mavsdk", observations="virtual", connect=(ap.url,)),
                on_event=lambda e: log.append(e.text) if isinstance(e, LogMessage) else None, on_status=log.append)
    said = "\n".join(log[-60:])   # what the service said, for a failure's message
    v = r.vehicles[0]
    assert r.steps == steps and not r.interrupted, said
    assert v.took_off and v.flew_guided and v.guided_modes == {"OFFBOARD"} and v.lost_count == 0, (v.summary(), said)
    assert v.final_mode == "RTL", (v.summary(), said)
    planned = r.planned[spec.name].planned
    if kind == "px4_quad":  # measured on its approach, below the 12 m/s of its parameters
        assert r.planned[spec.name].flown_speed_m_s is not None and planned.speed_m_s < 11.5, planned
    flown = dataclasses.replace(m, vehicles=(dataclasses.replace(
        spec, platform=dataclasses.replace(spec.platform, vehicle=planned)),))
    offline = offline_ensemble(flown.scenario(), flown.make_planner, r.start_poses, r.steps)
    print(f"{kind} mavsdk: P {r.P[-1]:.3f}, offline {min(offline):.3f}-{max(offline):.3f}, "
          f"ratio {r.P[-1] / max(max(offline), 1e-9):.3f}, planned {planned}")
    assert min(offline) - 0.05 <= r.P[-1] <= max(offline) + 0.1, (r.P[-1], offline, said)
