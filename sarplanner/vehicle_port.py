"""The vehicle port: what a link to one vehicle reports and what it can be told.

It sits below both sides that meet here, so each imports it and neither imports the other: the
service (``sarplanner.service``) drives vehicles only through this protocol, and the adapters
implement it without knowing the service. Standard library only.

Two implementations sit in the adapters: ``sarplanner.adapters.mavlink.link.PymavlinkVehicle``
(PX4 and ArduPilot, the default) and ``sarplanner.adapters.mavsdk.MavsdkVehicle`` (PX4, through
the MAVSDK offboard API). The service runtime only talks to this protocol, so both behave the
same from the planner's side. Tests use an in-memory fake.

Time: ``Telemetry.time_s`` is the vehicle's own clock (``time_boot_ms``), so a simulator that
runs faster than real time paces the planner; ``received_wall_s`` is when the link last heard
from the vehicle (``time.monotonic()``), for heartbeat-loss detection.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleIdentity:
    """What the first heartbeat says: who the vehicle is and which autopilot family flies it."""

    sysid: int
    autopilot: str  # "px4" | "ardupilot"
    airframe: str   # "plane" | "copter"


@dataclass(frozen=True, slots=True, kw_only=True)
class Telemetry:
    time_s: float            # vehicle clock, seconds since boot
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    rel_alt_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    heading_deg: float       # compass, clockwise from north
    armed: bool
    mode: str                # the autopilot's mode name (OFFBOARD, GUIDED, RTL, HOLD, LOITER, ...)
    in_air: bool
    healthy: bool            # SYS_STATUS: gyro, accel, GPS and pre-arm checks all good
    battery_pct: float | None
    received_wall_s: float   # monotonic wall clock of the latest message from the vehicle


@dataclass(frozen=True, slots=True, kw_only=True)
class PayloadReport:
    """One observation from the vehicle's payload (the TUNNEL message of sarplanner/wire/payload_format.py)."""

    seq: int
    time_s: float            # vehicle clock of the observation
    detected: bool
    lat_deg: float
    lon_deg: float
    rel_alt_m: float


NORMAL_REFUSALS = frozenset({"before_binding", "unknown_message"})
"""Reasons in a link's ``rejected_frames`` that every healthy link has, counted but not warned of:
frames heard while it listens for its autopilot's heartbeat, and its own autopilot's frames of
standard messages newer than the dialect (read by nobody, since they cannot be decoded)."""


class Vehicle(Protocol):
    name: str

    async def connect(self, timeout_s: float) -> VehicleIdentity:
        """Wait for a heartbeat; raise sarplanner.errors.ConnectionLostError on timeout."""
        ...

    def telemetry(self) -> Telemetry | None:
        """The latest state (None before the first position), without blocking."""
        ...

    async def wait_ready(self, timeout_s: float) -> None:
        """Wait until position and health are reported; raise VehicleError with what is missing."""
        ...

    async def take_off(self, alt_m: float) -> None:
        """Arm and climb to alt_m above home, or do nothing if it is already flying."""
        ...

    async def start_guided(self, speed_m_s: float, alt_m: float) -> None:
        """Start streaming setpoints (straight ahead at speed and altitude), then switch to
        OFFBOARD (PX4) or GUIDED (ArduPilot); raise CommandError if refused."""
        ...

    def set_heading_rate(self, turn_rate_rad_s: float) -> None:
        """The planner's decision: hold this heading rate (CCW positive) until the next one."""
        ...

    async def return_to_launch(self) -> None:
        ...

    def drain_payload(self) -> list[PayloadReport]:
        """Payload observations received since the last call."""
        ...

    async def close(self) -> None:
        ...
