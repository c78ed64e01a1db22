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

from sarplanner.core.belief import Belief
from sarplanner.core.bounds import search_bound
from sarplanner.core.stats import SearchStats
from sarplanner.core.vehicle import Pose
from sarplanner.events import (
    EventSink,
    SearchEnded,
    SearchStarted,
    TargetDetected,
)
from sarplanner.network import LinkFaults
from sarplanner.network.team import SearchTeam
from sarplanner.planning.base import Planner
from sarplanner.planning.geofence import outlines
from sarplanner.sim.scenario import Scenario
from sarplanner.sim.truth import TruthTarget, draw_from_prior

MODES = ("expected", "truth")


def bound_summary(sc: Scenario) -> dict:
    """``P_bound`` / ``P_bound_method`` of the JSON summaries: Stone's bound for the whole mission's effort."""
    b = search_bound(sc.prior, sc.motion, [(p.sensor, q.alt_m) for p, q in zip(sc.platforms, sc.start_poses,
                                                                                strict=True)], sc.steps)
    return {"P_bound": b.P, "P_bound_method": b.method}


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
    bound: dict = field(default_factory=dict)  # P_bound, P_bound_method (sarplanner.core.bounds)
    fence_overruled: dict | None = None  # per vehicle, the rates the fence changed (SearchTeam.fence_summary)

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
            **({"fence_overruled": self.fence_overruled} if self.fence_overruled is not None else {}),
            **self.bound,
        }


def simulate(scenario: Scenario, make_planner: Callable[[], Planner], *, mode: str = "expected",
             seed: int = 0, on_event: EventSink | None = None,
             progress: Callable[[int, int], None] | None = None,
             timer: Callable[[str], contextlib.AbstractContextManager] | None = None,
             faults: LinkFaults | None = None, quiet_rounds: int = 300,
             shared_belief: bool | None = None, plan_threads: int = 1) -> SimResult:
    """Run the scenario to its horizon (or, in truth mode, to the first detection).

    ``make_planner`` builds one planner per vehicle (or one, for a centralised planner).
    ``on_event`` receives the events of sarplanner.events; ``progress(k, K)`` is called after each
    step; ``timer(phase)`` wraps the "predict", "plan" and "update" phases (for benchmarks).
    ``faults`` makes the links between nodes lossy (see sarplanner.network.bus); after the last
    step the links quiet down: the nodes keep exchanging adverts (for at most ``quiet_rounds``
    rounds of dt, partitions over, loss and delay as before) until every node holds every
    observation, and the result says whether every node's belief then equals the centralised
    one built from all observations. ``shared_belief`` (default: when the links are reliable)
    keeps one belief for every node instead of one per node (sarplanner.network.team).
    ``plan_threads`` nodes plan at once (threads): the same result for any count.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    emit = on_event or (lambda event: None)
    phase = timer or (lambda name: contextlib.nullcontext())
    rng = np.random.default_rng(seed)
    sc = scenario
    names = tuple(p.name for p in sc.platforms)
    team = SearchTeam(grid=sc.grid, prior=sc.prior, motion=sc.motion, dt_s=sc.dt_s, platforms=sc.platforms,
                      make_planner=make_planner, faults=faults, seed=seed, shared=shared_belief,
                      track_contributions=on_event is not None, fence=sc.fence,  # only events show them
                      end_step=sc.steps, one_joint_plan=True, plan_threads=plan_threads)
    truth = None
    if mode == "truth":
        east, north = sc.truth_east_north_m or draw_from_prior(sc.prior, rng)
        truth = TruthTarget(east, north, sc.motion, rng)

    poses = list(sc.start_poses)
    result = SimResult(scenario=sc.name, planner=team.planner_name, mode=mode, seed=seed,
                       stats=SearchStats.from_q([], sc.dt_s),
                       trajectories={n: [p] for n, p in zip(names, poses, strict=True)},
                       turn_rates={n: [] for n in names})
    if truth:
        result.truth_track.append((truth.east_m, truth.north_m))
    emit(SearchStarted(mission=sc.name, grid=sc.grid, dt_s=sc.dt_s, vehicle_names=names, prior=sc.prior,
                       truth_east_north_m=(truth.east_m, truth.north_m) if truth else None,
                       planner=team.planner_name, **outlines(sc.fence)))
    for k in range(1, sc.steps + 1):
        with phase("predict"):
            predictions = team.predict()
        with phase("plan"):
            rates = team.plan(k - 1, poses, predictions)
        for i, plat in enumerate(sc.platforms):
            poses[i] = plat.vehicle.step(poses[i], rates[i], sc.dt_s)
            result.trajectories[plat.name].append(poses[i])
            result.turn_rates[plat.name].append(float(plat.vehicle.clamp(rates[i])))
        if truth:
            truth.advance(sc.dt_s)
            result.truth_track.append((truth.east_m, truth.north_m))
        reports = [team.report(p.name, k, poses[i], bool(truth and truth.detected_by(p.sensor, poses[i])))
                   for i, p in enumerate(sc.platforms)]
        with phase("update"):
            team.observe(reports, now_s=k * sc.dt_s)
        if on_event is not None:
            emit(team.step_recorded(k, poses, truth_east_north_m=(truth.east_m, truth.north_m) if truth else None))
        if progress:
            progress(k, sc.steps)
        found = next((o for o in reports if o.detected), None)
        if found is not None:
            result.detected, result.detected_by, result.detection_step = True, found.sender, k
            emit(TargetDetected(step=k, time_s=k * sc.dt_s, vehicle=found.sender, east_m=found.pose.east_m,
                                north_m=found.pose.north_m))
            break
    consensus = team.finish(len(team.console.q_history) * sc.dt_s, quiet_rounds)
    result.stats = team.stats
    result.final_belief = team.console.belief
    result.nodes_identical = consensus.nodes_identical
    result.observations_lost = consensus.observations_lost
    result.network = team.network_summary()
    result.fence_overruled = team.fence_summary()
    result.bound = bound_summary(sc)
    emit(SearchEnded(steps=result.steps, time_s=result.steps * sc.dt_s, detected=result.detected,
                     P_final=float(result.stats.P[-1])))
    return result
