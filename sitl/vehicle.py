"""One simulated vehicle: the autopilot state machine, an airframe, telemetry and its links.

The vehicle is driven from outside (``Fleet``): ``advance(sim_s, wall_s)`` runs the physics at a
fixed rate up to vehicle time ``sim_s`` and sends what is due; ``handle(msg, link, addr)``
processes one received message. Messages carrying a ``target_system`` other than 0 or ours, or
a ``target_component`` other than 0 or 1, are ignored (several vehicles may share a port).
The autopilot is component 1; the optional payload simulator is component 25.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from sarplanner.core.geodesy import LocalFrame
from sarplanner.wire.payload_format import PAYLOAD_COMPONENT_ID, tunnel_fields
from sarplanner.wire.signing import FrameAuthenticator, enable_signing, keep_timestamp_current
from sitl import protocols
from sitl.airframe import G_M_S2, FixedWingAirframe, Goto, MulticopterAirframe
from sitl.autopilot import SEV_INFO, Autopilot
from sitl.commands import Command, CommandHandler
from sitl.links import Link
from sitl.mav import mavlink as L
from sitl.payload import PayloadConfig, PayloadSimulator
from sitl.personality import make_personality
from sitl.setpoints import decode_global_int, decode_local_ned
from sitl.telemetry import StreamScheduler, TelemetryBuilder


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleConfig:
    sysid: int
    autopilot: str = "px4"                 # "px4" | "ardupilot"
    airframe: str = "copter"               # "copter" | "plane"
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0              # AMSL
    physics_hz: float = 50.0
    wind_e_m_s: float = 0.0
    wind_n_m_s: float = 0.0
    airspeed_m_s: float | None = None      # fixed-wing cruise airspeed override
    max_lat_accel_m_s2: float | None = None  # turn limit override (plane: V * u_max; copter: accel)
    max_speed_m_s: float | None = None     # multicopter speed limit override
    battery_full_s: float | None = None    # time from full to empty while armed (vehicle clock)
    payload: PayloadConfig | None = None   # None: no payload component
    signing_key: bytes | None = None       # MAVLink 2 signing: sign what we send, refuse unsigned input
    ready_scale: float = 1.0               # x the real boot-to-ready times (GPS, EKF, IMUs); 0: at once

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 254:
            raise ValueError(f"sysid must be in 1..254, got {self.sysid}")
        if self.physics_hz <= 0:
            raise ValueError(f"physics_hz must be > 0, got {self.physics_hz}")
        make_personality(self.autopilot, self.airframe)  # validates both names


def vehicle_params(cfg: VehicleConfig) -> dict[str, float]:
    """The autopilot's parameters: the real defaults, with the config's overrides written where the
    real autopilot keeps them (so a planner reading them learns what this vehicle flies)."""
    p = dict(make_personality(cfg.autopilot, cfg.airframe).params)
    px4 = cfg.autopilot == "px4"
    if cfg.airframe == "plane":
        cruise, vmin, vmax, roll = (("FW_AIRSPD_TRIM", "FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_R_LIM") if px4 else
                                    ("AIRSPEED_CRUISE", "AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG"))
        if cfg.airspeed_m_s is not None:
            p[cruise] = cfg.airspeed_m_s
            p[vmin] = min(p[vmin], cfg.airspeed_m_s)
            p[vmax] = max(p[vmax], cfg.airspeed_m_s)
        if cfg.max_lat_accel_m_s2 is not None:
            p[roll] = math.degrees(math.atan2(cfg.max_lat_accel_m_s2, G_M_S2))
    else:
        if cfg.max_speed_m_s is not None:
            if px4:
                p["MPC_XY_VEL_MAX"] = cfg.max_speed_m_s
            else:
                p["WPNAV_SPEED"] = 100.0 * cfg.max_speed_m_s
        if cfg.max_lat_accel_m_s2 is not None:
            if px4:
                p["MPC_ACC_HOR"] = cfg.max_lat_accel_m_s2
            else:
                p["WPNAV_ACCEL"] = 100.0 * cfg.max_lat_accel_m_s2
    p["SYSID_THISMAV" if not px4 else "MAV_SYS_ID"] = float(cfg.sysid)
    return p


# The PX4 SIH quad tops out at about 9.8 m/s (drag, 45 deg tilt) whatever MPC_XY_VEL_MAX says.
PX4_SIH_QUAD_TOP_SPEED_M_S = 9.8


def make_airframe(cfg: VehicleConfig, params: dict[str, float]) -> FixedWingAirframe | MulticopterAirframe:
    """The airframe flying what ``params`` say (read once at boot)."""
    px4, wind = cfg.autopilot == "px4", {"wind_e_m_s": cfg.wind_e_m_s, "wind_n_m_s": cfg.wind_n_m_s}
    if cfg.airframe == "plane":
        keys = (("FW_AIRSPD_TRIM", "FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_R_LIM", "FW_T_CLMB_MAX", "FW_T_SINK_MAX",
                 "NAV_LOITER_RAD") if px4 else
                ("AIRSPEED_CRUISE", "AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG", "TECS_CLMB_MAX",
                 "TECS_SINK_MAX", "WP_LOITER_RAD"))
        cruise, vmin, vmax, roll, climb, sink, loiter = (params[k] for k in keys)
        # ArduPlane's course loop, measured on GUIDED_CHANGE_HEADING ramps: it holds a ramp's rate
        # about 3.5 s behind it, and the bank follows with about 0.5 s lag
        tuning = {} if px4 else {"course_gain_per_s": 0.28, "turn_lag_s": 0.5}
        return FixedWingAirframe(airspeed_m_s=cruise, min_airspeed_m_s=vmin, max_airspeed_m_s=vmax,
                                 max_lat_accel_m_s2=G_M_S2 * math.tan(math.radians(min(roll, 89.0))),
                                 climb_rate_m_s=climb, sink_rate_m_s=sink, loiter_radius_m=loiter, **tuning, **wind)
    if px4:
        top = params["MPC_XY_VEL_MAX"] if cfg.max_speed_m_s is not None else min(
            params["MPC_XY_VEL_MAX"], PX4_SIH_QUAD_TOP_SPEED_M_S)
        return MulticopterAirframe(max_speed_m_s=top, max_accel_m_s2=params["MPC_ACC_HOR"],
                                   climb_rate_m_s=params["MPC_Z_VEL_MAX_UP"],
                                   descent_rate_m_s=params["MPC_Z_VEL_MAX_DN"],
                                   cruise_speed_m_s=params["MPC_XY_CRUISE"], **wind)
    speed = params["WPNAV_SPEED"] / 100.0
    return MulticopterAirframe(max_speed_m_s=speed, max_accel_m_s2=params["WPNAV_ACCEL"] / 100.0,
                               climb_rate_m_s=params["WPNAV_SPEED_UP"] / 100.0,
                               descent_rate_m_s=params["WPNAV_SPEED_DN"] / 100.0, cruise_speed_m_s=speed, **wind)


@dataclass(slots=True)
class SimVehicle:
    config: VehicleConfig
    links: list[Link]
    ap: Autopilot = field(init=False)
    home: LocalFrame = field(init=False)
    payload: PayloadSimulator | None = field(init=False)
    _scheduler: StreamScheduler = field(init=False)
    _builder: TelemetryBuilder = field(init=False)
    _commands: CommandHandler = field(init=False)
    _enc: object = field(init=False)
    _payload_enc: object = field(init=False)
    _next_hb_sim: float = 0.0
    _next_hb_wall: float = 0.0
    messages_in: int = 0
    messages_out: int = 0
    refused_unsigned: int = 0              # frames refused for their signature (signing_key set)
    _auth: FrameAuthenticator | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        c = self.config
        self.home = LocalFrame(lat_deg=c.home_lat_deg, lon_deg=c.home_lon_deg, alt_m=c.home_alt_m)
        params = vehicle_params(c)
        self.ap = Autopilot(personality=make_personality(c.autopilot, c.airframe), airframe=make_airframe(c, params),
                            battery_full_s=c.battery_full_s, params=params, ready_scale=c.ready_scale)
        self._scheduler = StreamScheduler.for_personality(self.ap.personality)
        self._builder = TelemetryBuilder(home=self.home, sysid=c.sysid)
        self._commands = CommandHandler(ap=self.ap, home=self.home, scheduler=self._scheduler,
                                        builder=self._builder)
        self._enc = L.MAVLink(None, srcSystem=c.sysid, srcComponent=1)
        self._payload_enc = L.MAVLink(None, srcSystem=c.sysid, srcComponent=PAYLOAD_COMPONENT_ID)
        self.payload = None if c.payload is None else PayloadSimulator(config=c.payload, home=self.home)
        self._auth = None
        if c.signing_key is not None:  # as PX4 and ArduPilot with signing on: signed out, only signed in
            for enc in (self._enc, self._payload_enc):
                enable_signing(enc, c.signing_key)
            self._auth = FrameAuthenticator(c.signing_key)
        self.ap.events.append((SEV_INFO, f"sitl {c.autopilot} {c.airframe} sysid {c.sysid} ready"))

    @property
    def sim_s(self) -> float:
        return self.ap.sim_s

    # -- output ------------------------------------------------------------------------------------
    def _pack(self, msg, enc) -> bytes:
        keep_timestamp_current(enc)
        data = msg.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        self.messages_out += 1
        return data

    def broadcast(self, msg, payload_component: bool = False) -> None:
        data = self._pack(msg, self._payload_enc if payload_component else self._enc)
        for link in self.links:
            link.send(data)

    def _reply(self, link: Link, addr, msgs) -> None:
        for msg in msgs:
            link.send_to(addr, self._pack(msg, self._enc))

    # -- time --------------------------------------------------------------------------------------
    def advance(self, sim_target_s: float, wall_s: float) -> None:
        """Step the physics at the fixed rate up to ``sim_target_s``, then send what is due."""
        dt = 1.0 / self.config.physics_hz
        steps = 0
        while self.ap.sim_s + dt <= sim_target_s + 1e-9 and steps < 1000:
            self.ap.step(dt, wall_s)
            steps += 1
        if steps:
            self._send_due(wall_s)
        elif wall_s >= self._next_hb_wall:  # a held clock (Fleet.hold_at) still says it is alive
            self._heartbeat(wall_s)

    def _send_due(self, wall_s: float) -> None:
        ap, t = self.ap, self.ap.sim_s
        self._flush_events()
        if ap.heartbeat_due or t >= self._next_hb_sim or wall_s >= self._next_hb_wall:
            self._heartbeat(wall_s)
        for msg_id in self._scheduler.due(t):
            self.broadcast(self._builder.build(msg_id, ap))
        if self.payload is not None:
            obs = self.payload.observe(ap.state, t)
            if obs is not None:
                ptype, plen, pdata = tunnel_fields(obs)
                self.broadcast(L.MAVLink_tunnel_message(0, 0, ptype, plen, pdata), payload_component=True)

    def _heartbeat(self, wall_s: float) -> None:
        self.ap.heartbeat_due = False
        self._next_hb_sim = self.ap.sim_s + 1.0
        self._next_hb_wall = wall_s + 1.0
        self.broadcast(self._builder.heartbeat(self.ap))
        if self.payload is not None:
            self.broadcast(L.MAVLink_heartbeat_message(L.MAV_TYPE_ONBOARD_CONTROLLER, L.MAV_AUTOPILOT_INVALID,
                                                       0, 0, L.MAV_STATE_ACTIVE, 3), payload_component=True)

    def _flush_events(self) -> None:
        events, self.ap.events[:] = list(self.ap.events), []
        for severity, text in events:
            self.broadcast(self._builder.statustext(severity, text))

    # -- input -------------------------------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.config.sysid) and tc in (0, 1)

    def handle(self, msg, link: Link, addr, wall_s: float) -> None:
        """Process one received message; replies go back to the sender on its link."""
        self.messages_in += 1
        if self._auth is not None and self._auth.check(msg) is not None:
            self.refused_unsigned += 1
            return
        if msg.get_srcSystem() == self.config.sysid or not self._for_us(msg):
            return
        t = msg.get_type()
        fn = _DISPATCH.get(t)
        if fn is None:
            return
        replies = fn(self, msg) or []
        self._reply(link, addr, replies)
        if self.ap.events:
            self._flush_events()
        if self.ap.heartbeat_due:
            self._heartbeat(wall_s)

    def _command(self, msg):
        out = self._commands.handle(Command.from_message(msg))
        ack = L.MAVLink_command_ack_message(msg.command, out.result, 0, 0, msg.get_srcSystem(),
                                            msg.get_srcComponent())
        return [ack, *out.messages]

    def _set_mode(self, msg):
        mode = self.ap.personality.decode_set_mode(msg.base_mode, (msg.custom_mode >> 16) & 0xFF,
                                                   (msg.custom_mode >> 24) & 0xFF)
        if not self.ap.personality.is_px4:
            mode = self.ap.personality.mode_for_custom(msg.custom_mode) if msg.base_mode & 1 else None
        result = 2 if mode is None else self.ap.set_mode(mode)
        return [L.MAVLink_command_ack_message(L.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, msg.get_srcSystem(),
                                              msg.get_srcComponent())]

    def _setpoint(self, msg):
        ap = self.ap
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            sp = decode_local_ned(msg, ap.state)
            altitude_frame_ok = msg.coordinate_frame == 7
        else:
            sp = decode_global_int(msg, ap.state, self.home)
            altitude_frame_ok = True
        if sp is None:
            return []
        if ap.personality.is_plane and not ap.personality.is_px4:
            # ArduPlane: only the altitude of a setpoint is used, and only in GUIDED
            up = sp.up_only_m if sp.up_only_m is not None else _goto_alt(sp.guidance)
            if altitude_frame_ok and up is not None and math.isfinite(up):
                ap.guided_change_altitude(up)
            return []
        guidance = sp.guidance
        if ap.personality.is_plane and isinstance(guidance, Goto):
            # real PX4 (SIH plane, measured): an offboard position setpoint is flown at, whatever its
            # distance; it does not loiter round a point within NAV_LOITER_RAD as ArduPlane does
            guidance = dataclasses.replace(guidance, pursue=True)
        if guidance is not None:
            ap.set_setpoint(guidance, sp.is_velocity)
        return []

    def _data_stream(self, msg):
        if not self.ap.personality.is_px4:   # PX4 ignores the deprecated REQUEST_DATA_STREAM
            self._scheduler.request_data_stream(msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop))
        return []

    def _params(self, msg):
        t, p = msg.get_type(), self.ap.params
        if t == "PARAM_REQUEST_LIST":
            return protocols.param_request_list(p)
        if t == "PARAM_REQUEST_READ":
            return protocols.param_request_read(p, msg)
        return protocols.param_set(p, msg)

    def _mission(self, msg):
        return protocols.mission(msg)

    def _ftp(self, msg):
        if getattr(msg, "target_system", 0) == 0:
            return []
        return protocols.ftp_nak(msg)

    def _timesync(self, msg):
        return protocols.timesync(msg, int(self.ap.sim_s * 1e9))

    def _ping(self, msg):
        return protocols.ping(msg)


def _goto_alt(g) -> float | None:
    return getattr(g, "up_m", None)


_DISPATCH = {
    "COMMAND_LONG": SimVehicle._command,
    "COMMAND_INT": SimVehicle._command,
    "SET_MODE": SimVehicle._set_mode,
    "SET_POSITION_TARGET_LOCAL_NED": SimVehicle._setpoint,
    "SET_POSITION_TARGET_GLOBAL_INT": SimVehicle._setpoint,
    "REQUEST_DATA_STREAM": SimVehicle._data_stream,
    "PARAM_REQUEST_LIST": SimVehicle._params,
    "PARAM_REQUEST_READ": SimVehicle._params,
    "PARAM_SET": SimVehicle._params,
    "MISSION_REQUEST_LIST": SimVehicle._mission,
    "MISSION_CLEAR_ALL": SimVehicle._mission,
    "MISSION_COUNT": SimVehicle._mission,
    "MISSION_REQUEST_INT": SimVehicle._mission,
    "MISSION_REQUEST": SimVehicle._mission,
    "FILE_TRANSFER_PROTOCOL": SimVehicle._ftp,
    "TIMESYNC": SimVehicle._timesync,
    "PING": SimVehicle._ping,
}
