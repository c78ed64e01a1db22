"""A whole search team in one process: one node per vehicle plus the console, the network between
them, and each vehicle's planner. The offline simulator and the MAVLink service both drive it, so
both filter, share and decide in exactly the same way (no I/O, no clocks: time is passed in).

Per step k: ``decide(k - 1, poses)`` predicts every node to k and returns u_{k-1} for every vehicle
(each on its own node's prediction; a centralised planner on the console's); the vehicles fly;
``observe(k, observations, now_s)`` hands each vehicle's report to its own node at once and to the
others over the network, and every node applies what it holds for step k.

With reliable links every node holds every observation of step k when it applies them, in the
same canonical order, so every node's belief is bit-identical to the console's (tests prove it).
The team then keeps one shared belief, the console's, for everyone (``shared=True``, the
default for reliable links): the same numbers for N + 1 times less work and memory. Per-node
beliefs, a bus and checkpoints for late observations are kept only where the links can make the
nodes differ (lossy links, or ``shared=False``). ``plan_threads`` nodes plan at once, each on its
own belief with its own planner: the decisions do not depend on it.
"""

from __future__ import annotations

import functools
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sarplanner.core.belief import Belief, Predictor
from sarplanner.core.grid import Grid
from sarplanner.core.motion import MotionModel
from sarplanner.core.reports import Report
from sarplanner.core.stats import SearchStats
from sarplanner.core.vehicle import Pose
from sarplanner.events import StepRecorded, VehicleSnapshot
from sarplanner.network.bus import InMemoryBus, LinkFaults
from sarplanner.network.node import SearchNode
from sarplanner.network.observation import OPERATOR, Entry, LikelihoodCache, Observation, OperatorInput
from sarplanner.network.sync import Endpoint
from sarplanner.planning.base import Planner, PlanRequest, Platform, decide
from sarplanner.planning.geofence import Geofence
from sarplanner.planning.score_field import ScoreFields


@functools.cache
def _thread_pool(threads: int) -> ThreadPoolExecutor:
    """One pool per thread count for the whole process (its threads wait idle between steps)."""
    return ThreadPoolExecutor(max_workers=threads, thread_name_prefix="plan")


def own_decision(planner: Planner, i: int, request: PlanRequest) -> tuple[float, Counter[tuple[int, str]]]:
    """Vehicle i's rate on its own node (``request.controlled == (i,)``), through the fence, and what
    the fence overruled (a counter per call: the calls may run in threads or other processes)."""
    overruled: Counter[tuple[int, str]] = Counter()
    return float(decide(planner, request, overruled)[i]), overruled


class RemotePlanning(Protocol):
    """Planners of the vehicles ``indices`` elsewhere (service/plan_pool.py): ``start`` a step on the
    shared predicted belief, then ``results``: (vehicle index, rate, the fence's overrulings)."""

    indices: frozenset[int]

    def start(self, step: int, poses: Sequence[Pose], searching: Sequence[int], belief: Belief) -> None: ...

    def results(self) -> list[tuple[int, float, Counter[tuple[int, str]]]]: ...


@dataclass(frozen=True, slots=True, kw_only=True)
class Consensus:
    """How the nodes ended up, compared with one centralised belief built from every observation."""

    nodes_identical: bool
    observations_lost: int
    central_stats: SearchStats


class SearchTeam:
    def __init__(self, *, grid: Grid, prior: Belief, motion: MotionModel, dt_s: float,
                 platforms: Sequence[Platform], make_planner: Callable[[], Planner],
                 faults: LinkFaults | None = None, seed: int = 0, shared: bool | None = None,
                 track_contributions: bool = True, fence: Geofence | None = None, end_step: int | None = None,
                 one_joint_plan: bool = False, plan_threads: int = 1):
        if plan_threads < 1:
            raise ValueError(f"plan_threads must be >= 1, got {plan_threads}")
        self.plan_threads = plan_threads  # nodes planning at once (threads), the same decisions for any count
        self.platforms = tuple(platforms)
        self.names = tuple(p.name for p in self.platforms)
        self.dt_s = dt_s
        self.motion = motion
        self.fence = fence  # every decision passes it (planning.base.decide)
        self.overruled: Counter[tuple[int, str]] = Counter()  # the rates the fence changed (fence_summary)
        self.end_step = end_step  # the mission's last step, for planners that look ahead
        self.faults = faults or LinkFaults()
        self.prior = prior
        self.predictor = Predictor(grid, motion.kernel(grid.cell_m, dt_s))
        self.cache = LikelihoodCache({p.name: p.sensor for p in self.platforms})
        self.bus = InMemoryBus(self.faults, seed=seed + 7919)
        self.shared = self.faults.reliable if shared is None else shared
        if self.shared and not self.faults.reliable:
            raise ValueError("one shared belief needs reliable links: lossy links can make the nodes differ")
        if self.shared:  # nothing can arrive late: no checkpoints
            self.nodes: list[SearchNode] = []
            self.console = SearchNode("console", prior, self.predictor, self.cache,
                                      track_contributions=track_contributions, history_steps=0)
        else:
            self.nodes = [SearchNode(n, prior, self.predictor, self.cache) for n in self.names]
            self.console = SearchNode("console", prior, self.predictor, self.cache,
                                      track_contributions=track_contributions)
            for node in self.everyone:
                self.bus.attach(Endpoint(node))
        first = make_planner()
        self.planner_name = first.name
        self.centralised = first.centralised
        # Nodes holding one belief compute one joint plan (planners that plan jointly, deterministically
        # without a clock): ``one_joint_plan`` computes it once per step, on the first node, and gives each
        # node its own piece, the same decisions n times cheaper (the simulator; not the service, whose
        # planners read a clock).
        self.one_joint_plan = one_joint_plan and self.shared and getattr(first, "plans_jointly", False)
        self.planners = [first] if first.centralised or self.one_joint_plan else \
            [first] + [make_planner() for _ in self.names[1:]]
        self.made: list[Entry] = []
        # planners of some vehicles in other processes (service/plan_pool.py), for a shared belief and
        # per-node planners only; set by whoever owns those processes
        self.remote: RemotePlanning | None = None
        self._seq = dict.fromkeys(self.names, 0)
        self._operator_seq = 0

    @property
    def everyone(self) -> tuple[SearchNode, ...]:
        return (*self.nodes, self.console)

    @property
    def stats(self) -> SearchStats:
        return SearchStats.from_q(self.console.q_history, self.dt_s)

    def step_recorded(self, step: int, poses: Sequence[Pose], *, statuses: Sequence[str] | None = None,
                      truth_east_north_m: tuple[float, float] | None = None) -> StepRecorded:
        """The per-step event of this search (the console's belief and statistics): the one place the
        simulator and the MAVLink service make it."""
        stats, console = self.stats, self.console
        return StepRecorded(
            step=step, time_s=step * self.dt_s, belief=console.belief,
            vehicles=tuple(VehicleSnapshot(name=p.name, pose=poses[i],
                                           status=statuses[i] if statuses is not None else "searching",
                                           footprint_radius_m=p.sensor.footprint_radius_m(poses[i].alt_m))
                           for i, p in enumerate(self.platforms)),
            q=console.q_history[-1], P=float(stats.P[-1]), p=float(stats.p[-1]),
            contributions=dict(console.contributions), truth_east_north_m=truth_east_north_m)

    def decide(self, step: int, poses: Sequence[Pose], planning: Sequence[bool] | None = None) -> list[float]:
        """Predict every node to step+1 and return each vehicle's heading rate u_step (``planning``: see plan)."""
        return self.plan(step, poses, self.predict(), planning)

    def predict(self) -> tuple[list[Belief], Belief]:
        """Every node's belief predicted to the next step (eq. 2), and the console's."""
        if self.shared:
            p = self.console.predict()
            return [p] * len(self.names), p
        return [node.predict() for node in self.nodes], self.console.predict()

    def plan(self, step: int, poses: Sequence[Pose], predictions: tuple[list[Belief], Belief],
             planning: Sequence[bool] | None = None) -> list[float]:
        """Each vehicle's heading rate u_step, on its own node's prediction (or the console's). A vehicle whose
        ``planning`` is False (sent home) gets 0 without a plan, and no planner models it any more."""
        predicted, console_predicted = predictions
        n = len(self.platforms)
        poses = tuple(poses)
        searching = tuple(i for i in range(n) if planning is None or planning[i])
        if self.centralised or self.one_joint_plan:
            req = PlanRequest(belief=console_predicted, step=step, dt_s=self.dt_s, poses=poses,
                              platforms=self.platforms, controlled=searching, motion=self.motion,
                              fence=self.fence, end_step=self.end_step, searching=searching)
            decision = decide(self.planners[0], req, self.overruled) if searching else {}
            return [float(decision.get(i, 0.0)) for i in range(n)]
        # one belief for every node: the footprints' score fields are computed once for all of them
        fields = ScoreFields(predicted[0], [(self.platforms[i].sensor, poses[i].alt_m) for i in searching]) \
            if self.shared else None

        def own_rate(i: int) -> tuple[float, Counter[tuple[int, str]]]:
            return own_decision(self.planners[i], i, PlanRequest(
                belief=predicted[i], step=step, dt_s=self.dt_s, poses=poses, platforms=self.platforms, controlled=(i,),
                motion=self.motion, fence=self.fence, end_step=self.end_step, searching=searching, fields=fields))

        remote = self.remote if self.shared else None
        todo = [i for i in searching if remote is None or i not in remote.indices]
        if remote is not None:   # its share plans in other processes meanwhile
            remote.start(step, poses, searching, predicted[0])
        rates = [0.0] * n
        # Each node plans on its own (read-only) belief with its own planner: the decisions do not
        # depend on the order, so several run at once (numpy releases the GIL in the large array work)
        done = map(own_rate, todo) if self.plan_threads == 1 or len(todo) < 2 else \
            _thread_pool(self.plan_threads).map(own_rate, todo)
        decided = [(i, rate, overruled) for i, (rate, overruled) in zip(todo, done, strict=True)]
        if remote is not None:
            decided += remote.results()
        for i, rate, overruled in decided:
            rates[i] = rate
            self.overruled.update(overruled)
        return rates

    def fence_summary(self) -> dict[str, dict[str, int]] | None:
        """Per vehicle, how many of its decided rates the fence changed: "moved" to the nearest allowed
        rate, "turned_away" with none allowed (a pose that broke the fence's invariant, e.g. a real
        vehicle blown off its arc). None without a fence."""
        if self.fence is None:
            return None
        out = {name: {"moved": 0, "turned_away": 0} for name in self.names}
        for (i, what), count in self.overruled.items():
            out[self.names[i]][what] = count
        return out

    def report(self, vehicle: str, step: int, pose: Pose, detected: bool) -> Observation:
        """A vehicle's observation of a step, numbered in its own sequence."""
        self._seq[vehicle] += 1
        return Observation(sender=vehicle, seq=self._seq[vehicle], step=step, pose=pose, sensor_id=vehicle,
                           detected=detected)

    def operator_input(self, report: Report, now_s: float) -> OperatorInput:
        """An operator's report, for the next step: made by the console and sent to every node like an
        observation (applied by each after the step's observations, in the canonical order)."""
        self._operator_seq += 1
        entry = OperatorInput(sender=OPERATOR, seq=self._operator_seq, step=self.console.step + 1, report=report)
        self.made.append(entry)
        self.console.receive(entry)
        if not self.shared:
            self.bus.send(self.console.name, entry, now_s=now_s)
        return entry

    def observe(self, observations: Sequence[Observation], now_s: float) -> float:
        """Share the step's observations and apply them on every node; returns the console's q_k."""
        # the step's likelihoods, several at once when there are planning threads (the same values)
        if self.plan_threads > 1 and len(observations) > 1:
            self.cache.prefetch(observations, self.prior.grid, _thread_pool(self.plan_threads).map)
        if self.shared:
            for obs in observations:
                self.made.append(obs)
                self.console.receive(obs)
            return self.console.apply_observations()
        for obs in observations:
            self.made.append(obs)
            self.nodes[self.names.index(obs.sender)].receive(obs)  # its own node holds it at once
            self.bus.send(obs.sender, obs, now_s=now_s)
        self.bus.deliver(now_s)
        for node in self.nodes:
            node.apply_observations()
        q = self.console.apply_observations()
        if not self.faults.reliable:
            self.bus.advertise(now_s)
            self.bus.deliver(now_s)
        return q

    def finish(self, now_s: float, quiet_rounds: int = 300) -> Consensus:
        """Let the links quiet down, catch every node up, and compare with the centralised belief.

        With one shared belief the console is that centralised belief (built from every
        observation, in the canonical order, by the same code): nothing to replay."""
        all_ids = {o.id for o in self.made}
        if self.shared:
            self.console.catch_up()
            return Consensus(nodes_identical=True, observations_lost=len(all_ids - self.console.log.ids()),
                             central_stats=self.stats)
        if not self.faults.reliable:
            t = now_s
            for _ in range(quiet_rounds):
                if all(node.log.ids() >= all_ids for node in self.everyone):
                    break
                t += self.dt_s
                self.bus.deliver(t)
                self.bus.advertise(t)
                self.bus.deliver(t)
            self.bus.deliver(t + 1e9)  # whatever is still in flight lands; nothing new is sent
        for node in self.everyone:
            node.catch_up()
        central = SearchNode("central", self.prior, self.predictor, self.cache)
        for obs in self.made:
            central.receive(obs)
        for _ in range(self.console.step):
            central.apply_observations()
        identical = all(np.array_equal(n.belief.pdf, central.belief.pdf)
                        and n.belief.outside_mass == central.belief.outside_mass for n in self.everyone)
        lost: set[tuple[str, int]] = set()
        for node in self.everyone:
            lost |= (all_ids - node.log.ids()) | node.too_late
        return Consensus(nodes_identical=identical, observations_lost=len(lost),
                         central_stats=SearchStats.from_q(central.q_history, self.dt_s))

    def network_summary(self) -> dict[str, Any]:
        b = self.bus
        return {"faults": "reliable" if self.faults.reliable else repr(self.faults),
                "beliefs": "shared" if self.shared else "per-node", "sent": b.sent,
                "dropped": b.dropped, "duplicated": b.duplicated, "delivered": b.delivered,
                "refilters": sum(n.refilters for n in self.everyone)}
