"""One vehicle's search node in its own process, as on that aircraft's companion computer
(``sarplanner node``): its vehicle over a MAVLink link, the other nodes over UDP MAVLink.

The story (the service's pieces for one vehicle, runtime.py):

1. connect to the vehicle, wait until it is ready, take off, start guided control, and fly onto
   the mission's start pose (transit);
2. search, paced by the vehicle's own clock (``dt_s`` of vehicle time per step). Per step k: the
   pose from telemetry; the node's own observation (virtual sensor, expected-mode miss or the
   payload) goes into its node at once and out to every peer; the messages received meanwhile
   are handled by the node's ``Endpoint`` (observations into the log, adverts answered with
   requests, requests with the observations asked for); the node applies step k; it advertises
   its log; it predicts, and its planner picks its own heading rate u_k;
3. end at the horizon or the first detection (its own or a peer's), and send the vehicle home;
4. quiet down: keep handling messages and advertising every ``advert_period_s`` wall seconds until
   every peer's latest advert equals this node's own log summary and has for ``quiet_s`` wall
   seconds (or ``max_quiet_s`` passed), then re-filter what came late and report.

Step numbers are each node's own (its search clock starts when its own transit ends); nodes do
not synchronise their step clocks, so with a drifting target a peer's observation is predicted
with the receiving node's step index for it. Only the planners that declare ``runs_on_node`` run
here: greedy (each node plans for its own vehicle on its own belief), horizon (each node plans the
whole team on its own belief and flies its own first piece; nodes with the same belief compute the
same plan) and formation (lanes fixed from the mission's start poses, so every node computes the
same ones); the others are refused.
"""

from __future__ import annotations

import asyncio
import hashlib
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from sarplanner.core.belief import Belief, Predictor
from sarplanner.core.vehicle import Pose
from sarplanner.errors import ConnectionLostError, MissionError, VehicleError
from sarplanner.mission import Mission
from sarplanner.network.bus import LinkFaults
from sarplanner.network.node import SearchNode
from sarplanner.network.observation import LikelihoodCache, Observation, OperatorInput
from sarplanner.network.sync import Advert, Endpoint, Message
from sarplanner.planning.base import PlanRequest, decide
from sarplanner.planning.registry import PLANNERS
from sarplanner.service import endurance as endurance_watch
from sarplanner.service.flights import (
    Flight,
    ServiceOptions,
    keep_control,
    pose_from_telemetry,
    send_home,
    wait_for_step,
)
from sarplanner.service.observations import ObservationSource
from sarplanner.service.runtime import prepare, transit
from sarplanner.vehicle_port import Vehicle


def node_planners() -> tuple[str, ...]:
    """The planners that declare they run one copy per vehicle (``runs_on_node``), in registry order."""
    return tuple(name for name, factory in PLANNERS.items() if getattr(factory, "runs_on_node", False))


@dataclass(frozen=True, slots=True, kw_only=True)
class NodeOptions:
    service: ServiceOptions = ServiceOptions()
    quiet_s: float = 3.0          # wall seconds of agreement with every peer before stopping
    max_quiet_s: float = 60.0     # wall seconds of quieting down at most (a peer may be gone)
    advert_period_s: float = 0.1  # wall seconds between adverts while quieting down


class Peers(Protocol):
    """The transport between nodes, as the node sees it (adapters/mavlink/peers.py: UdpPeers)."""

    def send(self, message: Message, to: str | None = None) -> None: ...

    def poll(self) -> list[tuple[Message, str | None]]: ...

    def counters(self, vehicle_s: float | None = None) -> Mapping: ...


@dataclass(slots=True)
class NodeResult:
    name: str
    mission: str
    planner: str
    node: SearchNode
    endpoint: Endpoint
    dt_s: float
    steps: int = 0
    made: int = 0
    detected_by: str | None = None
    detection_step: int | None = None
    quiet_wall_s: float = 0.0
    agreed: bool = False          # every peer advertised exactly this node's log at the end
    interrupted: bool = False
    error: str | None = None
    final_mode: str | None = None
    flew_guided: bool = False
    search_wall_s: float = 0.0
    bandwidth: dict = field(default_factory=dict)
    rejected_frames: dict = field(default_factory=dict)  # frames from the network refused, by reason
    vehicle_rejected_frames: dict = field(default_factory=dict)  # refused on the link to our vehicle
    returned: str | None = None   # sent home during the search: "endurance" (endurance.py)
    endurance: dict | None = None  # what decided it, else the latest estimate of time left

    def state(self) -> dict:
        """What ``--state-out`` writes: enough to check consensus and rebuild the central belief."""
        node = self.node
        obs = sorted(node.log.lookup(node.log.ids()), key=lambda o: (o.sender, o.seq))
        return {
            "node": self.name, "mission": self.mission, "planner": self.planner, "steps": node.step,
            "dt_s": self.dt_s, "q_history": list(node.q_history), "made": self.made,
            "observation_ids": [list(o.id) for o in obs], "too_late": sorted(list(i) for i in node.too_late),
            "observations": [observation_to_json(o) for o in obs if isinstance(o, Observation)],
            "belief_sha256": belief_digest(node.belief), "outside_mass": node.belief.outside_mass,
            "refilters": node.refilters, "duplicates_ignored": self.endpoint.duplicates,
            "detected_by": self.detected_by, "detection_step": self.detection_step, "agreed": self.agreed,
            "quiet_wall_s": self.quiet_wall_s, "search_wall_s": self.search_wall_s,
            "interrupted": self.interrupted, "error": self.error, "final_mode": self.final_mode,
            "flew_guided": self.flew_guided, "bandwidth": self.bandwidth, "rejected_frames": self.rejected_frames,
            "vehicle_rejected_frames": self.vehicle_rejected_frames, "returned": self.returned,
            "endurance": self.endurance,
        }


def belief_digest(belief: Belief) -> str:
    return hashlib.sha256(belief.pdf.tobytes()).hexdigest()


def observation_to_json(o: Observation) -> dict:
    p = o.pose
    return {"sender": o.sender, "seq": o.seq, "step": o.step, "sensor_id": o.sensor_id, "detected": o.detected,
            "east_m": p.east_m, "north_m": p.north_m, "alt_m": p.alt_m, "heading_rad": p.heading_rad}


def observation_from_json(d: dict) -> Observation:
    return Observation(sender=d["sender"], seq=d["seq"], step=d["step"], sensor_id=d["sensor_id"],
                       detected=d["detected"], pose=Pose(east_m=d["east_m"], north_m=d["north_m"], alt_m=d["alt_m"],
                                                         heading_rad=d["heading_rad"]))


def node_for(mission: Mission, name: str) -> SearchNode:
    """A node on the mission's prior, drift and sensor models (what every node, and a central
    belief rebuilt from all observations, starts from)."""
    predictor = Predictor(mission.grid, mission.motion.kernel(mission.grid.cell_m, mission.dt_s))
    cache = LikelihoodCache(mission.sensors)  # by sensor name: the sensor id node messages carry
    return SearchNode(name, mission.prior, predictor, cache)


def node_planner(mission: Mission, planner: str | None, index: int) -> tuple[str, Callable[..., float]]:
    """(planner name, plan(step, poses, belief) -> this vehicle's heading rate); only decentralised
    planners (MissionError otherwise)."""
    p = mission.make_planner(planner)
    if not p.runs_on_node:
        raise MissionError(f"planner {p.name!r} decides for every vehicle jointly on one belief and cannot run "
                           f"one node per vehicle; choose one of {', '.join(node_planners())}",
                           key="mission.planner", source=mission.source)
    platforms = tuple(v.platform for v in mission.vehicles)
    controlled = (index,) if not p.centralised else tuple(range(len(platforms)))

    def request(step: int, poses: tuple[Pose, ...], belief: Belief) -> PlanRequest:
        return PlanRequest(belief=belief, step=step, dt_s=mission.dt_s, poses=poses, platforms=platforms,
                           controlled=controlled, motion=mission.motion, fence=mission.geofence,
                           end_step=mission.steps)

    if p.centralised:  # formation: fix its lanes from the mission's start poses, the same on every node
        p.plan(request(0, tuple(v.start for v in mission.vehicles), mission.prior))

    def plan(step: int, poses: tuple[Pose, ...], belief: Belief) -> float:
        return decide(p, request(step, poses, belief))[index]

    return p.name, plan


async def run_node(mission: Mission, vehicle: str, link: Vehicle, peers: Peers, *, source: ObservationSource,
                   planner: str | None = None, options: NodeOptions | None = None,
                   on_status: Callable[[str], None] | None = None,
                   on_clock: Callable[[float], None] | None = None) -> NodeResult:
    """Fly this vehicle's part of the search as its own node (the module docstring's story).
    ``on_clock`` is told the search's vehicle seconds at each step (for timed link faults); with
    ``options.service.journal`` (journal.py) what the node receives is written to it before it is
    applied, and a resumed journal's belief is rebuilt (and checked) before the vehicle is flown."""
    opts = options or NodeOptions()
    say = on_status or (lambda text: None)
    names = [v.name for v in mission.vehicles]
    if vehicle not in names:
        raise MissionError(f"no vehicle {vehicle!r} in the mission; it has {', '.join(names)}",
                           key="vehicles", source=mission.source)
    index = names.index(vehicle)
    planner_name, plan = node_planner(mission, planner, index)
    node = node_for(mission, vehicle)
    endpoint = Endpoint(node)
    result = NodeResult(name=vehicle, mission=mission.name, planner=planner_name, node=node, endpoint=endpoint,
                        dt_s=mission.dt_s)
    flight = Flight(mission.vehicles[index], link)

    def log(level: str, text: str, t: float = 0.0) -> None:
        say(f"{vehicle}: {text}" if not text.startswith(vehicle) else text)

    journal = opts.service.journal
    k0 = journal.replay_node(node) if journal is not None else 0
    if k0 and journal is not None:
        log("info", f"belief at step {k0} rebuilt from the journal, sha256 {journal.replayed_sha256} (as recorded)")

    try:
        await prepare([flight], mission, opts.service, log)
        endurance = endurance_watch.watch_for(mission, [flight])  # from take-off: transit and search
        if opts.service.transit:
            await transit([flight], mission, opts.service, log, endurance=endurance)
        if flight.outcome.returned:
            log("warning", "sent home for endurance in transit: this node does not search")
        else:
            await _search(mission, index, flight, node, endpoint, peers, source, plan, opts, result, log, on_clock,
                          endurance)
    except asyncio.CancelledError:
        result.interrupted = True
        log("warning", "interrupted: sending the vehicle home")
    except (ConnectionLostError, VehicleError) as exc:
        result.error = str(exc)
        log("error", f"search ended: {exc}")
    finally:
        await send_home([flight], log)
        result.final_mode = flight.outcome.final_mode
        result.vehicle_rejected_frames = dict(flight.outcome.rejected_frames)
        result.flew_guided = flight.outcome.flew_guided
        result.returned, result.endurance = flight.outcome.returned, flight.outcome.endurance
        t0 = time.monotonic()
        result.agreed = await _quiet_down(node, endpoint, peers, [n for n in names if n != vehicle], opts)
        result.quiet_wall_s = time.monotonic() - t0
        node.catch_up()
        result.steps = node.step
        result.bandwidth["total"] = dict(peers.counters(vehicle_s=node.step * mission.dt_s or None))
        result.rejected_frames = dict(result.bandwidth["total"].get("rejected_frames", {}))
        if any(result.rejected_frames.values()):
            log("warning", "refused frames from the network: " + ", ".join(
                f"{n} {reason}" for reason, n in result.rejected_frames.items() if n))
        if journal is not None:
            journal.ended(node.step, result.detected_by is not None, result.interrupted)
        log("info", f"done: {node.step} steps, {len(node.log)} observations held, peers agree: {result.agreed}")
    return result


async def _search(mission: Mission, index: int, flight: Flight, node: SearchNode, endpoint: Endpoint, peers: Peers,
                  source: ObservationSource, plan, opts: NodeOptions, result: NodeResult, log, on_clock,
                  endurance: endurance_watch.EnduranceWatch | None) -> None:
    name, link, dt = flight.name, flight.link, mission.dt_s
    names = [v.name for v in mission.vehicles]
    journal = opts.service.journal
    k0 = journal.last_step if journal is not None else 0  # resumed: the step its replay reached
    sensor_id = mission.vehicles[index].sensor  # carried in every observation (node_codec.py)
    t = link.telemetry()
    if t is None:
        raise VehicleError("no telemetry heard before the search (no position yet)", vehicle=name)
    flight.clock0 = t.time_s
    flight.clock0 -= k0 * dt  # resumed after step k0: its clock counts as if started k0 steps ago
    pose = pose_from_telemetry(mission, t)
    poses = [v.start for v in mission.vehicles]  # peers: their latest observation's pose once known
    poses[index] = pose
    latest: dict[str, int] = {}
    for sender, n in node.log.ids():  # resumed: what the journal held
        latest[sender] = max(latest.get(sender, 0), n)
    seq = latest.pop(name, 0)
    source.start({name: pose}, {name: flight.clock0})
    for k in range(1, k0 + 1):
        source.observe(k, {}, {})  # a simulated truth moves on to step k0 (with no vehicle, nothing is drawn)
    if journal is not None:
        journal.started(k0, names, poses)
    rate = plan(k0, tuple(poses), node.predict())
    if journal is not None:
        journal.decided(k0, [rate])
    link.set_heading_rate(rate)
    wall0 = time.monotonic()
    counters0 = dict(peers.counters())
    for k in range(k0 + 1, mission.steps + 1):
        await wait_for_step([flight], k * dt, opts.service, log)
        if on_clock:
            on_clock(k * dt)
        t = link.telemetry()
        if t is not None:
            poses[index] = pose_from_telemetry(mission, t)
            flight.outcome.flew_guided |= t.mode in ("OFFBOARD", "GUIDED")
            await keep_control(flight, t, opts.service, log, k * dt)
            if flight.grounded:
                raise VehicleError(f"out of the planner's control: {flight.lost_why}", vehicle=name)
            # sent home: this node stops planning; its observations stay with its peers, who search on
            if endurance is not None and await endurance_watch.check_flight(
                    endurance, flight, t, poses[index], k * dt, lambda event: None, lambda text: log("warning", text)):
                break
        found = None
        own = []
        for _, step, p, detected in source.observe(k, {name: poses[index]}, {name: link}):
            if any(o.sender == name for o in node.log.at_step(step)):
                continue  # resumed: made before the restart (and maybe sent): not made again
            seq += 1
            own.append(Observation(sender=name, seq=seq, step=step, pose=p, sensor_id=sensor_id, detected=detected))
        if journal is not None:
            journal.observed(k, own)  # before anyone has it
        for obs in own:
            node.receive(obs)
            peers.send(obs)
            result.made += 1
            found = found or (obs if obs.detected else None)
        operator_inputs: list[OperatorInput] = []
        received = exchange(endpoint, peers, operator_inputs)
        if journal is not None:
            journal.observed(k, received)
            if operator_inputs:
                journal.operated(k, operator_inputs)
        for obs in received:
            if obs.sender != name and obs.seq > latest.get(obs.sender, 0):
                latest[obs.sender] = obs.seq
                poses[names.index(obs.sender)] = obs.pose
            found = found or (obs if obs.detected else None)
        node.apply_observations()
        if journal is not None:
            journal.stepped(k, node.belief, 1 - math.prod(node.q_history), names, poses)
        peers.send(endpoint.advert())
        if k % opts.service.status_every_steps == 0:
            log("info", f"step {k}/{mission.steps} (wall {time.monotonic() - wall0:.1f} s), "
                        f"{len(node.log)} observations held, P_k={1 - math.prod(node.q_history):.3f}")
        if found is not None:
            result.detected_by, result.detection_step = found.sender, found.step
            log("warning", f"target detected by {found.sender} at step {found.step}")
            break
        if k < mission.steps:
            rate = plan(k, tuple(poses), node.predict())
            if journal is not None:
                journal.decided(k, [rate])
            link.set_heading_rate(rate)
    result.search_wall_s = time.monotonic() - wall0
    result.bandwidth["search"] = rates_between(counters0, dict(peers.counters()), vehicle_s=node.step * dt,
                                               wall_s=result.search_wall_s)


COUNTED = ("bytes_sent", "frames_sent", "messages_sent", "bytes_received", "frames_received", "messages_received")


def rates_between(before: Mapping, after: Mapping, *, vehicle_s: float, wall_s: float) -> dict:
    """What went over the links between two ``counters()`` snapshots, and per second of vehicle
    and of wall time."""
    out: dict = {"vehicle_s": vehicle_s, "wall_s": wall_s}
    for key in COUNTED:
        n = after[key] - before[key]
        out[key] = n
        out[f"{key}_per_vehicle_s"] = n / vehicle_s if vehicle_s > 0 else None
        out[f"{key}_per_wall_s"] = n / wall_s if wall_s > 0 else None
    return out


def exchange(endpoint: Endpoint, peers: Peers, operator_inputs: list[OperatorInput] | None = None
             ) -> list[Observation]:
    """Handle every message received so far and send the replies; returns the new observations (and
    adds the new operator inputs, relayed by a peer, to ``operator_inputs``)."""
    new = []
    for message, _to in peers.poll():
        if isinstance(message, Observation) and message.id not in endpoint.node.log:
            new.append(message)
        if isinstance(message, OperatorInput) and operator_inputs is not None and message.id not in endpoint.node.log:
            operator_inputs.append(message)
        for out in endpoint.handle(message, message.sender):
            peers.send(out.message, to=out.to)
    return new


async def _quiet_down(node: SearchNode, endpoint: Endpoint, peers: Peers, others: list[str],
                      opts: NodeOptions) -> bool:
    """Advertise and answer until every peer's latest advert equals our summary for quiet_s."""
    heard: dict[str, dict] = {}
    start = time.monotonic()
    agreed_since: float | None = None
    last_advert = -math.inf
    while True:
        for message, _to in peers.poll():
            if isinstance(message, Advert) and message.sender != node.name:
                merged = heard.setdefault(message.sender, {})  # an advert of many senders comes in parts
                merged.update(message.summary)
            for out in endpoint.handle(message, message.sender):
                peers.send(out.message, to=out.to)
        now = time.monotonic()
        if now - last_advert >= opts.advert_period_s:
            peers.send(endpoint.advert())
            last_advert = now
        mine = node.log.summary()
        agreed = all(heard.get(p) == mine for p in others)
        agreed_since = (agreed_since or now) if agreed else None
        if agreed_since is not None and now - agreed_since >= opts.quiet_s:
            return True
        if now - start >= opts.max_quiet_s:
            return False
        await asyncio.sleep(0.01)


@dataclass(frozen=True, slots=True, kw_only=True)
class NodeRequest:
    """``sarplanner node`` put together: one vehicle, its link, its peers."""

    mission: Mission
    vehicle: str
    connect: str
    peers: tuple[str, ...]
    signing_key: bytes                   # the team's 32-byte MAVLink 2 signing key (mandatory)
    vehicle_signing_key: bytes | None = None  # signing on the link to this node's own vehicle
    listen: str | None = None            # default 127.0.0.1:(14600 + sysid)
    planner: str | None = None
    mode: str = "truth"                  # truth | expected (every report a miss)
    observations: str = "virtual"        # virtual (telemetry + hidden truth) | payload (the vehicle's TUNNEL)
    seed: int = 0
    faults: LinkFaults | None = None
    options: NodeOptions = NodeOptions()
    state_out: Path | None = None


NODE_PORT_BASE = 14600


def default_listen(sysid: int) -> str:
    return f"127.0.0.1:{NODE_PORT_BASE + sysid}"  # loopback unless the operator opens it with --listen


SEQ_SLACK = 16  # observations a node may number beyond one per step (none today)


def limits_for_mission(mission: Mission):
    """What a valid node message of this mission can carry: positions within one grid size of
    the grid, altitudes 0..10 km, steps of the horizon, one observation per vehicle and step."""
    from sarplanner.adapters.mavlink.node_codec import NodeLimits

    g = mission.grid
    margin = max(g.east_m - g.west_m, g.north_m - g.south_m)
    return NodeLimits(max_seq=mission.steps + SEQ_SLACK, max_step=mission.steps,
                      east_m=(g.west_m - margin, g.east_m + margin), north_m=(g.south_m - margin, g.north_m + margin),
                      alt_m=(-100.0, 10_000.0))


def fly_node(request: NodeRequest, *, on_status: Callable[[str], None] | None = None) -> NodeResult:
    """Run this vehicle's node to its end (or Ctrl-C), write the state file, close everything."""
    import json

    from sarplanner.adapters.mavlink.node_codec import NodeCodec
    from sarplanner.adapters.mavlink.peers import UdpPeers
    from sarplanner.service.launch import make_link
    from sarplanner.service.observations import PayloadObservations, VirtualSensor

    m = request.mission
    names = [v.name for v in m.vehicles]
    if request.vehicle not in names:
        raise MissionError(f"no vehicle {request.vehicle!r} in the mission; it has {', '.join(names)}",
                           key="vehicles", source=m.source)
    sysid = names.index(request.vehicle) + 1
    node_planner(m, request.planner, sysid - 1)  # refuse a centralised planner before connecting
    source: ObservationSource
    if request.mode == "expected":
        source = VirtualSensor(m, expected=True)
    elif request.observations == "payload":
        source = PayloadObservations(m)
    else:
        source = VirtualSensor(m, seed=request.seed)
    clock = {"s": 0.0}
    codec = NodeCodec({i + 1: n for i, n in enumerate(names)}, limits_for_mission(m), m.sensor_wire_ids)
    peers = UdpPeers(request.vehicle, codec, request.listen or default_listen(sysid), request.peers,
                     key=request.signing_key, faults=request.faults, seed=request.seed * 1000 + sysid,
                     clock=lambda: clock["s"])
    link = make_link("pymavlink", request.connect, request.vehicle, sysid, request.vehicle_signing_key)
    if on_status:
        on_status(f"{request.vehicle}: node of system {sysid} listening on {peers.address[0]}:{peers.address[1]}, "
                  f"{len(peers.peers)} peer(s)")

    async def main() -> NodeResult:
        try:
            return await run_node(m, request.vehicle, link, peers, source=source, planner=request.planner,
                                  options=request.options, on_status=on_status,
                                  on_clock=lambda s: clock.__setitem__("s", s))
        finally:
            await link.close()

    try:
        result = asyncio.run(main())
    finally:
        peers.close()
    if request.state_out is not None:
        request.state_out.parent.mkdir(parents=True, exist_ok=True)
        request.state_out.write_text(json.dumps(result.state()), encoding="utf-8")
    return result
