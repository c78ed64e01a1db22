"""Vehicle state -> MAVLink telemetry messages, and the per-message stream intervals.

Every timestamp comes from the vehicle clock (``Autopilot.sim_s``, which runs ``--speedup`` times
faster than the wall clock): ``time_boot_ms`` and ``time_usec`` are time since boot. Stream
intervals are on the vehicle clock too. ``MAV_CMD_SET_MESSAGE_INTERVAL`` changes them
(interval 0 = default, -1 = off) for the messages listed in ``DEFAULT_INTERVALS_S``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sarplanner.core.geodesy import LocalFrame, enu_rad_to_compass_deg, wrap_pi
from sitl.airframe import G_M_S2
from sitl.autopilot import Autopilot
from sitl.mav import mavlink as L
from sitl.personality import Behaviour

# Health bits that make MAVSDK's health_all_ok() true (reference section 6), plus GEOFENCE in
# "health" so that MAVProxy does not report a fence breach.
SENSORS = (L.MAV_SYS_STATUS_SENSOR_3D_GYRO | L.MAV_SYS_STATUS_SENSOR_3D_ACCEL | L.MAV_SYS_STATUS_SENSOR_3D_MAG
           | L.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | L.MAV_SYS_STATUS_SENSOR_GPS)
PREARM = L.MAV_SYS_STATUS_PREARM_CHECK
GEOFENCE = L.MAV_SYS_STATUS_GEOFENCE

CAPABILITIES = (L.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | L.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | L.MAV_PROTOCOL_CAPABILITY_MISSION_INT | L.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | L.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | L.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | L.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

DEFAULT_INTERVALS_S: dict[int, float] = {
    L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    L.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    L.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    L.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    L.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    L.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    L.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    L.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    L.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    L.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
}
# ArduPlane's SRn_* defaults stream about 1 Hz; ArduCopter's are 0 (see Personality.streams_off_at_boot).
ARDUPILOT_INTERVAL_S = 1.0

# REQUEST_DATA_STREAM stream ids (ArduPilot's SRn_* groups) -> the messages of each this fake sends
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    L.MAV_DATA_STREAM_EXTENDED_STATUS: (L.MAVLINK_MSG_ID_SYS_STATUS, L.MAVLINK_MSG_ID_GPS_RAW_INT),
    L.MAV_DATA_STREAM_POSITION: (L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, L.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    L.MAV_DATA_STREAM_EXTRA1: (L.MAVLINK_MSG_ID_ATTITUDE,),
    L.MAV_DATA_STREAM_EXTRA2: (L.MAVLINK_MSG_ID_VFR_HUD,),
    L.MAV_DATA_STREAM_EXTRA3: (L.MAVLINK_MSG_ID_BATTERY_STATUS, L.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                               L.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, L.MAVLINK_MSG_ID_HOME_POSITION),
}
EKF_BEFORE_GPS = (L.EKF_ATTITUDE | L.EKF_VELOCITY_HORIZ | L.EKF_VELOCITY_VERT | L.EKF_POS_VERT_ABS
                  | L.EKF_CONST_POS_MODE)
EKF_USING_GPS = (L.EKF_ATTITUDE | L.EKF_VELOCITY_HORIZ | L.EKF_VELOCITY_VERT | L.EKF_POS_HORIZ_REL
                 | L.EKF_POS_HORIZ_ABS | L.EKF_POS_VERT_ABS | L.EKF_PRED_POS_HORIZ_REL | L.EKF_PRED_POS_HORIZ_ABS)

CELLS, V_FULL, V_EMPTY = 4, 4.2, 3.3


@dataclass(slots=True)
class StreamScheduler:
    """Which streamed messages are due at vehicle time t (each at most once per call)."""

    defaults_s: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_INTERVALS_S))
    intervals_s: dict[int, float] = field(default_factory=dict)
    _next_s: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.intervals_s = {**self.defaults_s, **self.intervals_s}

    @classmethod
    def for_personality(cls, p) -> StreamScheduler:
        if p.is_px4:
            return cls()
        iv = math.inf if p.streams_off_at_boot else ARDUPILOT_INTERVAL_S
        return cls(defaults_s=dict.fromkeys(DEFAULT_INTERVALS_S, iv))

    def request_data_stream(self, stream_id: int, rate_hz: float, start: bool) -> None:
        """REQUEST_DATA_STREAM: set a whole group (MAV_DATA_STREAM_ALL: every group)."""
        groups = DATA_STREAMS.values() if stream_id == L.MAV_DATA_STREAM_ALL else [DATA_STREAMS.get(stream_id, ())]
        for group in groups:
            for msg_id in group:
                self.intervals_s[msg_id] = 1.0 / rate_hz if start and rate_hz > 0 else math.inf
                self._next_s.pop(msg_id, None)

    def set_interval_us(self, msg_id: int, interval_us: float) -> bool:
        if msg_id not in DEFAULT_INTERVALS_S:
            return False
        if interval_us == 0 or not math.isfinite(interval_us):
            self.intervals_s[msg_id] = self.defaults_s[msg_id]
        elif interval_us < 0:
            self.intervals_s[msg_id] = math.inf
        else:
            self.intervals_s[msg_id] = max(interval_us * 1e-6, 0.005)
        self._next_s.pop(msg_id, None)
        return True

    def interval_us(self, msg_id: int) -> int:
        iv = self.intervals_s.get(msg_id)
        if iv is None:
            return 0
        return -1 if math.isinf(iv) else int(iv * 1e6)

    def due(self, t_s: float) -> list[int]:
        out = []
        for msg_id, iv in self.intervals_s.items():
            if math.isinf(iv):
                continue
            nxt = self._next_s.get(msg_id, 0.0)
            if t_s >= nxt:
                out.append(msg_id)
                self._next_s[msg_id] = max(nxt + iv, t_s + 0.5 * iv)
        return out


@dataclass(slots=True)
class TelemetryBuilder:
    """Builds the messages a ground station expects from the autopilot's current state."""

    home: LocalFrame            # local origin; its alt_m is the home altitude AMSL
    sysid: int

    def heartbeat(self, ap: Autopilot):
        base = L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (L.MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)
        if ap.behaviour in (Behaviour.HOLD, Behaviour.GUIDED, Behaviour.RTL, Behaviour.MISSION,
                            Behaviour.TAKEOFF, Behaviour.LAND):
            base |= L.MAV_MODE_FLAG_GUIDED_ENABLED | L.MAV_MODE_FLAG_AUTO_ENABLED
        base |= L.MAV_MODE_FLAG_STABILIZE_ENABLED
        status = L.MAV_STATE_ACTIVE if ap.armed else L.MAV_STATE_STANDBY
        p = ap.personality
        return L.MAVLink_heartbeat_message(p.mav_type, p.mav_autopilot, base, ap.mode.custom_mode, status, 3)

    def build(self, msg_id: int, ap: Autopilot):
        fn = _BUILDERS.get(msg_id)
        return None if fn is None else fn(self, ap)

    # -- one method per message ------------------------------------------------------------------
    def _position(self, ap: Autopilot):
        s = ap.state
        lat, lon, _ = self.home.to_geodetic(s.east_m, s.north_m, s.up_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((self.home.alt_m + s.up_m) * 1000))

    def global_position_int(self, ap: Autopilot):
        s = ap.state
        lat, lon, alt = self._position(ap)
        hdg = int(round(enu_rad_to_compass_deg(s.heading_rad) * 100)) % 36000
        return L.MAVLink_global_position_int_message(
            _ms(ap), lat, lon, alt, int(round(s.up_m * 1000)),
            _cm(s.vn_m_s), _cm(s.ve_m_s), _cm(-s.vu_m_s), hdg)

    def local_position_ned(self, ap: Autopilot):
        s = ap.state
        return L.MAVLink_local_position_ned_message(_ms(ap), s.north_m, s.east_m, -s.up_m,
                                                    s.vn_m_s, s.ve_m_s, -s.vu_m_s)

    def attitude(self, ap: Autopilot):
        s = ap.state
        roll = math.atan2(-s.airspeed_m_s * s.turn_rate_rad_s, G_M_S2) if ap.personality.is_plane else 0.0
        pitch = math.atan2(s.vu_m_s, max(s.airspeed_m_s, 1.0)) if ap.personality.is_plane else 0.0
        return L.MAVLink_attitude_message(_ms(ap), roll, pitch, wrap_pi(math.pi / 2 - s.heading_rad),
                                          0.0, 0.0, -s.turn_rate_rad_s)

    def vfr_hud(self, ap: Autopilot):
        s = ap.state
        gs = math.hypot(s.ve_m_s, s.vn_m_s)
        hdg = int(enu_rad_to_compass_deg(s.heading_rad)) % 360
        throttle = 0 if not ap.armed or s.on_ground else 55
        alt = self.home.alt_m + s.up_m
        return L.MAVLink_vfr_hud_message(s.airspeed_m_s, gs, hdg, throttle, alt, s.vu_m_s)

    def sys_status(self, ap: Autopilot):
        health = SENSORS | GEOFENCE | (PREARM if ap.battery_remaining > 0.2 and ap.prearm_ok else 0)
        if not ap.gps_fix:
            health &= ~L.MAV_SYS_STATUS_SENSOR_GPS
        present = SENSORS | PREARM
        mv, ca, pct = _battery(ap)
        return L.MAVLink_sys_status_message(present, present, health, 250, mv, ca, pct, 0, 0, 0, 0, 0, 0)

    def gps_raw_int(self, ap: Autopilot):
        s = ap.state
        lat, lon, alt = self._position(ap)
        gs = math.hypot(s.ve_m_s, s.vn_m_s)
        cog = 65535
        if gs > 0.2:
            cog = int(round(math.degrees(math.atan2(s.ve_m_s, s.vn_m_s)) % 360 * 100)) % 36000
        fix = (3 if ap.personality.is_px4 else 6) if ap.gps_fix else 1   # ArduPilot's SITL GPS reports 6
        return L.MAVLink_gps_raw_int_message(_us(ap), fix, lat, lon, alt, 80, 120, int(gs * 100), cog,
                                             12 if ap.gps_fix else 0)

    def ekf_status_report(self, ap: Autopilot):
        flags = EKF_USING_GPS if ap.position_estimate else EKF_BEFORE_GPS
        return L.MAVLink_ekf_status_report_message(flags, 0.01, 0.01, 0.01, 0.01, 0.0)

    def home_position(self, ap: Autopilot):
        h = self.home
        return L.MAVLink_home_position_message(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)),
                                               int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0,
                                               [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, _us(ap))

    def extended_sys_state(self, ap: Autopilot):
        return L.MAVLink_extended_sys_state_message(L.MAV_VTOL_STATE_UNDEFINED, ap.landed_state)

    def battery_status(self, ap: Autopilot):
        """As the real ones send it: battery 0, no temperature, one voltage; PX4 names it an "all" LiPo with no
        energy count, ArduPilot SITL leaves function and type unknown and counts energy from 0 (measured:
        ArduCopter V4.6 SITL); the charge state follows the low-battery threshold (OK, LOW, CRITICAL)."""
        mv, ca, pct = _battery(ap)
        voltages = [mv] + [65535] * 9
        used_mah = int((1.0 - ap.battery_remaining) * 5000)
        low = ap.low_battery_threshold()
        charge = (L.MAV_BATTERY_CHARGE_STATE_OK if ap.battery_remaining > low else
                  L.MAV_BATTERY_CHARGE_STATE_LOW if ap.battery_remaining > low / 2 else
                  L.MAV_BATTERY_CHARGE_STATE_CRITICAL)
        if ap.personality.is_px4:
            function, kind, energy = L.MAV_BATTERY_FUNCTION_ALL, L.MAV_BATTERY_TYPE_LIPO, -1
        else:
            function, kind, energy = L.MAV_BATTERY_FUNCTION_UNKNOWN, L.MAV_BATTERY_TYPE_UNKNOWN, 0
        return L.MAVLink_battery_status_message(0, function, kind, 32767, voltages, ca, used_mah, energy, pct,
                                                charge_state=charge)

    def autopilot_version(self, ap: Autopilot):
        v = ap.personality.flight_sw_version
        return L.MAVLink_autopilot_version_message(CAPABILITIES, v, v, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                   0, 0, self.sysid)

    def statustext(self, severity: int, text: str):
        return L.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50])


_BUILDERS = {
    L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: TelemetryBuilder.global_position_int,
    L.MAVLINK_MSG_ID_LOCAL_POSITION_NED: TelemetryBuilder.local_position_ned,
    L.MAVLINK_MSG_ID_ATTITUDE: TelemetryBuilder.attitude,
    L.MAVLINK_MSG_ID_VFR_HUD: TelemetryBuilder.vfr_hud,
    L.MAVLINK_MSG_ID_SYS_STATUS: TelemetryBuilder.sys_status,
    L.MAVLINK_MSG_ID_GPS_RAW_INT: TelemetryBuilder.gps_raw_int,
    L.MAVLINK_MSG_ID_HOME_POSITION: TelemetryBuilder.home_position,
    L.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: TelemetryBuilder.extended_sys_state,
    L.MAVLINK_MSG_ID_BATTERY_STATUS: TelemetryBuilder.battery_status,
    L.MAVLINK_MSG_ID_EKF_STATUS_REPORT: TelemetryBuilder.ekf_status_report,
    L.MAVLINK_MSG_ID_AUTOPILOT_VERSION: TelemetryBuilder.autopilot_version,
    L.MAVLINK_MSG_ID_HEARTBEAT: TelemetryBuilder.heartbeat,
}


def _battery(ap: Autopilot) -> tuple[int, int, int]:
    volts = CELLS * (V_EMPTY + (V_FULL - V_EMPTY) * ap.battery_remaining)
    idle_ca = 50 if ap.personality.is_px4 else 0   # ArduPilot SITL: no current while disarmed
    current_ca = (1800 if ap.personality.is_plane else 2500) if ap.armed and not ap.state.on_ground else idle_ca
    return int(volts * 1000), current_ca, int(round(100 * ap.battery_remaining))


def _ms(ap: Autopilot) -> int:
    return int(ap.sim_s * 1000) & 0xFFFFFFFF


def _us(ap: Autopilot) -> int:
    return int(ap.sim_s * 1e6)


def _cm(v: float) -> int:
    return max(-32768, min(32767, int(round(v * 100))))
