"""The paper's coordinated greedy planner (section 4.2, one-step lookahead).

Each vehicle, on its own node's belief, picks the heading rate among ``n_candidates`` evenly
spaced values in [-u_max, u_max] that maximises its own probability of detection at the next
step, 1 - q (eq. 6 for its sensor alone), scored exactly: eq. 20 at each candidate's continuous
next position (``ExpectedDetection``, all candidates of a vehicle in one vectorised call), so the
decision does not depend on the cell size beyond the belief's own discretisation. Vehicles
coordinate only through the shared belief: a region another vehicle has searched carries less
mass, so it scores less. Ties go to the smallest |u| (straight flight), then to the left turn;
scores within a relative ``TIE_RTOL`` of the best count as ties (exact scores of equally good
headings differ by the belief's discretisation, around 1e-7 relative on a flat belief, and that
noise should not steer the vehicle).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from sarplanner.planning.base import PlanRequest, allowed_candidates, option
from sarplanner.planning.reward import ExpectedDetection
from sarplanner.planning.score_field import ScoreFields

TIE_RTOL = 1e-6


def best_index(scores: np.ndarray) -> int:
    """The first (straightest) candidate whose score is within ``TIE_RTOL`` of the best."""
    top = float(np.max(scores))
    return int(np.argmax(scores >= top - TIE_RTOL * abs(top)))


def best_candidate(reward: ExpectedDetection, east_m: np.ndarray, north_m: np.ndarray) -> int:
    """``best_index`` of the exact scores at these positions, scoring exactly only the candidates
    that the brackets, cheapest first (the score field's, then float32's), cannot rule out (none
    when one is left).

    The same choice as ``best_index(reward.at_many(east, north))``: a candidate is ruled out only
    when even its upper bound is below the tie threshold of the best lower bound, so it is below
    the tie threshold of the true best (which itself can never be ruled out); among the rest the
    exact scores and the tie rule decide, in the candidates' order."""
    east_m, north_m = np.asarray(east_m, float), np.asarray(north_m, float)
    keep = np.arange(len(east_m))
    for bracket in (reward.field_bounds_many, reward.bounds_many):
        bounds = bracket(east_m[keep], north_m[keep])
        if bounds is None:
            continue
        lo, hi = bounds
        floor = float(np.max(lo))
        keep = keep[hi >= floor - TIE_RTOL * abs(floor)]
        if len(keep) == 1:
            return int(keep[0])
    return int(keep[best_index(reward.at_many(east_m[keep], north_m[keep]))])


def candidate_rates(max_turn_rate_rad_s: float, n: int) -> np.ndarray:
    """n heading rates spanning [-u_max, u_max], ordered by |u| (0 first) then positive first."""
    if n < 1:
        raise ValueError("n_candidates must be >= 1")
    if n == 1:
        return np.zeros(1)
    u = np.linspace(-max_turn_rate_rad_s, max_turn_rate_rad_s, n)
    return u[np.lexsort((-u, np.round(np.abs(u), 12)))]


@dataclass(slots=True)
class GreedyPlanner:
    n_candidates: int = option(21, "heading rates tried per vehicle and step, evenly over [-u_max, u_max]",
                               range=(1, 1_000))
    name: str = "greedy"
    centralised: bool = False
    runs_on_node: ClassVar[bool] = True  # each vehicle's node decides for its own vehicle

    def best_rate(self, request: PlanRequest, index: int, fields: ScoreFields) -> float:
        """Vehicle ``index``'s best candidate rate: its sensor's expected detection on the request's
        belief, its candidates screened by a score field of ``fields`` where one pays."""
        plat = request.platforms[index]
        pose = request.poses[index]
        rates = allowed_candidates(request, index, candidate_rates(plat.vehicle.max_turn_rate_rad_s,
                                                                   self.n_candidates))
        east, north, _ = plat.vehicle.step_many(pose, rates, request.dt_s)
        field = fields.get(plat.sensor, pose.alt_m, east, north)
        reward = ExpectedDetection(request.belief, plat.sensor, pose.alt_m, field)
        return float(rates[best_candidate(reward, east, north)])

    def plan(self, request: PlanRequest) -> Mapping[int, float]:
        # the request's fields when several vehicles plan on its belief (the team's shared one), else its own
        fields = request.fields if request.fields is not None else ScoreFields(
            request.belief, [(request.platforms[i].sensor, request.poses[i].alt_m) for i in request.controlled])
        return {i: self.best_rate(request, i, fields) for i in request.controlled}
