"""Each vehicle during a search: its ``Flight``, the service's look at every vehicle between steps,
and what is done when one falls silent, is taken out of the planner's control, or goes home.

``wait_for_step`` waits until the search clock (the furthest live vehicle clock) reaches the next
step. Meanwhile it marks lost a vehicle silent for ``lost_after_s`` of *vehicle* time (on the other
vehicles' clocks; alone, its own clock rate times the wall silence) and rejoins one that talks
again, after guided control is restarted; with pacing it holds the bundled fleet near the newest
vehicle time seen. ``keep_control`` acts on a mode the planner did not command (vehicle_watch.py).
``send_home`` sends every vehicle that was told to take off home, and keeps what each link refused.
runtime.py (``sarplanner run``) and node_runtime.py (``sarplanner node``) fly with these; the
service's options and clock are here because these read them.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field
from typing import Protocol

from sarplanner.core.vehicle import Pose, measured_heading_rad
from sarplanner.errors import CommandError, ConnectionLostError, VehicleError
from sarplanner.events import FramesRefused
from sarplanner.mission import Mission, VehicleSpec
from sarplanner.service.journal import SearchJournal
from sarplanner.service.operator import OperatorInbox
from sarplanner.service.pacing import ClockPacer, Pacing
from sarplanner.service.vehicle_watch import watch
from sarplanner.vehicle_port import NORMAL_REFUSALS, Telemetry, Vehicle, VehicleIdentity


class ServiceClock(Protocol):
    """Where the service gets "now" (seconds, the time base of ``Telemetry.received_wall_s``) and how it
    waits; ``WallClock`` for real links, a virtual clock for in-memory vehicles in tests."""

    def now(self) -> float: ...

    async def sleep(self, seconds: float) -> None: ...


class WallClock:
    def now(self) -> float:
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)


WALL_CLOCK = WallClock()
PACE_SILENT_WALL_S = 0.5  # clock seconds: a link not heard this long does not hold the paced fleet back


@dataclass(frozen=True, slots=True, kw_only=True)
class ServiceOptions:
    connect_timeout_s: float = 30.0
    ready_timeout_s: float = 60.0
    takeoff_timeout_s: float = 120.0
    lost_after_s: float = 3.0       # vehicle seconds without telemetry before a vehicle is lost
    lost_min_wall_s: float = 2.0    # a lone vehicle: also this long on the clock (a stalled ground station)
    poll_s: float = 0.002           # clock seconds between looks at the vehicles' clocks
    status_every_steps: int = 10
    transit: bool = True            # fly to the mission's start poses before searching
    transit_timeout_s: float = 600.0  # vehicle seconds; then the search starts where they are
    clock: ServiceClock = WALL_CLOCK
    strict_vehicles: bool = False   # refuse a mission that asks more than a vehicle can do (else clamp)
    on_mode_change: str = "take-back"  # a mode the planner did not command: take-back | lost (vehicle_watch.py)
    max_take_backs: int = 3
    pacer: ClockPacer | None = None  # a vehicle clock the service may hold back (the bundled fleet; pacing.py)
    journal: SearchJournal | None = None  # written before anything is applied; resumed from (journal.py)
    operator: OperatorInbox | None = None  # the operator's reports while it flies (operator.py)
    plan_threads: int = 1           # nodes planning at once (network/team.py): the same decisions for any count
    plan_processes: int = 0         # processes planning a share of the vehicles (plan_pool.py): the same decisions


@dataclass(slots=True)
class VehicleOutcome:
    name: str
    identity: VehicleIdentity | None = None
    took_off: bool = False
    flew_guided: bool = False
    guided_modes: set[str] = field(default_factory=set)
    observations: int = 0
    lost_count: int = 0
    status: str = "connecting"
    final_mode: str | None = None
    error: str | None = None
    take_backs: int = 0                      # guided control restarted after a mode change not commanded
    rejected_frames: dict = field(default_factory=dict)  # refused by the link, by reason
    returned: str | None = None              # sent home during the search: "endurance" (endurance.py)
    endurance: dict | None = None            # what decided it, else the latest estimate of time left
    # rates the geofence changed, by phase and by what it did (Geofence.checked_rate): the search's
    # are the team's count (network/team.py), copied at the end
    fence_overruled: dict = field(default_factory=lambda: {phase: {"moved": 0, "turned_away": 0}
                                                           for phase in ("transit", "search")})

    def summary(self) -> dict:
        ident = self.identity
        return {"name": self.name, "sysid": ident.sysid if ident else None,
                "autopilot": ident.autopilot if ident else None, "airframe": ident.airframe if ident else None,
                "took_off": self.took_off, "flew_guided": self.flew_guided,
                "guided_modes": sorted(self.guided_modes), "observations": self.observations,
                "lost_count": self.lost_count, "status": self.status, "final_mode": self.final_mode,
                "error": self.error, "take_backs": self.take_backs, "rejected_frames": self.rejected_frames,
                "returned": self.returned, "endurance": self.endurance, "fence_overruled": self.fence_overruled}


def relay_status_text(flights: list[Flight], log, t_s: float = 0.0) -> None:
    """Pass on what the vehicles said (STATUSTEXT) to the status output and the event log."""
    for f in flights:
        drain = getattr(f.link, "drain_status_text", None)
        if drain is None:
            continue
        for severity, text in drain():
            log("warning" if severity <= 4 else "info", f"{f.name} says: {text}", t_s)


def pose_from_telemetry(mission: Mission, t: Telemetry) -> Pose:
    """The vehicle's pose in the mission's local frame; heading from the ground track when moving."""
    east, north, _ = mission.datum.to_local(t.lat_deg, t.lon_deg, 0.0)
    return Pose(east_m=east, north_m=north, heading_rad=measured_heading_rad(t.vn_m_s, t.ve_m_s, t.heading_deg),
                alt_m=t.rel_alt_m)


class Flight:
    """One vehicle during the search: its link, its mission entry and what happened to it."""

    def __init__(self, spec: VehicleSpec, link: Vehicle):
        self.spec, self.link = spec, link
        self.outcome = VehicleOutcome(name=spec.name)
        self.clock0: float | None = None   # vehicle clock when the search started
        self.lost = False
        self.grounded = False              # lost for good: down in flight, or its mode taken (keep_control)
        self.lost_why = ""                 # keep_control's reason when it was lost for good
        self.launching = False             # told to take off: sent home whatever happens next
        self.heard_time_s: float | None = None   # its latest telemetry time
        self.heard_at_s = 0.0              # the search clock when that telemetry was new
        self.heard_wall_s = 0.0
        self.heard_wall_lost = -math.inf   # received_wall_s when it was marked lost
        self.launch: Telemetry | None = None  # its telemetry when ready to take off (endurance.py: home, flight time)

    @property
    def name(self) -> str:
        return self.spec.name

    def elapsed(self) -> float | None:
        """Vehicle seconds since the search started, by its latest telemetry."""
        return self.elapsed_at(self.link.telemetry())

    def elapsed_at(self, t: Telemetry | None) -> float | None:
        """Vehicle seconds since the search started, by telemetry ``t``."""
        if t is None or self.clock0 is None:
            return None
        return t.time_s - self.clock0


async def wait_for_step(flights: list[Flight], due_s: float, opts: ServiceOptions, log,
                        pacing: Pacing | None = None) -> None:
    """Wait until the search clock (the furthest live vehicle clock) reaches due_s, watching for
    vehicles that go silent (``lost_after_s`` of vehicle time) or come back; with ``pacing``, the
    vehicles may run only a little past the newest vehicle time seen (pacing.py)."""
    clock = opts.clock

    def heard_live(g: Flight) -> bool:
        return not g.lost and g.heard_time_s is not None

    while True:  # each look is O(vehicles): with a hundred, a look every few ms must stay cheap
        now = clock.now()
        tel = [f.link.telemetry() for f in flights]
        search_clock = max((f.elapsed_at(t) or 0.0 for f, t in zip(flights, tel, strict=True) if not f.lost),
                           default=0.0)
        n_heard_live = sum(map(heard_live, flights))
        for f, t in zip(flights, tel, strict=True):
            was, was_lost = heard_live(f), f.lost
            if t is not None and t.time_s != f.heard_time_s:
                f.heard_time_s, f.heard_at_s, f.heard_wall_s = t.time_s, search_clock, t.received_wall_s
            if was_lost and t is not None and t.received_wall_s > f.heard_wall_lost and not f.grounded:
                await _rejoin(f, log, due_s)
            n_heard_live += heard_live(f) - was
            if was_lost:
                continue
            others = n_heard_live - heard_live(f) > 0  # another live vehicle that has been heard
            if _silence_s(f, others, t, now, search_clock, opts) > opts.lost_after_s:
                n_heard_live -= heard_live(f)
                f.lost = True
                f.heard_wall_lost = t.received_wall_s if t is not None else -math.inf
                f.outcome.lost_count += 1
                f.outcome.status = "lost"
                log("warning", f"{f.name}: no telemetry for {opts.lost_after_s:g} s of vehicle time, marked lost; "
                               "the search goes on without it", due_s)
        relay_status_text(flights, log, due_s)
        if pacing is not None:  # the laggiest link that is still talking (one that fell silent must not stop all)
            seen = [t.time_s for f, t in zip(flights, tel, strict=True) if not f.lost and t is not None
                    and now - t.received_wall_s < PACE_SILENT_WALL_S]
            pacing.follow(min(seen, default=None))
        if not any(not f.lost for f in flights):
            raise ConnectionLostError("every vehicle is lost (silent, or out of the planner's control); "
                                      "ending the search")
        ahead = [e for e in (f.elapsed_at(t) for f, t in zip(flights, tel, strict=True) if not f.lost) if e is not None]
        if ahead and max(ahead) >= due_s:
            return
        await clock.sleep(opts.poll_s)


def _silence_s(f: Flight, others: bool, t: Telemetry | None, now: float, search_clock: float,
               opts: ServiceOptions) -> float:
    """Vehicle seconds since ``f`` was last heard: on the other live vehicles' clocks when there are any
    (a busy ground station stalls them all alike), else its own clock rate times the clock's silence,
    counted only past ``lost_min_wall_s`` (alone, a stalled ground station looks like a silent vehicle)."""
    if t is None:
        return math.inf if f.heard_time_s is not None else 0.0
    if others and f.clock0 is not None:
        return search_clock - f.heard_at_s
    wall = now - t.received_wall_s
    if wall <= opts.lost_min_wall_s:
        return 0.0
    return wall * float(getattr(f.link, "clock_ratio", 1.0) or 1.0)


async def keep_control(f: Flight, t: Telemetry, opts: ServiceOptions, log, t_s: float,
                       pacing: Pacing | None = None) -> None:
    """Act on what the telemetry says about who flies the vehicle (vehicle_watch.py). A take-back
    waits for setpoints to stream for a while of vehicle time, so a held fleet (``pacing``) is let
    run meanwhile: held half a step past the last look, it would wait out its timeout; the next
    look at the vehicles holds it again."""
    verdict = watch(t, on_mode_change=opts.on_mode_change, take_backs=f.outcome.take_backs,
                    max_take_backs=opts.max_take_backs)
    if verdict.action == "ok":
        return
    log("warning", f"{f.name}: {verdict.reason}", t_s)
    if verdict.action == "take_back":
        f.outcome.take_backs += 1
        if pacing is not None:
            pacing.release()
        try:
            await f.link.start_guided(f.spec.platform.vehicle.speed_m_s, f.spec.start.alt_m)
            return
        except (CommandError, VehicleError) as exc:
            log("warning", f"{f.name}: could not take it back ({exc}); marked lost", t_s)
    f.lost = f.grounded = True   # not rejoined when it talks again: it is not ours to fly any more
    f.lost_why = verdict.reason
    f.heard_wall_lost = t.received_wall_s
    f.outcome.lost_count += 1
    f.outcome.status = "lost"


async def _rejoin(f: Flight, log, t_s: float) -> None:
    try:
        await f.link.start_guided(f.spec.platform.vehicle.speed_m_s, f.spec.start.alt_m)
    except (CommandError, VehicleError) as exc:
        log("warning", f"{f.name}: answering again but guided control was refused: {exc}", t_s)
        return
    f.lost = False
    f.outcome.status = "searching"
    log("info", f"{f.name}: back in contact, rejoined the search", t_s)


def emit_refused(flights: list[Flight], emit, t_s: float) -> None:
    """Each link's running totals of refused frames (for the recording), when it has refused any."""
    for f in flights:
        counts = {k: int(v) for k, v in dict(getattr(f.link, "rejected_frames", None) or {}).items() if v}
        if counts:
            emit(FramesRefused(time_s=t_s, link=f.name, counts=counts))


async def send_home(flights: list[Flight], log) -> None:
    async def home(f: Flight) -> None:
        t = f.link.telemetry()
        if f.lost or t is None:
            f.outcome.final_mode = t.mode if t else None
            return
        try:
            await f.link.return_to_launch()
            f.outcome.status = "returning"
            log("info", f"{f.name}: returning to launch")
        except (CommandError, VehicleError) as exc:
            f.outcome.error = str(exc)
            log("error", f"{f.name}: return to launch failed: {exc}")
        t = f.link.telemetry()
        f.outcome.final_mode = t.mode if t else None

    await asyncio.gather(*(home(f) for f in flights if f.outcome.took_off or f.launching), return_exceptions=False)
    for f in flights:  # what each link refused (forged, malformed, flooded), for the summary
        refused = getattr(f.link, "rejected_frames", None) or {}
        f.outcome.rejected_frames = {k: v for k, v in dict(refused).items() if v}
        suspect = {k: v for k, v in f.outcome.rejected_frames.items() if k not in NORMAL_REFUSALS}
        if suspect:
            log("warning", f"{f.name}: refused frames on its link: "
                           + ", ".join(f"{n} {k}" for k, n in suspect.items()))
