"""Vehicle kinematics: constant speed, heading-rate control (the paper's eqs. 14-18).

Heading ``heading_rad`` is the paper's theta: counter-clockwise from east. One step of length dt
with heading rate u moves the vehicle along a circular arc:

    x' = x + V dt sinc(u dt / 2) cos(theta + u dt / 2)      (eq. 14, and eq. 17 as u -> 0)
    y' = y + V dt sinc(u dt / 2) sin(theta + u dt / 2)      (eq. 15, and eq. 18 as u -> 0)
    theta' = theta + u dt                                    (eq. 16)

with sinc(a) = sin(a)/a, which equals 2 sin(u dt/2) / (u dt) and is numerically safe at u = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sarplanner.core.geodesy import compass_deg_to_enu_rad


@dataclass(frozen=True, slots=True, kw_only=True)
class Pose:
    """A vehicle's (and its sensor's) pose in the local frame."""

    east_m: float
    north_m: float
    heading_rad: float
    alt_m: float


def _sinc(a: np.ndarray) -> np.ndarray:
    # np.sinc is sin(pi x)/(pi x)
    return np.sinc(np.asarray(a) / np.pi)


def _sinc_scalar(a: float) -> float:
    return math.sin(a) / a if a != 0.0 else 1.0


def arc(heading_rad: ArrayLike, turn_rate_rad_s: ArrayLike, speed_m_s: float, dt_s: float
        ) -> tuple[Any, Any, Any]:
    """One step of eqs. 14-18, the only copy: (east, north) travelled and the heading after, from
    ``heading_rad`` at heading rate u (not clamped here) for ``dt_s``. Arrays broadcast; two Python
    floats give floats, through ``math`` (a 50 Hz physics step of a hundred simulated aircraft:
    about 1 us a call against 30 through numpy's scalars)."""
    if type(heading_rad) is float and type(turn_rate_rad_s) is float:
        xp: Any = math
        sinc: Any = _sinc_scalar
    else:
        xp, sinc = np, _sinc
        heading_rad, turn_rate_rad_s = np.asarray(heading_rad, float), np.asarray(turn_rate_rad_s, float)
    half = 0.5 * turn_rate_rad_s * dt_s
    chord = speed_m_s * dt_s * sinc(half)
    return chord * xp.cos(heading_rad + half), chord * xp.sin(heading_rad + half), heading_rad + turn_rate_rad_s * dt_s


MIN_COURSE_SPEED_M_S = 1.0  # below this a measured velocity gives no course; the compass heading is used


def measured_heading_rad(vn_m_s: float, ve_m_s: float, hdg_deg: float | None) -> float:
    """theta (ENU) of a vehicle as measured: the course over ground from its velocity; the compass
    heading when it is too slow for the velocity to mean anything (a hovering copter), else 0."""
    if math.hypot(vn_m_s, ve_m_s) >= MIN_COURSE_SPEED_M_S:
        return math.atan2(vn_m_s, ve_m_s)
    if hdg_deg is not None and math.isfinite(hdg_deg):
        return compass_deg_to_enu_rad(hdg_deg)
    return 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class ConstantSpeedVehicle:
    """A platform at constant speed V whose only control is the heading rate u, |u| <= u_max."""

    speed_m_s: float
    max_turn_rate_rad_s: float

    def __post_init__(self) -> None:
        if self.speed_m_s <= 0 or self.max_turn_rate_rad_s < 0:
            raise ValueError("speed_m_s must be > 0 and max_turn_rate_rad_s >= 0")

    def clamp(self, turn_rate_rad_s: ArrayLike) -> np.ndarray:
        return np.clip(turn_rate_rad_s, -self.max_turn_rate_rad_s, self.max_turn_rate_rad_s)

    def step(self, pose: Pose, turn_rate_rad_s: float, dt_s: float) -> Pose:
        """The pose after dt seconds at heading rate u (clamped to +-u_max), eqs. 14-18."""
        e, n, h = self.step_many(pose, np.asarray([turn_rate_rad_s], float), dt_s)
        return replace(pose, east_m=float(e[0]), north_m=float(n[0]), heading_rad=float(h[0]))

    def step_many(
        self, pose: Pose, turn_rates_rad_s: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised ``step`` over candidate heading rates: arrays (east, north, heading)."""
        de, dn, heading = arc(pose.heading_rad, self.clamp(np.asarray(turn_rates_rad_s, float)), self.speed_m_s, dt_s)
        return pose.east_m + de, pose.north_m + dn, heading

    def rollout(self, pose: Pose, turn_rates_rad_s: ArrayLike, dt_s: float) -> list[Pose]:
        """Poses after each of a sequence of heading rates (excluding the start pose)."""
        poses = []
        for u in np.asarray(turn_rates_rad_s, float):
            pose = self.step(pose, float(u), dt_s)
            poses.append(pose)
        return poses
