"""Small scenarios built by hand for fast tests (the mission files are smoke-run separately)."""

from __future__ import annotations

import math

from sarplanner.core import (
    ConstantSpeedVehicle,
    Grid,
    Pose,
    RangeDetectionSensor,
    StationaryMotion,
    WindDriftMotion,
    gaussian_prior,
)
from sarplanner.planning import Platform
from sarplanner.sim import Scenario


def small_scenario(*, vehicles: int = 2, steps: int = 30, drifting: bool = False, cell_m: float = 40.0,
                   width_m: float = 4000.0, truth=None) -> Scenario:
    grid = Grid.centered(center_east_m=0.0, center_north_m=0.0, width_m=width_m, height_m=width_m, cell_m=cell_m)
    prior = gaussian_prior(grid, east_m=0.0, north_m=0.0, sigma_m=500.0)
    motion = WindDriftMotion(drift_factor=0.2, mean_direction_rad=math.pi / 4) if drifting else StationaryMotion()
    low = RangeDetectionSensor()
    high = RangeDetectionSensor(d_std_m=500.0, alpha_per_m=1 / 500, alpha_std_per_m=1 / 500)
    platforms, poses = [], []
    for i in range(vehicles):
        fast = i % 2 == 0
        platforms.append(Platform(
            name=f"uav{i + 1}",
            vehicle=ConstantSpeedVehicle(speed_m_s=50.0 if fast else 40.0, max_turn_rate_rad_s=1.1607),
            sensor=low if fast else high))
        poses.append(Pose(east_m=(i - (vehicles - 1) / 2) * 100.0, north_m=-1250.0, heading_rad=math.pi / 2,
                          alt_m=250.0 if fast else 600.0))
    return Scenario(name="small", grid=grid, prior=prior, motion=motion, dt_s=1.0, steps=steps,
                    platforms=tuple(platforms), start_poses=tuple(poses), truth_east_north_m=truth)
