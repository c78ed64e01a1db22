"""Events that the offline simulator and the MAVLink service emit while a search runs.

They are plain values (no I/O): recorders (Rerun), progress displays and tests consume them
through ``EventSink``. Both the simulator and the service emit the same events in the same order:
``SearchStarted``, then per step one ``StepRecorded`` (and ``TargetDetected`` /
``LogMessage`` when they happen), then ``SearchEnded``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from sarplanner.core.belief import Belief
from sarplanner.core.grid import Grid
from sarplanner.core.reports import Report
from sarplanner.core.vehicle import Pose


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleSnapshot:
    """One vehicle at one step: where it is, how far its sensor reaches, what it is doing."""

    name: str
    pose: Pose
    footprint_radius_m: float
    status: str = "searching"  # searching | lost | returning (endurance) | landed


@dataclass(frozen=True, slots=True, kw_only=True)
class SearchStarted:
    mission: str
    grid: Grid
    dt_s: float
    vehicle_names: tuple[str, ...]
    prior: Belief
    truth_east_north_m: tuple[float, float] | None = None
    planner: str = ""
    # the mission's geofence (planning.geofence) as plain east/north polygons, for maps
    geofence_east_north_m: tuple[tuple[float, float], ...] | None = None
    no_fly_east_north_m: tuple[tuple[tuple[float, float], ...], ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True)
class StepRecorded:
    """State after step k (k = 1..K) at t = k dt: the console belief and the statistics.

    ``q`` is q_k (eq. 6), ``P`` the cumulative P_k, ``p`` the first-detection p_k. The entropy
    is left to consumers (``belief.entropy_nats()``): it costs a log over the whole grid.
    ``contributions`` maps each vehicle to its own conditional detection probability this step
    (1 - q_k^i, as if it had been the only sensor).
    """

    step: int
    time_s: float
    belief: Belief
    vehicles: tuple[VehicleSnapshot, ...]
    q: float
    P: float
    p: float
    contributions: Mapping[str, float] = field(default_factory=dict)
    truth_east_north_m: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class TargetDetected:
    step: int
    time_s: float
    vehicle: str
    east_m: float
    north_m: float


@dataclass(frozen=True, slots=True, kw_only=True)
class LogMessage:
    time_s: float
    level: str  # "info" | "warning" | "error"
    text: str


@dataclass(frozen=True, slots=True, kw_only=True)
class SearchEnded:
    steps: int
    time_s: float
    detected: bool
    P_final: float


@dataclass(frozen=True, slots=True, kw_only=True)
class FramesRefused:
    """What one link has refused so far (forged, unsigned, malformed, flooded), by reason: running totals."""
    time_s: float
    link: str          # the vehicle's name (its MAVLink link) or "network" (a node's peers)
    counts: dict[str, int]


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleSentHome:
    """A vehicle sent home during the search (``reason`` "endurance": service/endurance.py), with the
    numbers that decided it; the others search on."""
    time_s: float
    vehicle: str
    reason: str
    text: str
    numbers: dict[str, float | str | None] = field(default_factory=dict)


@dataclass(frozen=True, slots=True, kw_only=True)
class OperatorReported:
    """An operator's report (a sighting, a cleared area, a datum: core/reports.py), applied at ``step``
    (vehicle time ``time_s``) as the operator's input number ``seq``; received at ``received_wall`` (UTC)."""
    step: int
    time_s: float
    seq: int
    received_wall: str
    report: Report


Event = (SearchStarted | StepRecorded | TargetDetected | LogMessage | SearchEnded | FramesRefused | VehicleSentHome
         | OperatorReported)


class EventSink(Protocol):
    def __call__(self, event: Event) -> None: ...
