"""The bundled fake autopilots (sitl/) set up for a mission: one vehicle per mission vehicle,
with its autopilot family and airframe, its home at its start position, its speed and turn limit,
and (when asked) the payload simulator reporting from a hidden truth with its sensor model. The
fleet runs in a process of its own (``sitl.fleet_process``), as real autopilots do: in the ground
station's process it competed with the planner for the interpreter lock.

Ports: free ones unless asked (``PortLayout.any_free``: the fleet runs beside QGroundControl,
MAVProxy, PX4 SITL or another run); with a given layout PX4 vehicle i sends to UDP ``api_base + i``
and ArduPilot vehicle i listens on TCP ``tcp_base + 10 i``. Each vehicle is system ``i + 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sarplanner.mission import Mission
from sarplanner.sim.truth import draw_from_prior
from sitl.fleet import FleetConfig, PortLayout
from sitl.fleet_process import FleetProcess
from sitl.payload import PayloadConfig
from sitl.vehicle import VehicleConfig


@dataclass(frozen=True, slots=True, kw_only=True)
class BundledFleet:
    fleet: FleetProcess                   # start() it; fleet.endpoints() then says where each vehicle is
    truth_east_north_m: tuple[float, float] | None


def bundled_fleet(mission: Mission, *, speedup: float = 1.0, payload: bool = True, seed: int = 0,
                  ports: PortLayout | None = None, signing_key: bytes | None = None) -> BundledFleet:
    """Configure (not start) the fake fleet for this mission; ``ports`` None: every port free; signing
    with ``signing_key``, if given."""
    ports = ports or PortLayout.any_free(len(mission.vehicles))
    truth = None
    if payload:
        truth = mission.truth_east_north_m or draw_from_prior(mission.prior, np.random.default_rng(seed))
    configs = []
    for i, v in enumerate(mission.vehicles):
        lat, lon, _ = mission.datum.to_geodetic(v.start.east_m, v.start.north_m, 0.0)
        pl = None
        if truth is not None:
            # The same truth for every vehicle: the same drift seed, in each vehicle's home frame.
            pl = PayloadConfig(truth_east_m=truth[0] - v.start.east_m, truth_north_m=truth[1] - v.start.north_m,
                               motion=mission.motion, sensor=v.platform.sensor, period_s=mission.dt_s, seed=seed,
                               detector_seed=i)
        speed = v.platform.vehicle.speed_m_s
        configs.append(VehicleConfig(
            sysid=i + 1, autopilot=v.autopilot, airframe=v.airframe, home_lat_deg=lat, home_lon_deg=lon,
            home_alt_m=mission.datum.alt_m, airspeed_m_s=speed if v.airframe == "plane" else None,
            max_speed_m_s=speed * 1.2 if v.airframe == "copter" else None,
            max_lat_accel_m_s2=speed * v.platform.vehicle.max_turn_rate_rad_s, payload=pl, signing_key=signing_key,
            wind_e_m_s=mission.sitl.wind_e_m_s, wind_n_m_s=mission.sitl.wind_n_m_s,
            battery_full_s=mission.sitl.battery_of(v.name)))
    fleet = FleetProcess(FleetConfig(vehicles=len(configs), speedup=speedup, ports=ports, per_vehicle=tuple(configs)))
    return BundledFleet(fleet=fleet, truth_east_north_m=truth)
