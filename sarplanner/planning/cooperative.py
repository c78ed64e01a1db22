"""Cooperative one-step lookahead: the heading rates of all vehicles chosen jointly.

The paper (section 4, fig. 6f) contrasts its coordinated greedy method with the *cooperative*
one-step solution: the joint decision u_{k-1} = (u^1, ..., u^N) that maximises the probability
that the team detects the target at step k,

    1 - q_k(u) = sum_x b(x) [1 - prod_i (1 - P_D^i(x | pose_k^i(u^i)))]      (eqs. 5-6)

where a cell seen by two sensors counts once. The coordinated greedy planner instead lets every
vehicle maximise its own 1 - q^i on the same belief, so two vehicles side by side may pick
footprints that overlap.

Exhaustive search over the joint candidates costs n^N evaluations; this planner runs iterated
best response (coordinate ascent) instead:

1. start from the coordinated solution (each vehicle's greedy choice on the belief);
2. sweep over the vehicles in index order: vehicle i re-chooses among its ``n_candidates``
   heading rates the one that maximises its *marginal* gain, its expected detection on the belief
   multiplied by the other vehicles' planned no-detection likelihoods,
   sum_x b(x) prod_{j != i} (1 - P_D^j(x)) P_D^i(x); this equals the joint reward minus a term
   that does not depend on u^i, so each move cannot lower the joint reward;
3. stop after a sweep in which no vehicle changes (a Nash equilibrium of the joint reward, a
   local optimum over single-vehicle moves), or after ``max_sweeps``.

Marginal gains are scored with ``ExpectedDetection`` (exact: eq. 20 at each continuous position),
like the greedy planner; the final decision is the better of the start and the end of the
ascent under the exact joint reward, so the cooperative joint reward is never below the
coordinated one. A vehicle moves only for a strict improvement (ties keep the current choice,
so the result is deterministic). Vehicles outside ``request.controlled`` are not modelled.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from sarplanner.core.belief import Belief
from sarplanner.planning.base import PlanRequest, allowed_candidates, option
from sarplanner.planning.greedy import best_index, candidate_rates
from sarplanner.planning.reward import ExpectedDetection, SensorPose, joint_expected_detection, no_detection_product


@dataclass(slots=True)
class CooperativePlanner:
    n_candidates: int = option(21, "heading rates tried per vehicle, evenly over [-u_max, u_max]",
                               range=(1, 1_000))
    max_sweeps: int = option(5, "rounds of improving one vehicle at a time on the others' choices",
                             range=(1, 100))
    name: str = "cooperative"
    centralised: bool = True
    runs_on_node: ClassVar[bool] = False  # decides jointly on one belief

    def plan(self, request: PlanRequest) -> Mapping[int, float]:
        return self.solve(request)[0]

    def solve(self, request: PlanRequest) -> tuple[dict[int, float], float, float]:
        """(decision, exact joint reward of the decision, exact joint reward of the coordinated start)."""
        b = request.belief
        ids = tuple(request.controlled)
        rates, east, north = {}, {}, {}
        for i in ids:
            plat, pose = request.platforms[i], request.poses[i]
            rates[i] = allowed_candidates(request, i, candidate_rates(plat.vehicle.max_turn_rate_rad_s,
                                                                      self.n_candidates))
            east[i], north[i], _ = plat.vehicle.step_many(pose, rates[i], request.dt_s)

        choice = {}
        for i in ids:
            reward = ExpectedDetection(b, request.platforms[i].sensor, request.poses[i].alt_m)
            scores = reward.at_many(east[i], north[i])
            choice[i] = best_index(scores)
        start = dict(choice)

        def sensor_pose(i: int, c: int) -> SensorPose:
            return (request.platforms[i].sensor, float(east[i][c]), float(north[i][c]),
                    request.poses[i].alt_m)

        if len(ids) > 1:
            for _ in range(self.max_sweeps):
                changed = False
                for i in ids:
                    others = [sensor_pose(j, choice[j]) for j in ids if j != i]
                    weighted = Belief(grid=b.grid, pdf=no_detection_product(b, others),
                                      outside_mass=b.outside_mass)
                    reward = ExpectedDetection(weighted, request.platforms[i].sensor, request.poses[i].alt_m)
                    scores = reward.at_many(east[i], north[i])
                    best = int(np.argmax(scores))
                    if scores[best] > scores[choice[i]] + 1e-15:
                        choice[i] = best
                        changed = True
                if not changed:
                    break

        j_start = joint_expected_detection(b, [sensor_pose(i, start[i]) for i in ids])
        j_end = joint_expected_detection(b, [sensor_pose(i, choice[i]) for i in ids])
        if j_end < j_start:
            choice, j_end = start, j_start
        return {i: float(rates[i][choice[i]]) for i in ids}, j_end, j_start

