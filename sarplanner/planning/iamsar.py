"""The visual/radar search patterns of IAMSAR Vol. II (ch. 5), as planners that ignore the belief.

- ``parallel_track`` (PS): legs parallel to the search area's major axis, ``spacing_m`` apart,
  the area swept from one side to the other.
- ``creeping_line`` (CS): the same, legs parallel to the minor axis, progressing along the major
  axis (the pattern for a target more likely at one end of a long area).
- ``expanding_square`` (SS): from the datum, legs of S, S, 2S, 2S, 3S, ... turning 90 deg each
  (right turns), S = ``spacing_m``.
- ``sector_search`` (VS): from the datum, legs of ``radius_m`` out and across, turning 120 deg
  (right), three sectors form a pattern; a second pattern is rotated by 30 deg.

Geometry, fixed at the first call from the prior (the request's belief at step 0) unless the
mission sets it: the datum / commence-search reference is the prior's mean (``datum_east_m``,
``datum_north_m``), the major axis its principal axis (``orientation_deg``, compass degrees),
the search area the rectangle +- ``extent_sigma`` standard deviations along each principal axis
(``length_m``, ``width_m``). The spacing defaults to the first vehicle's effective sweep width
(``effective_sweep_width_m``).

Multi-vehicle, as coordinators assign it: PS and CS split the area into one sub-area per vehicle
(strips across the legs for PS, along them for CS), each vehicle sweeping its own; SS and VS are
flown from the same datum with each vehicle's pattern rotated by 90 deg / N (SS) or
120 deg / N (VS), vehicles in their cross order at the start. A vehicle flies to its first
waypoint (the commence-search point of its pattern: S/2 inside a corner of its sub-area for PS
and CS, the datum for SS and VS) and then the legs; when the pattern ends it starts over.

Guidance: steer towards the current waypoint, as fast as one step allows (clamped to +-u_max);
a waypoint is reached within ``capture_m`` or once passed along its leg.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sarplanner.core.belief import Belief
from sarplanner.core.geodesy import compass_deg_to_enu_rad, wrap_pi
from sarplanner.core.vehicle import Pose
from sarplanner.planning.base import PlanRequest
from sarplanner.planning.patterns import effective_sweep_width_m

KINDS = ("parallel_track", "creeping_line", "expanding_square", "sector_search")
_COMMON = {"datum_east_m", "datum_north_m", "orientation_deg", "extent_sigma", "capture_m"}
USES = {"parallel_track": _COMMON | {"spacing_m", "length_m", "width_m"},
        "creeping_line": _COMMON | {"spacing_m", "length_m", "width_m"},
        "expanding_square": _COMMON | {"spacing_m", "length_m"},
        "sector_search": _COMMON | {"radius_m"}}


def prior_axes(belief: Belief) -> tuple[tuple[float, float], float, float, float]:
    """(mean east/north, major-axis direction rad CCW from east, sigma along it, sigma across)."""
    g = belief.grid
    w = belief.pdf / belief.pdf.sum()
    e, n = np.meshgrid(g.centers_east(), g.centers_north())
    me, mn = float((w * e).sum()), float((w * n).sum())
    de, dn = e - me, n - mn
    cov = np.array([[(w * de * de).sum(), (w * de * dn).sum()], [(w * de * dn).sum(), (w * dn * dn).sum()]])
    vals, vecs = np.linalg.eigh(cov)
    major = vecs[:, 1]
    return (me, mn), math.atan2(major[1], major[0]), math.sqrt(max(vals[1], 0.0)), math.sqrt(max(vals[0], 0.0))


def _number(name: str, value: object, *, positive: bool = True) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return float(value)


def _sweep(origin: tuple[float, float], along: tuple[float, float], across: tuple[float, float], length: float,
           width: float, spacing: float, legs_along: bool) -> list[tuple[float, float]]:
    """Boustrophedon waypoints over a length x width rectangle whose corner is ``origin``.

    Legs run along ``along`` (legs_along) or ``across``; the first leg lies S/2 inside the edge."""
    leg_dir, step_dir = (along, across) if legs_along else (across, along)
    leg_len, span = (length, width) if legs_along else (width, length)
    n_legs = max(1, int(math.ceil(span / spacing)))
    pts = []
    for k in range(n_legs):
        off = (k + 0.5) * min(spacing, span / n_legs) if n_legs > 1 else span / 2
        a, b = (0.0, leg_len) if k % 2 == 0 else (leg_len, 0.0)
        for s in (a, b):
            pts.append((origin[0] + s * leg_dir[0] + off * step_dir[0], origin[1] + s * leg_dir[1] + off * step_dir[1]))
    return pts


@dataclass
class PatternPlanner:
    """One IAMSAR pattern (``kind``, set by the subclasses); see the module docstring for every option."""

    kind: ClassVar[str] = "parallel_track"
    spacing_m: float | None = None
    datum_east_m: float | None = None
    datum_north_m: float | None = None
    orientation_deg: float | None = None
    length_m: float | None = None
    width_m: float | None = None
    extent_sigma: float = 2.0
    radius_m: float | None = None
    capture_m: float | None = None
    name: str = ""
    centralised: bool = True
    runs_on_node: ClassVar[bool] = False  # lanes over the whole team from the console
    _routes: dict[int, list[tuple[float, float]]] = field(default_factory=dict, init=False, repr=False, compare=False)
    _next: dict[int, int] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for key in ("spacing_m", "length_m", "width_m", "radius_m", "datum_east_m", "datum_north_m",
                    "orientation_deg", "capture_m"):
            if getattr(self, key) is not None and key not in USES[self.kind]:
                uses = ", ".join(sorted(USES[self.kind]))
                raise ValueError(f"{key} is not an option of {self.kind}; its options: {uses}")
        for key in ("spacing_m", "length_m", "width_m", "radius_m", "capture_m", "extent_sigma"):
            setattr(self, key, _number(key, getattr(self, key)))
        for key in ("datum_east_m", "datum_north_m", "orientation_deg"):
            setattr(self, key, _number(key, getattr(self, key), positive=False))
        if (self.datum_east_m is None) != (self.datum_north_m is None):
            raise ValueError("datum_east_m and datum_north_m go together")
        self.name = self.name or self.kind

    def plan(self, request: PlanRequest) -> Mapping[int, float]:
        ids = tuple(request.controlled)
        # sub-areas are dealt once for the team; a vehicle that leaves (sent home) leaves its own unsearched
        if not set(ids) <= set(self._routes):
            self._routes = self.routes(request)
            self._next = dict.fromkeys(ids, 0)
        out = {}
        for i in ids:
            pose, veh = request.poses[i], request.platforms[i].vehicle
            route = self._routes[i]
            capture = self.capture_m or 1.5 * veh.speed_m_s * request.dt_s
            for _ in range(len(route)):  # skip every waypoint already reached
                j = self._next[i]
                tx, ty = route[j]
                px, py = route[j - 1] if j > 0 else (pose.east_m, pose.north_m)
                passed = j > 0 and (tx - pose.east_m) * (tx - px) + (ty - pose.north_m) * (ty - py) < 0
                if math.hypot(tx - pose.east_m, ty - pose.north_m) > capture and not passed:
                    break
                self._next[i] = (j + 1) % len(route)
            tx, ty = route[self._next[i]]
            err = wrap_pi(math.atan2(ty - pose.north_m, tx - pose.east_m) - pose.heading_rad)
            out[i] = float(veh.clamp(err / request.dt_s))
        return out

    def routes(self, request: PlanRequest) -> dict[int, list[tuple[float, float]]]:
        """Each controlled vehicle's waypoints (local metres), from the prior and the options."""
        ids = tuple(request.controlled)
        (me, mn), axis, s_major, s_minor = prior_axes(request.belief)
        if self.datum_east_m is not None and self.datum_north_m is not None:  # set together (__post_init__)
            me, mn = self.datum_east_m, self.datum_north_m
        if self.orientation_deg is not None:
            axis = compass_deg_to_enu_rad(self.orientation_deg)
        first = request.platforms[ids[0]]
        spacing = self.spacing_m or effective_sweep_width_m(first.sensor, request.poses[ids[0]].alt_m,
                                                            first.vehicle.speed_m_s, request.dt_s)
        along = (math.cos(axis), math.sin(axis))
        across = (-along[1], along[0])
        # vehicles in their order across the major axis at the start (left to right looking along it)
        order = sorted(ids, key=lambda i: -((request.poses[i].east_m - me) * across[0]
                                            + (request.poses[i].north_m - mn) * across[1]))
        n = len(ids)
        routes = {}
        if self.kind in ("parallel_track", "creeping_line"):
            length = self.length_m or 2 * self.extent_sigma * s_major
            width = self.width_m or 2 * self.extent_sigma * s_minor
            for rank, i in enumerate(order):
                if self.kind == "parallel_track":  # strips across the legs: each vehicle a width / n strip
                    sub_w, sub_l = width / n, length
                    corner = (me - length / 2 * along[0] + (width / 2 - (rank + 1) * sub_w) * across[0],
                              mn - length / 2 * along[1] + (width / 2 - (rank + 1) * sub_w) * across[1])
                else:  # creeping line: sub-areas one after the other along the major axis
                    sub_w, sub_l = width, length / n
                    corner = (me + (-length / 2 + rank * sub_l) * along[0] - width / 2 * across[0],
                              mn + (-length / 2 + rank * sub_l) * along[1] - width / 2 * across[1])
                pts = _sweep(corner, along, across, sub_l, sub_w, spacing, self.kind == "parallel_track")
                routes[i] = self._nearest_end_first(pts, request.poses[i])
        elif self.kind == "expanding_square":
            legs = max(4, int(2 * math.ceil((self.length_m or 2 * self.extent_sigma * s_major) / spacing)))
            for rank, i in enumerate(order):
                h = axis + rank * (math.pi / 2) / n
                pts, x, y = [(me, mn)], me, mn
                for k in range(legs):
                    d = spacing * (k // 2 + 1)
                    x, y = x + d * math.cos(h), y + d * math.sin(h)
                    pts.append((x, y))
                    h -= math.pi / 2  # right turns
                routes[i] = pts
        else:  # sector search: three 120-deg sectors, then the same rotated by 30 deg
            radius = self.radius_m or self.extent_sigma * s_major
            for rank, i in enumerate(order):
                pts = [(me, mn)]
                for rot in (0.0, math.pi / 6):
                    out = axis + rank * (2 * math.pi / 3) / n + rot
                    x, y = me, mn
                    for _ in range(3):  # legs out, across, back (an equilateral triangle, right turns of 120 deg)
                        for h in (out, out - 2 * math.pi / 3, out - 4 * math.pi / 3):
                            x, y = x + radius * math.cos(h), y + radius * math.sin(h)
                            pts.append((x, y))
                        out -= 4 * math.pi / 3  # straight on through the datum: the next sector's out leg
                routes[i] = pts
        return routes

    @staticmethod
    def _nearest_end_first(pts: list[tuple[float, float]], pose: Pose) -> list[tuple[float, float]]:
        """Fly the sweep from whichever of its two ends is nearer (a shorter transit)."""
        d0 = math.hypot(pts[0][0] - pose.east_m, pts[0][1] - pose.north_m)
        d1 = math.hypot(pts[-1][0] - pose.east_m, pts[-1][1] - pose.north_m)
        return pts if d0 <= d1 else pts[::-1]


@dataclass
class ParallelTrackPlanner(PatternPlanner):
    kind: ClassVar[str] = "parallel_track"


@dataclass
class CreepingLinePlanner(PatternPlanner):
    kind: ClassVar[str] = "creeping_line"


@dataclass
class ExpandingSquarePlanner(PatternPlanner):
    kind: ClassVar[str] = "expanding_square"


@dataclass
class SectorSearchPlanner(PatternPlanner):
    kind: ClassVar[str] = "sector_search"


PATTERN_PLANNERS = {c.kind: c for c in (ParallelTrackPlanner, CreepingLinePlanner, ExpandingSquarePlanner,
                                        SectorSearchPlanner)}
