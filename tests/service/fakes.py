"""An in-memory vehicle for service tests: the eqs. 14-18 kinematics on a vehicle clock that runs
``speedup`` times faster than the service clock, behind the service's Vehicle protocol.

The service clock is a ``VirtualClock`` (give the same one to ``ServiceOptions(clock=...)``): time
moves only when the service sleeps, so the tests do not depend on how busy the machine is."""

from __future__ import annotations

import asyncio
import dataclasses
import math

from sarplanner.core.geodesy import LocalFrame, enu_rad_to_compass_deg
from sarplanner.core.vehicle import ConstantSpeedVehicle, Pose
from sarplanner.errors import CommandError, ConnectionLostError, VehicleError
from sarplanner.vehicle_port import Telemetry, VehicleIdentity


class VirtualClock:
    """Service time that moves only when someone sleeps on it."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    async def sleep(self, seconds: float) -> None:
        self.t += max(seconds, 1e-4)
        await asyncio.sleep(0)


class FakeVehicle:
    def __init__(self, name: str, datum: LocalFrame, start: Pose, *, speed_m_s: float, max_turn_rate_rad_s: float,
                 clock: VirtualClock, speedup: float = 20.0, sysid: int = 1, answers: bool = True,
                 refuse_guided: bool = False, params: dict[str, float] | None = None,
                 identity: tuple[str, str] = ("px4", "plane"), battery_full_s: float | None = None):
        self.name = name
        self._datum = datum
        self._model = ConstantSpeedVehicle(speed_m_s=speed_m_s, max_turn_rate_rad_s=max_turn_rate_rad_s)
        self._pose = start
        self._speedup = speedup
        self._sysid = sysid
        self.answers = answers            # False: a vehicle that is switched off (no telemetry)
        self.refuse_guided = refuse_guided
        self.params = params            # None: a link that cannot read parameters
        self._family = identity
        self.mode = "HOLD"
        self.armed = False
        self.in_air = False
        self.u = 0.0
        self.commands: list[str] = []
        self._t = 0.0
        self._clock = clock
        self._wall = clock.now()
        self._last_heard = self._wall
        self.clock_ratio = speedup
        self.status_texts: list[tuple[int, str]] = []
        self.battery_full_s = battery_full_s   # None: a steady 90 %; else drains full-to-empty in this flight time
        self._flown_s = 0.0

    def _advance(self) -> None:
        now = self._clock.now()
        dt = (now - self._wall) * self._speedup
        self._wall = now
        if not self.answers:
            return
        self._last_heard = now
        steps = max(1, int(dt / 0.05))
        if self.in_air:
            self._flown_s += dt
        for _ in range(steps):
            if self.in_air:
                self._pose = self._model.step(self._pose, self.u if self.mode == "OFFBOARD" else 0.0, dt / steps)
        self._t += dt

    async def connect(self, timeout_s: float) -> VehicleIdentity:
        if not self.answers:
            await self._clock.sleep(timeout_s)
            raise ConnectionLostError(f"no heartbeat within {timeout_s:g} s", vehicle=self.name)
        self.connected = True
        return VehicleIdentity(sysid=self._sysid, autopilot=self._family[0], airframe=self._family[1])

    async def read_params(self, names) -> dict[str, float]:
        return {n: self.params[n] for n in names if n in (self.params or {})}

    def telemetry(self) -> Telemetry | None:
        self._advance()
        lat, lon, _ = self._datum.to_geodetic(self._pose.east_m, self._pose.north_m, 0.0)
        v = self._model.speed_m_s if self.in_air else 0.0
        return Telemetry(time_s=self._t, lat_deg=lat, lon_deg=lon, alt_amsl_m=self._pose.alt_m,
                         rel_alt_m=self._pose.alt_m, vn_m_s=v * math.sin(self._pose.heading_rad),
                         ve_m_s=v * math.cos(self._pose.heading_rad), vd_m_s=0.0,
                         heading_deg=enu_rad_to_compass_deg(self._pose.heading_rad), armed=self.armed,
                         mode=self.mode, in_air=self.in_air, healthy=True, battery_pct=self.battery_pct(),
                         received_wall_s=self._last_heard)

    def battery_pct(self) -> float | None:
        """As MAVLink reports it: whole percent."""
        if self.battery_full_s is None:
            return 90.0
        return float(max(0, round(100.0 * (1.0 - self._flown_s / self.battery_full_s))))

    async def wait_ready(self, timeout_s: float) -> None:
        return None

    async def take_off(self, alt_m: float) -> None:
        if not getattr(self, "connected", False):   # as the real links: no commands before connect
            raise VehicleError("not connected (no heartbeat yet)", vehicle=self.name)
        self.commands.append("takeoff")
        self.armed = self.in_air = True
        self._pose = dataclasses.replace(self._pose, alt_m=alt_m)

    async def start_guided(self, speed_m_s: float, alt_m: float) -> None:
        self.commands.append("guided")
        self.guided_speed_m_s = speed_m_s
        if self.refuse_guided:
            raise CommandError("offboard refused", vehicle=self.name, command="DO_SET_MODE", result="DENIED")
        self.mode = "OFFBOARD"

    def set_heading_rate(self, turn_rate_rad_s: float) -> None:
        self.u = turn_rate_rad_s

    async def return_to_launch(self) -> None:
        self.commands.append("rtl")
        self.mode = "RTL"

    def drain_payload(self) -> list:
        return []

    def drain_status_text(self) -> list[tuple[int, str]]:
        out, self.status_texts = self.status_texts, []
        return out

    async def close(self) -> None:
        pass


def fakes_for(mission, clock: VirtualClock, **kw) -> list[FakeVehicle]:
    return [FakeVehicle(v.name, mission.datum, v.start, speed_m_s=v.platform.vehicle.speed_m_s,
                        max_turn_rate_rad_s=v.platform.vehicle.max_turn_rate_rad_s, clock=clock, sysid=i + 1, **kw)
            for i, v in enumerate(mission.vehicles)]
