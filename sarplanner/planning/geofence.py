"""Geofence and no-fly zones: which heading rates keep a vehicle clear of them, now and afterwards.

Free space is inside the geofence polygon (when the mission has one) and outside every no-fly
polygon, ``margin_m`` away from every boundary. Polygons are plain (n, 2) arrays of east/north
vertices, not closed (the mission loader checks them with shapely: simple, at least 3 points,
some area); this module is numpy only.

The rule. A heading rate u is *allowed* from pose s for a step of dt when

1. the arc flown at u (``core.vehicle.arc``, the one copy of eqs. 14-18) stays clear: it is
   sampled at points h apart along it (h <= ``SAMPLE_SPACING_M``) and every sample lies at least
   margin_m + h/2 inside free space. The distance to a boundary changes by at most one metre per
   metre flown, so every point between two samples is at least margin_m clear; and
2. the vehicle can still turn away afterwards: at the end of the arc at least one of its two
   full-rate turning circles (radius R = V / u_max, centred R to the left or to the right of the
   end pose) lies clear by the same margin + h/2 (an exact circle-to-segment distance). A vehicle
   on such a circle can fly it forever at +-u_max, so it is never trapped. An arc that ends
   pointing at a boundary closer than its turning circle allows is refused although the arc
   itself is clear: that is the trap the rule exists for.

Why it suffices: if the pose a step starts from satisfies 2 (the mission loader refuses a start
pose that does not, ``turn_away_clearance_m``), holding the full rate of its clear circle is
allowed: that arc lies on the circle and ends on it, with the same circle. So some allowed rate
exists at every step, and by induction no flown arc ever leaves free space, whatever the planner
wanted. (Floating point moves a circle's centre by ~1e-12 m per step; ``TOLERANCE_M`` absorbs it.)

``safe_rate`` is what every planner's decision passes through (``planning.base.decide``): the
planner's own rate when it is allowed; otherwise the allowed rate nearest to it among
``N_CANDIDATES`` evenly spaced over [-u_max, u_max]; when none is allowed (a pose that broke the
invariant, e.g. a real vehicle blown off its arc) the candidate that turns away hardest: the one
with the largest clearance score, min(clearance of its arc, clearance of its better end circle).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sarplanner.core.vehicle import ConstantSpeedVehicle, Pose, arc

SAMPLE_SPACING_M = 5.0   # the arc is checked at points at most this far apart
MAX_SAMPLES = 200        # ... but at most this many per arc (h grows for very long steps)
N_CANDIDATES = 41        # rates tried when the planner's own is refused
TOLERANCE_M = 1e-6       # floating point of the circle's centre, step after step


def _as_polygon(vertices: ArrayLike, what: str) -> np.ndarray:
    p = np.asarray(vertices, float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3 or not np.all(np.isfinite(p)):
        raise ValueError(f"{what}: a polygon is at least 3 finite (east, north) vertices")
    if np.array_equal(p[0], p[-1]):
        p = p[:-1]  # a closed ring: the last vertex repeats the first
    if len(p) < 3 or np.any(np.all(p == np.roll(p, -1, axis=0), axis=1)):
        raise ValueError(f"{what}: a polygon needs 3 distinct vertices, none repeated in a row")
    return p


class _Edges:
    """A polygon's edges a -> b as arrays (computed once: every step checks every edge)."""

    def __init__(self, poly: np.ndarray):
        self.ax, self.ay = poly[:, 0], poly[:, 1]
        self.bx, self.by = np.roll(self.ax, -1), np.roll(self.ay, -1)
        self.dx, self.dy = self.bx - self.ax, self.by - self.ay
        self.length2 = self.dx * self.dx + self.dy * self.dy
        self.safe_dy = np.where(self.dy == 0, 1.0, self.dy)  # horizontal edges cross no ray (below)


def _segment_distance(x: np.ndarray, y: np.ndarray, e: _Edges) -> np.ndarray:
    """(K, E): distance of each of K points to each of the polygon's E edges."""
    px, py = x[:, None] - e.ax, y[:, None] - e.ay
    t = np.clip((px * e.dx + py * e.dy) / e.length2, 0.0, 1.0)
    result: np.ndarray = np.hypot(px - t * e.dx, py - t * e.dy)
    return result


def _inside(x: np.ndarray, y: np.ndarray, e: _Edges) -> np.ndarray:
    """(K,) bool: each point inside the polygon (even-odd rule, a ray to the east)."""
    crosses = (e.ay > y[:, None]) != (e.by > y[:, None])
    x_at = e.ax + (y[:, None] - e.ay) * e.dx / e.safe_dy
    inside: np.ndarray = np.count_nonzero(crosses & (x[:, None] < x_at), axis=1) % 2 == 1
    return inside


def _point_gap(x: np.ndarray, y: np.ndarray, e: _Edges, keep_inside: bool) -> np.ndarray:
    """Signed distance to the polygon's boundary: positive on the side the vehicle must stay on."""
    d = _segment_distance(x, y, e).min(axis=1)
    gap: np.ndarray = np.where(_inside(x, y, e) == keep_inside, d, -d)
    return gap


def _circle_gap(ce: np.ndarray, cn: np.ndarray, radius: float, e: _Edges, keep_inside: bool) -> np.ndarray:
    """Signed distance from the circles (centres ce, cn) to the polygon's boundary, positive when the
    whole circle is on the side the vehicle must stay on; negative when it crosses an edge."""
    near = _segment_distance(ce, cn, e)
    far = np.maximum(np.hypot(ce[:, None] - e.ax, cn[:, None] - e.ay), np.hypot(ce[:, None] - e.bx, cn[:, None] - e.by))
    # an edge wholly outside the circle is near - R from it, one wholly inside the disc R - far;
    # both are negative when the edge crosses the circle
    gap = np.maximum(near - radius, radius - far).min(axis=1)
    on_side = _inside(ce + radius, cn, e) == keep_inside  # a point of the circle (it crosses nothing)
    signed: np.ndarray = np.where(on_side, gap, -np.abs(gap))
    return signed


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Geofence:
    """The polygon every vehicle stays inside (``inclusion``, optional) and the no-fly polygons,
    east/north metres in the mission's local frame; ``margin_m`` is kept from every boundary."""

    inclusion: np.ndarray | None = None
    no_fly: tuple[np.ndarray, ...] = ()
    margin_m: float = 0.0
    names: tuple[str, ...] = field(default=())  # the no-fly zones' names (for messages and maps)
    _parts: list[tuple[_Edges, bool]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.inclusion is not None:
            object.__setattr__(self, "inclusion", _as_polygon(self.inclusion, "the geofence"))
        object.__setattr__(self, "no_fly", tuple(_as_polygon(p, f"no-fly zone {j}")
                                                 for j, p in enumerate(self.no_fly)))
        if not np.isfinite(self.margin_m) or self.margin_m < 0:
            raise ValueError(f"margin_m must be a finite number >= 0, got {self.margin_m}")
        if not self.names:
            object.__setattr__(self, "names", tuple(f"no-fly zone {j}" for j in range(len(self.no_fly))))
        if len(self.names) != len(self.no_fly):
            raise ValueError("one name per no-fly zone")
        parts = [(_Edges(p), False) for p in self.no_fly]
        object.__setattr__(self, "_parts", parts if self.inclusion is None else [(_Edges(self.inclusion), True),
                                                                                 *parts])

    # -- distances --------------------------------------------------------------------------
    def clearance_m(self, east_m: ArrayLike, north_m: ArrayLike) -> np.ndarray:
        """Signed distance of each point to the nearest boundary: > 0 in free space, < 0 outside it
        (inf with no polygons). The margin is not subtracted."""
        x, y = np.atleast_1d(np.asarray(east_m, float)).ravel(), np.atleast_1d(np.asarray(north_m, float)).ravel()
        out = np.full(len(x), np.inf)
        for edges, keep_inside in self._parts:
            out = np.minimum(out, _point_gap(x, y, edges, keep_inside))
        return out

    def circle_clearance_m(self, center_east_m: ArrayLike, center_north_m: ArrayLike, radius_m: float) -> np.ndarray:
        """Signed distance of each circle (as a flown curve, not a disc) to the nearest boundary."""
        ce = np.atleast_1d(np.asarray(center_east_m, float)).ravel()
        cn = np.atleast_1d(np.asarray(center_north_m, float)).ravel()
        out = np.full(len(ce), np.inf)
        for edges, keep_inside in self._parts:
            out = np.minimum(out, _circle_gap(ce, cn, radius_m, edges, keep_inside))
        return out

    def where(self, east_m: float, north_m: float) -> str | None:
        """Why a point is not in free space ("outside the geofence", "inside <zone name>"), or None."""
        x, y = np.array([east_m], float), np.array([north_m], float)
        zones = [e for e, keep_inside in self._parts if not keep_inside]
        if self.inclusion is not None and not _inside(x, y, self._parts[0][0])[0]:
            return "outside the geofence"
        for name, edges in zip(self.names, zones, strict=True):
            if _inside(x, y, edges)[0]:
                return f"inside {name}"
        return None

    # -- the rule of the module docstring ----------------------------------------------------
    @staticmethod
    def spacing_m(vehicle: ConstantSpeedVehicle, dt_s: float) -> tuple[int, float]:
        """(samples per arc, spacing h along it)."""
        length = vehicle.speed_m_s * dt_s
        n = int(min(MAX_SAMPLES, max(2, np.ceil(length / SAMPLE_SPACING_M))))
        return n, length / n

    def _best_circle(self, vehicle: ConstantSpeedVehicle, east: np.ndarray, north: np.ndarray,
                     heading: np.ndarray) -> np.ndarray:
        """Clearance of the better of the two full-rate turning circles at each pose."""
        if vehicle.max_turn_rate_rad_s <= 0:
            return np.full(len(east), -np.inf)  # it cannot turn: it cannot turn away
        r = vehicle.speed_m_s / vehicle.max_turn_rate_rad_s
        side_e, side_n = -r * np.sin(heading), r * np.cos(heading)  # to the left
        both = self.circle_clearance_m(np.concatenate([east + side_e, east - side_e]),
                                       np.concatenate([north + side_n, north - side_n]), r)
        best: np.ndarray = np.maximum(both[:len(east)], both[len(east):])
        return best

    def scores_m(self, vehicle: ConstantSpeedVehicle, pose: Pose, turn_rates_rad_s: ArrayLike,
                 dt_s: float) -> np.ndarray:
        """Per heading rate (clamped to +-u_max), how many metres it has to spare under the rule:
        min(arc clearance, better end circle's clearance) - margin - h/2; allowed when >= 0."""
        u = vehicle.clamp(np.atleast_1d(np.asarray(turn_rates_rad_s, float)))
        n, h = self.spacing_m(vehicle, dt_s)
        # samples j h along each arc, j = 1..n (its start is the end of the last arc: checked then)
        de, dn = [], []
        for j in range(1, n + 1):
            e, nn, heading = arc(pose.heading_rad, u, vehicle.speed_m_s, dt_s * j / n)
            de.append(e)
            dn.append(nn)
        east, north = pose.east_m + np.asarray(de), pose.north_m + np.asarray(dn)  # (n, K)
        arc_gap = self.clearance_m(east, north).reshape(n, len(u)).min(axis=0)
        end = self._best_circle(vehicle, east[-1], north[-1], np.broadcast_to(heading, u.shape))
        scores: np.ndarray = np.minimum(arc_gap, end) - self.margin_m - h / 2
        return scores

    def allowed(self, vehicle: ConstantSpeedVehicle, pose: Pose, turn_rates_rad_s: ArrayLike,
                dt_s: float) -> np.ndarray:
        ok: np.ndarray = self.scores_m(vehicle, pose, turn_rates_rad_s, dt_s) >= -TOLERANCE_M
        return ok

    def turn_away_clearance_m(self, vehicle: ConstantSpeedVehicle, pose: Pose, dt_s: float) -> float:
        """Metres to spare of the pose's better turning circle (>= 0: it can always turn away;
        the condition the mission loader asks of every start pose)."""
        _, h = self.spacing_m(vehicle, dt_s)
        best = self._best_circle(vehicle, np.array([pose.east_m]), np.array([pose.north_m]),
                                 np.array([pose.heading_rad]))
        return float(best[0]) - self.margin_m - h / 2

    def safe_rate(self, vehicle: ConstantSpeedVehicle, pose: Pose, turn_rate_rad_s: float, dt_s: float) -> float:
        """The planner's rate if allowed, else the nearest allowed one, else the hardest turn away."""
        return self.checked_rate(vehicle, pose, turn_rate_rad_s, dt_s)[0]

    def checked_rate(self, vehicle: ConstantSpeedVehicle, pose: Pose, turn_rate_rad_s: float,
                     dt_s: float) -> tuple[float, str]:
        """``safe_rate`` and what it did: "allowed" (the rate as asked, clamped), "moved" (to the nearest
        allowed one) or "turned_away" (none allowed: the pose broke the invariant)."""
        u = float(vehicle.clamp(turn_rate_rad_s))
        if self.allowed(vehicle, pose, [u], dt_s)[0]:
            return u, "allowed"
        umax = vehicle.max_turn_rate_rad_s
        candidates = np.linspace(-umax, umax, N_CANDIDATES)
        scores = self.scores_m(vehicle, pose, candidates, dt_s)
        ok = np.flatnonzero(scores >= -TOLERANCE_M)
        if len(ok):
            return float(candidates[ok[np.argmin(np.abs(candidates[ok] - u))]]), "moved"
        return float(candidates[np.argmax(scores)]), "turned_away"


def outlines(fence: Geofence | None) -> dict[str, Any]:
    """The fence as the plain polygons a ``SearchStarted`` event carries (its keyword arguments)."""
    if fence is None:
        return {}

    def ring(p: np.ndarray) -> tuple[tuple[float, float], ...]:
        return tuple((float(e), float(n)) for e, n in p)

    return {"geofence_east_north_m": None if fence.inclusion is None else ring(fence.inclusion),
            "no_fly_east_north_m": tuple(ring(p) for p in fence.no_fly)}
