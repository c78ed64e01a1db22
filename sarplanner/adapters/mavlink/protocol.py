"""The vehicle's side of one MAVLink link, without I/O: frames in -> state, state -> frames out.

``VehicleProtocol`` is driven by ``link.PymavlinkVehicle`` (which owns the socket and the threads)
and unit-tested with hand-made pymavlink messages. Every call takes the wall time it happens at;
the protocol never reads a clock, sleeps or touches a socket.

* ``receive(msg, wall_s)``: the one frame-in point. ``frame_filter`` (a callable returning False to
  refuse a frame) runs first, so a source filter (bound sysid/compid) or a MAVLink 2 signing check
  plugs in there; refused frames are counted in ``refused``.
* State: identity of the first autopilot heard, mode and armed flag, GLOBAL_POSITION_INT (its
  ``time_boot_ms`` feeds the ``VehicleClock``), SYS_STATUS, GPS_RAW_INT, EKF_STATUS_REPORT,
  EXTENDED_SYS_STATE, battery, STATUSTEXT (bounded), PARAM_VALUEs of the names asked for (bounded),
  COMMAND_ACK results of the commands in flight.
* Frames out are built here (heartbeat, COMMAND_LONG/INT, set mode, telemetry requests, parameter
  read/set, setpoints) and sent by the driver.
* ``takeoff_steps``: how each family takes off, as a list of steps the driver runs in order.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sarplanner.adapters.mavlink import setpoints as sp
from sarplanner.adapters.vehicle_clock import VehicleClock
from sarplanner.vehicle_port import Telemetry, VehicleIdentity
from sarplanner.wire.statustext import StatusTextChunks

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
COPTER_TYPES = {2, 3, 4, 13, 14, 15, 29}          # quad, coaxial, heli, hexa, octo, tri, dodeca
PLANE_TYPES = {1, 16, 19, 20, 21, 22, 23, 24, 25}  # fixed wing, flapping wing, VTOLs
MAV_COMP_ID_MISSIONPLANNER = 190

RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}
ACCEPTED, IN_PROGRESS, UNSUPPORTED = 0, 5, 3

MODE_FLAG_CUSTOM = 1
MODE_FLAG_ARMED = 128
GYRO, ACCEL, GPS, PREARM = 0x1, 0x2, 0x20, 0x10000000
EKF_POS_HORIZ_ABS = 16
GPS_FIX_3D = 3

PX4_MODES = {(1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (4, 1): "READY", (4, 2): "TAKEOFF",
             (4, 3): "HOLD", (4, 4): "MISSION", (4, 5): "RTL", (4, 6): "LAND", (4, 7): "RTGS",
             (4, 8): "FOLLOW_ME", (4, 9): "PRECLAND", (5, 0): "ACRO", (6, 0): "OFFBOARD",
             (7, 0): "STABILIZED"}
PX4_SET = {"OFFBOARD": (6, 0), "RTL": (4, 5), "HOLD": (4, 3)}
ARDUPILOT_SET = {("copter", "GUIDED"): 4, ("copter", "RTL"): 6, ("plane", "GUIDED"): 15,
                 ("plane", "RTL"): 11, ("plane", "TAKEOFF"): 13}
GUIDED_MODES = ("OFFBOARD", "GUIDED")

# what the planner needs, in vehicle Hz (SET_MESSAGE_INTERVAL), and the ArduPilot stream groups
# that carry them (REQUEST_DATA_STREAM, for versions or links that ignore the interval command)
TELEMETRY_HZ = {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0, mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
                mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
                mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0}   # the endurance watch fits its drain rate
ARDUPILOT_TELEMETRY_HZ = {mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0}
ARDUPILOT_STREAMS = {mavlink.MAV_DATA_STREAM_POSITION: 10, mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: 2,
                     mavlink.MAV_DATA_STREAM_EXTRA3: 2}

# PX4 streams these at up to 50 Hz on its offboard and GCS links; the planner reads none of them, and
# with a hundred vehicles every frame costs the planner's process (link_io.py): once heard, each is
# asked off (interval -1) on our link only (PX4 keeps its streams per MAVLink instance)
UNREAD_PX4_STREAMS = tuple(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in (
    "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "VFR_HUD", "ATTITUDE_TARGET",
    "POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT", "HIGHRES_IMU", "SCALED_IMU", "ALTITUDE",
    "ODOMETRY", "SERVO_OUTPUT_RAW", "NAV_CONTROLLER_OUTPUT", "ESTIMATOR_STATUS", "VIBRATION",
    "UTM_GLOBAL_POSITION", "WIND_COV"))

EKF_REPORT_GRACE_S = 5.0   # vehicle seconds
MAX_STATUS_TEXTS = 500
MAX_PARAMS = 256


def mode_name(autopilot: str, airframe: str, custom_mode: int) -> str:
    """The autopilot's name of a heartbeat's custom_mode (as MAVSDK/QGC show it for PX4, as
    pymavlink/MAVProxy print it for ArduPilot)."""
    if autopilot == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return PX4_MODES.get((main, sub if main == 4 else 0), f"PX4_{main}_{sub}")
    from pymavlink import mavutil  # the mode tables only; mavutil's transports are not used

    table = mavutil.mode_mapping_apm if airframe == "plane" else mavutil.mode_mapping_acm
    return table.get(custom_mode, f"MODE_{custom_mode}")


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


@dataclass(frozen=True, slots=True)
class Step:
    """One step of a take-off: ``kind`` "param" (name, value), "mode" (name), "arm", or "command"
    (command, params, label)."""

    kind: str
    name: str = ""
    value: float = 0.0
    command: int = 0
    params: tuple[float, ...] = ()
    optional: bool = False     # a vehicle that does not take it goes on without it


class VehicleProtocol:
    """One vehicle's protocol state (module docstring). Not thread-safe: the driver holds a lock."""

    def __init__(self, *, want_sysid: int | None = None, source_system: int = 246,
                 source_component: int = MAV_COMP_ID_MISSIONPLANNER,
                 frame_filter: Callable[[object], bool] | None = None) -> None:
        self.want_sysid = want_sysid
        self.source_system, self.source_component = source_system, source_component
        self.frame_filter = frame_filter
        self.identity: VehicleIdentity | None = None
        self.target_comp = 1
        self.custom_mode = 0
        self.armed = False
        self.hb_wall: float | None = None
        self.gpi = None
        self.gpi_wall: float | None = None             # when the latest GLOBAL_POSITION_INT came
        self.first_gpi_s: float | None = None
        self.landed_state: int | None = None
        self.sys_status = None
        self.gps_raw = None
        self.ekf_flags: int | None = None
        self.battery_pct: float | None = None
        self.battery_status_seen = False               # then SYS_STATUS's battery is not used
        self.battery_invalid = 0                       # battery_remaining outside -1..100: refused
        self.received_wall: float | None = None
        self.clock = VehicleClock()
        self.acks: dict[int, int | None] = {}          # command -> latest result, for commands in flight
        self.status: collections.deque[tuple[int, str]] = collections.deque(maxlen=MAX_STATUS_TEXTS)
        self.recent_status: collections.deque[tuple[int, str]] = collections.deque(maxlen=8)
        self._chunks = StatusTextChunks()
        self.params: dict[str, float] = {}
        self.params_wanted: set[str] = set()
        self.stray_acks: collections.Counter[str] = collections.Counter()
        self.refused = 0
        self.seen_ids: set[int] = set()                 # message ids heard from the vehicle
        self.frames_by_id: collections.Counter[int] = collections.Counter()   # of the first 512 ids
        self.asked_off: set[int] = set()                # UNREAD_PX4_STREAMS asked off
        self.payload_messages: list = []                # TUNNEL frames, decoded by the driver
        self._telemetry: Telemetry | None = None       # telemetry() since the last frame taken

    # -- frames in -------------------------------------------------------------------------------
    def receive(self, msg, wall_s: float) -> bool:
        """Take one decoded frame; False if it was refused or is not from our vehicle."""
        if self.frame_filter is not None and not self.frame_filter(msg):
            self.refused += 1
            return False
        self._telemetry = None  # the state may change: built again when next asked for
        t = msg.get_type()
        src = msg.get_srcSystem()
        if self.identity is None:
            if not self._identify(msg, t, src):
                return False
        if self.identity is None or src != self.identity.sysid:  # _identify set it or refused the frame
            return False
        self.received_wall = wall_s
        msg_id = msg.get_msgId()
        if len(self.seen_ids) < 512 or msg_id in self.seen_ids:
            self.seen_ids.add(msg_id)
            self.frames_by_id[msg_id] += 1
        handler = _HANDLERS.get(t)
        if handler is not None:
            handler(self, msg, wall_s)
        return True

    def _identify(self, msg, t: str, src: int) -> bool:
        if t != "HEARTBEAT" or msg.autopilot not in (MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA):
            return False
        if self.want_sysid is not None and src != self.want_sysid:
            return False
        if msg.type not in PLANE_TYPES | COPTER_TYPES:
            return False
        autopilot = "px4" if msg.autopilot == MAV_AUTOPILOT_PX4 else "ardupilot"
        airframe = "plane" if msg.type in PLANE_TYPES else "copter"
        self.identity = VehicleIdentity(sysid=src, autopilot=autopilot, airframe=airframe)
        self.target_comp = msg.get_srcComponent()
        return True

    def _on_heartbeat(self, msg, wall_s: float) -> None:
        if msg.get_srcComponent() == self.target_comp:
            self.custom_mode = msg.custom_mode
            self.armed = bool(msg.base_mode & MODE_FLAG_ARMED)
            self.hb_wall = wall_s

    def _on_gpi(self, msg, wall_s: float) -> None:
        self.gpi = msg
        self.gpi_wall = wall_s
        if self.first_gpi_s is None or msg.time_boot_ms / 1000.0 < self.first_gpi_s:
            self.first_gpi_s = msg.time_boot_ms / 1000.0
        self.clock.sample(msg.time_boot_ms / 1000.0, wall_s)

    def _on_sys_status(self, msg, wall_s: float) -> None:
        self.sys_status = msg
        if not self.battery_status_seen:   # as MAVSDK: SYS_STATUS's battery until a BATTERY_STATUS comes
            self._take_battery(msg.battery_remaining)

    def _on_battery(self, msg, wall_s: float) -> None:
        if msg.id != 0:   # the first battery (PX4 and ArduPilot number it 0)
            return
        self.battery_status_seen = True
        self._take_battery(msg.battery_remaining)

    def _take_battery(self, raw) -> None:
        try:
            self.battery_pct = battery_percent(raw)
        except ValueError:
            self.battery_invalid += 1

    def _on_ack(self, msg, wall_s: float) -> None:
        if msg.get_srcComponent() != self.target_comp:
            return
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        if ts not in (0, self.source_system) or tc not in (0, self.source_component):
            return
        if msg.command in self.acks:
            self.acks[msg.command] = msg.result
        else:
            self.stray_acks[RESULT_NAMES.get(msg.result, str(msg.result))] += 1

    def _on_statustext(self, msg, wall_s: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        text = text.split("\x00", 1)[0]
        for entry in self._chunks.add(int(msg.severity), text, int(getattr(msg, "id", 0) or 0),
                                      int(getattr(msg, "chunk_seq", 0) or 0), wall_s):
            self._say(entry)

    def _say(self, entry: tuple[int, str]) -> None:
        self.status.append(entry)
        self.recent_status.append(entry)

    def _on_param(self, msg, wall_s: float) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode("ascii", "replace")
        name = name.rstrip("\x00")
        if name in self.params_wanted and math.isfinite(msg.param_value) and len(self.params) < MAX_PARAMS:
            self.params[name] = float(msg.param_value)

    def _on_tunnel(self, msg, wall_s: float) -> None:
        if len(self.payload_messages) < 10_000:
            self.payload_messages.append(msg)

    # -- state -------------------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        ident = self.identity
        if ident is None or self.hb_wall is None:
            return "UNKNOWN"
        return mode_name(ident.autopilot, ident.airframe, self.custom_mode)

    def vehicle_now(self, wall_s: float) -> float | None:
        return self.clock.now(wall_s)

    def measured_heading(self) -> float:
        g = self.gpi
        if g is None:
            return 0.0
        hdg = None if g.hdg == 65535 else g.hdg / 100.0
        return sp.measured_heading_rad(g.vx / 100.0, g.vy / 100.0, hdg)

    def measured_course(self) -> tuple[float, float]:
        """The measured course and the vehicle time it was measured at: a course integrator anchors on
        both together (an extrapolated "now" runs ahead of a paused or held vehicle)."""
        g = self.gpi
        return self.measured_heading(), (g.time_boot_ms / 1000.0 if g is not None else 0.0)

    def gpi_span_s(self) -> float:
        """Vehicle seconds between the first and the latest GLOBAL_POSITION_INT."""
        if self.gpi is None or self.first_gpi_s is None:
            return 0.0
        return self.gpi.time_boot_ms / 1000.0 - self.first_gpi_s

    def in_air(self) -> bool:
        if self.landed_state is not None and self.landed_state != 0:
            return self.landed_state in (2, 3, 4)
        return self.armed and self.gpi is not None and self.gpi.relative_alt > 1000

    def position(self) -> sp.Position | None:
        g = self.gpi
        if g is None:
            return None
        return sp.Position(lat_deg=g.lat / 1e7, lon_deg=g.lon / 1e7, rel_alt_m=g.relative_alt / 1000.0)

    def health_missing(self) -> list[str]:
        """What SYS_STATUS says is not good (empty: healthy)."""
        s = self.sys_status
        if s is None:
            return ["no SYS_STATUS"]
        present, health = s.onboard_control_sensors_present, s.onboard_control_sensors_health
        bad = [n for n, b in (("gyro", GYRO), ("accel", ACCEL), ("GPS", GPS)) if not health & b]
        if present & PREARM and not health & PREARM:
            bad.append("pre-arm checks")
        return bad

    def not_ready(self) -> list[str]:
        """Why the vehicle cannot arm yet: position, health, and a position estimate (a 3-D GPS fix;
        ArduPilot: EKF_STATUS_REPORT with an absolute horizontal position). Empty: ready."""
        missing = []
        if self.identity is None:
            missing.append("no heartbeat")
        if self.gpi is None:
            missing.append("no GLOBAL_POSITION_INT")
        missing += self.health_missing()
        if self.gps_raw is None:
            if self.identity is not None and self.identity.autopilot == "ardupilot":
                missing.append("no GPS_RAW_INT")
        elif self.gps_raw.fix_type < GPS_FIX_3D:
            missing.append(f"GPS fix {self.gps_raw.fix_type} (< 3-D)")
        if self.identity is not None and self.identity.autopilot == "ardupilot":
            if self.ekf_flags is None:
                # asked for with the telemetry; a build that never sends it is let through after a while
                if self.gpi_span_s() < EKF_REPORT_GRACE_S:
                    missing.append("no EKF_STATUS_REPORT")
            elif not self.ekf_flags & EKF_POS_HORIZ_ABS:
                missing.append("EKF has no absolute position")
        return missing

    def telemetry(self) -> Telemetry | None:
        """The latest state as the service sees it; the same object until the next frame is taken
        (the service looks at every vehicle every few milliseconds, far more often than they send)."""
        if self._telemetry is None:
            self._telemetry = self._build_telemetry()
        return self._telemetry

    def _build_telemetry(self) -> Telemetry | None:
        g, ident = self.gpi, self.identity
        if g is None or ident is None:
            return None
        hdg = g.hdg / 100.0 if g.hdg != 65535 else (math.degrees(math.atan2(g.vy, g.vx)) % 360.0)
        return Telemetry(time_s=g.time_boot_ms / 1000.0, lat_deg=g.lat / 1e7, lon_deg=g.lon / 1e7,
                         alt_amsl_m=g.alt / 1000.0, rel_alt_m=g.relative_alt / 1000.0,
                         vn_m_s=g.vx / 100.0, ve_m_s=g.vy / 100.0, vd_m_s=g.vz / 100.0, heading_deg=hdg,
                         armed=self.armed, mode=self.mode, in_air=self.in_air(),
                         healthy=not self.health_missing(), battery_pct=self.battery_pct,
                         received_wall_s=self.received_wall or 0.0)

    def drain_status_text(self) -> list[tuple[int, str]]:
        if self.received_wall is not None:
            for entry in self._chunks.overdue(self.received_wall):
                self._say(entry)
        out = list(self.status)
        self.status.clear()
        return out

    def recent_status_text(self) -> str:
        """The last few STATUSTEXTs, for error messages ("" when there were none)."""
        return "; ".join(text for _, text in self.recent_status)

    # -- command bookkeeping -------------------------------------------------------------------------
    def begin_command(self, command: int) -> bool:
        """Reserve ``command`` (one of each id in flight); False if one is already waiting."""
        if command in self.acks:
            return False
        self.acks[command] = None
        return True

    def ack(self, command: int) -> int | None:
        return self.acks.get(command)

    def clear_ack(self, command: int) -> None:
        if command in self.acks:
            self.acks[command] = None

    def end_command(self, command: int) -> None:
        self.acks.pop(command, None)

    # -- frames out ------------------------------------------------------------------------------------
    def target(self) -> tuple[int, int]:
        ident = self.identity
        return (ident.sysid if ident else (self.want_sysid or 1)), self.target_comp

    @staticmethod
    def heartbeat_msg():
        return mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)   # GCS, INVALID, ACTIVE

    def command_msg(self, command: int, params, frame: int | None = None, confirmation: int = 0):
        ts, tc = self.target()
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if frame is None:
            return mavlink.MAVLink_command_long_message(ts, tc, command, confirmation, *p)
        return mavlink.MAVLink_command_int_message(ts, tc, frame, command, 0, 0, p[0], p[1], p[2], p[3],
                                                   int(p[4]), int(p[5]), p[6])

    def set_mode_params(self, name: str) -> tuple[float, ...]:
        """DO_SET_MODE parameters for the mode ``name`` of this vehicle's family."""
        ident = self.identity
        if ident is None:
            raise ValueError("no identity yet")
        if ident.autopilot == "px4":
            main, sub = PX4_SET[name]
            return (MODE_FLAG_CUSTOM | (MODE_FLAG_ARMED if self.armed else 0), main, sub)
        return (MODE_FLAG_CUSTOM, ARDUPILOT_SET[(ident.airframe, name)])

    def telemetry_requests(self) -> list:
        """SET_MESSAGE_INTERVAL for what the planner reads (at vehicle rates), and for ArduPilot the
        REQUEST_DATA_STREAM groups too (its stream rates default to 0 on some links); PX4 is asked
        only for what it does not send yet, and to stop the streams of ``UNREAD_PX4_STREAMS`` heard."""
        ts, tc = self.target()
        rates = dict(TELEMETRY_HZ)
        ardupilot = self.identity is not None and self.identity.autopilot == "ardupilot"
        if ardupilot:
            rates.update(ARDUPILOT_TELEMETRY_HZ)
        else:   # PX4 streams most of it already, faster than we would ask: only what is missing
            rates = {i: hz for i, hz in rates.items() if i not in self.seen_ids}
        out = [self.command_msg(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz)) for msg_id, hz in
               rates.items()]
        if ardupilot:
            out += [mavlink.MAVLink_request_data_stream_message(ts, tc, stream, hz, 1)
                    for stream, hz in ARDUPILOT_STREAMS.items()]
        else:  # and what PX4 streams that nobody here reads, off
            unread = [i for i in UNREAD_PX4_STREAMS if i in self.seen_ids]
            self.asked_off.update(unread)
            out += [self.command_msg(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, -1)) for msg_id in unread]
        return out

    def unread_stream_heard(self) -> bool:
        """A PX4 stream of ``UNREAD_PX4_STREAMS`` heard and not asked off yet (one that starts late,
        e.g. POSITION_TARGET_GLOBAL_INT once setpoints come): time to ask again."""
        return (self.identity is not None and self.identity.autopilot == "px4"
                and any(i in self.seen_ids and i not in self.asked_off for i in UNREAD_PX4_STREAMS))

    def param_request_msg(self, name: str):
        ts, tc = self.target()
        self.params_wanted.add(name)
        return mavlink.MAVLink_param_request_read_message(ts, tc, name.encode("ascii"), -1)

    def param_set_msg(self, name: str, value: float):
        ts, tc = self.target()
        self.params_wanted.add(name)
        self.params.pop(name, None)    # the echo confirms it
        return mavlink.MAVLink_param_set_message(ts, tc, name.encode("ascii"), float(value),
                                                 mavlink.MAV_PARAM_TYPE_REAL32)

    def setpoint_msg(self, s: sp.Setpoint, time_boot_ms: int):
        ts, tc = self.target()
        if isinstance(s, sp.LocalNedTarget):
            return mavlink.MAVLink_set_position_target_local_ned_message(
                time_boot_ms, ts, tc, s.coordinate_frame, s.type_mask, s.x, s.y, s.z, s.vx, s.vy, s.vz,
                0.0, 0.0, 0.0, s.yaw, s.yaw_rate)
        if isinstance(s, sp.GlobalIntTarget):
            return mavlink.MAVLink_set_position_target_global_int_message(
                time_boot_ms, ts, tc, s.coordinate_frame, s.type_mask, s.lat_int, s.lon_int, s.alt,
                s.vx, s.vy, s.vz, 0.0, 0.0, 0.0, s.yaw, s.yaw_rate)
        return self.command_msg(s.command, s.params, s.frame)

    # -- take-off per family ---------------------------------------------------------------------------
    def takeoff_steps(self, alt_m: float) -> list[Step]:
        """PX4: arm + NAV_TAKEOFF (AMSL altitude). ArduCopter: GUIDED, arm, NAV_TAKEOFF (above home).
        ArduPlane: TKOFF_ALT, arm, TAKEOFF mode (it takes NAV_TAKEOFF only as a quadplane)."""
        ident = self.identity
        if ident is None:
            raise ValueError("no identity yet")
        nan = math.nan
        arm = Step("arm")
        if ident.autopilot == "px4":
            g = self.gpi
            if g is None:
                raise ValueError("PX4 take-off needs a position first: its NAV_TAKEOFF altitude is AMSL")
            home_amsl = (g.alt - g.relative_alt) / 1000.0
            return [arm, Step("command", name="NAV_TAKEOFF", command=mavlink.MAV_CMD_NAV_TAKEOFF,
                              params=(nan, nan, nan, nan, nan, nan, home_amsl + alt_m))]
        if ident.airframe == "copter":
            return [Step("mode", name="GUIDED"), arm,
                    Step("command", name="NAV_TAKEOFF", command=mavlink.MAV_CMD_NAV_TAKEOFF,
                         params=(0, 0, 0, 0, 0, 0, alt_m))]
        return [Step("param", name="TKOFF_ALT", value=float(alt_m), optional=True), arm, Step("mode", name="TAKEOFF")]

    def climbed(self, alt_m: float) -> bool:
        g = self.gpi
        return g is not None and self.in_air() and g.relative_alt / 1000.0 >= alt_m - max(1.0, 0.1 * alt_m)

    def takeoff_done(self, alt_m: float) -> bool:
        """Climbed to ``alt_m`` (10 %, at least 1 m), or ArduPlane's TAKEOFF mode finished at its own
        TKOFF_ALT (it then loiters; guided control climbs on)."""
        g = self.gpi
        if g is None or not self.in_air():
            return False
        if self.climbed(alt_m):
            return True
        ident = self.identity
        return bool(ident and (ident.autopilot, ident.airframe) == ("ardupilot", "plane")
                    and self.mode != "TAKEOFF" and g.relative_alt > 5000)

    def arm_params(self) -> tuple[float, ...]:
        if self.identity is not None and self.identity.autopilot == "px4":
            return (1, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
        return (1,)


def battery_percent(raw: float | None) -> float | None:
    """A reported battery remaining (percent, SYS_STATUS/BATTERY_STATUS int8, MAVSDK float) checked: -1 or
    NaN or None is unknown (None), 0..100 the value; anything else raises ValueError (to be counted)."""
    if raw is None or (isinstance(raw, float) and math.isnan(raw)) or raw == -1:
        return None
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not 0.0 <= raw <= 100.0:
        raise ValueError(f"battery remaining {raw!r} outside 0..100 %")
    return float(raw)


def _on_gps_raw(self: VehicleProtocol, msg, wall_s: float) -> None:
    self.gps_raw = msg


def _on_ekf(self: VehicleProtocol, msg, wall_s: float) -> None:
    self.ekf_flags = int(msg.flags)


def _on_ext_state(self: VehicleProtocol, msg, wall_s: float) -> None:
    self.landed_state = msg.landed_state


_HANDLERS = {
    "HEARTBEAT": VehicleProtocol._on_heartbeat,
    "GLOBAL_POSITION_INT": VehicleProtocol._on_gpi,
    "SYS_STATUS": VehicleProtocol._on_sys_status,
    "BATTERY_STATUS": VehicleProtocol._on_battery,
    "EXTENDED_SYS_STATE": _on_ext_state,
    "GPS_RAW_INT": _on_gps_raw,
    "EKF_STATUS_REPORT": _on_ekf,
    "COMMAND_ACK": VehicleProtocol._on_ack,
    "STATUSTEXT": VehicleProtocol._on_statustext,
    "PARAM_VALUE": VehicleProtocol._on_param,
    "TUNNEL": VehicleProtocol._on_tunnel,
}

__all__ = ["GUIDED_MODES", "RESULT_NAMES", "Step", "VehicleProtocol", "battery_percent", "command_name", "mode_name"]
