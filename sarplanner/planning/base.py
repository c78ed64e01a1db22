"""The planner role: a decision about heading rates from a belief and the searchers' poses.

A planner is called at step k-1 with the belief *predicted* to step k, p(x_k | z_{1:k-1}), and
the poses at k-1; it returns the heading rate u_{k-1} that each vehicle it controls holds for
one step (the paper's eqs. 14-16), after which each sensor observes from its pose at k.

``centralised = False`` planners (greedy) decide for one vehicle on that vehicle's own node;
``centralised = True`` planners (cooperative, quasi-optimal, formation) decide jointly for every
vehicle from one belief (the console's).

``runs_on_node`` says whether the planner can run one copy per vehicle in ``sarplanner node``
(its own process, its own belief): a decentralised planner, or a centralised one whose decision
every node computes identically without the others' beliefs (formation: lanes from the start
poses). Planners declare it as a class attribute; it defaults to False.

A planner's options are its dataclass fields; ``option`` declares one with what it means and,
for an integer that costs time, the values a mission may give (mission.py reads both).

Planners are built from their own options only (every one is constructible with no
arguments); what they need to know about the scenario travels in the request: the grid in
``request.belief.grid``, and the target's motion model in ``request.motion`` for planners that
look more than one step ahead (``None`` means: plan as if the target were stationary).

Geofence and no-fly zones travel in ``request.fence`` (planning.geofence). ``decide`` is the one
place every planner's decision is made safe: the simulator, the MAVLink service and the nodes call
it instead of ``plan``, so no planner's rate reaches a vehicle unless its arc stays clear (and the
vehicle can turn away afterwards). Planners that choose among candidate rates also drop the
refused ones first (``allowed_candidates``), so that they choose the best allowed rate rather
than have their choice moved to the nearest allowed one.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from sarplanner.core.belief import Belief
from sarplanner.core.motion import MotionModel
from sarplanner.core.sensor import Sensor
from sarplanner.core.vehicle import ConstantSpeedVehicle, Pose
from sarplanner.planning.geofence import Geofence
from sarplanner.planning.score_field import ScoreFields


def option(default: Any, help: str, *, range: tuple[int, int] | None = None) -> Any:
    """A planner option's field: its default, a one-line description, and an allowed range."""
    return field(default=default, metadata={"help": help, "range": range})


@dataclass(frozen=True, slots=True, kw_only=True)
class Platform:
    """One searcher: its name, kinematics and sensor (its altitude is in its Pose)."""

    name: str
    vehicle: ConstantSpeedVehicle
    sensor: Sensor


@dataclass(frozen=True, slots=True, kw_only=True)
class PlanRequest:
    belief: Belief
    step: int
    dt_s: float
    poses: tuple[Pose, ...]
    platforms: tuple[Platform, ...]
    controlled: tuple[int, ...]
    motion: MotionModel | None = None  # the target's motion, for multi-step lookahead
    fence: Geofence | None = None      # where the vehicles may fly (planning.geofence)
    end_step: int | None = None        # the search's last glimpse (its duration), None: open-ended
    searching: tuple[int, ...] | None = None  # the vehicles still searching (None: all), see ``team``
    fields: ScoreFields | None = None  # score fields of ``belief``, when several vehicles plan on it

    @property
    def team(self) -> tuple[int, ...]:
        """The vehicles a planner that models the team plans for: those still searching. A vehicle sent
        home observes nothing more, so a joint plan that still counted its footprint would leave to it
        cells nobody will search."""
        return tuple(range(len(self.platforms))) if self.searching is None else self.searching

    @property
    def time_s(self) -> float:
        return self.step * self.dt_s


def team_request(request: PlanRequest) -> tuple[PlanRequest, tuple[int, ...]]:
    """The request with only the vehicles still searching (indices renumbered from 0, ``searching``
    cleared), and the original index of each: for planners that model every platform of a request."""
    team = request.team
    if len(team) == len(request.platforms):
        return request, team
    if not set(request.controlled) <= set(team):
        raise ValueError(f"vehicles {sorted(set(request.controlled) - set(team))} are controlled but not searching")
    sub = dataclasses.replace(request, poses=tuple(request.poses[i] for i in team),
                              platforms=tuple(request.platforms[i] for i in team),
                              controlled=tuple(team.index(i) for i in request.controlled), searching=None)
    return sub, team


class Planner(Protocol):
    name: str
    centralised: bool
    runs_on_node: ClassVar[bool]

    def plan(self, request: PlanRequest) -> Mapping[int, float]:
        """Heading rate (rad/s, CCW positive) for each controlled vehicle index."""
        ...


def allowed_candidates(request: PlanRequest, index: int, turn_rates_rad_s: np.ndarray) -> np.ndarray:
    """The candidate rates of vehicle ``index`` that its fence allows (all of them without a fence,
    or when it allows none: ``decide`` then turns the vehicle away)."""
    fence = request.fence
    if fence is None:
        return turn_rates_rad_s
    ok = fence.allowed(request.platforms[index].vehicle, request.poses[index], turn_rates_rad_s, request.dt_s)
    return turn_rates_rad_s[ok] if ok.any() else turn_rates_rad_s


def decide(planner: Planner, request: PlanRequest,
           overruled: Counter[tuple[int, str]] | None = None) -> dict[int, float]:
    """The planner's heading rates, each passed through the request's fence (``Geofence.checked_rate``);
    ``overruled`` counts the rates the fence changed, by (vehicle index, "moved" or "turned_away")."""
    decision = planner.plan(request)
    fence = request.fence
    if fence is None:
        return {i: float(u) for i, u in decision.items()}
    out = {}
    for i, u in decision.items():
        out[i], what = fence.checked_rate(request.platforms[i].vehicle, request.poses[i], float(u), request.dt_s)
        if overruled is not None and what != "allowed":
            overruled[i, what] += 1
    return out
