"""Standard search patterns as heading rates: the straight formation ("combing") of fig. 9e.

``FormationPlanner`` flies the controlled vehicles abreast along parallel straight lanes
``lane_spacing_m`` apart, across the whole search area, and at the end of the area turns the
formation at up to the maximum rate into the next block of lanes (the boustrophedon, or
lawnmower, of a formation): N vehicles sweep a swath N * spacing wide per pass, and pass j + 1
lies beside pass j, flown the other way. With one vehicle it is the classic lawnmower
(parallel-track) pattern. The pattern ignores the belief, as coast-guard patterns do.

Geometry, fixed at the first call (so the pattern is a pure function of the start):
- lane direction: ``heading_rad`` (CCW from east), or the vehicles' mean heading at the start;
- the first pass is centred on the vehicles' mean cross-track position; each vehicle keeps its
  rank across the track (left to right as at the start) in every pass;
- later passes go to the side of the first pass where more of the grid lies;
- a pass ends when a vehicle's along-track position leaves the grid's extent along the lanes.

Guidance: each step a vehicle steers for a point ``lookahead_m`` ahead on its lane
(desired heading = lane heading - atan(cross-track error / lookahead)) and turns toward it as
fast as one step allows, clamped to +-u_max; at the end of a pass this is a maximum-rate turn.

The default lane spacing is the sensor's effective sweep width (``effective_sweep_width_m``):
the integral across the track of the lateral range curve, the probability that a target at
cross-track offset x is detected at least once by the glimpses (one per ``dt``, ``V dt`` apart)
of one straight pass,

    W = integral of [1 - prod_j (1 - P_D(sqrt(x^2 + (j V dt)^2)))] dx            (eq. 20 inside)

For the paper's sensor at h = 250 m, V = 50 m/s, dt = 1 s, W = 524 m (a single glimpse's
integral of P_D across the track would be 227 m).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sarplanner.core.sensor import Sensor
from sarplanner.planning.base import PlanRequest


def effective_sweep_width_m(sensor: Sensor, altitude_m: float, speed_m_s: float,
                            dt_s: float, resolution_m: float = 1.0) -> float:
    """Sweep width W of a straight pass: the integral of the lateral range curve (module docstring)."""
    radius = sensor.footprint_radius_m(altitude_m)
    x = np.arange(-radius, radius + resolution_m, resolution_m)
    spacing = speed_m_s * dt_s
    along = np.arange(-math.floor(radius / spacing), math.floor(radius / spacing) + 1) * spacing
    pd = sensor.p_detect(np.hypot(x[:, None], along[None, :]), altitude_m)
    lateral = 1.0 - np.prod(1.0 - pd, axis=1)
    return float(np.trapezoid(lateral, x))


@dataclass(frozen=True, slots=True)
class _Frame:
    origin: tuple[float, float]     # a point on the first pass's centre line
    heading_rad: float              # lane direction of pass 0
    side: int                       # +1: later passes lie to the left of pass 0, -1: to the right
    rank: dict[int, int]            # vehicle index -> rank from the left
    spacing_m: float
    along_extent: tuple[float, float]  # min, max of the grid's projection on the lane direction

    def lane(self, i: int, pass_index: int) -> tuple[float, int]:
        """Cross-track offset (left of pass 0's direction) and direction (+1/-1) of vehicle i's lane."""
        n = len(self.rank)
        offset = (self.rank[i] - (n - 1) / 2.0) * -self.spacing_m  # rank 0 is the leftmost
        offset += self.side * pass_index * n * self.spacing_m
        return offset, (1 if pass_index % 2 == 0 else -1)


@dataclass(slots=True)
class FormationPlanner:
    lane_spacing_m: float | None = None
    heading_rad: float | None = None
    lookahead_m: float | None = None
    name: str = "formation"
    centralised: bool = True
    runs_on_node: ClassVar[bool] = True  # lanes from the mission's start poses: every node fixes the same
    _frame: _Frame | None = field(default=None, init=False, repr=False, compare=False)
    _pass: dict[int, int] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.lane_spacing_m is not None and self.lane_spacing_m <= 0:
            raise ValueError("lane_spacing_m must be > 0")

    def spacing_m(self, request: PlanRequest) -> float:
        if self.lane_spacing_m is not None:
            return self.lane_spacing_m
        plat = request.platforms[request.controlled[0]]
        return effective_sweep_width_m(plat.sensor, request.poses[request.controlled[0]].alt_m,
                                       plat.vehicle.speed_m_s, request.dt_s)

    def _setup(self, request: PlanRequest) -> _Frame:
        ids = tuple(request.controlled)
        poses = [request.poses[i] for i in ids]
        if self.heading_rad is not None:
            psi = self.heading_rad
        else:
            psi = math.atan2(sum(math.sin(p.heading_rad) for p in poses),
                             sum(math.cos(p.heading_rad) for p in poses))
        a = (math.cos(psi), math.sin(psi))
        c = (-a[1], a[0])
        e0 = sum(p.east_m for p in poses) / len(poses)
        n0 = sum(p.north_m for p in poses) / len(poses)
        cross = {i: (p.east_m - e0) * c[0] + (p.north_m - n0) * c[1] for i, p in zip(ids, poses, strict=True)}
        order = sorted(ids, key=lambda i: (-cross[i], i))
        g = request.belief.grid
        corners = [(g.west_m, g.south_m), (g.east_m, g.south_m), (g.west_m, g.north_m), (g.east_m, g.north_m)]
        along = [(x - e0) * a[0] + (y - n0) * a[1] for x, y in corners]
        across = [(x - e0) * c[0] + (y - n0) * c[1] for x, y in corners]
        side = 1 if max(across) >= -min(across) else -1
        return _Frame(origin=(e0, n0), heading_rad=psi, side=side, rank={i: r for r, i in enumerate(order)},
                      spacing_m=self.spacing_m(request), along_extent=(min(along), max(along)))

    def plan(self, request: PlanRequest) -> Mapping[int, float]:
        f = self._frame
        # lanes are dealt once for the team; a vehicle that leaves (sent home) leaves its lane unflown
        if f is None or not set(request.controlled) <= set(f.rank):
            f = self._frame = self._setup(request)
            self._pass = {i: 0 for i in request.controlled}
        a = (math.cos(f.heading_rad), math.sin(f.heading_rad))
        c = (-a[1], a[0])
        out = {}
        for i in request.controlled:
            pose, plat = request.poses[i], request.platforms[i]
            de, dn = pose.east_m - f.origin[0], pose.north_m - f.origin[1]
            s = de * a[0] + dn * a[1]
            _, direction = f.lane(i, self._pass[i])
            end = f.along_extent[1] if direction > 0 else -f.along_extent[0]
            if direction * s >= end:
                self._pass[i] += 1
            offset, direction = f.lane(i, self._pass[i])
            error = (de * c[0] + dn * c[1] - offset) * direction  # left of the direction of travel
            lane_heading = f.heading_rad + (0.0 if direction > 0 else math.pi)
            lookahead = self.lookahead_m or 4.0 * plat.vehicle.speed_m_s * request.dt_s
            desired = lane_heading - math.atan2(error, lookahead)
            turn = math.remainder(desired - pose.heading_rad, math.tau) / request.dt_s
            out[i] = float(plat.vehicle.clamp(turn))
        return out
