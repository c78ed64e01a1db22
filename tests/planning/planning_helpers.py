"""Helpers shared by the planning tests (imported by name; pytest's conftest holds the fixtures)."""

import math

from sarplanner.core import ConstantSpeedVehicle, Pose, RangeDetectionSensor
from sarplanner.planning import PlanRequest, Platform

U_MAX = 1.1607


def platforms(n: int) -> tuple[Platform, ...]:
    veh = ConstantSpeedVehicle(speed_m_s=50, max_turn_rate_rad_s=U_MAX)
    return tuple(Platform(name=f"uav{i}", vehicle=veh, sensor=RangeDetectionSensor()) for i in range(n))


def fig7_poses(n: int = 2, north_m: float = -1250.0) -> tuple[Pose, ...]:
    """Vehicles side by side 100 m apart, south of the prior's centre, heading north (issue 2)."""
    return tuple(Pose(east_m=100.0 * (i - (n - 1) / 2), north_m=north_m, heading_rad=math.pi / 2, alt_m=250)
                 for i in range(n))


def request_for(belief, poses, *, controlled=None, step=0, motion=None, end_step=None) -> PlanRequest:
    ids = tuple(range(len(poses))) if controlled is None else controlled
    return PlanRequest(belief=belief, step=step, dt_s=1.0, poses=tuple(poses),
                       platforms=platforms(len(poses)), controlled=ids, motion=motion, end_step=end_step)
