"""The offline simulator: every node, vehicle, sensor and the truth in one fast loop, with no
sockets and no clocks.

Step k = 1..K: every node predicts its belief to k; each vehicle's planner picks u_{k-1} on its
node's prediction (a centralised planner decides for all on the console's); vehicles fly one step;
each sensor reports from its new pose; the reports go out on the bus to every node; each node
applies them. The console is a node without a sensor (the paper's mission console); it is the
belief that events and results report.

Modes: ``expected`` reports no detection at every step, giving the P_k curve of the paper's
figures; ``truth`` samples reports from a hidden target and ends at the first detection.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sarplanner.core.belief import Belief, Predictor
from sarplanner.core.stats import SearchStats
from sarplanner.core.vehicle import Pose
from sarplanner.events import (
    EventSink,
    SearchEnded,
    SearchStarted,
    StepRecorded,
    TargetDetected,
    VehicleSnapshot,
)
from sarplanner.network import Endpoint, InMemoryBus, LikelihoodCache, LinkFaults, Observation, SearchNode
from sarplanner.planning.base import Planner, PlanRequest
from sarplanner.sim.scenario import Scenario
from sarplanner.sim.truth import TruthTarget, draw_from_prior

MODES = ("expected", "truth")


@dataclass(slots=True)
class SimResult:
    scenario: str
    planner: str
    mode: str
    seed: int
    stats: SearchStats
    detected: bool = False
    detected_by: str | None = None
    detection_step: int | None = None
    trajectories: dict[str, list[Pose]] = field(default_factory=dict)
    turn_rates: dict[str, list[float]] = field(default_factory=dict)
    truth_track: list[tuple[float, float]] = field(default_factory=list)
    final_belief: Belief | None = None
    nodes_identical: bool = True
    observations_lost: int = 0
    network: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.stats.q)

    def summary(self) -> dict:
        """The JSON summary of ``simulate --json`` (and later ``run --json``)."""
        return {
            "mission": self.scenario,
            "planner": self.planner,
            "mode": self.mode,
            "seed": self.seed,
            "steps": self.steps,
            "dt_s": self.stats.dt_s,
            "P_k": [float(x) for x in self.stats.P],
            "P_final": float(self.stats.P[-1]) if self.steps else 0.0,
            "mttd_s": self.stats.mttd_s(),
            "detected": self.detected,
            "detected_by": self.detected_by,
            "detection_step": self.detection_step,
            "nodes_identical": self.nodes_identical,
            "observations_lost": self.observations_lost,
            "network": self.network,
        }


def simulate(scenario: Scenario, make_planner: Callable[[], Planner], *, mode: str = "expected",
             seed: int = 0, on_event: EventSink | None = None,
             progress: Callable[[int, int], None] | None = None,
             timer: Callable[[str], contextlib.AbstractContextManager] | None = None,
             faults: LinkFaults | None = None, quiet_rounds: int = 300) -> SimResult:
    """Run the scenario to its horizon (or, in truth mode, to the first detection).

    ``make_planner`` builds one planner per vehicle (or one, for a centralised planner).
    ``on_event`` receives the events of sarplanner.events; ``progress(k, K)`` is called after each
    step; ``timer(phase)`` wraps the "predict", "plan" and "update" phases (for benchmarks).
    ``faults`` makes the links between nodes lossy (see sarplanner.network.bus); after the last
    step the links quiet down: the nodes keep exchanging adverts (for at most ``quiet_rounds``
    rounds of dt, partitions over, loss and delay as before) until every node holds every
    observation, and the result says whether every node's belief then equals the centralised
    one built from all observations.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    emit = on_event or (lambda event: None)
    phase = timer or (lambda name: contextlib.nullcontext())
    rng = np.random.default_rng(seed)
    sc = scenario
    names = tuple(p.name for p in sc.platforms)
    predictor = Predictor(sc.grid, sc.motion.kernel(sc.grid.cell_m, sc.dt_s))
    cache = LikelihoodCache({p.name: p.sensor for p in sc.platforms})
    faults = faults or LinkFaults()
    bus = InMemoryBus(faults, seed=seed + 7919)
    nodes = [SearchNode(n, sc.prior, predictor, cache) for n in names]
    console = SearchNode("console", sc.prior, predictor, cache, track_contributions=True)
    for node in (*nodes, console):
        bus.attach(Endpoint(node))
    made: list[Observation] = []

    probe = make_planner()
    planners = [probe] if probe.centralised else [probe] + [make_planner() for _ in names[1:]]
    truth = None
    if mode == "truth":
        east, north = sc.truth_east_north_m or draw_from_prior(sc.prior, rng)
        truth = TruthTarget(east, north, sc.motion, rng)

    poses = list(sc.start_poses)
    result = SimResult(scenario=sc.name, planner=probe.name, mode=mode, seed=seed,
                       stats=SearchStats.from_q([], sc.dt_s),
                       trajectories={n: [p] for n, p in zip(names, poses, strict=True)},
                       turn_rates={n: [] for n in names})
    if truth:
        result.truth_track.append((truth.east_m, truth.north_m))
    emit(SearchStarted(mission=sc.name, grid=sc.grid, dt_s=sc.dt_s, vehicle_names=names, prior=sc.prior,
                       truth_east_north_m=(truth.east_m, truth.north_m) if truth else None,
                       planner=probe.name))
    for k in range(1, sc.steps + 1):
        now = k * sc.dt_s
        with phase("predict"):
            predicted = [node.predict() for node in nodes]
            console_predicted = console.predict()
        with phase("plan"):
            rates = _decide(planners, predicted, console_predicted, k - 1, sc, tuple(poses))
        for i, plat in enumerate(sc.platforms):
            poses[i] = plat.vehicle.step(poses[i], rates[i], sc.dt_s)
            result.trajectories[plat.name].append(poses[i])
            result.turn_rates[plat.name].append(float(plat.vehicle.clamp(rates[i])))
        if truth:
            truth.advance(sc.dt_s)
            result.truth_track.append((truth.east_m, truth.north_m))
        found_by = None
        for i, plat in enumerate(sc.platforms):
            detected = bool(truth and truth.detected_by(plat.sensor, poses[i]))
            if detected and found_by is None:
                found_by = plat.name
            obs = Observation(sender=plat.name, seq=k, step=k, pose=poses[i], sensor_id=plat.name,
                              detected=detected)
            made.append(obs)
            nodes[i].receive(obs)  # a node holds its own vehicle's observations at once
            bus.send(plat.name, obs, now_s=now)
        bus.deliver(now)
        with phase("update"):
            for node in nodes:
                node.apply_observations()
            console.apply_observations()
        if not faults.reliable:
            bus.advertise(now)
            bus.deliver(now)
        if on_event is not None:
            stats = SearchStats.from_q(console.q_history, sc.dt_s)
            emit(StepRecorded(
                step=k, time_s=k * sc.dt_s, belief=console.belief,
                vehicles=tuple(VehicleSnapshot(name=p.name, pose=poses[i],
                                               footprint_radius_m=p.sensor.footprint_radius_m(poses[i].alt_m))
                               for i, p in enumerate(sc.platforms)),
                q=console.q_history[-1], P=float(stats.P[-1]), p=float(stats.p[-1]),
                contributions=dict(console.contributions),
                truth_east_north_m=(truth.east_m, truth.north_m) if truth else None))
        if progress:
            progress(k, sc.steps)
        if found_by is not None:
            pose = poses[names.index(found_by)]
            result.detected, result.detected_by, result.detection_step = True, found_by, k
            emit(TargetDetected(step=k, time_s=k * sc.dt_s, vehicle=found_by, east_m=pose.east_m,
                                north_m=pose.north_m))
            break
    everyone = (*nodes, console)
    steps_run = len(console.q_history)
    if not faults.reliable:
        _quiet_down(bus, everyone, {o.id for o in made}, steps_run * sc.dt_s, sc.dt_s, quiet_rounds)
    for node in everyone:
        node.catch_up()
    central = SearchNode("central", sc.prior, predictor, cache)
    for obs in made:
        central.receive(obs)
    for _ in range(steps_run):
        central.apply_observations()
    result.stats = SearchStats.from_q(console.q_history, sc.dt_s)
    result.final_belief = console.belief
    result.nodes_identical = all(np.array_equal(n.belief.pdf, central.belief.pdf)
                                 and n.belief.outside_mass == central.belief.outside_mass for n in everyone)
    all_ids = {o.id for o in made}
    lost = set()
    for node in everyone:
        lost |= (all_ids - node.log.ids()) | node.too_late
    result.observations_lost = len(lost)
    result.network = {"faults": "reliable" if faults.reliable else repr(faults), "sent": bus.sent,
                      "dropped": bus.dropped, "duplicated": bus.duplicated, "delivered": bus.delivered,
                      "refilters": sum(n.refilters for n in everyone)}
    emit(SearchEnded(steps=result.steps, time_s=result.steps * sc.dt_s, detected=result.detected,
                     P_final=float(result.stats.P[-1])))
    return result


def _quiet_down(bus: InMemoryBus, nodes, all_ids: set, t0: float, dt: float, rounds: int) -> None:
    """Keep the anti-entropy rounds going after the search until every node holds everything."""
    t = t0
    for _ in range(rounds):
        if all(node.log.ids() >= all_ids for node in nodes):
            break
        t += dt
        bus.deliver(t)
        bus.advertise(t)
        bus.deliver(t)
    bus.deliver(t + 1e9)  # whatever is still in flight lands (links quiet: nothing new is sent)


def _decide(planners, predicted, console_belief, step, sc: Scenario, poses) -> list[float]:
    n = len(sc.platforms)
    if planners[0].centralised:
        req = PlanRequest(belief=console_belief, step=step, dt_s=sc.dt_s, poses=poses,
                          platforms=sc.platforms, controlled=tuple(range(n)), motion=sc.motion)
        decision = planners[0].plan(req)
        return [float(decision[i]) for i in range(n)]
    rates = []
    for i in range(n):
        req = PlanRequest(belief=predicted[i], step=step, dt_s=sc.dt_s, poses=poses,
                          platforms=sc.platforms, controlled=(i,), motion=sc.motion)
        rates.append(float(planners[i].plan(req)[i]))
    return rates
