"""Kinematic airframes: a fixed-wing that cannot hover and a multicopter that can.

Frames and units follow ``sarplanner.core``: local ENU metres around home, ``up_m`` above home,
``heading_rad`` counter-clockwise from east. The autopilot hands the airframe one guidance
command per physics step (``Idle``, ``Velocity``, ``Goto``, ``Heading``, ``Land``); ``step``
returns the next state. Everything here is pure.

Fixed-wing: constant airspeed, heading rate bounded by ``max_lat_accel / V`` (the paper's
u_max; eqs. 14-18 via ``core.vehicle.arc``), climb/sink limits; ground velocity is the air
velocity plus the constant wind. A reached goto point becomes a clockwise loiter.
Multicopter: velocity tracked with an acceleration limit, speed, climb, descent and yaw-rate
limits. Wind is assumed to be rejected by the position controller (it does not move a copter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sarplanner.core.geodesy import wrap_pi
from sarplanner.core.vehicle import arc

G_M_S2 = 9.80665


@dataclass(frozen=True, slots=True, kw_only=True)
class AirframeState:
    east_m: float = 0.0
    north_m: float = 0.0
    up_m: float = 0.0
    ve_m_s: float = 0.0
    vn_m_s: float = 0.0
    vu_m_s: float = 0.0
    heading_rad: float = math.pi / 2  # facing north
    turn_rate_rad_s: float = 0.0
    airspeed_m_s: float = 0.0
    on_ground: bool = True


# -- guidance commands -------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, kw_only=True)
class Idle:
    """Stay on the ground (motors idle or disarmed)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Velocity:
    """Track a ground velocity (ENU). ``body``: (ve, vn) are (forward, left) in the body frame.

    ``up_m`` (if set) holds that altitude instead of using ``vu``. ``heading_rad`` or
    ``turn_rate_rad_s`` steer the nose (copter); a fixed-wing flies along the velocity.
    """

    ve_m_s: float = 0.0
    vn_m_s: float = 0.0
    vu_m_s: float = 0.0
    up_m: float | None = None
    body: bool = False
    heading_rad: float | None = None
    turn_rate_rad_s: float | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Goto:
    """Fly to a point and stay there (copter hovers, fixed-wing loiters at ``loiter_radius_m``)."""

    east_m: float
    north_m: float
    up_m: float
    speed_m_s: float | None = None
    heading_rad: float | None = None
    loiter_radius_m: float | None = None
    clockwise: bool = True
    pursue: bool = False      # fixed-wing: steer at the point, never loiter (PX4 offboard position)


@dataclass(frozen=True, slots=True, kw_only=True)
class Heading:
    """Fixed-wing: turn to a heading with a lateral-acceleration limit, hold altitude ``up_m``."""

    heading_rad: float
    up_m: float
    lat_accel_m_s2: float | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Land:
    """Descend to the ground at (east, north) (copter vertical; fixed-wing spirals down)."""

    east_m: float
    north_m: float


Guidance = Idle | Velocity | Goto | Heading | Land


# -- airframes -----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, kw_only=True)
class FixedWingAirframe:
    airspeed_m_s: float = 25.0
    min_airspeed_m_s: float = 15.0
    max_airspeed_m_s: float = 60.0
    max_lat_accel_m_s2: float = G_M_S2  # 45 deg bank
    climb_rate_m_s: float = 5.0
    sink_rate_m_s: float = 4.0
    loiter_radius_m: float = 80.0
    course_gain_per_s: float = 1.5      # turn rate per rad of course error on a Heading command
    turn_lag_s: float = 0.0             # first-order lag of the turn rate (roll dynamics)
    wind_e_m_s: float = 0.0
    wind_n_m_s: float = 0.0
    can_hover = False

    def max_turn_rate(self, airspeed_m_s: float) -> float:
        return self.max_lat_accel_m_s2 / max(airspeed_m_s, 1.0)

    def step(self, s: AirframeState, cmd: Guidance, dt_s: float, speed_m_s: float | None = None
             ) -> AirframeState:
        if isinstance(cmd, Idle) or (s.on_ground and isinstance(cmd, Land)):
            return replace(s, ve_m_s=0.0, vn_m_s=0.0, vu_m_s=0.0, turn_rate_rad_s=0.0,
                           airspeed_m_s=0.0, on_ground=True)
        v = min(max(speed_m_s or self.airspeed_m_s, self.min_airspeed_m_s), self.max_airspeed_m_s)
        u_max = self.max_turn_rate(v)
        target_heading, up_target, vu_cmd, u_direct = s.heading_rad, s.up_m, None, None
        gain = 1.5
        if isinstance(cmd, Velocity):
            if cmd.body:
                if cmd.turn_rate_rad_s is not None:
                    u_direct = cmd.turn_rate_rad_s
                else:
                    target_heading = s.heading_rad + math.atan2(cmd.vn_m_s, max(cmd.ve_m_s, 0.0) + 1e-9)
            elif cmd.turn_rate_rad_s is not None and math.hypot(cmd.ve_m_s, cmd.vn_m_s) <= 0.1:
                u_direct = cmd.turn_rate_rad_s
            elif math.hypot(cmd.ve_m_s, cmd.vn_m_s) > 0.1:
                target_heading = math.atan2(cmd.vn_m_s, cmd.ve_m_s)
            if cmd.up_m is not None:
                up_target = cmd.up_m
            else:
                vu_cmd = cmd.vu_m_s
        elif isinstance(cmd, Heading):
            target_heading, up_target = cmd.heading_rad, cmd.up_m
            gain = self.course_gain_per_s
            if cmd.lat_accel_m_s2 is not None:
                u_max = min(u_max, max(cmd.lat_accel_m_s2, 0.05) / v)
        elif isinstance(cmd, Goto) and cmd.pursue:
            de, dn = cmd.east_m - s.east_m, cmd.north_m - s.north_m
            if math.hypot(de, dn) > 1.0:
                target_heading = math.atan2(dn, de)
            up_target = cmd.up_m
        elif isinstance(cmd, Goto):
            target_heading = _loiter_heading(s, cmd.east_m, cmd.north_m,
                                             cmd.loiter_radius_m or self.loiter_radius_m, cmd.clockwise)
            up_target = cmd.up_m
        elif isinstance(cmd, Land):
            target_heading = _loiter_heading(s, cmd.east_m, cmd.north_m, self.loiter_radius_m, True)
            vu_cmd = -min(self.sink_rate_m_s, 2.0)
        if u_direct is None:
            u_direct = gain * wrap_pi(target_heading - s.heading_rad)
        u = max(-u_max, min(u_max, u_direct))
        if self.turn_lag_s > 0 and not s.on_ground:
            u = s.turn_rate_rad_s + (u - s.turn_rate_rad_s) * min(1.0, dt_s / self.turn_lag_s)
        if vu_cmd is None:
            vu_cmd = 0.5 * (up_target - s.up_m)
        vu = max(-self.sink_rate_m_s, min(self.climb_rate_m_s, vu_cmd))
        de, dn, heading = arc(float(s.heading_rad), float(max(-u_max, min(u_max, u))), v, dt_s)
        de += self.wind_e_m_s * dt_s
        dn += self.wind_n_m_s * dt_s
        up = s.up_m + vu * dt_s
        on_ground = up <= 0.0 and vu <= 0.0 and not s.on_ground and isinstance(cmd, Land)
        if up < 0.0:
            up, vu = 0.0, 0.0
        return AirframeState(east_m=s.east_m + de, north_m=s.north_m + dn, up_m=up,
                             ve_m_s=de / dt_s, vn_m_s=dn / dt_s, vu_m_s=vu,
                             heading_rad=wrap_pi(heading), turn_rate_rad_s=u,
                             airspeed_m_s=v, on_ground=on_ground)


@dataclass(frozen=True, slots=True, kw_only=True)
class MulticopterAirframe:
    max_speed_m_s: float = 12.0
    max_accel_m_s2: float = 4.0
    climb_rate_m_s: float = 3.0
    descent_rate_m_s: float = 1.5
    max_yaw_rate_rad_s: float = math.radians(90.0)
    cruise_speed_m_s: float = 8.0
    wind_e_m_s: float = 0.0  # rejected by the position controller; kept for the shared interface
    wind_n_m_s: float = 0.0
    can_hover = True

    def step(self, s: AirframeState, cmd: Guidance, dt_s: float, speed_m_s: float | None = None
             ) -> AirframeState:
        if isinstance(cmd, Idle) or (s.on_ground and isinstance(cmd, Land)):
            return replace(s, ve_m_s=0.0, vn_m_s=0.0, vu_m_s=0.0, turn_rate_rad_s=0.0, on_ground=True)
        ve, vn, vu = 0.0, 0.0, 0.0
        yaw_target, yaw_rate = None, None
        if isinstance(cmd, Velocity):
            ve, vn = cmd.ve_m_s, cmd.vn_m_s
            if cmd.body:
                c, sn = math.cos(s.heading_rad), math.sin(s.heading_rad)
                ve, vn = c * cmd.ve_m_s - sn * cmd.vn_m_s, sn * cmd.ve_m_s + c * cmd.vn_m_s
            vu = cmd.vu_m_s if cmd.up_m is None else 1.0 * (cmd.up_m - s.up_m)
            yaw_target, yaw_rate = cmd.heading_rad, cmd.turn_rate_rad_s
        elif isinstance(cmd, Goto):
            cruise = speed_m_s or cmd.speed_m_s or self.cruise_speed_m_s
            de, dn = cmd.east_m - s.east_m, cmd.north_m - s.north_m
            d = math.hypot(de, dn)
            sp = min(cruise, math.sqrt(2.0 * 0.5 * self.max_accel_m_s2 * d), 1.0 * d)
            if d > 1e-6:
                ve, vn = sp * de / d, sp * dn / d
            vu = 1.0 * (cmd.up_m - s.up_m)
            yaw_target = cmd.heading_rad
        elif isinstance(cmd, Land):
            de, dn = cmd.east_m - s.east_m, cmd.north_m - s.north_m
            ve, vn = 0.5 * de, 0.5 * dn
            vu = -self.descent_rate_m_s if s.up_m > 3.0 else -0.7
        elif isinstance(cmd, Heading):
            yaw_target = cmd.heading_rad
            vu = 1.0 * (cmd.up_m - s.up_m)
        # limits: speed, climb, acceleration
        sp = math.hypot(ve, vn)
        if sp > self.max_speed_m_s:
            ve, vn = ve * self.max_speed_m_s / sp, vn * self.max_speed_m_s / sp
        vu = max(-self.descent_rate_m_s, min(self.climb_rate_m_s, vu))
        dve, dvn, dvu = ve - s.ve_m_s, vn - s.vn_m_s, vu - s.vu_m_s
        dv = math.sqrt(dve * dve + dvn * dvn + dvu * dvu)
        lim = self.max_accel_m_s2 * dt_s
        if dv > lim:
            dve, dvn, dvu = dve * lim / dv, dvn * lim / dv, dvu * lim / dv
        ve, vn, vu = s.ve_m_s + dve, s.vn_m_s + dvn, s.vu_m_s + dvu
        # yaw
        r_max = self.max_yaw_rate_rad_s
        if yaw_rate is not None:
            r = max(-r_max, min(r_max, yaw_rate))
        elif yaw_target is not None:
            r = max(-r_max, min(r_max, 2.0 * wrap_pi(yaw_target - s.heading_rad)))
        else:
            r = 0.0
        up = s.up_m + vu * dt_s
        on_ground = False
        if up <= 0.0:
            up = 0.0
            if vu <= 0.0:
                vu = 0.0
                on_ground = isinstance(cmd, Land) or s.on_ground
        if on_ground:
            ve = vn = 0.0
        return AirframeState(east_m=s.east_m + ve * dt_s, north_m=s.north_m + vn * dt_s, up_m=up,
                             ve_m_s=ve, vn_m_s=vn, vu_m_s=vu,
                             heading_rad=wrap_pi(s.heading_rad + r * dt_s), turn_rate_rad_s=r,
                             airspeed_m_s=math.hypot(ve, vn), on_ground=on_ground)


Airframe = FixedWingAirframe | MulticopterAirframe


def _loiter_heading(s: AirframeState, ce: float, cn: float, radius_m: float, clockwise: bool) -> float:
    """Heading that flies to a circle of ``radius_m`` around (ce, cn) and then around it."""
    de, dn = s.east_m - ce, s.north_m - cn
    d = math.hypot(de, dn)
    phi = math.atan2(dn, de)  # direction from the centre to the vehicle
    if d > 3.0 * radius_m:
        return phi + math.pi
    sign = -1.0 if clockwise else 1.0
    corr = max(-math.pi / 2, min(math.pi / 2, 2.0 * (d - radius_m) / radius_m))
    return phi + sign * (math.pi / 2 + corr)
