"""``MavsdkVehicle``: the ``Vehicle`` protocol for PX4 through MAVSDK 4.x (the native binding).

MAVSDK >= 4 is a ctypes binding of ``libcmavsdk`` (no ``mavsdk_server``, no gRPC); this module
uses its asyncio API (``mavsdk.asyncio``). One ``Mavsdk`` instance per vehicle, one connection.

How each ``Vehicle`` method maps to MAVSDK:

    connect        add_any_connection(url) -> first_autopilot(timeout) (or the system with the
                   asked sysid); System.autopilot_type() must be PX4 (ArduPilot: VehicleError,
                   use the pymavlink backend); System.vehicle_type() gives the airframe
    telemetry      one subscription per stream, fanned into one latest value: Telemetry
                   subscribe_position / velocity_ned / heading / armed / flight_mode / in_air /
                   health / battery, System.is_connected_state, and MavlinkDirect
                   GLOBAL_POSITION_INT (the clock) and TUNNEL (payload)
    read_params    Param.get_param_float (get_param_int for an int one): the limits the service
                   plans with (service/limits.py), as the pymavlink backend reads them
    take_off       Action.set_takeoff_altitude (PARAM_SET MIS_TAKEOFF_ALT), arm, takeoff; then
                   wait until airborne near the altitude. A vehicle already armed and in the air
                   is joined as it is.
    start_guided   the course anchored on the measured one; a plane: Action.set_current_speed
                   (DO_CHANGE_SPEED); a first Offboard setpoint, the refresh task, a vehicle second
                   of setpoints, Offboard.start() (DO_SET_MODE OFFBOARD), then wait for the
                   heartbeat to report OFFBOARD (as adapters/mavlink/link.py steers PX4).
                   copter: set_velocity_ned(VelocityNedYaw) along the integrated course;
                   plane:  set_position_global(PositionGlobalYaw, REL_HOME), a carrot on the
                   commanded arc ``lookahead_s`` ahead (reference §8.2)
    set_heading_rate  stores u; the refresh task (``setpoint_hz`` of vehicle time) integrates the
                   course with the *vehicle* clock (extrapolated to now), so an accelerated
                   simulator turns as far per vehicle second as a real vehicle would
    return_to_launch  stops the refresh task, Action.return_to_launch(), waits for RTL
    close          cancels the tasks (which unsubscribes every stream), destroys the Mavsdk
                   instance; idempotent

Vehicle clock: none of the Telemetry streams used here carries ``time_boot_ms``, so the clock
comes from the same GLOBAL_POSITION_INT that fills ``position()``, read raw through the
MavlinkDirect plugin (``time_boot_ms``). ``telemetry()`` is None until both a position and a
clock reading have arrived.

Payload observations: TUNNEL messages (``sarplanner/wire/payload_format.py``) from any component of the
vehicle's system, received through MavlinkDirect ``subscribe_message("TUNNEL")``.

Errors: a MAVSDK ActionError/OffboardError becomes ``CommandError`` after ``command_retries``
attempts (results that cannot change by retrying, e.g. UNSUPPORTED, are raised at once);
NO_SYSTEM / CONNECTION_ERROR, a lost connection (MAVSDK's 3 s heartbeat timeout) and a
connect timeout become ``ConnectionLostError``.

Heading convention: the planner's heading rate ``u`` is counter-clockwise positive (ENU); MAVSDK
yaw and course are degrees clockwise from north. Course integration (``CourseIntegrator``, on
the vehicle clock, re-anchored on the measured course at each decision), the carrot and the one
angle conversion are shared with the pymavlink backend: ``sarplanner.adapters.mavlink.setpoints``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, MavsdkConnectionError
from mavsdk.asyncio import Vehicle as MavsdkVehicleType
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, PositionGlobalYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk.plugins.telemetry import TelemetryError

from sarplanner.adapters.mavlink.protocol import PX4_MODES, battery_percent
from sarplanner.adapters.mavlink.setpoints import (
    CourseIntegrator,
    GlobalIntTarget,
    LocalNedTarget,
    Position,
    SetpointConfig,
    guided_setpoint,
    measured_heading_rad,
    to_mavlink_course,
)
from sarplanner.adapters.mavlink.transport import parse_connection
from sarplanner.adapters.vehicle_clock import VehicleClock
from sarplanner.errors import CommandError, ConnectionLostError, VehicleError
from sarplanner.vehicle_port import PayloadReport, Telemetry, VehicleIdentity
from sarplanner.wire.payload_format import ObservationFormatError, decode, is_observation

log = logging.getLogger(__name__)

# MAVSDK flight modes under the names the pymavlink backend gives PX4 modes (one table,
# adapters/mavlink/protocol.PX4_MODES: PX4's own names, e.g. HOLD for AUTO.LOITER), so both
# backends report the same strings.
_MODE_NAMES = {
    FlightMode.UNKNOWN: "UNKNOWN", FlightMode.READY: PX4_MODES[(4, 1)], FlightMode.TAKEOFF: PX4_MODES[(4, 2)],
    FlightMode.HOLD: PX4_MODES[(4, 3)], FlightMode.MISSION: PX4_MODES[(4, 4)],
    FlightMode.RETURN_TO_LAUNCH: PX4_MODES[(4, 5)], FlightMode.LAND: PX4_MODES[(4, 6)],
    FlightMode.OFFBOARD: PX4_MODES[(6, 0)], FlightMode.FOLLOW_ME: PX4_MODES[(4, 8)],
    FlightMode.MANUAL: PX4_MODES[(1, 0)], FlightMode.ALTCTL: PX4_MODES[(2, 0)], FlightMode.POSCTL: PX4_MODES[(3, 0)],
    FlightMode.ACRO: PX4_MODES[(5, 0)], FlightMode.STABILIZED: PX4_MODES[(7, 0)], FlightMode.RATTITUDE: "RATTITUDE",
}

# Results that a retry cannot change.
_FINAL_RESULTS = {"UNSUPPORTED", "PARAMETER_ERROR", "INVALID_ARGUMENT", "NO_SETPOINT_SET",
                  "NO_VTOL_TRANSITION_SUPPORT", "VTOL_TRANSITION_SUPPORT_UNKNOWN"}
_LOST_RESULTS = {"NO_SYSTEM", "CONNECTION_ERROR"}


def mavsdk_url(connection: str) -> str:
    """A connection string (``transport.parse_connection``, which also reads MAVSDK URLs) -> a
    MAVSDK 4.x URL: ``udpin:H:P`` / ``udp:H:P`` -> ``udpin://H:P``, ``udpout:H:P`` -> ``udpout://``,
    ``tcp:H:P`` -> ``tcpout://H:P``, ``tcpin:H:P`` -> ``tcpin://H:P``, a serial device ->
    ``serial:///dev/ttyX:BAUD`` (or ``serial_flowcontrol://``). An empty host is filled in
    (0.0.0.0 to listen: MAVSDK rejects ``udpin://:P``)."""
    try:
        spec = parse_connection(connection)
    except ValueError as exc:
        raise VehicleError(str(exc)) from None
    if spec.kind == "serial":
        return f"{'serial_flowcontrol' if spec.flow_control else 'serial'}://{spec.device}:{spec.baud}"
    return f"{_MAVSDK_SCHEMES[spec.kind]}://{spec.host}:{spec.port}"


_MAVSDK_SCHEMES = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}


class MavsdkVehicle:
    """One PX4 vehicle through MAVSDK. ``connection`` is a pymavlink-style string or a MAVSDK URL.

    ``sysid``: pick this system on a shared port (default: the first autopilot).
    ``setpoint_hz``: how often (vehicle clock) the offboard setpoint is recomputed; MAVSDK itself
    repeats the latest one at 20 Hz. ``lookahead_s``: carrot lead for fixed-wing (vehicle seconds).
    ``command_retries``: attempts per command before CommandError. ``takeoff_timeout_s``: wall
    seconds to reach the takeoff altitude. ``pre_stream_s``: vehicle seconds of setpoints before
    ``Offboard.start()`` (PX4 wants the signal for about a second).
    """

    def __init__(self, name: str, connection: str, *, sysid: int | None = None, setpoint_hz: float = 10.0,
                 lookahead_s: float = 8.0, command_retries: int = 3, retry_delay_s: float = 0.5,
                 takeoff_timeout_s: float = 120.0, mode_timeout_s: float = 10.0,
                 pre_stream_s: float = 1.0) -> None:
        self.name = name
        self.connection = connection
        self.url = mavsdk_url(connection)
        self.sysid = sysid
        self.setpoint_hz = setpoint_hz
        self.lookahead_s = lookahead_s
        self.command_retries = max(1, command_retries)
        self.retry_delay_s = retry_delay_s
        self.takeoff_timeout_s = takeoff_timeout_s
        self.mode_timeout_s = mode_timeout_s
        self.pre_stream_s = pre_stream_s
        self.identity: VehicleIdentity | None = None

        self._mavsdk: Mavsdk | None = None
        self._telemetry: TelemetryAsync | None = None
        self._action: ActionAsync | None = None
        self._offboard: OffboardAsync | None = None
        self._direct: MavlinkDirectAsync | None = None
        self._param: ParamAsync | None = None
        self._tasks: list[asyncio.Task] = []
        self._guided_task: asyncio.Task | None = None
        self._closed = False
        self._connected = False
        self._lost = False

        # latest values, one per stream
        self._pos: Any = None
        self._vel: Any = None
        self._heading_deg = math.nan
        self._armed = False
        self._mode = "UNKNOWN"
        self._in_air = False
        self._health: Any = None
        self._battery_pct: float | None = None
        self.battery_invalid = 0       # battery reports outside 0..100 %: refused
        self._time_s: float | None = None
        self._clock = VehicleClock()   # the one estimator, shared with the pymavlink backend
        self._wall_s = 0.0
        self._payload: list[PayloadReport] = []

        # guided state
        self._turn_rate_rad_s = 0.0
        self._course = CourseIntegrator()
        self._setpoint_cfg: SetpointConfig | None = None
        self.setpoints_sent = 0
        self.setpoint_errors = 0

    # -- connection ----------------------------------------------------------------------------
    async def connect(self, timeout_s: float) -> VehicleIdentity:
        if self._closed:
            raise VehicleError("connect() after close()", vehicle=self.name)
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await self._mavsdk.add_any_connection(self.url)
        except MavsdkConnectionError as e:
            raise VehicleError(f"MAVSDK refused connection {self.url!r} (from {self.connection!r}): {e}",
                               vehicle=self.name) from e
        system = await self._find_system(timeout_s)
        if system is None:
            raise ConnectionLostError(f"no autopilot heartbeat on {self.connection} within {timeout_s:g} s",
                                      vehicle=self.name)
        sysid = await system.get_system_id()
        autopilot = await system.autopilot_type()
        if autopilot == Autopilot.ARDUPILOT:
            raise VehicleError(f"sysid {sysid} is an ArduPilot vehicle; the MAVSDK backend flies PX4 only "
                               "(MAVSDK's Offboard cannot drive ArduPilot GUIDED, it stops streaming "
                               "setpoints for ArduPlane). Use the pymavlink backend (--backend pymavlink)",
                               vehicle=self.name)
        if autopilot != Autopilot.PX4:
            raise VehicleError(f"sysid {sysid} reports autopilot {autopilot.name}, not PX4; the MAVSDK backend "
                               "flies PX4 only (use the pymavlink backend)", vehicle=self.name)
        vtype = await system.vehicle_type()
        airframe = {MavsdkVehicleType.FIXED_WING: "plane", MavsdkVehicleType.MULTICOPTER: "copter"}.get(vtype)
        if airframe is None:
            raise VehicleError(f"sysid {sysid} is a {vtype.name} vehicle; only fixed-wing and multicopter "
                               "are supported", vehicle=self.name)
        self._connected = True
        self._wall_s = time.monotonic()
        self._telemetry = TelemetryAsync(system)
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._direct = MavlinkDirectAsync(system)
        self._param = ParamAsync(system)
        self._start_streams(system)
        self.identity = VehicleIdentity(sysid=sysid, autopilot="px4", airframe=airframe)
        log.info("%s: connected to sysid %d (PX4 %s) on %s", self.name, sysid, airframe, self.url)
        return self.identity

    async def _find_system(self, timeout_s: float):
        assert self._mavsdk is not None
        if self.sysid is None:
            return await self._mavsdk.first_autopilot(timeout_s=max(timeout_s, 0.0))
        deadline = time.monotonic() + timeout_s
        while True:
            for s in await self._mavsdk.get_systems():
                if await s.get_system_id() == self.sysid and await s.has_autopilot() and await s.is_connected():
                    return s
            if time.monotonic() >= deadline:
                return None
            await asyncio.sleep(0.1)

    # -- telemetry -----------------------------------------------------------------------------
    def _start_streams(self, system) -> None:
        tel, direct = self._telemetry, self._direct
        assert tel is not None and direct is not None

        def setter(attr: str, convert: Callable[[Any], Any] = lambda v: v) -> Callable[[Any], None]:
            def apply(value: Any) -> None:
                setattr(self, attr, convert(value))
            return apply

        streams: list[tuple[str, Any, Callable[[Any], None]]] = [
            ("position", tel.subscribe_position(), setter("_pos")),
            ("velocity_ned", tel.subscribe_velocity_ned(), setter("_vel")),
            ("heading", tel.subscribe_heading(), setter("_heading_deg", lambda h: h.heading_deg)),
            ("armed", tel.subscribe_armed(), setter("_armed", bool)),
            ("flight_mode", tel.subscribe_flight_mode(),
             setter("_mode", lambda m: _MODE_NAMES.get(m, getattr(m, "name", str(m))))),
            ("in_air", tel.subscribe_in_air(), setter("_in_air", bool)),
            ("health", tel.subscribe_health(), setter("_health")),
            ("battery", tel.subscribe_battery(), self._on_battery),
            ("clock", direct.subscribe_message("GLOBAL_POSITION_INT"), self._on_global_position_int),
            ("payload", direct.subscribe_message("TUNNEL"), self._on_tunnel),
            ("connection", system.is_connected_state(), self._on_connection_state),
        ]
        for label, gen, apply in streams:
            self._tasks.append(asyncio.create_task(self._pump(label, gen, apply), name=f"{self.name}:{label}"))

    async def _pump(self, label: str, gen, apply: Callable[[Any], None]) -> None:
        try:
            async for value in gen:
                if label != "connection":
                    self._wall_s = time.monotonic()
                try:
                    apply(value)
                except Exception:  # noqa: BLE001 - one bad message must not end the stream
                    log.exception("%s: bad %s update", self.name, label)
        finally:
            await gen.aclose()

    def _on_battery(self, b) -> None:
        """MAVSDK's battery (BATTERY_STATUS, SYS_STATUS's until one comes): percent 0..100, NaN unknown;
        the first battery only, validated as the pymavlink backend does."""
        if getattr(b, "id", 0) != 0:
            return
        try:
            self._battery_pct = battery_percent(b.remaining_percent)
        except ValueError:
            self.battery_invalid += 1

    @property
    def rejected_frames(self) -> dict[str, int]:
        """What this link refused (MAVSDK drops malformed frames itself): battery reports out of range."""
        return {"battery_invalid": self.battery_invalid}

    def _on_global_position_int(self, msg) -> None:
        if msg.component_id != 1:
            return
        self._time_s = json.loads(msg.fields_json)["time_boot_ms"] / 1000.0
        self._clock.sample(self._time_s, time.monotonic())

    def _on_tunnel(self, msg) -> None:
        f = json.loads(msg.fields_json)
        if not is_observation(int(f.get("payload_type", -1))):
            return
        try:
            obs = decode(int(f["payload_type"]), int(f["payload_length"]), f["payload"])
        except (ObservationFormatError, KeyError, TypeError, ValueError) as e:
            log.warning("%s: ignoring a malformed observation: %s", self.name, e)
            return
        self._payload.append(PayloadReport(seq=obs.seq, time_s=obs.time_s, detected=obs.detected,
                                           lat_deg=obs.lat_deg, lon_deg=obs.lon_deg, rel_alt_m=obs.rel_alt_m))

    def _on_connection_state(self, connected: bool) -> None:
        self._connected = bool(connected)
        if not connected:
            self._lost = True
            log.warning("%s: heartbeat lost", self.name)
        else:
            self._lost = False

    def telemetry(self) -> Telemetry | None:
        p, t = self._pos, self._time_s
        if p is None or t is None or not math.isfinite(p.latitude_deg):
            return None
        v = self._vel
        vn, ve, vd = (v.north_m_s, v.east_m_s, v.down_m_s) if v is not None else (0.0, 0.0, 0.0)
        return Telemetry(time_s=t, lat_deg=p.latitude_deg, lon_deg=p.longitude_deg,
                         alt_amsl_m=p.absolute_altitude_m, rel_alt_m=p.relative_altitude_m,
                         vn_m_s=vn, ve_m_s=ve, vd_m_s=vd, heading_deg=self._heading_deg, armed=self._armed,
                         mode=self._mode, in_air=self._in_air, healthy=self._healthy(),
                         battery_pct=self._battery_pct, received_wall_s=self._wall_s)

    def _healthy(self) -> bool:
        h = self._health
        return bool(h is not None and h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
                    and h.is_global_position_ok and h.is_armable)

    def _missing(self) -> list[str]:
        missing = []
        p = self._pos
        if p is None or not math.isfinite(p.latitude_deg):
            missing.append("position (GLOBAL_POSITION_INT)")
        if self._time_s is None:
            missing.append("vehicle clock (GLOBAL_POSITION_INT.time_boot_ms)")
        h = self._health
        if h is None:
            missing.append("health (SYS_STATUS)")
        else:
            for attr, what in (("is_gyrometer_calibration_ok", "gyro"), ("is_accelerometer_calibration_ok", "accel"),
                               ("is_global_position_ok", "GPS"), ("is_armable", "pre-arm checks")):
                if not getattr(h, attr):
                    missing.append(f"{what} not healthy")
        return missing

    async def wait_ready(self, timeout_s: float) -> None:
        self._require_connected("wait_ready")
        deadline = time.monotonic() + timeout_s
        while (missing := self._missing()):
            self._check_link()
            if time.monotonic() >= deadline:
                raise VehicleError(f"not ready after {timeout_s:g} s: " + ", ".join(missing), vehicle=self.name)
            await asyncio.sleep(0.1)
        await self._ask_battery_rate()

    async def _ask_battery_rate(self, hz: float = 1.0) -> None:
        """BATTERY_STATUS at ``hz`` (SET_MESSAGE_INTERVAL through MAVSDK) for the endurance watch's drain fit;
        PX4 streams it anyway, slower on some links, so a refusal or no answer is not an error."""
        tel = self._telemetry
        assert tel is not None
        try:
            await asyncio.wait_for(tel.set_rate_battery(hz), 3.0)
        except (TelemetryError, TimeoutError) as e:
            log.info("%s: battery rate not set (%s)", self.name, e)

    async def read_params(self, names, timeout_s: float = 5.0) -> dict[str, float]:
        """The values of those parameters the vehicle has (Param.get_param_float, an int parameter
        through get_param_int); a name it does not have, or that does not come within ``timeout_s``
        wall seconds in all, is missing from the answer. The service plans with these limits
        (service/limits.py), as through the pymavlink backend."""
        self._require_connected("read_params")
        param = self._param
        assert param is not None
        out: dict[str, float] = {}
        deadline = time.monotonic() + timeout_s
        for name in names:
            for get in (param.get_param_float, param.get_param_int):
                left = deadline - time.monotonic()
                if left <= 0:
                    return out
                try:
                    value = float(await asyncio.wait_for(get(name), left))
                except ParamError as e:
                    if e.result.name in ("WRONG_TYPE", "TYPE_MISMATCH"):
                        continue
                    log.info("%s: parameter %s not read (%s)", self.name, name, e.result.name)
                    break
                except TimeoutError:
                    return out
                if math.isfinite(value):
                    out[name] = value
                break
        return out

    # -- commands ------------------------------------------------------------------------------
    async def take_off(self, alt_m: float) -> None:
        self._require_connected("take_off")
        tel = self.telemetry()
        if tel is not None and tel.armed and tel.in_air:
            log.info("%s: already flying at %.1f m, joining", self.name, tel.rel_alt_m)
            return
        act = self._action
        assert act is not None
        await self._command("set_takeoff_altitude", lambda: act.set_takeoff_altitude(float(alt_m)), (alt_m,))
        await self._command("arm", act.arm)
        await self._command("takeoff", act.takeoff, (alt_m,))
        threshold = max(alt_m - 1.0, 0.8 * alt_m)

        def up() -> bool:
            t = self.telemetry()
            return t is not None and t.in_air and t.rel_alt_m >= threshold

        if not await self._wait(up, self.takeoff_timeout_s):
            t = self.telemetry()
            got = "no telemetry" if t is None else f"in_air={t.in_air}, {t.rel_alt_m:.1f} m, mode {t.mode}"
            raise CommandError(f"did not reach {alt_m:g} m within {self.takeoff_timeout_s:g} s ({got})",
                               vehicle=self.name, command="MAV_CMD_NAV_TAKEOFF", result="TIMEOUT",
                               params=(float(alt_m),))

    async def start_guided(self, speed_m_s: float, alt_m: float) -> None:
        """As the pymavlink backend steers PX4 (adapters/mavlink/link.py): the course anchored on
        the measured one, a plane told its speed (DO_CHANGE_SPEED), setpoints for at least a
        vehicle second before the switch to OFFBOARD."""
        self._require_connected("start_guided")
        off, act = self._offboard, self._action
        assert off is not None and act is not None and self.identity is not None
        tel = self.telemetry()
        if tel is None:
            raise VehicleError("start_guided before any telemetry", vehicle=self.name)
        self._setpoint_cfg = SetpointConfig(autopilot="px4", airframe=self.identity.airframe,
                                            speed_m_s=float(speed_m_s), alt_m=float(alt_m),
                                            lookahead_s=self.lookahead_s)
        self._course.reset(self._measured(tel), tel.time_s, self._turn_rate_rad_s)
        await self._stop_guided_task()
        if self.identity.airframe == "plane":
            try:   # position setpoints alone fly at the trim airspeed
                await self._command("set_current_speed", lambda: act.set_current_speed(float(speed_m_s)),
                                    (speed_m_s,))
            except CommandError as e:
                log.warning("%s: %s", self.name, e)
        await self._send_setpoint(tel)          # MAVSDK needs one before start(); it repeats it at 20 Hz
        self._guided_task = asyncio.create_task(self._guided_loop(), name=f"{self.name}:setpoints")
        t0, n0 = self._vehicle_now(tel), self.setpoints_sent
        # PX4 wants the offboard signal for more than a second (vehicle time) before the switch
        await self._wait(lambda: (self.vehicle_time_s or t0) - t0 >= self.pre_stream_s
                         and self.setpoints_sent - n0 >= 5, 10.0 * max(self.pre_stream_s, 1.0))
        await self._command("offboard_start", off.start, (float(speed_m_s), float(alt_m)))
        if not await self._wait(lambda: self._mode == "OFFBOARD", self.mode_timeout_s):
            raise CommandError(f"mode is {self._mode}, not OFFBOARD, {self.mode_timeout_s:g} s after start",
                               vehicle=self.name, command="MAV_CMD_DO_SET_MODE", result="MODE_NOT_ENTERED",
                               params=(129.0, 6.0, 0.0))

    def set_heading_rate(self, turn_rate_rad_s: float) -> None:
        if not math.isfinite(turn_rate_rad_s):
            raise ValueError(f"heading rate must be finite, got {turn_rate_rad_s}")
        self._turn_rate_rad_s = float(turn_rate_rad_s)
        tel = self.telemetry()
        if tel is not None:   # re-anchor the commanded course on the measured one, when it was measured
            self._course.decide(self._turn_rate_rad_s, self._measured(tel), tel.time_s)

    async def return_to_launch(self) -> None:
        self._require_connected("return_to_launch")
        await self._stop_guided_task()
        act = self._action
        assert act is not None
        await self._command("return_to_launch", act.return_to_launch)
        if not await self._wait(lambda: self._mode == "RTL", self.mode_timeout_s):
            raise CommandError(f"mode is {self._mode}, not RTL, {self.mode_timeout_s:g} s after the command",
                               vehicle=self.name, command="MAV_CMD_DO_SET_MODE", result="MODE_NOT_ENTERED",
                               params=(129.0, 4.0, 5.0))

    @property
    def vehicle_time_s(self) -> float | None:
        """The vehicle clock now, extrapolated from the latest GLOBAL_POSITION_INT."""
        return self._clock.now(time.monotonic())

    @property
    def clock_ratio(self) -> float:
        return self._clock.ratio

    def drain_payload(self) -> list[PayloadReport]:
        out, self._payload = self._payload, []
        return out

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        await self._stop_guided_task()
        tasks, self._tasks = self._tasks, []
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        mv, self._mavsdk = self._mavsdk, None
        self._telemetry = self._action = self._offboard = self._direct = self._param = None
        if mv is not None:
            mv.destroy()

    # -- setpoints -----------------------------------------------------------------------------
    def _vehicle_now(self, tel: Telemetry) -> float:
        """The vehicle clock extrapolated to now (as the pymavlink streamer integrates the course),
        not the time of the last GLOBAL_POSITION_INT, which lags by up to a telemetry period."""
        now = self._clock.now(time.monotonic())
        return tel.time_s if now is None else max(now, tel.time_s)

    @staticmethod
    def _measured(tel: Telemetry) -> float:
        """Measured course, ENU radians (ground course if moving, else the compass heading)."""
        return measured_heading_rad(tel.vn_m_s, tel.ve_m_s, tel.heading_deg)

    async def _guided_loop(self) -> None:
        # setpoint_hz of VEHICLE time (an accelerated simulator needs them faster), 5-50 Hz of wall time
        period = 1.0 / self.setpoint_hz
        while True:
            await asyncio.sleep(min(0.2, max(0.02, period / self._clock.ratio)))
            tel = self.telemetry()
            if tel is None:
                continue
            try:
                await self._send_setpoint(tel)
            except OffboardError as e:
                self.setpoint_errors += 1
                log.warning("%s: setpoint not sent: %s", self.name, e)

    async def _send_setpoint(self, tel: Telemetry) -> None:
        """The shared heading-rate -> setpoint conversion (adapters/mavlink/setpoints.py), sent
        through the Offboard plugin: copter velocity + yaw, plane global position carrot."""
        off, cfg = self._offboard, self._setpoint_cfg
        assert off is not None and cfg is not None
        heading = self._course.heading_at(self._vehicle_now(tel))
        sp = guided_setpoint(cfg, heading, self._turn_rate_rad_s,
                             Position(lat_deg=tel.lat_deg, lon_deg=tel.lon_deg, rel_alt_m=tel.rel_alt_m))
        if isinstance(sp, LocalNedTarget):
            await off.set_velocity_ned(VelocityNedYaw(sp.vx, sp.vy, sp.vz, math.degrees(sp.yaw)))
        elif isinstance(sp, GlobalIntTarget):
            # MAVSDK sends mask 2552 (yaw used): give the commanded course, not north
            await off.set_position_global(PositionGlobalYaw(sp.lat_int / 1e7, sp.lon_int / 1e7, sp.alt,
                                                            to_mavlink_course(heading)[0],
                                                            PositionGlobalYaw.AltitudeType.REL_HOME))
        else:  # pragma: no cover - PX4 families only give setpoint messages
            raise VehicleError(f"no Offboard form for {sp!r}", vehicle=self.name)
        self.setpoints_sent += 1

    async def _stop_guided_task(self) -> None:
        task, self._guided_task = self._guided_task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    # -- helpers -------------------------------------------------------------------------------
    def _require_connected(self, what: str) -> None:
        if self._closed:
            raise VehicleError(f"{what}() after close()", vehicle=self.name)
        if self._mavsdk is None or self.identity is None:
            raise VehicleError(f"{what}() before connect()", vehicle=self.name)
        self._check_link()

    def _check_link(self) -> None:
        if self._lost:
            raise ConnectionLostError(f"no heartbeat for more than 3 s (last message "
                                      f"{time.monotonic() - self._wall_s:.1f} s ago)", vehicle=self.name)

    async def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            self._check_link()
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(0.05)
        return True

    async def _command(self, command: str, call: Callable[[], Awaitable[Any]],
                       params: tuple[float, ...] = ()) -> None:
        """Run one MAVSDK action/offboard call with bounded retries; map its errors."""
        result = "UNKNOWN"
        for attempt in range(1, self.command_retries + 1):
            self._check_link()
            try:
                await call()
                return
            except (ActionError, OffboardError) as e:
                result = e.result.name
                if result in _LOST_RESULTS:
                    raise ConnectionLostError(f"{command}: {result}", vehicle=self.name) from e
                log.warning("%s: %s failed (%s), attempt %d/%d", self.name, command, result, attempt,
                            self.command_retries)
                if result in _FINAL_RESULTS or attempt == self.command_retries:
                    raise CommandError(f"{command} failed after {attempt} attempt(s)", vehicle=self.name,
                                       command=command, result=result,
                                       params=tuple(float(p) for p in params)) from e
            await asyncio.sleep(self.retry_delay_s)
        raise CommandError(f"{command} failed", vehicle=self.name, command=command, result=result,
                           params=tuple(float(p) for p in params))


