"""SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> airframe guidance, with MAVLink type_mask rules.

type_mask bits (set = ignore): 1 x, 2 y, 4 z, 8 vx, 16 vy, 32 vz, 64..256 accel, 512 force,
1024 yaw, 2048 yaw_rate. Frames: LOCAL_NED 1, LOCAL_OFFSET_NED 7, BODY_NED 8, BODY_OFFSET_NED 9;
GLOBAL 0/5 (AMSL), GLOBAL_RELATIVE_ALT 3/6, GLOBAL_TERRAIN_ALT 10/11 (terrain taken as flat home
level). MAVLink angles are NED (yaw clockwise from north); the airframe uses ENU
(``heading_rad`` counter-clockwise from east), hence heading = pi/2 - yaw and rate = -yaw_rate.

A position (x and y used) gives ``Goto``; otherwise a velocity gives ``Velocity`` (z, if used,
holds that altitude); z alone gives an altitude-only target (what ArduPlane honours); anything
else (acceleration-only, all ignored) is ``None`` and changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sarplanner.core.geodesy import LocalFrame
from sitl.airframe import AirframeState, Goto, Guidance, Velocity

FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 1, 7, 8, 9
GLOBAL_AMSL_FRAMES = (0, 5)
GLOBAL_RELATIVE_FRAMES = (3, 6, 10, 11)
LOCAL_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)


@dataclass(frozen=True, slots=True, kw_only=True)
class DecodedSetpoint:
    guidance: Guidance | None
    is_velocity: bool = False
    up_only_m: float | None = None    # z was the only thing used


def _mask(type_mask: int):
    m = int(type_mask)
    return ((m & 3) == 0, not m & 4, (m & 56) != 56, not m & 1024, not m & 2048)


def _combine(use, east_m, north_m, up_m, ve, vn, vu, body, yaw, yaw_rate) -> DecodedSetpoint:
    use_xy, use_z, use_vel, use_yaw, use_rate = use
    heading = (math.pi / 2 - yaw) if use_yaw and math.isfinite(yaw) else None
    rate = -yaw_rate if use_rate and math.isfinite(yaw_rate) and heading is None else None
    if use_xy and math.isfinite(east_m) and math.isfinite(north_m):
        return DecodedSetpoint(guidance=Goto(east_m=east_m, north_m=north_m, up_m=up_m, heading_rad=heading))
    if use_vel:
        vals = [v if math.isfinite(v) else 0.0 for v in (ve, vn, vu)]
        return DecodedSetpoint(is_velocity=True, guidance=Velocity(
            ve_m_s=vals[0], vn_m_s=vals[1], vu_m_s=vals[2], up_m=up_m if use_z else None, body=body,
            heading_rad=heading, turn_rate_rad_s=rate))
    if use_z and math.isfinite(up_m):
        return DecodedSetpoint(guidance=None, up_only_m=up_m)
    return DecodedSetpoint(guidance=None)


def decode_local_ned(msg, state: AirframeState) -> DecodedSetpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED (fields as in pymavlink); None for an unsupported frame."""
    frame = int(msg.coordinate_frame)
    if frame not in LOCAL_FRAMES:
        return None
    use = _mask(msg.type_mask)
    x, y, z = float(msg.x), float(msg.y), float(msg.z)
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
    if frame == FRAME_LOCAL_NED:
        east, north, up = y, x, -z
    elif frame == FRAME_LOCAL_OFFSET_NED:
        east, north, up = state.east_m + y, state.north_m + x, state.up_m - z
    else:   # body offsets: x forward, y right, z down, rotated by the current heading
        c, s = math.cos(state.heading_rad), math.sin(state.heading_rad)
        fwd, left = x, -y
        east, north = state.east_m + c * fwd - s * left, state.north_m + s * fwd + c * left
        up = state.up_m - z
    up = up if use[1] and math.isfinite(up) else state.up_m
    if body:
        ve, vn = float(msg.vx), -float(msg.vy)      # forward, left
    else:
        ve, vn = float(msg.vy), float(msg.vx)
    return _combine(use, east, north, up, ve, vn, -float(msg.vz), body, float(msg.yaw), float(msg.yaw_rate))


def decode_global_int(msg, state: AirframeState, home: LocalFrame) -> DecodedSetpoint | None:
    """SET_POSITION_TARGET_GLOBAL_INT; ``home`` is the local frame (its alt_m is home AMSL)."""
    frame = int(msg.coordinate_frame)
    if frame not in GLOBAL_AMSL_FRAMES + GLOBAL_RELATIVE_FRAMES:
        return None
    use = _mask(msg.type_mask)
    up = float(msg.alt) - (home.alt_m if frame in GLOBAL_AMSL_FRAMES else 0.0)
    up = up if use[1] and math.isfinite(up) else state.up_m
    east, north = math.nan, math.nan
    if use[0]:
        east, north, _ = home.to_local(msg.lat_int / 1e7, msg.lon_int / 1e7, home.alt_m)
    return _combine(use, east, north, up, float(msg.vy), float(msg.vx), -float(msg.vz), False,
                    float(msg.yaw), float(msg.yaw_rate))
