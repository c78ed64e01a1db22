"""The autopilot state machine: arming, modes, takeoff/land/RTL, guided targets, failsafes, battery.

Pure: no sockets, no clocks. The shell calls ``step(dt_s, wall_s)`` at the physics rate and the
command/setpoint handlers in between; every call returns a MAV_RESULT code where MAVLink wants
one. Announcements (mode changes, failsafes) are queued in ``events`` as (severity, text), and
``heartbeat_due`` tells the shell to send an extra HEARTBEAT now (MAVSDK reads mode and armed
state only from heartbeats).

Timeouts (PX4 offboard loss ``COM_OF_LOSS_T``, ArduCopter ``GUID_TIMEOUT``) run on the vehicle
clock, as in real SITL, with one guard for accelerated runs: a link is only "lost" once it has
also been silent for ``min(timeout, 0.5 s)`` of wall time, so a ground station streaming at
wall-clock rates is not cut off by scheduling jitter at --speedup 10.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from sitl.airframe import (
    AirframeState,
    FixedWingAirframe,
    Goto,
    Guidance,
    Heading,
    Idle,
    Land,
    MulticopterAirframe,
    Velocity,
)
from sitl.personality import Behaviour, Mode, Personality, Readiness

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 0, 1, 2, 3, 4


@dataclass(slots=True)
class _Setpoint:
    guidance: Guidance
    is_velocity: bool
    sim_s: float
    wall_s: float


@dataclass(slots=True)
class Autopilot:
    personality: Personality
    airframe: FixedWingAirframe | MulticopterAirframe
    state: AirframeState = field(default_factory=AirframeState)
    battery_full_s: float | None = None    # overrides SIM_BAT_DRAIN when set
    params: dict[str, float] = field(default_factory=dict)
    ready_scale: float = 1.0               # x the measured boot-to-ready times (0: ready at once)
    mode: Mode = field(init=False)
    armed: bool = False
    sim_s: float = 0.0
    wall_s: float = 0.0
    battery_remaining: float = 1.0
    events: list[tuple[int, str]] = field(default_factory=list)
    heartbeat_due: bool = False
    _setpoint: _Setpoint | None = None
    _guided: Guidance | None = None        # ArduPilot GUIDED target (takeoff, reposition, heading)
    _hold: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _hold_radius_m: float | None = None
    _hold_clockwise: bool = True
    _takeoff_alt_m: float = 0.0
    _rtl_phase: str = "climb"
    _speed_m_s: float | None = None
    _landed_since_s: float | None = None
    _battery_failsafe: bool = False
    _sp_failsafe: bool = False
    _takeoff_done: bool = False
    readiness: Readiness = field(init=False)

    def __post_init__(self) -> None:
        self.params = {**self.personality.params, **self.params}
        self.mode = self.personality.mode(self.personality.boot_mode)
        self.readiness = self.personality.readiness.scaled(self.ready_scale)

    # -- boot: GPS fix, EKF using GPS, IMUs settled (vehicle clock) --------------------------------
    @property
    def gps_fix(self) -> bool:
        return self.sim_s >= self.readiness.gps_fix_s

    @property
    def position_estimate(self) -> bool:
        return self.sim_s >= self.readiness.ekf_gps_s

    @property
    def prearm_ok(self) -> bool:
        return self.sim_s >= self.readiness.imu_s and self.position_estimate

    def _arm_refusal(self) -> str | None:
        """Why an ArduPilot vehicle refuses to arm now (its STATUSTEXT), or None."""
        if self.sim_s < self.readiness.imu_s:
            return "Arm: Gyros inconsistent"
        if not self.position_estimate and (self.personality.is_plane or self.behaviour is not Behaviour.MANUAL):
            return "Arm: Need Position Estimate"
        return None

    # -- queries ---------------------------------------------------------------------------------
    @property
    def behaviour(self) -> Behaviour:
        return self.mode.behaviour

    @property
    def landed_state(self) -> int:
        if self.state.on_ground:
            return LANDED_ON_GROUND
        climbing_out = self.behaviour is Behaviour.TAKEOFF and not self._takeoff_done
        if climbing_out or (self._guided is not None and self._taking_off()):
            return LANDED_TAKEOFF
        b = self.behaviour
        if b is Behaviour.LAND or (b is Behaviour.RTL and self._rtl_phase == "land"):
            return LANDED_LANDING
        return LANDED_IN_AIR

    def setpoint_fresh(self, timeout_s: float) -> bool:
        sp = self._setpoint
        if sp is None:
            return False
        return self.sim_s - sp.sim_s <= timeout_s or self.wall_s - sp.wall_s <= min(timeout_s, 0.5)

    # -- commands --------------------------------------------------------------------------------
    def arm(self, arm: bool, force: bool = False) -> int:
        if arm == self.armed:
            return ACCEPTED
        if not arm:
            if not self.state.on_ground and not force:
                return DENIED
            self.armed = False
            if not self.state.on_ground:
                self.state = replace(self.state, up_m=0.0, on_ground=True)
                self._event(SEV_CRITICAL, "Disarmed in flight (forced)")
            else:
                self._event(SEV_INFO, "Disarmed by external command")
            return ACCEPTED
        if self.behaviour in (Behaviour.RTL, Behaviour.LAND) and not force:
            self._event(SEV_CRITICAL, f"Arming denied: not in {self.mode.name}")
            return DENIED
        if self.battery_remaining <= self.low_battery_threshold() and not force:
            self._event(SEV_CRITICAL, "Arming denied: battery low")
            return DENIED
        refusal = None if force or self.personality.is_px4 else self._arm_refusal()
        if refusal is not None:
            self._event(SEV_CRITICAL, refusal)
            return FAILED
        self.armed = True
        self._landed_since_s = None
        self._battery_failsafe = False
        self._event(SEV_INFO, "Armed by external command")
        return ACCEPTED

    def set_mode(self, mode: Mode) -> int:
        if mode.name == self.mode.name:
            return ACCEPTED
        if mode.behaviour is Behaviour.GUIDED and self.personality.is_px4 and not self.setpoint_fresh(
                self.params["COM_OF_LOSS_T"]):
            self._event(SEV_CRITICAL, "Switching to OFFBOARD denied: no offboard signal")
            return DENIED
        if mode.behaviour is Behaviour.TAKEOFF:
            if self.personality.is_arduplane:   # flies once armed, to TKOFF_ALT
                self._enter(mode)
                return ACCEPTED
            return self.takeoff(None)
        self._enter(mode)
        return ACCEPTED

    def takeoff(self, alt_rel_m: float | None) -> int:
        p = self.personality
        if p.is_arduplane:
            return FAILED   # MAV_CMD_NAV_TAKEOFF is for quadplanes only: use TAKEOFF mode
        if not self.armed:
            return DENIED if p.is_px4 else FAILED
        if p.takeoff_mode is None and self.behaviour is not Behaviour.GUIDED:
            return FAILED   # ArduCopter: NAV_TAKEOFF only in GUIDED
        if not self.state.on_ground and p.takeoff_mode is None:
            return FAILED
        if alt_rel_m is None or not math.isfinite(alt_rel_m) or alt_rel_m <= 0.5:
            alt_rel_m = self.params.get("MIS_TAKEOFF_ALT", 30.0 if p.is_plane else 2.5)
        self._takeoff_alt_m = float(alt_rel_m)
        if p.takeoff_mode is None:
            s = self.state
            self._guided = Goto(east_m=s.east_m, north_m=s.north_m, up_m=self._takeoff_alt_m)
            self._setpoint = None
            self._event(SEV_INFO, f"Takeoff to {self._takeoff_alt_m:.1f} m")
        else:
            self._enter(p.mode(p.takeoff_mode))
        return ACCEPTED

    def land(self) -> int:
        if self.personality.land_mode is None:
            return UNSUPPORTED
        if self.state.on_ground:
            return DENIED if not self.armed else ACCEPTED
        self._enter(self.personality.mode(self.personality.land_mode))
        return ACCEPTED

    def return_to_launch(self) -> int:
        if self.state.on_ground:
            return DENIED
        self._enter(self.personality.mode(self.personality.rtl_mode))
        return ACCEPTED

    def reposition(self, east_m: float, north_m: float, up_m: float | None, change_mode: bool,
                   radius_m: float | None = None, clockwise: bool = True) -> int:
        """MAV_CMD_DO_REPOSITION: PX4 holds at the point, ArduPilot flies there in GUIDED."""
        p = self.personality
        if not self.armed or self.state.on_ground:
            return DENIED if p.is_px4 else FAILED
        up = self.state.up_m if up_m is None or not math.isfinite(up_m) else up_m
        target_mode = p.mode(p.hold_mode if p.is_px4 else p.guided_mode)
        if self.mode.name != target_mode.name:
            if not change_mode and not p.is_px4:
                return FAILED
            self._enter(target_mode)
        if p.is_px4:
            self._hold = (east_m, north_m, up)
            self._hold_radius_m, self._hold_clockwise = radius_m, clockwise
        else:
            self._guided = Goto(east_m=east_m, north_m=north_m, up_m=up, loiter_radius_m=radius_m,
                                clockwise=clockwise)
        return ACCEPTED

    def orbit(self, east_m: float, north_m: float, up_m: float | None, radius_m: float) -> int:
        """MAV_CMD_DO_ORBIT: loiter around a point (radius sign: > 0 clockwise)."""
        if self.state.on_ground or not self.armed:
            return DENIED
        up = self.state.up_m if up_m is None or not math.isfinite(up_m) else up_m
        r = abs(radius_m) if math.isfinite(radius_m) and radius_m != 0 else None
        cw = not (math.isfinite(radius_m) and radius_m < 0)
        if self.personality.is_px4:
            return self.reposition(east_m, north_m, up, True, r, cw)
        self._enter(self.personality.mode(self.personality.guided_mode))
        self._guided = Goto(east_m=east_m, north_m=north_m, up_m=up, loiter_radius_m=r, clockwise=cw)
        return ACCEPTED

    def change_speed(self, speed_m_s: float, out_of_range: int = DENIED) -> int:
        """DO_CHANGE_SPEED / GUIDED_CHANGE_SPEED. A non-positive or NaN speed restores the default.
        A plane refuses an airspeed outside its limits (AIRSPEED_MIN/MAX, FW_AIRSPD_MIN/MAX);
        ArduPlane answers DENIED to GUIDED_CHANGE_SPEED and FAILED to DO_CHANGE_SPEED."""
        if not math.isfinite(speed_m_s) or speed_m_s <= 0:
            self._speed_m_s = None
            return ACCEPTED
        if isinstance(self.airframe, FixedWingAirframe) and not (
                self.airframe.min_airspeed_m_s <= speed_m_s <= self.airframe.max_airspeed_m_s):
            return out_of_range
        self._speed_m_s = float(speed_m_s)
        return ACCEPTED

    def guided_change_heading(self, heading_type: int, course_rad: float, lat_accel_m_s2: float) -> int:
        """ArduPlane MAV_CMD_GUIDED_CHANGE_HEADING (43002): only in GUIDED; type 2 cancels."""
        if self.behaviour is not Behaviour.GUIDED:
            return FAILED
        if heading_type == 2:
            s = self.state
            self._guided = Goto(east_m=s.east_m, north_m=s.north_m, up_m=self._guided_alt())
            return ACCEPTED
        if heading_type not in (0, 1) or not math.isfinite(course_rad):
            return DENIED
        acc = lat_accel_m_s2 if math.isfinite(lat_accel_m_s2) and lat_accel_m_s2 > 0 else None
        self._guided = Heading(heading_rad=course_rad, up_m=self._guided_alt(), lat_accel_m_s2=acc)
        return ACCEPTED

    def guided_change_altitude(self, up_m: float) -> int:
        if self.behaviour is not Behaviour.GUIDED:
            return FAILED
        if not math.isfinite(up_m):
            return DENIED
        g = self._guided
        if isinstance(g, (Goto, Heading)):
            self._guided = replace(g, up_m=up_m)
        else:
            s = self.state
            self._guided = Goto(east_m=s.east_m, north_m=s.north_m, up_m=up_m)
        return ACCEPTED

    def set_home_here(self) -> None:
        """Home is the local origin: moving it is not modelled (DO_SET_HOME is accepted as a no-op)."""

    # -- setpoints -------------------------------------------------------------------------------
    def guided_setpoint_sim_s(self) -> float | None:
        """Vehicle time of the newest setpoint while flying guided (None otherwise)."""
        if self.behaviour is Behaviour.GUIDED and self._setpoint is not None:
            return self._setpoint.sim_s
        return None

    def set_setpoint(self, guidance: Guidance, is_velocity: bool) -> None:
        self._setpoint = _Setpoint(guidance, is_velocity, self.sim_s, self.wall_s)
        self._sp_failsafe = False
        if not self.personality.is_px4 and self.behaviour is Behaviour.GUIDED:
            self._guided = None  # ArduCopter: the newest target wins

    # -- physics step ----------------------------------------------------------------------------
    def step(self, dt_s: float, wall_s: float) -> None:
        self.sim_s += dt_s
        self.wall_s = wall_s
        self._check_failsafes()
        cmd = self._guidance()
        was_on_ground = self.state.on_ground
        self.state = self.airframe.step(self.state, cmd, dt_s, self._speed_m_s)
        self._after_step(was_on_ground)
        if self.armed:
            drain_s = self.battery_full_s or self.params.get("SIM_BAT_DRAIN", 1800.0)
            self.battery_remaining = max(0.0, self.battery_remaining - dt_s / max(drain_s, 1e-3))

    def _guidance(self) -> Guidance:
        s, b = self.state, self.behaviour
        if not self.armed:
            return Idle()
        if b is Behaviour.GUIDED:
            target = self._guided_target()
            if s.on_ground and (self.personality.is_plane or not _climbs(target)):
                return Idle()
            return target
        if s.on_ground and b is not Behaviour.TAKEOFF:
            return Idle()
        if b is Behaviour.TAKEOFF:
            if self.personality.is_arduplane:
                if self._takeoff_done:   # TAKEOFF mode loiters at TKOFF_ALT until told otherwise
                    e, n, up = self._hold
                    return Goto(east_m=e, north_m=n, up_m=up, loiter_radius_m=self.params.get("WP_LOITER_RAD"))
                return Heading(heading_rad=s.heading_rad, up_m=self.params["TKOFF_ALT"])
            if self.personality.is_plane:
                return Heading(heading_rad=s.heading_rad, up_m=self._takeoff_alt_m)
            return Goto(east_m=self._hold[0], north_m=self._hold[1], up_m=self._takeoff_alt_m)
        if b is Behaviour.LAND:
            return Land(east_m=self._hold[0], north_m=self._hold[1])
        if b is Behaviour.RTL:
            return self._rtl_guidance()
        e, n, up = self._hold
        return Goto(east_m=e, north_m=n, up_m=up, loiter_radius_m=self._hold_radius_m,
                    clockwise=self._hold_clockwise)

    def _guided_target(self) -> Guidance:
        s = self.state
        if self.personality.is_px4:
            if self._setpoint is not None:
                return self._setpoint.guidance
        else:
            if self._setpoint is not None:
                if not (self._setpoint.is_velocity and not self.setpoint_fresh(self.params["GUID_TIMEOUT"])):
                    return self._setpoint.guidance
                self._setpoint = None   # ArduCopter guided timeout: stop where we are
                self._guided = Goto(east_m=s.east_m, north_m=s.north_m, up_m=s.up_m)
                self._event(SEV_WARNING, "Guided: setpoint timeout, stopping")
            if self._guided is not None:
                return self._guided
        return Goto(east_m=self._hold[0], north_m=self._hold[1], up_m=self._hold[2])

    def _rtl_guidance(self) -> Guidance:
        s = self.state
        rtl_alt = self._rtl_alt()
        d_home = math.hypot(s.east_m, s.north_m)
        if self.personality.is_plane:
            return Goto(east_m=0.0, north_m=0.0, up_m=max(rtl_alt, 30.0))
        if self._rtl_phase == "climb" and s.up_m >= rtl_alt - 0.5:
            self._rtl_phase = "return"
        if self._rtl_phase == "return" and d_home < 1.0:
            self._rtl_phase = "land"
        if self._rtl_phase == "climb":
            return Goto(east_m=s.east_m, north_m=s.north_m, up_m=rtl_alt)
        if self._rtl_phase == "return":
            return Goto(east_m=0.0, north_m=0.0, up_m=max(self._hold[2], rtl_alt))
        return Land(east_m=0.0, north_m=0.0)

    def _after_step(self, was_on_ground: bool) -> None:
        s, b = self.state, self.behaviour
        if b is Behaviour.TAKEOFF and self.personality.is_arduplane:
            if not self._takeoff_done and s.up_m >= self.params["TKOFF_ALT"] - 0.5:
                self._takeoff_done = True
                self._hold = (s.east_m, s.north_m, self.params["TKOFF_ALT"])
                self._event(SEV_INFO, "Takeoff complete")
        elif b is Behaviour.TAKEOFF and s.up_m >= self._takeoff_alt_m - 0.5:
            self._enter(self.personality.mode(self.personality.hold_mode))
            self._event(SEV_INFO, "Takeoff complete")
        if s.on_ground and not was_on_ground and self.armed:
            self._event(SEV_INFO, "Landing detected")
            self._landed_since_s = self.sim_s
        if s.on_ground and self.armed and self._landed_since_s is not None:
            if self.sim_s - self._landed_since_s >= self.params.get("COM_DISARM_LAND", 2.0):
                self.armed = False
                self._landed_since_s = None
                self._event(SEV_INFO, "Disarmed after landing")

    def _check_failsafes(self) -> None:
        p = self.personality
        if (p.is_px4 and self.behaviour is Behaviour.GUIDED and not self._sp_failsafe
                and not self.setpoint_fresh(self.params["COM_OF_LOSS_T"])):
            self._sp_failsafe = True
            self._enter(p.mode(p.hold_mode))
            self._event(SEV_CRITICAL, "Failsafe: offboard signal lost, switching to HOLD")
        if (self.armed and not self.state.on_ground and not self._battery_failsafe
                and self.battery_remaining <= self.low_battery_threshold()):
            self._battery_failsafe = True
            if self.behaviour not in (Behaviour.RTL, Behaviour.LAND):
                self._enter(p.mode(p.rtl_mode))
            self._event(SEV_CRITICAL, f"Failsafe: battery low ({100 * self.battery_remaining:.0f}%), "
                                      "returning to launch")

    # -- helpers ---------------------------------------------------------------------------------
    def _enter(self, mode: Mode) -> None:
        s = self.state
        self.mode = mode
        self.heartbeat_due = True
        self._hold = (s.east_m, s.north_m, s.up_m)
        self._hold_radius_m, self._hold_clockwise = None, True
        self._rtl_phase = "climb"
        self._takeoff_done = False
        if mode.behaviour is Behaviour.TAKEOFF and self.personality.is_arduplane:
            self._event(SEV_INFO, f"Takeoff to {self.params['TKOFF_ALT']:.0f}m")
        if mode.behaviour is Behaviour.GUIDED:
            self._guided = None
            if self.personality.is_plane and not self.personality.is_px4:
                self._guided = Goto(east_m=s.east_m, north_m=s.north_m, up_m=s.up_m)
        self._event(SEV_INFO, f"Mode {mode.name}")

    def _event(self, severity: int, text: str) -> None:
        self.events.append((severity, text[:50]))

    def _taking_off(self) -> bool:
        g = self._guided
        return (self.behaviour is Behaviour.GUIDED and isinstance(g, Goto) and self._setpoint is None
                and self._takeoff_alt_m > 0 and self.state.up_m < self._takeoff_alt_m - 0.5
                and g.up_m == self._takeoff_alt_m)

    def _guided_alt(self) -> float:
        g = self._guided
        return g.up_m if isinstance(g, (Goto, Heading)) else self.state.up_m

    def _rtl_alt(self) -> float:
        if self.personality.is_px4:
            return self.params["RTL_RETURN_ALT"]
        if self.personality.is_plane:
            return self.params["RTL_ALTITUDE"]
        return self.params["RTL_ALT"] / 100.0

    def low_battery_threshold(self) -> float:
        if self.personality.is_px4:
            return self.params.get("BAT_LOW_THR", 0.15)
        return self.params.get("BATT_LOW_PCT", 15.0) / 100.0


def _climbs(g: Guidance) -> bool:
    if isinstance(g, Velocity):
        return g.vu_m_s > 0.1 or (g.up_m is not None and g.up_m > 0.5)
    return isinstance(g, Goto) and g.up_m > 0.5
