"""The planner service: telemetry in -> search nodes -> heading rates out, over real links.

This is the only asyncio code of sarplanner (DESIGN.md). It flies one mission with one
``Vehicle`` per mission vehicle (pymavlink or MAVSDK links, or a test fake):

1. connect to every vehicle (a heartbeat within ``connect_timeout_s``, else a clear error);
2. wait until each reports position and health, arm and take off (or join one already flying),
   and start guided/offboard control;
3. search: the vehicles' own clocks pace the steps (``dt_s`` of vehicle time each), so an
   accelerated simulator runs the search faster unchanged. At each step every live vehicle's
   pose (from GLOBAL_POSITION_INT and the mission datum) and observation go to the search
   team (one node per vehicle plus the console, as in the offline simulator), and each node's
   heading rate goes back to its vehicle;
4. end at the first detection or the mission's time limit, and send every vehicle home.

Time: the service reads no clock of its own. ``ServiceOptions.clock`` (``WallClock`` by default;
tests give a virtual one) is the time base of ``Telemetry.received_wall_s`` and of every poll; the
search itself is paced by the vehicles' clocks.

Failsafes: a vehicle silent for ``lost_after_s`` of *vehicle* time (measured on the other vehicles'
clocks; alone, its own clock rate times the wall silence) is marked lost and the search goes on
with the others (its node keeps filtering their observations); it rejoins when it talks again,
after guided control is restarted. Any failure while launching sends home every vehicle that was
told to take off, then raises. Cancellation (Ctrl-C) still sends every vehicle home. The
vehicles' STATUSTEXT messages go to the status output and the event log as they arrive.

Each vehicle's ``Flight``, the look at the vehicles between steps (``wait_for_step``), taking a
vehicle back and sending every vehicle home are in flights.py. ``prepare``, ``transit`` and those
work on any list of vehicles; node_runtime.py flies a single vehicle's node (``sarplanner node``)
with them.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import functools
import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sarplanner.core.stats import SearchStats
from sarplanner.core.vehicle import Pose
from sarplanner.errors import ConnectionLostError, MissionError, SarplannerError, VehicleError
from sarplanner.events import (
    EventSink,
    LogMessage,
    SearchEnded,
    SearchStarted,
    TargetDetected,
)
from sarplanner.mission import Mission
from sarplanner.network import LinkFaults
from sarplanner.network.team import SearchTeam
from sarplanner.planning.geofence import outlines
from sarplanner.planning.transit import TransitGuidance
from sarplanner.service import endurance as endurance_watch
from sarplanner.service.flights import (
    Flight,
    ServiceOptions,
    VehicleOutcome,
    emit_refused,
    keep_control,
    pose_from_telemetry,
    send_home,
    wait_for_step,
)
from sarplanner.service.flown_speed import FlownSpeeds, replan_with_flown_speed
from sarplanner.service.limits import PARAMS, PlannedVehicle, derive_limits, plan_vehicle
from sarplanner.service.observations import ObservationSource
from sarplanner.service.operator import apply_operator_inputs
from sarplanner.service.pacing import Pacing
from sarplanner.service.plan_pool import PlanProcesses, TeamSetup
from sarplanner.sim.loop import bound_summary
from sarplanner.vehicle_port import Vehicle


@dataclass(slots=True)
class ServiceResult:
    mission: str
    planner: str
    steps: int
    dt_s: float
    P: list[float]
    detected: bool
    detected_by: str | None
    detection_step: int | None
    start_poses: dict[str, Pose]
    vehicles: list[VehicleOutcome]
    latencies_ms: list[float]
    lateness_s: list[float]  # vehicle seconds between a step falling due and the service taking it
    nodes_identical: bool
    observations_lost: int
    interrupted: bool = False
    planned: dict[str, PlannedVehicle] = field(default_factory=dict)  # the vehicle models flown
    bound: dict = field(default_factory=dict)  # P_bound, P_bound_method (sarplanner.sim.loop.bound_summary)
    pacing: dict = field(default_factory=dict)  # speedup asked and flown (pacing.Pacing.summary)

    def summary(self) -> dict:
        p = np.asarray(self.P)
        lat = sorted(self.latencies_ms)
        return {
            "mission": self.mission, "planner": self.planner, "mode": "mavlink", "steps": self.steps,
            "dt_s": self.dt_s, "P_k": [float(x) for x in p], "P_final": float(p[-1]) if len(p) else 0.0,
            "mttd_s": SearchStats.from_P(p, self.dt_s).mttd_s(),
            "detected": self.detected, "detected_by": self.detected_by, "detection_step": self.detection_step,
            "nodes_identical": self.nodes_identical, "observations_lost": self.observations_lost,
            "interrupted": self.interrupted,
            "start_poses": {n: {"east_m": q.east_m, "north_m": q.north_m, "heading_rad": q.heading_rad,
                                "alt_m": q.alt_m} for n, q in self.start_poses.items()},
            "step_lateness_s": {"median": statistics.median(self.lateness_s) if self.lateness_s else None,
                                "max": max(self.lateness_s) if self.lateness_s else None},
            "step_latency_ms": {"median": statistics.median(lat) if lat else None,
                                "p95": lat[int(0.95 * (len(lat) - 1))] if lat else None,
                                "max": lat[-1] if lat else None},
            "vehicles": [v.summary() for v in self.vehicles],
            "vehicle_limits": {n: p.summary() for n, p in self.planned.items()},
            "pacing": self.pacing,
            **self.bound,
        }


async def run_search(mission: Mission, links: Sequence[Vehicle], *, planner: str | None = None,
                     observations: ObservationSource, options: ServiceOptions | None = None,
                     on_event: EventSink | None = None, on_status: Callable[[str], None] | None = None,
                     faults: LinkFaults | None = None, seed: int = 0) -> ServiceResult:
    """Fly the mission's search with these vehicle links (one per mission vehicle, in order); with
    ``options.journal`` (journal.py) everything the belief is made of is written to it first, and a
    resumed journal's belief is rebuilt (and checked) when the search starts."""
    opts = options or ServiceOptions()
    emit = on_event or (lambda event: None)
    say = on_status or (lambda text: None)
    if len(links) != len(mission.vehicles):
        raise VehicleError(f"the mission has {len(mission.vehicles)} vehicles but {len(links)} links were given")
    flights = [Flight(spec, link) for spec, link in zip(mission.vehicles, links, strict=True)]

    def log(level: str, text: str, t: float = 0.0) -> None:
        emit(LogMessage(time_s=t, level=level, text=text))
        say(text)

    # nothing flies yet: a failure here needs no one sent home
    await connect_all(flights, opts, log)
    planned = await plan_with_vehicle_limits(flights, opts, log)

    def make_team() -> SearchTeam:
        return SearchTeam(grid=mission.grid, prior=mission.prior, motion=mission.motion, dt_s=mission.dt_s,
                          platforms=[f.spec.platform for f in flights],
                          make_planner=lambda: mission.make_planner(planner), faults=faults, seed=seed,
                          fence=mission.geofence, end_step=mission.steps, plan_threads=opts.plan_threads)

    def bound() -> dict:
        return bound_summary(dataclasses.replace(mission.scenario(), platforms=tuple(f.spec.platform for f in flights)))

    team = make_team()
    result = ServiceResult(mission=mission.name, planner=team.planner_name, steps=0, dt_s=mission.dt_s, P=[],
                           detected=False, detected_by=None, detection_step=None, start_poses={},
                           vehicles=[f.outcome for f in flights], latencies_ms=[], lateness_s=[], nodes_identical=True,
                           observations_lost=0, planned=planned, bound=bound())

    pacing = Pacing(opts.pacer, mission.dt_s, log)
    try:
        await prepare(flights, mission, opts, log)
        endurance = endurance_watch.watch_for(mission, flights)  # from take-off: transit and search
        if opts.transit:
            speeds = FlownSpeeds()
            await transit(flights, mission, opts, log, pacing, speeds, endurance=endurance, emit=emit, say=say)
            if plan_with_flown_speeds(flights, result.planned, speeds, log):
                team, result.bound = make_team(), bound()
        if all(f.lost for f in flights) and any(f.outcome.returned for f in flights):
            log("warning", "no vehicle is left to search (sent home for endurance in transit)")
        else:
            with _plan_processes(team, mission, planner, opts, log) as team.remote:
                try:
                    await _search(SearchRun(flights=flights, mission=mission, team=team, source=observations,
                                            opts=opts, result=result, emit=emit, log=log, say=say, pacing=pacing,
                                            endurance=endurance))
                finally:
                    team.remote = None   # its processes end with this block
    except asyncio.CancelledError:
        result.interrupted = True
        log("warning", "interrupted: sending every vehicle home")
    finally:
        pacing.release()
        result.pacing = pacing.summary()
        await send_home(flights, log)
        emit_refused(flights, emit, team.console.step * mission.dt_s)
        fenced = team.fence_summary()
        if fenced is not None:
            for f in flights:
                f.outcome.fence_overruled["search"] = fenced[f.name]
        consensus = team.finish(team.console.step * mission.dt_s)
        result.nodes_identical = consensus.nodes_identical
        result.observations_lost = consensus.observations_lost
        result.P = [float(x) for x in team.stats.P]
        result.steps = len(result.P)
        if opts.journal is not None:
            opts.journal.ended(result.steps, result.detected, result.interrupted)
        emit(SearchEnded(steps=result.steps, time_s=result.steps * mission.dt_s, detected=result.detected,
                         P_final=result.P[-1] if result.P else 0.0))
    return result


@contextlib.contextmanager
def _plan_processes(team: SearchTeam, mission: Mission, planner: str | None, opts: ServiceOptions, log):
    """``opts.plan_processes`` processes planning a share of the vehicles (plan_pool.py), for a shared
    belief and per-node planners (else, or with 0, None: the team plans them all)."""
    if opts.plan_processes < 1 or not team.shared or team.centralised or len(team.platforms) < 2:
        yield None
        return
    setup = TeamSetup(grid=mission.grid, platforms=team.platforms, dt_s=team.dt_s, motion=team.motion,
                      fence=team.fence, end_step=team.end_step,
                      make_planner=functools.partial(mission.make_planner, planner))
    processes = min(opts.plan_processes, len(team.platforms) - 1)
    with PlanProcesses(setup, processes) as pool:
        log("info", f"{len(pool.indices)} of {len(team.platforms)} vehicles planned in {processes} other "
                    f"process{'es' if processes > 1 else ''}")
        yield pool


async def connect_all(flights: list[Flight], opts: ServiceOptions, log) -> None:
    async def connect(f: Flight) -> None:
        if f.outcome.identity is not None:
            return
        f.outcome.identity = await f.link.connect(opts.connect_timeout_s)
        ident = f.outcome.identity
        log("info", f"{f.name}: connected to system {ident.sysid}, {ident.autopilot} {ident.airframe}")
        f.outcome.status = "connected"

    results = await asyncio.gather(*(connect(f) for f in flights), return_exceptions=True)
    failed = [r for r in results if isinstance(r, BaseException)]
    if len(failed) == 1 or any(not isinstance(e, SarplannerError) for e in failed):
        raise failed[0]
    if failed:  # say every vehicle that did not answer, in mission order, not just the first
        raise ConnectionLostError("; ".join(str(e) for e in failed))


async def plan_with_vehicle_limits(flights: list[Flight], opts: ServiceOptions, log) -> dict[str, PlannedVehicle]:
    """Read each vehicle's limits from its parameters and fly the mission's V and u_max where it can,
    else what it can (a warning), or refuse (``strict_vehicles``: MissionError naming the vehicle)."""
    async def one(i: int, f: Flight) -> PlannedVehicle:
        ident = f.outcome.identity
        read = getattr(f.link, "read_params", None)
        limits = None
        if read is not None and ident is not None:
            names = PARAMS.get((ident.autopilot, ident.airframe), ())
            limits = derive_limits(ident.autopilot, ident.airframe, await read(names))
        return plan_vehicle(f.name, f.spec.platform.vehicle, limits)

    planned = await asyncio.gather(*(one(i, f) for i, f in enumerate(flights)))
    refused = []
    for i, (f, p) in enumerate(zip(flights, planned, strict=True)):
        if p.limits is None:
            log("warning", p.report())
        elif p.clamped:
            if opts.strict_vehicles:
                refused.append((i, p))
                continue
            log("warning", f"{p.report()}: planning with {p.planned.speed_m_s:g} m/s and "
                           f"{p.planned.max_turn_rate_rad_s:.3f} rad/s")
        else:
            log("info", p.report())
        f.spec = dataclasses.replace(f.spec, platform=dataclasses.replace(f.spec.platform, vehicle=p.planned))
    if refused:
        i, p = refused[0]
        raise MissionError("; ".join(q.report() for _, q in refused) + " (--strict-vehicles: refused)",
                           key=f"vehicles[{i}].{'speed_m_s' if 'speed' in p.clamped else 'max_turn_rate_rad_s'}")
    return {p.name: p for p in planned}


def plan_with_flown_speeds(flights: list[Flight], planned: dict[str, PlannedVehicle], speeds: FlownSpeeds,
                           log) -> bool:
    """Plan each copter at the speed it held on its approach where that is well below the plan
    (flown_speed.py); True when any vehicle model changed."""
    changed = False
    for f in flights:
        p = planned.get(f.name)
        if p is None:
            continue
        ident = f.outcome.identity
        q = replan_with_flown_speed(p, ident.airframe if ident else None, speeds.held_m_s(f.name))
        if q is None:
            continue
        log("warning", f"{f.name}: held {q.planned.speed_m_s:.1f} m/s on its approach where it was planned at "
                       f"{p.planned.speed_m_s:g} m/s; planning its search with {q.planned.speed_m_s:.1f} m/s")
        planned[f.name] = q
        f.spec = dataclasses.replace(f.spec, platform=dataclasses.replace(f.spec.platform, vehicle=q.planned))
        changed = True
    return changed


async def prepare(flights: list[Flight], mission: Mission, opts: ServiceOptions, log) -> None:
    await connect_all(flights, opts, log)

    async def launch(f: Flight) -> None:
        await f.link.wait_ready(opts.ready_timeout_s)
        f.launch = f.link.telemetry()
        alt = f.spec.start.alt_m
        f.launching = True
        await f.link.take_off(alt)   # bounded by the link's own vehicle-time limits
        f.outcome.took_off = True
        log("info", f"{f.name}: airborne, climbing to {alt:g} m")
        await f.link.start_guided(f.spec.platform.vehicle.speed_m_s, alt)
        f.outcome.status = "searching"
        t = f.link.telemetry()
        log("info", f"{f.name}: under guided control ({t.mode if t else '?'})")

    results = await asyncio.gather(*(launch(f) for f in flights), return_exceptions=True)
    failed = [(f, r) for f, r in zip(flights, results, strict=True) if isinstance(r, BaseException)]
    for f, r in failed:
        f.outcome.status = "failed"
        f.outcome.error = str(r)
        log("error", f"{f.name}: launch failed: {r}")
    if failed:
        f, first = failed[0]
        if isinstance(first, (VehicleError, asyncio.CancelledError)):
            raise first
        raise VehicleError(f"launch failed: {first!r}", vehicle=f.name) from first


async def transit(flights: list[Flight], mission: Mission, opts: ServiceOptions, log,
                  pacing: Pacing | None = None, speeds: FlownSpeeds | None = None, *,
                  endurance: endurance_watch.EnduranceWatch | None = None, emit: EventSink | None = None,
                  say: Callable[[str], None] | None = None) -> None:
    """Fly every vehicle onto its start pose (planning/transit.py), paced by the vehicle clocks.
    The team starts its search together, when the last vehicle arrives, and a plane cannot wait: a
    vehicle that would arrive first flies a longer approach (``TransitGuidance.stretched``), and one
    on its final leg, with room for it before its start, that is early by a whole circle or more flies
    a holding circle that long (``holding_circle``: it comes back onto its start line where it began
    it). Only flight counts as another's time to go, not its circles: a circle flown to wait for one
    vehicle must not make the others wait for it in turn. Who flies each vehicle is watched as in the
    search (``keep_control``), and so is its endurance (``endurance``): a long transit on a low
    battery sends it home (its events at search time 0). Every transit rate passes the mission's
    geofence as the search's do (``Geofence.checked_rate``): the way to the start goes round a no-fly zone
    rather than through it."""
    guidance = TransitGuidance()
    fence = mission.geofence

    def steer(f: Flight, pose: Pose, rate: float) -> None:
        if fence is not None:
            rate, what = fence.checked_rate(f.spec.platform.vehicle, pose, rate, mission.dt_s)
            if what != "allowed":
                counts = f.outcome.fence_overruled["transit"]
                if what == "turned_away" and not counts[what]:
                    log("warning", f"{f.name}: in transit, no heading rate keeps it clear of the geofence "
                                   "(blown off its arc, or launched outside it?): turning away hardest")
                counts[what] += 1
        f.link.set_heading_rate(rate)

    entered = {f.name: False for f in flights}
    arrived = {f.name: False for f in flights}
    circling: dict[str, tuple[int, float, float]] = {}  # step a holding circle ends, its rate, time to go after
    guides: dict[str, TransitGuidance] = {}  # each vehicle's, fixed once it is on its final leg
    for f in flights:
        t = f.link.telemetry()
        if t is None:
            raise VehicleError("no telemetry heard before transit (no position yet)", vehicle=f.name)
        f.clock0, f.heard_time_s = t.time_s, None
    k = 0
    # a lost vehicle is not waited for (one silent or taken out of guided control must not hold the team
    # for the whole timeout); one that answers again flies on to its start, or searches from where it is
    while not all(arrived[f.name] or f.lost for f in flights):
        k += 1
        if k * mission.dt_s > opts.transit_timeout_s:
            late = [f.name for f in flights if not arrived[f.name] and not f.lost]
            log("warning", f"transit: {', '.join(late)} not at the start after {opts.transit_timeout_s:g} s; "
                           "searching from where they are")
            return
        await wait_for_step(flights, k * mission.dt_s, opts, log, pacing)
        poses, tels = {}, {}
        for f in flights:
            t = f.link.telemetry()
            if f.lost or t is None:
                continue
            await keep_control(f, t, opts, log, k * mission.dt_s, pacing)  # a failsafe in transit, as in the search
            if f.lost:
                continue
            pose = pose_from_telemetry(mission, t)
            if endurance is not None and await endurance_watch.check_flight(
                    endurance, f, t, pose, 0.0, emit or (lambda event: None),
                    say or (lambda text: log("warning", text))):
                continue   # sent home: no longer flown to its start
            poses[f.name], tels[f.name] = pose, t
        if k % TRANSIT_REPORT_STEPS == 0:  # long transits show progress (and where a stuck one is)
            log("info", f"transit {k * mission.dt_s:.0f} s: " + ", ".join(_transit_state(f, poses, arrived)
                                                                         for f in flights))
        flight_s = {f.name: circling[f.name][2] if k < circling.get(f.name, (0,))[0] else
                    guidance.time_to_go_s(poses[f.name], f.spec.start, f.spec.platform.vehicle.speed_m_s,
                                          entered=entered[f.name])
                    for f in flights if f.name in poses and not arrived[f.name]}
        last_s = max((s + max(0, circling.get(n, (0,))[0] - k) * mission.dt_s for n, s in flight_s.items()),
                     default=0.0)
        for f in flights:
            if f.name not in poses:
                continue
            pose, start, vehicle = poses[f.name], f.spec.start, f.spec.platform.vehicle
            end, rate, _ = circling.get(f.name, (0, 0.0, 0.0))
            if k < end:  # on a holding circle: it is not over the start until it is back on its line
                steer(f, pose, rate)
                continue
            g = guides.get(f.name) or guidance.stretched(pose, start, vehicle.speed_m_s, last_s)
            if not entered[f.name] and g.entered(pose, start):
                entered[f.name], guides[f.name] = True, g
            if entered[f.name] and not arrived[f.name] and g.arrived(
                    pose, start, reach_m=0.5 * mission.dt_s * vehicle.speed_m_s):
                arrived[f.name] = True
                log("info", f"{f.name}: at the start of its search ({k * mission.dt_s:.0f} s of transit)")
            if entered[f.name] and not arrived[f.name] and speeds is not None:  # straight down its final leg
                speeds.sample(f.name, tels[f.name].vn_m_s, tels[f.name].ve_m_s)
            if entered[f.name] and not arrived[f.name]:
                own_s = flight_s[f.name]
                early_s = max((s for n, s in flight_s.items() if n != f.name), default=0.0) - own_s
                circle = g.holding_circle(vehicle, mission.dt_s, early_s)
                if circle is not None and own_s * vehicle.speed_m_s >= 2.0 * vehicle.speed_m_s / circle[1]:
                    circling[f.name] = (k + circle[0], circle[1], own_s)
                    steer(f, pose, circle[1])
                    continue
            steer(f, pose, g.turn_rate(pose, start, vehicle, entered=entered[f.name]))


TRANSIT_REPORT_STEPS = 30


def warn_turned_away(team: SearchTeam, flights: list[Flight], warned: set[int], log, t_s: float) -> None:
    """Say so the first time the fence found no allowed rate for a searching vehicle (its pose broke the
    invariant: a real vehicle blown off its arc); every such decision is counted in the summary."""
    for i, f in enumerate(flights):
        if i not in warned and team.overruled[i, "turned_away"]:
            warned.add(i)
            log("warning", f"{f.name}: no heading rate keeps it clear of the geofence (blown off its arc?): "
                           "turning away hardest", t_s)


def _transit_state(f: Flight, poses: dict, arrived: dict[str, bool]) -> str:
    if f.lost:
        return f"{f.name} lost"
    if arrived[f.name]:
        return f"{f.name} at its start"
    p = poses.get(f.name)
    if p is None:
        return f"{f.name} no position"
    s = f.spec.start
    return f"{f.name} {math.hypot(p.east_m - s.east_m, p.north_m - s.north_m):.0f} m from its start"


@dataclass(frozen=True, slots=True, kw_only=True)
class SearchRun:
    """What the search loop works with: the flights, the mission and its team, where observations come
    from, the options, the result it fills in, and where events, log lines and status text go."""
    flights: list[Flight]
    mission: Mission
    team: SearchTeam
    source: ObservationSource
    opts: ServiceOptions
    result: ServiceResult
    emit: EventSink
    log: Callable[..., None]
    say: Callable[[str], None]
    pacing: Pacing
    endurance: endurance_watch.EnduranceWatch | None = None  # sends vehicles home (endurance.py)


async def _search(run: SearchRun) -> None:
    flights, mission, team, source, opts = run.flights, run.mission, run.team, run.source, run.opts
    result, emit, log, say, pacing = run.result, run.emit, run.log, run.say, run.pacing
    names = tuple(f.name for f in flights)
    journal = opts.journal  # the final team's belief rebuilt from a resumed one (the step it is at), else 0
    k0 = journal.replay(team) if journal is not None else 0
    if k0 and journal is not None:
        log("info", f"belief at step {k0} rebuilt from the journal, sha256 {journal.replayed_sha256} (as recorded)")
    poses = []
    clocks: dict[str, float] = {}
    for f in flights:
        t = f.link.telemetry()
        if t is None:
            raise VehicleError("no telemetry heard before the search (no position yet)", vehicle=f.name)
        # resumed after step k0: the vehicle clocks count as if the search had started k0 steps ago
        f.clock0, f.heard_time_s = t.time_s - k0 * mission.dt_s, None
        clocks[f.name] = f.clock0
        poses.append(pose_from_telemetry(mission, t))
    result.start_poses = dict(zip(names, poses, strict=True))
    source.start({n: p for n, p in zip(names, poses, strict=True)}, clocks)
    emit(SearchStarted(mission=mission.name, grid=mission.grid, dt_s=mission.dt_s, vehicle_names=names,
                       prior=mission.prior, truth_east_north_m=source.truth_east_north_m(), planner=team.planner_name,
                       **outlines(mission.geofence)))
    for k in range(1, k0 + 1):
        source.observe(k, {}, {})  # a simulated truth moves on to step k0 (with no vehicle, nothing is drawn)
    if journal is not None:
        journal.started(k0, names, poses)
    rates = team.decide(k0, poses, [not f.outcome.returned for f in flights])
    if journal is not None:
        journal.decided(k0, rates)
    for f, u in zip(flights, rates, strict=True):
        if not f.lost:   # one sent home in transit flies home
            f.link.set_heading_rate(u)
    wall0 = opts.clock.now()
    endurance = run.endurance
    turned_away_said: set[int] = set()  # vehicles warned of a turn away from the fence
    for k in range(k0 + 1, mission.steps + 1):
        await wait_for_step(flights, k * mission.dt_s, opts, log, pacing)
        t_in = time.perf_counter()  # a measurement only: how long the planner took
        live = [f for f in flights if not f.lost]
        search_clock = max((f.elapsed() or 0.0) for f in live)
        result.lateness_s.append(search_clock - k * mission.dt_s)
        pacing.step(k, result.lateness_s[-1], opts.clock.now(), search_clock)
        for i, f in enumerate(flights):
            t = f.link.telemetry()
            if t is not None and not f.lost:
                poses[i] = pose_from_telemetry(mission, t)
                if t.mode in ("OFFBOARD", "GUIDED"):
                    f.outcome.flew_guided = True
                    f.outcome.guided_modes.add(t.mode)
                await keep_control(f, t, opts, log, k * mission.dt_s, pacing)
                if endurance is not None and not f.lost:
                    await endurance_watch.check_flight(endurance, f, t, poses[i], k * mission.dt_s, emit, say)
        reports = source.observe(k, {f.name: poses[i] for i, f in enumerate(flights) if f in live},
                                 {f.name: f.link for f in live})
        obs = [team.report(name, step, pose, detected) for name, step, pose, detected in reports]
        for o in obs:
            flights[names.index(o.sender)].outcome.observations += 1
        if journal is not None:
            journal.observed(k, obs)
        if opts.operator is not None:  # the operator's reports since the last step, for this one (operator.py)
            apply_operator_inputs(opts.operator, team, k, emit, log, journal)
        team.observe(obs, now_s=k * mission.dt_s)
        if journal is not None:
            journal.stepped(k, team.console.belief, float(team.stats.P[-1]), names, poses)
        found = next((o for o in obs if o.detected), None)
        if found is None and k < mission.steps:
            rates = team.decide(k, poses, [not f.outcome.returned for f in flights])
            warn_turned_away(team, flights, turned_away_said, log, k * mission.dt_s)
            if journal is not None:
                journal.decided(k, rates)
            for f, u in zip(flights, rates, strict=True):
                if not f.lost:
                    f.link.set_heading_rate(u)
            result.latencies_ms.append(1e3 * (time.perf_counter() - t_in))
        stats = team.stats
        emit(team.step_recorded(k, poses, statuses=[_status(f) for f in flights],
                                truth_east_north_m=source.truth_east_north_m()))
        if k % opts.status_every_steps == 0 or found is not None:
            emit_refused(flights, emit, k * mission.dt_s)
            modes = {f.name: (t.mode if (t := f.link.telemetry()) is not None else "?") for f in flights}
            state = ", ".join(f"{f.name} {_status(f, modes[f.name]).upper()}" for f in flights)
            say(f"step {k}/{mission.steps}  t={k * mission.dt_s:.0f} s (wall {opts.clock.now() - wall0:.1f} s)  "
                f"P_k={float(stats.P[-1]):.3f}  {state}")
        if found is not None:
            result.detected, result.detected_by, result.detection_step = True, found.sender, k
            emit(TargetDetected(step=k, time_s=k * mission.dt_s, vehicle=found.sender,
                                east_m=found.pose.east_m, north_m=found.pose.north_m))
            log("warning", f"{found.sender}: target detected at step {k}", k * mission.dt_s)
            break
        if all(f.lost for f in flights) and any(f.outcome.returned for f in flights):
            log("warning", "no vehicle is left searching (sent home for endurance); ending the search",
                k * mission.dt_s)
            break


def _status(f: Flight, searching: str = "searching") -> str:
    """What a vehicle is doing, for the recording and the status line."""
    if f.outcome.returned:
        return f"returning ({f.outcome.returned})"
    return "lost" if f.lost else searching

