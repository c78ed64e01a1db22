"""A scenario: everything the offline simulator needs, already built from a mission."""

from __future__ import annotations

from dataclasses import dataclass

from sarplanner.core.belief import Belief
from sarplanner.core.grid import Grid
from sarplanner.core.motion import MotionModel
from sarplanner.core.vehicle import Pose
from sarplanner.planning.base import Platform
from sarplanner.planning.geofence import Geofence


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    name: str
    grid: Grid
    prior: Belief
    motion: MotionModel
    dt_s: float
    steps: int
    platforms: tuple[Platform, ...]
    start_poses: tuple[Pose, ...]
    truth_east_north_m: tuple[float, float] | None = None  # None: drawn from the prior
    fence: Geofence | None = None  # geofence and no-fly zones every planner keeps to

    def __post_init__(self) -> None:
        if len(self.platforms) != len(self.start_poses) or not self.platforms:
            raise ValueError("a scenario needs one start pose per platform, and at least one platform")
        names = [p.name for p in self.platforms]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicle names must be unique, got {names}")
        if self.dt_s <= 0 or self.steps < 1:
            raise ValueError("dt_s must be > 0 and steps >= 1")

    @property
    def sensors(self):
        return {p.name: p.sensor for p in self.platforms}
