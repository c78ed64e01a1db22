"""Heading rate -> guided setpoint, per autopilot family. Pure: plain values in, plain values out.

The planner decides a heading rate ``u`` (rad/s, counter-clockwise positive, the paper's eq. 16)
once per step. Between decisions the link streams setpoints along the *commanded course*
``theta_c(t) = theta_meas(t0) + u (t - t0)``, integrated over the vehicle's own clock and
re-anchored on the measured course at every decision (``CourseIntegrator``).

Angles: sarplanner.core uses theta counter-clockwise from east (ENU); MAVLink uses yaw/course
clockwise from north and a clockwise-positive yaw rate. The conversion happens in exactly one
place, ``to_mavlink_course``; everything else here works in ENU.

Per family (reference/mavlink.md section 8):

====================  =======================================================================
PX4 multicopter        SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED (1), mask 2503:
                       velocity V along theta_c, vertical velocity holding the search altitude,
                       yaw = theta_c (nose along the track)
ArduCopter GUIDED      SET_POSITION_TARGET_LOCAL_NED, frame 1, mask 1479: the same velocity,
                       yaw_rate = u (clockwise positive on the wire)
PX4 fixed wing         SET_POSITION_TARGET_GLOBAL_INT, frame GLOBAL_RELATIVE_ALT_INT (6),
                       mask 3576: a carrot on the commanded arc ``lookahead_s`` ahead, whose
                       bearing is theta_c (``carrot_offset``), at the search altitude (PX4 FW
                       offboard takes positions only)
ArduPlane GUIDED       COMMAND_LONG MAV_CMD_GUIDED_CHANGE_HEADING (43002): p1 = 0 (course over
                       ground), p2 = wrap360(course theta_c + u * lead), p3 = lateral-accel
                       limit max(V |u|, 1.0) m/s^2 (a saturated bank turns at a/V = |u|);
                       speed and altitude once with 43000 / 43001. Alternative: DO_REPOSITION
                       (192) to the carrot on the arc (``ardupilot_plane_reposition``).
====================  =======================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sarplanner.core.geodesy import LocalFrame, enu_rad_to_compass_deg, wrap_pi
from sarplanner.core.vehicle import arc
from sarplanner.core.vehicle import measured_heading_rad as measured_heading_rad  # the links' measured course

# type_mask bits are "ignore" flags: 1 x, 2 y, 4 z, 8 vx, 16 vy, 32 vz, 64/128/256 accel, 512 force,
# 1024 yaw, 2048 yaw_rate
MASK_VELOCITY_YAW = 2503          # 0x09C7: vx, vy, vz, yaw
MASK_VELOCITY_YAW_RATE = 1479     # 0x05C7: vx, vy, vz, yaw_rate
MASK_POSITION = 3576              # 0x0DF8: x, y, z
FRAME_LOCAL_NED = 1
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_RELATIVE_ALT_INT = 6

MAV_CMD_DO_REPOSITION = 192
MAV_CMD_GUIDED_CHANGE_SPEED = 43000
MAV_CMD_GUIDED_CHANGE_ALTITUDE = 43001
MAV_CMD_GUIDED_CHANGE_HEADING = 43002
HEADING_TYPE_COURSE_OVER_GROUND = 0

MIN_LAT_ACCEL_M_S2 = 1.0          # ArduPlane heading command: accel limit floor (u ~ 0)
MAX_HEADING_LEAD_RAD = math.radians(60.0)
MAX_CARROT_ARC_RAD = math.pi / 2  # carrot never more than 90 deg round the arc
CLIMB_GAIN_1_S = 0.5              # copters: vertical speed = gain * altitude error
MAX_CLIMB_M_S = 2.0


# -- values ----------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, kw_only=True)
class LocalNedTarget:
    """Fields of SET_POSITION_TARGET_LOCAL_NED (NED metres and m/s, yaw rad clockwise from north)."""

    coordinate_frame: int
    type_mask: int
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class GlobalIntTarget:
    """Fields of SET_POSITION_TARGET_GLOBAL_INT (lat/lon degE7, alt m in the frame's reference)."""

    coordinate_frame: int
    type_mask: int
    lat_int: int = 0
    lon_int: int = 0
    alt: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class GuidedCommand:
    """A MAV_CMD sent as COMMAND_LONG (``frame is None``: params p1..p7) or COMMAND_INT
    (``frame`` set: p1..p4, then x, y as degE7 integers and z)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None


Setpoint = LocalNedTarget | GlobalIntTarget | GuidedCommand


@dataclass(frozen=True, slots=True, kw_only=True)
class Position:
    """Where the vehicle is now: the start of the carrot's arc and the base of altitude hold."""

    lat_deg: float
    lon_deg: float
    rel_alt_m: float


# -- the one angle conversion ----------------------------------------------------------------------
def to_mavlink_course(heading_rad: float, turn_rate_rad_s: float = 0.0) -> tuple[float, float]:
    """ENU heading (CCW from east) and CCW rate -> (course deg clockwise from north in [0, 360),
    yaw rate rad/s clockwise positive). The only place the sign and origin change."""
    return enu_rad_to_compass_deg(heading_rad), -turn_rate_rad_s


# -- the course integrator -------------------------------------------------------------------------
class CourseIntegrator:
    """theta_c(t) = theta_anchor + u (t - t_anchor), on the vehicle clock.

    ``decide`` re-anchors at each planner decision on the measured course, so a vehicle that
    cannot follow (saturated, or just out of a loiter) never winds up a growing course error.
    The anchor keeps the vehicle's current lag behind the command, up to ``max_lag_rad``: a
    guidance loop with time constant tau trails a turning command by u * tau, and dropping that
    at every decision would lose it once per step (measured with decisions at 1 Hz: 0.85 of u for
    copters, 0.42 for the PX4 fixed-wing carrot). The lag is kept only while the new decision turns
    the same way: a lag left from turning the other way would steer against the new turn. With a
    20 deg cap the PX4 fixed wing (guidance gain about 1.5/s) could not turn faster than about
    0.5 rad/s and a figure-7 search over MAVLink reached 0.90-0.94 of the offline P; with 45 deg
    and the sign rule, 0.97-1.0 (bench/mavlink_vs_offline.py). ``max_lag_rad = 0`` anchors exactly
    on the measured course. Not thread-safe by itself: the link guards it with its lock.
    """

    def __init__(self, heading_rad: float = 0.0, time_s: float = 0.0, max_lag_rad: float = math.radians(45.0)
                 ) -> None:
        self.anchor_heading_rad = heading_rad
        self.anchor_time_s = time_s
        self.turn_rate_rad_s = 0.0
        self.max_lag_rad = max_lag_rad
        self._started = False

    def decide(self, turn_rate_rad_s: float, measured_heading_rad: float, time_s: float) -> None:
        if not math.isfinite(turn_rate_rad_s):
            raise ValueError(f"turn rate must be finite, got {turn_rate_rad_s}")
        lag = wrap_pi(self.heading_at(time_s) - measured_heading_rad) if self._started else 0.0
        if lag * turn_rate_rad_s <= 0.0:
            lag = 0.0  # a lag from turning the other way (or none to turn) would steer the wrong way
        lag = max(-self.max_lag_rad, min(self.max_lag_rad, lag))
        self.turn_rate_rad_s = float(turn_rate_rad_s)
        self.anchor_heading_rad = wrap_pi(measured_heading_rad + lag)
        self.anchor_time_s = float(time_s)
        self._started = True

    def reset(self, measured_heading_rad: float, time_s: float, turn_rate_rad_s: float = 0.0) -> None:
        """Anchor exactly on the measured course (start of guided flight, after a mode change)."""
        self._started = False
        self.decide(turn_rate_rad_s, measured_heading_rad, time_s)

    def heading_at(self, time_s: float) -> float:
        dt = max(0.0, time_s - self.anchor_time_s)
        return wrap_pi(self.anchor_heading_rad + self.turn_rate_rad_s * dt)


# -- geometry --------------------------------------------------------------------------------------
def arc_offset(heading_rad: float, turn_rate_rad_s: float, speed_m_s: float, duration_s: float
               ) -> tuple[float, float]:
    """(east_m, north_m) travelled in ``duration_s`` at constant speed and heading rate from
    heading theta: one step of eqs. 14-18 (core.vehicle.arc)."""
    east, north, _ = arc(heading_rad, turn_rate_rad_s, speed_m_s, duration_s)
    return float(east), float(north)


def climb_rate_up_m_s(alt_m: float, rel_alt_m: float) -> float:
    """Vertical speed (up positive) that brings a copter back to its search altitude."""
    return max(-MAX_CLIMB_M_S, min(MAX_CLIMB_M_S, CLIMB_GAIN_1_S * (alt_m - rel_alt_m)))


def carrot_offset(heading_rad: float, turn_rate_rad_s: float, speed_m_s: float, lookahead_s: float
                  ) -> tuple[float, float]:
    """(east_m, north_m) of the carrot: the point ``lookahead_s`` along an arc of rate u (at most
    90 deg round it), on the arc whose chord from the vehicle points along the commanded course.

    Autopilot position guidance points the course at the carrot. A carrot on the arc that starts
    tangent to theta_c has bearing theta_c + u T / 2, so the vehicle would lead its command by
    u T / 2 and every re-anchoring on the measured course would add that lead again (measured
    here: 2.6x the commanded turn). Starting the arc at theta_c - u T / 2 puts the chord, and so
    the course the guidance flies, on theta_c, which turns at exactly u.
    """
    t = lookahead_s
    if abs(turn_rate_rad_s) * t > MAX_CARROT_ARC_RAD:
        t = MAX_CARROT_ARC_RAD / abs(turn_rate_rad_s)
    return arc_offset(heading_rad - turn_rate_rad_s * t / 2, turn_rate_rad_s, speed_m_s, t)


def _carrot(heading_rad: float, turn_rate_rad_s: float, speed_m_s: float, pos: Position,
            lookahead_s: float) -> tuple[int, int]:
    east, north = carrot_offset(heading_rad, turn_rate_rad_s, speed_m_s, lookahead_s)
    lat, lon, _ = LocalFrame(lat_deg=pos.lat_deg, lon_deg=pos.lon_deg).to_geodetic(east, north, 0.0)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


# -- one function per family -----------------------------------------------------------------------
def px4_copter_setpoint(heading_rad: float, speed_m_s: float, alt_m: float, pos: Position) -> LocalNedTarget:
    course_deg, _ = to_mavlink_course(heading_rad)
    yaw = math.radians(course_deg)
    return LocalNedTarget(coordinate_frame=FRAME_LOCAL_NED, type_mask=MASK_VELOCITY_YAW,
                          vx=speed_m_s * math.cos(yaw), vy=speed_m_s * math.sin(yaw),
                          vz=-climb_rate_up_m_s(alt_m, pos.rel_alt_m), yaw=yaw)


def ardupilot_copter_setpoint(heading_rad: float, turn_rate_rad_s: float, speed_m_s: float, alt_m: float,
                              pos: Position) -> LocalNedTarget:
    course_deg, yaw_rate = to_mavlink_course(heading_rad, turn_rate_rad_s)
    yaw = math.radians(course_deg)
    return LocalNedTarget(coordinate_frame=FRAME_LOCAL_NED, type_mask=MASK_VELOCITY_YAW_RATE,
                          vx=speed_m_s * math.cos(yaw), vy=speed_m_s * math.sin(yaw),
                          vz=-climb_rate_up_m_s(alt_m, pos.rel_alt_m), yaw_rate=yaw_rate)


def px4_plane_setpoint(heading_rad: float, turn_rate_rad_s: float, speed_m_s: float, alt_m: float,
                       pos: Position, lookahead_s: float = 8.0) -> GlobalIntTarget:
    lat_int, lon_int = _carrot(heading_rad, turn_rate_rad_s, speed_m_s, pos, lookahead_s)
    return GlobalIntTarget(coordinate_frame=FRAME_GLOBAL_RELATIVE_ALT_INT, type_mask=MASK_POSITION,
                           lat_int=lat_int, lon_int=lon_int, alt=float(alt_m))


def ardupilot_plane_heading(heading_rad: float, turn_rate_rad_s: float, speed_m_s: float,
                            lead_s: float = 3.0) -> GuidedCommand:
    """MAV_CMD_GUIDED_CHANGE_HEADING towards the course ``lead_s`` ahead (lead <= 60 deg), with
    the lateral-acceleration limit that makes a saturated turn run at |u|."""
    lead = max(-MAX_HEADING_LEAD_RAD, min(MAX_HEADING_LEAD_RAD, turn_rate_rad_s * lead_s))
    course_deg, _ = to_mavlink_course(heading_rad + lead)
    accel = max(speed_m_s * abs(turn_rate_rad_s), MIN_LAT_ACCEL_M_S2)
    return GuidedCommand(command=MAV_CMD_GUIDED_CHANGE_HEADING,
                         params=(float(HEADING_TYPE_COURSE_OVER_GROUND), course_deg, accel, 0.0, 0.0, 0.0, 0.0))


def ardupilot_plane_reposition(heading_rad: float, turn_rate_rad_s: float, speed_m_s: float, alt_m: float,
                               pos: Position, lookahead_s: float = 8.0) -> GuidedCommand:
    """MAV_CMD_DO_REPOSITION (COMMAND_INT, frame 6) to the carrot on the arc, p2 = 1: switch to
    GUIDED. The alternative to the heading command."""
    lat_int, lon_int = _carrot(heading_rad, turn_rate_rad_s, speed_m_s, pos, lookahead_s)
    return GuidedCommand(command=MAV_CMD_DO_REPOSITION, frame=FRAME_GLOBAL_RELATIVE_ALT_INT,
                         params=(-1.0, 1.0, 0.0, 0.0, float(lat_int), float(lon_int), float(alt_m)))


def ardupilot_plane_speed(speed_m_s: float) -> GuidedCommand:
    """MAV_CMD_GUIDED_CHANGE_SPEED: p1 = 0 airspeed, p2 = V, p3 = 0 (change at once)."""
    return GuidedCommand(command=MAV_CMD_GUIDED_CHANGE_SPEED, params=(0.0, float(speed_m_s), 0.0, 0.0, 0.0, 0.0, 0.0))


def ardupilot_plane_altitude(alt_m: float) -> GuidedCommand:
    """MAV_CMD_GUIDED_CHANGE_ALTITUDE as COMMAND_INT, frame 3 (GLOBAL_RELATIVE_ALT: above home), z = alt,
    p3 = 0 (max rate). Frame 3, not 6: the ArduPlane of ../shared/sitl (4.6-dev of 2024-05) takes only
    frames 0 and 3 (6 is DENIED); newer ones take all three."""
    return GuidedCommand(command=MAV_CMD_GUIDED_CHANGE_ALTITUDE, frame=FRAME_GLOBAL_RELATIVE_ALT,
                         params=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(alt_m)))


# -- dispatch --------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, kw_only=True)
class SetpointConfig:
    """How one vehicle is steered. ``plane_steering``: ArduPlane heading command or reposition."""

    autopilot: str                  # "px4" | "ardupilot"
    airframe: str                   # "plane" | "copter"
    speed_m_s: float
    alt_m: float                    # above home
    lookahead_s: float = 8.0        # carrot on the arc (fixed wing)
    heading_lead_s: float = 3.0     # ArduPlane heading command
    plane_steering: str = "heading"  # ArduPlane: "heading" (43002) | "reposition" (192)

    def __post_init__(self) -> None:
        if self.autopilot not in ("px4", "ardupilot") or self.airframe not in ("plane", "copter"):
            raise ValueError(f"unknown family {self.autopilot}/{self.airframe}")
        if self.plane_steering not in ("heading", "reposition"):
            raise ValueError(f"plane_steering must be 'heading' or 'reposition', got {self.plane_steering!r}")
        if not (self.speed_m_s > 0 and math.isfinite(self.speed_m_s)):
            raise ValueError(f"speed_m_s must be > 0, got {self.speed_m_s}")

    @property
    def stream_period_s(self) -> float:
        """Vehicle-clock period of the setpoint stream: 10 Hz for the copters' velocity setpoints, 5 Hz
        for the PX4 fixed wing's carrot (``lookahead_s`` ahead on the arc, it moves a few metres
        between two; PX4 wants more than 2 Hz), 2 Hz for ArduPlane's acknowledged commands
        (reference: 1-5 Hz). With a hundred planes, each setpoint is CPU the planner's process
        shares with its planning (``bench/perf_run.py``)."""
        family = (self.autopilot, self.airframe)
        return 0.5 if family == ("ardupilot", "plane") else 0.2 if family == ("px4", "plane") else 0.1


def guided_setpoint(cfg: SetpointConfig, heading_rad: float, turn_rate_rad_s: float, pos: Position) -> Setpoint:
    """The setpoint for commanded course ``heading_rad`` (ENU) and heading rate u at ``pos``."""
    family = (cfg.autopilot, cfg.airframe)
    if family == ("px4", "copter"):
        return px4_copter_setpoint(heading_rad, cfg.speed_m_s, cfg.alt_m, pos)
    if family == ("ardupilot", "copter"):
        return ardupilot_copter_setpoint(heading_rad, turn_rate_rad_s, cfg.speed_m_s, cfg.alt_m, pos)
    if family == ("px4", "plane"):
        return px4_plane_setpoint(heading_rad, turn_rate_rad_s, cfg.speed_m_s, cfg.alt_m, pos, cfg.lookahead_s)
    if cfg.plane_steering == "reposition":
        return ardupilot_plane_reposition(heading_rad, turn_rate_rad_s, cfg.speed_m_s, cfg.alt_m, pos,
                                          cfg.lookahead_s)
    return ardupilot_plane_heading(heading_rad, turn_rate_rad_s, cfg.speed_m_s, cfg.heading_lead_s)
