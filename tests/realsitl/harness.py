"""Fly a short search with real autopilots (tests/real_autopilots.py) through ``sarplanner run``'s
service, and the offline reference for it with the vehicle models the run was planned with.

Missions are the shipped ones cut short (``steps`` search steps) with each autopilot's home put on
the line behind its start pose, so the transit is short: planes ``missions/paper-fig7-two-uav.toml``
(the paper's 50 m/s, 6 g vehicle: the run clamps it to the real plane), copters
``missions/demo-two-copters.toml``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

from sarplanner.core.geodesy import enu_rad_to_compass_deg
from sarplanner.events import StepRecorded
from sarplanner.mission import Mission, load_mission
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.launch import RunRequest, fly
from sarplanner.service.runtime import ServiceResult
from sarplanner.sim.compare import offline_ensemble

ROOT = Path(__file__).resolve().parents[2]
PLANES = ROOT / "missions" / "paper-fig7-two-uav.toml"
COPTERS = ROOT / "missions" / "demo-two-copters.toml"
# the run-vs-offline tolerance of tests/service/test_run_e2e.py: not below the offline spread by more
# than 0.05, not above it by more than 0.1
BELOW, ABOVE = 0.05, 0.1


def mission_for(kind: str, steps: int, n_vehicles: int = 2) -> Mission:
    m = load_mission(PLANES if kind in ("arduplane", "px4_plane") else COPTERS)
    autopilot = "px4" if kind.startswith("px4") else "ardupilot"
    airframe = "plane" if kind in ("arduplane", "px4_plane") else "copter"
    vehicles = tuple(dataclasses.replace(v, autopilot=autopilot, airframe=airframe) for v in m.vehicles)
    return dataclasses.replace(m, vehicles=vehicles[:n_vehicles], duration_s=float(steps) * m.dt_s)


def home_for(m: Mission, i: int, behind_m: float) -> tuple[float, float, float, float]:
    """Lat, lon, alt, heading of a home ``behind_m`` behind vehicle i's start pose, facing along it."""
    s = m.vehicles[i].start
    east = s.east_m - behind_m * math.cos(s.heading_rad)
    north = s.north_m - behind_m * math.sin(s.heading_rad)
    lat, lon, _ = m.datum.to_geodetic(east, north, 0.0)
    return (lat, lon, 0.0, enu_rad_to_compass_deg(s.heading_rad))


@dataclasses.dataclass
class RealRun:
    mission: Mission
    result: ServiceResult
    offline: list[float]
    wall_s: float
    log: list[str]
    killed_at_step: int | None = None

    @property
    def planned_mission(self) -> Mission:
        """The mission with the vehicle models the run was planned with (its clamp)."""
        p = self.result.planned
        vehicles = tuple(dataclasses.replace(v, platform=dataclasses.replace(v.platform, vehicle=p[v.name].planned))
                         for v in self.mission.vehicles)
        return dataclasses.replace(self.mission, vehicles=vehicles)

    @property
    def p_ratio(self) -> float:
        return self.result.P[-1] / self.offline[0] if self.offline and self.offline[0] > 0 else math.nan

    def within_tolerance(self) -> bool:
        return min(self.offline) - BELOW <= self.result.P[-1] <= max(self.offline) + ABOVE


def fly_real(start, kind: str, *, steps: int, n_vehicles: int = 2, speedup: float = 4.0,
             behind_m: float | None = None, kill_at_step: int | None = None, params=None,
             options: ServiceOptions | None = None) -> RealRun:
    """``start``: the ``real_autopilot`` fixture. Each vehicle gets its own autopilot; ``kill_at_step``
    kills the last one's process at that search step."""
    m = mission_for(kind, steps, n_vehicles)
    plane = kind in ("arduplane", "px4_plane")
    behind = behind_m if behind_m is not None else (300.0 if plane else 100.0)
    aps = [start(kind, home=home_for(m, i, behind), speedup=speedup if kind.startswith("ardu") else 1.0,
                 sysid=i + 1, params=params) for i in range(n_vehicles)]
    log: list[str] = []
    t0 = time.monotonic()

    def on_event(event):
        if kill_at_step is not None and isinstance(event, StepRecorded) and event.step == kill_at_step:
            aps[-1].kill()

    opts = options or ServiceOptions(ready_timeout_s=300.0, takeoff_timeout_s=300.0, transit_timeout_s=600.0)
    r = fly(RunRequest(mission=m, mode="expected", connect=tuple(a.url for a in aps), observations="virtual",
                       options=opts), on_event=on_event, on_status=log.append)
    wall = time.monotonic() - t0
    run = RealRun(mission=m, result=r, offline=[], wall_s=wall, log=log, killed_at_step=kill_at_step)
    if kill_at_step is None and r.steps:
        pm = run.planned_mission
        run.offline = offline_ensemble(pm.scenario(), pm.make_planner, r.start_poses, r.steps)
    return run
