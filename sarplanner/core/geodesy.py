"""Local east/north/up frame around a mission datum: the one place geodetic conversion lives.

The conversion is exact WGS-84 (geodetic -> ECEF -> ENU and back), so positions from a
vehicle's GLOBAL_POSITION_INT and the planner's grid agree to millimetres over a search area.

Angles: the core uses the paper's heading theta, counter-clockwise from east (ENU). MAVLink and
compasses use course clockwise from north. ``compass_deg_to_enu_rad`` and
``enu_rad_to_compass_deg`` convert between the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


class _Scalars:
    """numpy's names for the math module's functions: scalars skip numpy's per-call cost (a
    setpoint converts one point at a time, a thousand times a second for a hundred vehicles)."""

    sin, cos, sqrt, arctan2, hypot = math.sin, math.cos, math.sqrt, math.atan2, math.hypot


def _backend(*values: Any) -> Any:
    return _Scalars if all(isinstance(v, float | int) for v in values) else np


def _geodetic_to_ecef(lat_rad: Any, lon_rad: Any, alt_m: Any) -> tuple[Any, Any, Any]:
    xp = _backend(lat_rad, lon_rad, alt_m)
    sin_lat = xp.sin(lat_rad)
    n = WGS84_A_M / xp.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    x = (n + alt_m) * xp.cos(lat_rad) * xp.cos(lon_rad)
    y = (n + alt_m) * xp.cos(lat_rad) * xp.sin(lon_rad)
    z = (n * (1.0 - WGS84_E2) + alt_m) * sin_lat
    return x, y, z


def _ecef_to_geodetic(x: Any, y: Any, z: Any) -> tuple[Any, Any, Any]:
    """Bowring-style iteration; converges to sub-millimetre in a few rounds near the surface."""
    xp = _backend(x, y, z)
    lon = xp.arctan2(y, x)
    p = xp.hypot(x, y)
    lat = xp.arctan2(z, p * (1.0 - WGS84_E2))
    for _ in range(5):
        sin_lat = xp.sin(lat)
        n = WGS84_A_M / xp.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
        alt = p / xp.cos(lat) - n
        lat = xp.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
    sin_lat = xp.sin(lat)
    n = WGS84_A_M / xp.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    alt = p / xp.cos(lat) - n
    return lat, lon, alt


def _as_number(v: ArrayLike) -> Any:
    """A Python float for a scalar (the math module's path), else a float array."""
    if isinstance(v, float | int) or (isinstance(v, np.ndarray | np.generic) and np.ndim(v) == 0):
        return float(v)
    return np.asarray(v, float)


@dataclass(frozen=True, slots=True, kw_only=True)
class LocalFrame:
    """East/north/up metres around a datum (lat_deg, lon_deg, alt_m above the ellipsoid or MSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0) or not (-180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"datum out of range: lat {self.lat_deg}, lon {self.lon_deg}")

    def _axes(self) -> tuple[float, float, float, float]:
        """sin and cos of the datum's latitude and longitude: the ENU axes in ECEF are
        east (-so, co, 0), north (-sl co, -sl so, cl), up (cl co, cl so, sl)."""
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        return math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)

    # Scalars in give floats out, arrays in give arrays out.
    @overload
    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> tuple[float, float, float]: ...
    @overload
    def to_local(
        self, lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: float | np.ndarray = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def to_local(self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike = 0.0) -> tuple[Any, Any, Any]:
        """(lat, lon, alt) -> (east_m, north_m, up_m); accepts scalars or arrays."""
        lat, lon, alt = (_as_number(v) for v in (lat_deg, lon_deg, alt_m))
        x, y, z = _geodetic_to_ecef(lat * (math.pi / 180.0), lon * (math.pi / 180.0), alt)
        x0, y0, z0 = _geodetic_to_ecef(math.radians(self.lat_deg), math.radians(self.lon_deg), self.alt_m)
        sl, cl, so, co = self._axes()
        dx, dy, dz = x - x0, y - y0, z - z0
        e, n, u = -so * dx + co * dy, -sl * co * dx - sl * so * dy + cl * dz, cl * co * dx + cl * so * dy + sl * dz
        if np.ndim(e) == 0 and np.ndim(n) == 0 and np.ndim(u) == 0:
            return float(e), float(n), float(u)
        return _same_shape(e, n, u)

    @overload
    def to_geodetic(self, east_m: float, north_m: float, up_m: float = 0.0) -> tuple[float, float, float]: ...
    @overload
    def to_geodetic(
        self, east_m: np.ndarray, north_m: np.ndarray, up_m: float | np.ndarray = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def to_geodetic(self, east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike = 0.0) -> tuple[Any, Any, Any]:
        """(east_m, north_m, up_m) -> (lat_deg, lon_deg, alt_m); accepts scalars or arrays."""
        e, n, u = (_as_number(v) for v in (east_m, north_m, up_m))
        x0, y0, z0 = _geodetic_to_ecef(math.radians(self.lat_deg), math.radians(self.lon_deg), self.alt_m)
        sl, cl, so, co = self._axes()
        dx, dy, dz = -so * e - sl * co * n + cl * co * u, co * e - sl * so * n + cl * so * u, cl * n + sl * u
        lat, lon, alt = _ecef_to_geodetic(x0 + dx, y0 + dy, z0 + dz)
        lat_deg, lon_deg = lat * (180.0 / math.pi), lon * (180.0 / math.pi)
        if np.ndim(lat_deg) == 0 and np.ndim(lon_deg) == 0 and np.ndim(alt) == 0:
            return float(lat_deg), float(lon_deg), float(alt)
        return _same_shape(lat_deg, lon_deg, alt)


def _same_shape(*arrays: Any) -> tuple[Any, ...]:
    """Arrays broadcast to one shape (a coordinate given as a scalar among arrays), as new arrays."""
    shapes = {np.shape(a) for a in arrays}
    if len(shapes) == 1:
        return tuple(np.asarray(a) for a in arrays)
    return tuple(np.array(a) for a in np.broadcast_arrays(*arrays))


def compass_deg_to_enu_rad(course_deg: float) -> float:
    """Course clockwise from north in degrees -> heading counter-clockwise from east in radians."""
    return math.remainder(math.radians(90.0 - course_deg), 2.0 * math.pi)


def enu_rad_to_compass_deg(heading_rad: float) -> float:
    """Heading counter-clockwise from east (radians) -> course clockwise from north in [0, 360)."""
    course = (90.0 - math.degrees(heading_rad)) % 360.0
    return 0.0 if course >= 360.0 else course  # x % 360 rounds to 360.0 for tiny negative x


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi]."""
    return math.remainder(angle_rad, 2.0 * math.pi)
