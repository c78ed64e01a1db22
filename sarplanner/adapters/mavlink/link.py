"""``PymavlinkVehicle``: one MAVLink link to one vehicle, behind the service's ``Vehicle`` protocol.

The protocol state (what the frames mean, what to send, mode tables, the vehicle clock, command
bookkeeping, take-off per family) is ``protocol.VehicleProtocol``, without I/O; this module is the
thin driver that owns the socket (``transport.py``); its frames are read and its stream is sent on
the process's two shared threads (``link_io.py``: a thread per link and direction starved the planner
of a hundred vehicles), and a stream transport (TCP, serial) has a reader thread of its own; all
stopped for this link by ``close()``:

* the reader feeds every decoded frame, with the address it came from, to ``receive_frame``:
  ``VehicleProtocol.receive``, whose ``frame_filter`` is ``vehicle_guard.VehicleLinkGuard``
  (signature with ``signing_key``, binding to one system, then only its autopilot and payload
  components at its address) and then any ``frame_filter`` given. A TUNNEL payload report that
  does not decode is counted in ``payload_rejected``; at most ``MAX_PAYLOAD_QUEUE`` reports wait
  between drains (more are counted in ``payload_dropped``); an exception in a handler is counted
  and logged once per message type, without a traceback. With ``signing_key`` we sign what we send;
* the streamer sends our GCS heartbeat at 1 Hz, asks for the telemetry the planner needs until it
  arrives (SET_MESSAGE_INTERVAL; ArduPilot also REQUEST_DATA_STREAM) and, once ``start_guided``
  ran, the current setpoint of ``setpoints.guided_setpoint`` at the family's period on the
  *vehicle* clock (``SetpointConfig.stream_period_s``: 10 Hz for copters, 5 Hz for the PX4 fixed
  wing's carrot, 2 Hz for ArduPlane's heading command).

Commands are COMMAND_LONG (or COMMAND_INT) with an ACK wait of ``command_timeout_s`` wall seconds;
a refusal is retried after ``retry_s`` of *vehicle* time, ``command_tries`` times (arming: until
``arm_timeout_s`` of vehicle time, the EKF may still be converging), UNSUPPORTED is final at once;
the ``CommandError`` carries what the vehicle said in STATUSTEXT. Waits on the vehicle (ready,
take-off altitude, mode changes) are in vehicle seconds, with a wall cap for a vehicle that died.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sarplanner.adapters.mavlink import setpoints as sp
from sarplanner.adapters.mavlink.link_io import shared_link_io
from sarplanner.adapters.mavlink.protocol import (
    ACCEPTED,
    IN_PROGRESS,
    MAV_COMP_ID_MISSIONPLANNER,
    RESULT_NAMES,
    UNSUPPORTED,
    Step,
    VehicleProtocol,
    command_name,
    mode_name,
)
from sarplanner.adapters.mavlink.transport import FrameParser, Transport, open_transport, parse_connection
from sarplanner.adapters.mavlink.vehicle_guard import VehicleLinkGuard
from sarplanner.errors import CommandError, ConnectionLostError, VehicleError
from sarplanner.vehicle_port import NORMAL_REFUSALS, PayloadReport, Telemetry, VehicleIdentity
from sarplanner.wire.mavlink_frames import is_unknown
from sarplanner.wire.payload_format import ObservationFormatError, decode, is_observation
from sarplanner.wire.signing import FrameAuthenticator, enable_signing, keep_timestamp_current

log = logging.getLogger("sarplanner.mavlink")
MAX_PAYLOAD_QUEUE = 1000   # payload reports between two drains (one per step): a flood is dropped, counted


class PymavlinkVehicle:
    """One vehicle over one MAVLink link (see the module docstring).

    ``url``: a connection string (``parse_connection``). ``sysid``: the vehicle to talk to on a
    shared link (None: the first autopilot heard). ``source_system``/``source_component``: our ids
    (246 / MAV_COMP_ID_MISSIONPLANNER 190; never 255 with 190, which MAVSDK-based nodes drop).
    ``frame_filter``: passed to ``VehicleProtocol`` after the guard (refuse frames before they
    touch the state). ``signing_key``: MAVLink 2 signing, both ways.
    """

    def __init__(self, url: str, *, name: str | None = None, sysid: int | None = None,
                 source_system: int = 246, source_component: int = MAV_COMP_ID_MISSIONPLANNER,
                 command_timeout_s: float = 1.0, command_tries: int = 3, retry_s: float = 2.0,
                 arm_timeout_s: float = 60.0, takeoff_timeout_s: float = 120.0,
                 plane_steering: str = "heading", lookahead_s: float = 8.0, frame_filter=None,
                 signing_key: bytes | None = None) -> None:
        self.url = url
        self.spec = parse_connection(url)
        self.name = name or url
        self.source_system, self.source_component = source_system, source_component
        self.command_timeout_s, self.command_tries, self.retry_s = command_timeout_s, command_tries, retry_s
        self.arm_timeout_s, self.takeoff_timeout_s = arm_timeout_s, takeoff_timeout_s
        self.plane_steering, self.lookahead_s = plane_steering, lookahead_s
        self.guard = VehicleLinkGuard(want_sysid=sysid,
                                      authenticator=FrameAuthenticator(signing_key) if signing_key else None)
        self._frame_source: object = None   # where the frame being received came from

        def accept(msg) -> bool:
            if self.guard.check(msg, self._frame_source, time.monotonic()) is not None:
                return False
            if is_unknown(msg):  # the vehicle's own, of a message the dialect does not define: not read
                self.unknown_messages += 1
                return False
            return frame_filter is None or frame_filter(msg)

        self.proto = VehicleProtocol(want_sysid=sysid, source_system=source_system,
                                     source_component=source_component, frame_filter=accept)
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._transport: Transport | None = None
        self._threads: list[threading.Thread] = []
        self._closed = False
        self._enc = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        if signing_key is not None:
            enable_signing(self._enc, signing_key)
        self._parsers: dict[object, FrameParser] = {}
        self._payload: collections.deque[PayloadReport] = collections.deque()
        self.payload_rejected = 0       # TUNNEL payload reports that did not decode
        self.payload_dropped = 0        # reports beyond MAX_PAYLOAD_QUEUE between two drains
        self._handler_errors_logged: set[str] = set()
        # guidance
        self._integrator = sp.CourseIntegrator()
        self._pending_rate = 0.0
        self._setpoint_cfg: sp.SetpointConfig | None = None
        self._streaming = False
        self._next_hb = self._next_request = 0.0   # stream_tick's schedule (wall clock)
        self.setpoints_sent = 0
        self.telemetry_requests_sent = 0
        self._identified_wall: float | None = None
        self.bad_frames_dropped = 0
        self.unknown_messages = 0       # the bound vehicle's frames of ids the dialect does not define
        self.handler_errors = 0

    @property
    def identity(self) -> VehicleIdentity | None:
        return self.proto.identity

    @property
    def stream_acks(self):
        return self.proto.stray_acks

    # -- lifecycle -----------------------------------------------------------------------------
    def open(self) -> None:
        """Open (bind) the transport now rather than at ``connect``: a VehicleError from an OSError."""
        self._open()

    def _open(self) -> None:
        if self._transport is not None:
            return
        if self._closed:
            raise VehicleError("link is closed", vehicle=self.name)
        try:
            self._transport = open_transport(self.spec)
        except Exception as e:  # noqa: BLE001 - serial errors are not OSErrors
            raise VehicleError(f"cannot open {self.url}: {e}", vehicle=self.name) from e
        # datagram links are read and every link streams on the process's two shared threads
        # (link_io.py); a stream transport's reader waits on reconnections, so it has its own
        shared_link_io().add(self, read=not self._transport.stream)
        if self._transport.stream:
            t = threading.Thread(target=self._read_loop, name=f"mavlink-reader-{self.name}", daemon=True)
            t.start()
            self._threads.append(t)

    def close_sync(self) -> None:
        """Stop serving this link (the shared threads, its own reader) and close the socket; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        shared_link_io().remove(self)
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=3.0)
        self._threads = []
        if self._transport is not None:
            try:
                self._transport.close()
            except Exception:  # noqa: BLE001
                pass

    async def close(self) -> None:
        await asyncio.to_thread(self.close_sync)

    # -- reader --------------------------------------------------------------------------------
    def _read_loop(self) -> None:
        """A stream transport's own reader (datagram links are read by link_io's shared thread)."""
        while not self._stop.is_set():
            self._read_once(0.1)

    def read_socket(self):
        """The datagram socket the shared reader waits on (None: a stream transport, read by its own thread)."""
        tr = self._transport
        return None if tr is None or tr.stream or self._stop.is_set() else getattr(tr, "sock", None)

    def read_ready(self) -> None:
        """The shared reader's call: what has arrived, without waiting."""
        if not self._stop.is_set():
            self._read_once(0.0)

    def _read_once(self, timeout_s: float) -> None:
        tr = self._transport
        if tr is None:  # opened by open() before anything reads
            raise VehicleError("reader started before the link was opened", vehicle=self.name)
        try:
            chunks = tr.recv(timeout_s)
        except Exception:  # noqa: BLE001 - keep listening whatever the socket did
            if not self._stop.is_set():
                self.handler_errors += 1
                if timeout_s:   # a link's own reader: do not spin on a broken socket
                    time.sleep(0.05)
            return
        for data, key in chunks:
            parser = self._parsers.get(key)
            if parser is None:
                if len(self._parsers) > 64:
                    self._parsers.clear()
                parser = self._parsers[key] = FrameParser()
            before = parser.bad_frames
            msgs = parser.feed(data, datagram=not tr.stream, keep_unknown=True)
            self.bad_frames_dropped += parser.bad_frames - before
            for msg in msgs:  # a stream (TCP, serial) has one peer: its address is not checked
                self.receive_frame(msg, None if tr.stream else key)

    def receive_frame(self, msg, source: object) -> None:
        """The frame-in point (the guard, the protocol state, payload reports); never raises."""
        try:
            with self._lock:
                self._frame_source = source
                self.proto.receive(msg, time.monotonic())
                tunnels, self.proto.payload_messages = self.proto.payload_messages, []
            for m in tunnels:
                self._on_tunnel(m)
        except Exception as exc:  # noqa: BLE001 - one odd message must not stop the link
            self.handler_errors += 1
            kind = msg.get_type() if hasattr(msg, "get_type") else type(msg).__name__
            if kind not in self._handler_errors_logged:  # counted; said once per kind, no traceback
                self._handler_errors_logged.add(kind)
                log.warning("%s: cannot handle %s (%s: %s); counting further ones", self.name, kind,
                            type(exc).__name__, exc)

    @property
    def rejected_frames(self) -> dict[str, int]:
        """Frames refused on this link, by reason (the guard's, malformed, the vehicle's own of message
        ids the dialect does not define, bad payload reports, queue full)."""
        return {**self.guard.counts(), "malformed": self.bad_frames_dropped, "unknown_message": self.unknown_messages,
                "payload_invalid": self.payload_rejected, "payload_queue_full": self.payload_dropped,
                "battery_invalid": self.proto.battery_invalid}

    def _on_tunnel(self, msg) -> None:
        if not is_observation(msg.payload_type):
            return
        try:
            obs = decode(msg.payload_type, msg.payload_length, msg.payload)
        except ObservationFormatError:
            self.payload_rejected += 1
            return
        with self._lock:
            if len(self._payload) >= MAX_PAYLOAD_QUEUE:
                self.payload_dropped += 1
                return
            self._payload.append(PayloadReport(seq=obs.seq, time_s=obs.time_s, detected=obs.detected,
                                               lat_deg=obs.lat_deg, lon_deg=obs.lon_deg, rel_alt_m=obs.rel_alt_m))

    # -- sending -------------------------------------------------------------------------------
    def _send(self, msg) -> None:
        tr = self._transport
        if tr is None:
            return
        with self._send_lock:
            keep_timestamp_current(self._enc)
            data = msg.pack(self._enc)
            self._enc.seq = (self._enc.seq + 1) % 256
            if hasattr(tr, "send_only_to"):  # a listening UDP socket: send to the bound vehicle only
                bound = self.guard.bound
                tr.send_only_to = bound[2] if bound is not None and isinstance(bound[2], tuple) else None
            tr.send(data)

    def _now_v(self) -> float | None:
        with self._lock:
            return self.proto.vehicle_now(time.monotonic())

    async def _sleep_vehicle(self, seconds: float) -> None:
        """Sleep ``seconds`` of vehicle time (wall time before the clock is known; at most 10x wall)."""
        t0, w0 = self._now_v(), time.monotonic()
        while True:
            now = self._now_v()
            if (t0 is None or now is None) and time.monotonic() - w0 >= seconds:
                return
            if t0 is not None and now is not None and now - t0 >= seconds:
                return
            if time.monotonic() - w0 >= 10.0 * seconds:
                return
            await asyncio.sleep(0.01)

    async def command(self, command: int, *params: float, frame: int | None = None,
                      name: str | None = None, tries: int | None = None, until_s: float | None = None) -> None:
        """Send a command and wait for ACCEPTED; ``CommandError`` after ``tries`` tries (or until
        ``until_s`` vehicle seconds passed), refusals retried ``retry_s`` vehicle seconds apart."""
        label = name or command_name(command)
        result = "TIMEOUT"
        while True:   # one command of each id in flight at a time
            with self._lock:
                if self.proto.begin_command(command):
                    break
            await asyncio.sleep(0.01)
        t_start, attempt = self._now_v(), 0
        try:
            while True:
                with self._lock:
                    self.proto.clear_ack(command)
                    msg = self.proto.command_msg(command, params, frame, confirmation=min(attempt, 255))
                self._send(msg)
                deadline = time.monotonic() + self.command_timeout_s
                code = None
                while time.monotonic() < deadline:
                    with self._lock:
                        code = self.proto.ack(command)
                    if code == IN_PROGRESS:
                        with self._lock:
                            self.proto.clear_ack(command)
                        code = None
                        deadline = max(deadline, time.monotonic() + 3.0)
                    elif code is not None:
                        break
                    await asyncio.sleep(0.005)
                if code == ACCEPTED:
                    return
                attempt += 1
                result = "TIMEOUT" if code is None else RESULT_NAMES.get(code, str(code))
                if code == UNSUPPORTED:
                    break
                if until_s is not None:
                    now = self._now_v()
                    if t_start is not None and now is not None and now - t_start >= until_s:
                        break
                    if attempt >= 1000:
                        break
                elif attempt >= max(1, tries or self.command_tries):
                    break
                if code is not None:
                    await self._sleep_vehicle(self.retry_s)
        finally:
            with self._lock:
                self.proto.end_command(command)
                said = self.proto.recent_status_text()
        text = f"{label} not accepted" + (f"; the vehicle said: {said}" if said else "")
        raise CommandError(text, vehicle=self.name, command=label, result=result,
                           params=tuple(float(p) for p in params))

    # -- streamer ------------------------------------------------------------------------------
    def stream_tick(self, now: float) -> float:
        """The shared streamer's call (link_io.py): our heartbeat at 1 Hz, the telemetry requests, the
        current setpoint; returns the wall seconds until the next tick."""
        if self._stop.is_set():
            return 1.0
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            try:
                self._send(self.proto.heartbeat_msg())
            except Exception:  # noqa: BLE001
                self.handler_errors += 1
        if now >= self._next_request:
            self._next_request = now + (1.0 if self._identified_wall is None else 2.0)
            self._request_telemetry()
        period_wall = 0.1
        with self._lock:
            cfg = self._setpoint_cfg if self._streaming else None
            ratio = self.proto.clock.ratio
        if cfg is not None:
            try:
                self._stream_once(cfg, now)
            except Exception:  # noqa: BLE001 - keep streaming
                self.handler_errors += 1
                log.exception("%s: setpoint stream", self.name)
            period_wall = cfg.stream_period_s / max(ratio, 1e-3)
            is_command = (cfg.autopilot, cfg.airframe) == ("ardupilot", "plane")
            # at least every 5 ms of wall time: a simulator at speedup 20 still gets 10 Hz of its own time
            period_wall = min(max(period_wall, 0.02 if is_command else 0.005), 0.5 if is_command else 0.2)
        return period_wall

    def _request_telemetry(self) -> None:
        """Ask for the telemetry until it arrives (a few times: a link may drop the first asks)."""
        with self._lock:
            p = self.proto
            if p.identity is None:
                return
            if self._identified_wall is None:
                self._identified_wall = time.monotonic()
                return   # see first what the vehicle sends by itself
            have = p.gpi is not None and p.sys_status is not None and p.gps_raw is not None and (
                p.identity.autopilot == "px4" or p.ekf_flags is not None)
            # heartbeats but no position for 3 s: a vehicle that restarted streams nothing until asked again
            stale = p.gpi_wall is not None and p.hb_wall is not None and p.hb_wall - p.gpi_wall > 3.0
            if have and self.telemetry_requests_sent >= 2 and not stale and not p.unread_stream_heard():
                return
            msgs = p.telemetry_requests()
        for m in msgs:
            self._send(m)
        self.telemetry_requests_sent += 1

    def _stream_once(self, cfg: sp.SetpointConfig, wall_s: float) -> None:
        with self._lock:
            t = self.proto.vehicle_now(wall_s)
            pos = self.proto.position()
            if t is None or pos is None:
                return
            heading = self._integrator.heading_at(t)
            u = self._integrator.turn_rate_rad_s
            msg = self.proto.setpoint_msg(sp.guided_setpoint(cfg, heading, u, pos), int(t * 1000) & 0xFFFFFFFF)
        self._send(msg)
        self.setpoints_sent += 1

    # -- state ---------------------------------------------------------------------------------
    def telemetry(self) -> Telemetry | None:
        with self._lock:
            return self.proto.telemetry()

    @property
    def mode(self) -> str:
        with self._lock:
            return self.proto.mode

    def drain_payload(self) -> list[PayloadReport]:
        with self._lock:
            out = list(self._payload)
            self._payload.clear()
        return out

    def drain_status_text(self) -> list[tuple[int, str]]:
        """(severity, text) of the STATUSTEXT messages received since the last call."""
        with self._lock:
            return self.proto.drain_status_text()

    # -- waits in vehicle time -------------------------------------------------------------------
    async def _wait_for(self, what: str, cond, timeout_s: float, error=None) -> None:
        """Wait until ``cond()`` (called under the lock) holds, for ``timeout_s`` vehicle seconds
        (wall seconds while the vehicle clock is unknown; a vehicle whose clock stopped is given up
        on after 3x the timeout of wall time). ``error()`` says what is still missing."""
        t0, w0 = self._now_v(), time.monotonic()
        while True:
            with self._lock:
                if cond():
                    return
            now, wall = self._now_v(), time.monotonic()
            if t0 is None and now is not None:
                t0 = now - (wall - w0)
            over = (now - t0 >= timeout_s) if (t0 is not None and now is not None) else (wall - w0 >= timeout_s)
            if over or wall - w0 >= 3.0 * timeout_s + 5.0:
                with self._lock:
                    detail = error() if error is not None else ""
                    said = self.proto.recent_status_text()
                raise VehicleError(f"timed out after {timeout_s:g} s waiting for {what}"
                                   + (f": {detail}" if detail else "")
                                   + (f"; the vehicle said: {said}" if said else ""), vehicle=self.name)
            await asyncio.sleep(0.02)

    # -- the Vehicle protocol --------------------------------------------------------------------
    async def connect(self, timeout_s: float) -> VehicleIdentity:
        self._open()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.identity is not None:
                if self.guard.warning:
                    log.warning("%s: %s", self.name, self.guard.warning)
                return self.identity   # the streamer asks for telemetry (after a look at what comes)
            await asyncio.sleep(0.02)
        if self.guard.ambiguous:
            raise VehicleError(f"several autopilots answer on {self.url} (systems "
                               f"{', '.join(map(str, self.guard.ambiguous))}); refusing to guess which one to fly",
                               vehicle=self.name)
        refused = {k: v for k, v in self.rejected_frames.items() if v and k not in NORMAL_REFUSALS}
        raise ConnectionLostError(f"no autopilot heartbeat on {self.url} within {timeout_s:g} s"
                                  + (f" (refused: {refused})" if refused else ""), vehicle=self.name)

    async def wait_ready(self, timeout_s: float) -> None:
        """Position, health and a position estimate (``VehicleProtocol.not_ready``)."""
        def missing() -> str:
            return ", ".join(self.proto.not_ready())

        try:
            await self._wait_for("a position estimate", lambda: not self.proto.not_ready(), timeout_s, missing)
        except VehicleError as e:
            raise VehicleError(f"not ready after {timeout_s:g} s: {missing()}"
                               + (f"; the vehicle said: {self.proto.recent_status_text()}"
                                  if self.proto.recent_status_text() else ""), vehicle=self.name) from e

    def _require_identity(self) -> VehicleIdentity:
        if self.identity is None:
            raise VehicleError("not connected (no heartbeat yet)", vehicle=self.name)
        return self.identity

    async def set_mode(self, name: str, confirm_s: float = 5.0) -> None:
        """DO_SET_MODE, then wait (vehicle time) for the heartbeat to show the mode."""
        self._require_identity()
        with self._lock:
            params = self.proto.set_mode_params(name)
        await self.command(mavlink.MAV_CMD_DO_SET_MODE, *params, name=f"DO_SET_MODE {name}")
        await self._wait_for(f"mode {name}", lambda: self.proto.mode == name, confirm_s,
                             lambda: f"still in {self.proto.mode}")

    async def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> None:
        """PARAM_SET until the vehicle echoes the value."""
        for _ in range(3):
            with self._lock:
                msg = self.proto.param_set_msg(name, value)
            self._send(msg)
            try:
                await self._wait_for(f"parameter {name} = {value:g}",
                                     lambda: name in self.proto.params
                                     and abs(self.proto.params[name] - value) <= 1e-3 * max(1.0, abs(value)),
                                     timeout_s / 3)
                return
            except VehicleError:
                continue
        raise CommandError(f"parameter {name} not set", vehicle=self.name, command=f"PARAM_SET {name}",
                           result="TIMEOUT", params=(float(value),))

    async def read_params(self, names, timeout_s: float = 5.0) -> dict[str, float]:
        """The values of those parameters the vehicle has (PARAM_REQUEST_READ; a name it does not
        have is simply missing from the answer)."""
        names = list(names)
        for _ in range(3):
            with self._lock:
                todo = [n for n in names if n not in self.proto.params]
                msgs = [self.proto.param_request_msg(n) for n in todo]
            if not todo:
                break
            for m in msgs:
                self._send(m)
            try:
                await self._wait_for("parameters", lambda: all(n in self.proto.params for n in names), timeout_s / 3)
            except VehicleError:
                continue
        with self._lock:
            return {n: self.proto.params[n] for n in names if n in self.proto.params}

    async def take_off(self, alt_m: float) -> None:
        self._require_identity()
        # PX4's NAV_TAKEOFF altitude is AMSL, from the home altitude in GLOBAL_POSITION_INT: without
        # one it would go out as NaN and PX4 would climb to MIS_TAKEOFF_ALT (2.5 m) instead
        await self._wait_for("a position (GLOBAL_POSITION_INT) before take-off", lambda: self.proto.gpi is not None,
                             self.takeoff_timeout_s)
        with self._lock:
            flying = self.proto.armed and self.proto.in_air()
            steps = self.proto.takeoff_steps(alt_m)
        if flying:
            return   # join a vehicle that is already flying
        for step in steps:
            await self._run_step(step)
        def where() -> str:
            g = self.proto.gpi
            return f"at {g.relative_alt / 1000.0:.0f} m in {self.proto.mode}" if g is not None else ""

        await self._wait_for(f"take-off to {alt_m:g} m", lambda: self.proto.takeoff_done(alt_m),
                             self.takeoff_timeout_s, where)
        with self._lock:
            climbed = self.proto.climbed(alt_m)
        if not climbed:   # ArduPlane's TAKEOFF ended lower (TKOFF_ALT not taken): climb on in GUIDED
            await self.set_mode("GUIDED")
            a = sp.ardupilot_plane_altitude(alt_m)
            await self.command(a.command, *a.params, frame=a.frame, name="GUIDED_CHANGE_ALTITUDE")
            await self._wait_for(f"climb to {alt_m:g} m", lambda: self.proto.climbed(alt_m),
                                 self.takeoff_timeout_s, where)

    async def _run_step(self, step: Step) -> None:
        if step.kind == "param":
            try:
                await self.set_param(step.name, step.value)
            except CommandError as e:
                if not step.optional:
                    raise
                log.warning("%s; going on without it", e)
        elif step.kind == "mode":
            await self.set_mode(step.name)
        elif step.kind == "arm":
            with self._lock:
                params = self.proto.arm_params()
            await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, *params, name="ARM", until_s=self.arm_timeout_s)
        else:
            await self.command(step.command, *step.params, name=step.name)

    async def start_guided(self, speed_m_s: float, alt_m: float) -> None:
        ident = self._require_identity()
        cfg = sp.SetpointConfig(autopilot=ident.autopilot, airframe=ident.airframe, speed_m_s=speed_m_s,
                                alt_m=alt_m, plane_steering=self.plane_steering, lookahead_s=self.lookahead_s)
        with self._lock:
            self._integrator.reset(*self.proto.measured_course(), self._pending_rate)
            self._setpoint_cfg = cfg
        if ident.autopilot == "px4":
            if ident.airframe == "plane":
                try:
                    await self.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, speed_m_s, -1, name="DO_CHANGE_SPEED")
                except CommandError as e:  # position setpoints still fly at the cruise speed
                    log.warning("%s: %s", self.name, e)
            with self._lock:
                self._streaming = True
                t0 = self.proto.vehicle_now(time.monotonic()) or 0.0
                n0 = self.setpoints_sent
            # PX4 wants the offboard signal for more than a second before the switch
            await self._wait_for("setpoints streaming for 1 s", lambda: (self.proto.vehicle_now(time.monotonic())
                                                                         or 0.0) - t0 >= 1.0
                                 and self.setpoints_sent - n0 >= 5, 10.0)
            await self.set_mode("OFFBOARD")
            return
        await self.set_mode("GUIDED")
        if ident.airframe == "plane":
            s = sp.ardupilot_plane_speed(speed_m_s)
            await self.command(s.command, *s.params, name="GUIDED_CHANGE_SPEED")
            a = sp.ardupilot_plane_altitude(alt_m)
            await self.command(a.command, *a.params, frame=a.frame, name="GUIDED_CHANGE_ALTITUDE")
            with self._lock:
                heading = self._integrator.heading_at(self.proto.vehicle_now(time.monotonic()) or 0.0)
                u = self._integrator.turn_rate_rad_s
                pos = self.proto.position()
            if pos is None:
                raise VehicleError("no position yet: cannot aim the first guided setpoint", vehicle=self.name)
            first = sp.guided_setpoint(cfg, heading, u, pos)
            if not isinstance(first, sp.GuidedCommand):  # an ArduPilot plane is steered by commands
                raise VehicleError(f"expected a guided command for a plane, got {first!r}", vehicle=self.name)
            await self.command(first.command, *first.params, frame=first.frame, name=command_name(first.command))
        with self._lock:
            self._streaming = True

    def set_heading_rate(self, turn_rate_rad_s: float) -> None:
        with self._lock:
            self._pending_rate = float(turn_rate_rad_s)
            self._integrator.decide(self._pending_rate, *self.proto.measured_course())

    async def return_to_launch(self) -> None:
        """RTL, returned once the heartbeat shows it (so the final mode reported is the real one)."""
        self._require_identity()
        with self._lock:
            self._streaming = False
        try:
            await self.set_mode("RTL")
        except CommandError as first:
            try:
                await self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, name="NAV_RETURN_TO_LAUNCH")
            except CommandError:
                raise first from None
            await self._wait_for("mode RTL", lambda: self.proto.mode == "RTL", 5.0,
                                 lambda: f"still in {self.proto.mode}")

    @property
    def vehicle_time_s(self) -> float | None:
        """The vehicle clock now, extrapolated from the latest GLOBAL_POSITION_INT."""
        return self._now_v()

    @property
    def clock_ratio(self) -> float:
        return self.proto.clock.ratio


__all__ = ["FrameParser", "PymavlinkVehicle", "mode_name", "parse_connection"]
