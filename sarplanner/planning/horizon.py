"""Receding-horizon search: piecewise-constant heading rates over a short horizon, replanned every step.

At every step the planner optimises, for every vehicle of the request (jointly, on this node's
belief), ``n_pieces`` heading rates held ``piece_s`` seconds each, to maximise the probability
that the team detects the target within the horizon,

    J(x) = 1 - sum_c b(c) prod_{i, t} (1 - P_D^i(c | s_t^i(x)))        (eq. 13 over T steps)

with s_t^i the vehicle's position after t steps (eqs. 14-16), on a coarser copy of the belief
(``coarsen`` to about ``plan_cell_m``; the flown filter keeps the fine grid). P_D is eq. 20 at the
continuous position, read from a table over r^2 out to where it falls below ``plan_min_p_detect``
(``_Footprint``: a lookup instead of eq. 20's arithmetic, and windows half as wide as the filter's).
The horizon ends with the search (``request.end_step``): glimpses after it are worth nothing. It
flies only the first step of its own vehicles' plans and keeps the whole plan as the next step's
warm start, shifted by one step.

Decentralised: it runs on every vehicle's node (``centralised = False``); each node plans for
the whole team on its own belief and flies only its own vehicle. Nodes that hold the same belief
compute the same joint plan (the search is deterministic under an evaluation budget), so they
agree without exchanging plans; with lossy links their beliefs, and so their plans, differ.

Drifting target: the belief is not re-predicted inside the horizon; instead each glimpse t is
scored in the frame that drifts with the target's *mean* displacement d per step (from
``request.motion``), i.e. at s_t - (t - 1) d on the belief predicted to the first glimpse. This
predicts where the mass goes (the drift) but not how it spreads (the kernel's diffusion), which
over a 20 s horizon is small next to the footprint.

Optimisation: starts ``"warm"`` (the previous plan shifted), ``"greedy"`` (the coordinated greedy
rollout over the horizon, ``n_candidates`` rates per step), ``"straight"``, ``"fan"`` (vehicle i
opens at +-``fan`` u_max) and ``"mirror"`` (the fan the other way round) are scored; then, best
start first, each is climbed while budget remains, and the best plan of all is flown:

- ``search="gradient"`` (default): L-BFGS-B within +-u_max on J and its analytic gradient. The
  gradient of a track's score by its glimpses' positions costs one more table lookup per cell
  (``_Objective.gradient``); how the glimpses move with each piece comes from the kinematics by a
  one-sided difference, which costs no cell evaluations.
- ``search="pattern"``: coordinate pattern search; for each vehicle and piece in turn the rates
  x +- delta are scored against the others' no-detection product, a move is kept if it raises J,
  delta halves after a sweep with no move, down to ``tol`` u_max.

Defaults: twelve pieces of 5 s (a 60 s horizon), plans on 80 m cells, gradient search. On figure 7
(`bench/planners.py ensemble ... --runs 10`, P_60 mean +- std): 12 x 5 s 0.775 +- 0.002, 6 x 5 s
0.766 +- 0.001, 12 x 5 s on 40 m cells 0.769 +- 0.001 (more cells per track: the budget ends the
climb earlier). The best single plan from the start that L-BFGS-B finds from 52 starts and 150 rounds of basin
hopping (`bench/planners.py open-loop --hops 150`) flies 0.779: for a stationary target in expected
mode a receding horizon cannot beat the best open-loop plan, so this is about what the objective allows.

Budget: compute per step is bounded by ``budget_fraction * dt_s / speedup`` seconds, enforced as a
budget of cell evaluations (``cell_cost_s`` seconds each, overheads included, measured idle by
``bench/planners.py cell-cost``: 4.7e-8 to 7.1e-8 s on this machine), so the planning layer reads
no clock and its decisions are reproducible. An adapter may also inject a wall clock (``clock=`` or
``use_clock``; ``sarplanner run`` passes ``time.perf_counter``); then the search also stops at the
deadline. When the budget runs out the best plan so far is flown; the starts are always scored.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np
from scipy.optimize import minimize

from sarplanner.core.belief import Belief
from sarplanner.core.grid import Grid
from sarplanner.core.sensor import Sensor
from sarplanner.core.vehicle import Pose
from sarplanner.planning.base import PlanRequest, option, team_request
from sarplanner.planning.greedy import best_index, candidate_rates
from sarplanner.planning.quasi_optimal import coarsen, track

HORIZON_STARTS = ("warm", "greedy", "straight", "fan", "mirror")

# One vehicle's glimpses: its box (rows, cols) and the no-detection product on it (None: off the grid).
_Miss = tuple[slice, slice, np.ndarray | None]

FOOTPRINT_TABLE_SIZE = 4096


class _Footprint:
    """log(1 - P_D) of one sensor at one altitude, tabulated over the squared ground range.

    Scoring one step's plans takes thousands of tracks of T glimpses each; a lookup per cell
    replaces eq. 20's square root, exponential and division (P_D is radial: the Sensor role gives it
    by ground range). The table stops where P_D falls below ``min_p_detect``, the planner's cut
    (coarser than the filter's: the windows shrink, e.g. from 1150 m to about 590 m for the paper's
    radar at 1e-3), lifted so that it reaches zero at the cut (J then has no step at the window's edge),
    and is read at the nearest of ``size`` samples evenly spaced in r^2. Plans are scored with it;
    the flown filter still applies eq. 20 exactly."""

    def __init__(self, sensor: Sensor, altitude_m: float, min_p_detect: float, size: int = FOOTPRINT_TABLE_SIZE):
        full = sensor.footprint_radius_m(altitude_m)
        r = np.sqrt(np.linspace(0.0, full * full, size))
        kept = np.flatnonzero(sensor.p_detect(r, altitude_m) >= min_p_detect)
        self.radius_m = float(r[kept[-1]]) if kept.size else 0.0
        r2 = np.linspace(0.0, self.radius_m ** 2, size)
        p = np.minimum(sensor.p_detect(np.sqrt(r2), altitude_m), 1.0 - 1e-12)  # log(0) would poison sums
        log_miss = np.log1p(-p)
        # lifted by its value at the cut so that it reaches 0 there: no step in J for the gradient to miss
        self.table: np.ndarray = np.append(log_miss - log_miss[-1], 0.0)  # the last entry: beyond the cut
        self.per_r2 = (size - 1) / self.radius_m ** 2 if self.radius_m > 0 else 0.0
        # d log(1 - P_D) / d r^2 at the same samples, for the gradient of a track's score
        self.slope: np.ndarray = np.append(np.gradient(self.table[:-1]) * self.per_r2, 0.0)

    def cells(self, grid: Grid, east_m: np.ndarray, north_m: np.ndarray
              ) -> tuple[slice, slice, np.ndarray, np.ndarray, np.ndarray]:
        """The box bounding the positions' windows, its cell centres (east, north) and, for each
        position, the table index of every cell in it, shape (K, rows, cols)."""
        rows, cols = grid.box(east_m, north_m, self.radius_m)
        cx, cy = grid.centers_east()[cols], grid.centers_north()[rows]
        ex = (cx[None, :] - east_m[:, None]) ** 2 * self.per_r2
        ny = (cy[None, :] - north_m[:, None]) ** 2 * self.per_r2 + 0.5  # + 0.5: the nearest sample
        index = ny[:, :, None] + ex[:, None, :]
        np.minimum(index, len(self.table) - 1, out=index)
        return rows, cols, cx, cy, index.astype(np.intp)

    def log_miss(self, grid: Grid, east_m: np.ndarray, north_m: np.ndarray) -> tuple[slice, slice, np.ndarray]:
        """log(1 - P_D) of each position, shape (K, rows, cols), on the box bounding their windows."""
        rows, cols, _, _, index = self.cells(grid, east_m, north_m)
        return rows, cols, self.table[index]


@lru_cache(maxsize=64)
def _footprint(sensor: Sensor, altitude_m: float, min_p_detect: float) -> _Footprint:
    return _Footprint(sensor, altitude_m, min_p_detect)


@dataclass(frozen=True, slots=True)
class _Track:
    """One vehicle's glimpses over the horizon: positions, box, cell centres, table indices, miss product."""

    e: np.ndarray
    n: np.ndarray
    rows: slice
    cols: slice
    cx: np.ndarray
    cy: np.ndarray
    index: np.ndarray
    q: np.ndarray | None  # None: every glimpse off the grid


class _OutOfBudget(Exception):
    """Raised inside the optimiser's objective when the step's budget is spent."""


@dataclass(slots=True)
class StepBudget:
    """What one planning step may spend: eq. 20 cell evaluations, and optionally a wall-clock deadline."""

    max_cells: float
    clock: Callable[[], float] | None = None
    deadline: float = math.inf
    spent_cells: float = 0.0

    def charge(self, cells: float) -> None:
        self.spent_cells += cells

    @property
    def exhausted(self) -> bool:
        if self.spent_cells >= self.max_cells:
            return True
        return self.clock is not None and self.clock() >= self.deadline


class _Objective:
    """J of the module docstring on one (coarse) belief, for the request's whole team."""

    def __init__(self, belief: Belief, request: PlanRequest, n_pieces: int, steps_per_piece: int,
                 budget: StepBudget, min_p_detect: float = 1e-3):
        self.pdf = belief.pdf
        self.grid = belief.grid
        self.mass0 = float(belief.pdf.sum()) + belief.outside_mass
        self.platforms = request.platforms
        self.poses = request.poses
        self.dt_s = request.dt_s
        self.n_pieces, self.m = n_pieces, steps_per_piece
        self.T = n_pieces * steps_per_piece
        if request.end_step is not None:  # glimpses after the search's end are worth nothing
            self.T = max(1, min(self.T, request.end_step - request.step))
        self.budget = budget
        self.footprints = [_footprint(p.sensor, pose.alt_m, min_p_detect)
                           for p, pose in zip(request.platforms, request.poses, strict=True)]
        de, dn = request.motion.mean_displacement_m(request.dt_s) if request.motion is not None else (0.0, 0.0)
        self.shift_e = np.arange(self.T) * de  # glimpse t (0-based) in the frame drifting with the mean
        self.shift_n = np.arange(self.T) * dn

    def positions(self, i: int, pieces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.platforms[i]
        east, north, _ = track(p.vehicle, self.poses[i], np.repeat(pieces, self.m)[:self.T], self.dt_s)
        return east - self.shift_e, north - self.shift_n

    def miss(self, i: int, many: np.ndarray) -> list[_Miss]:
        """For each row of ``many`` (K, n_pieces): vehicle i's no-detection product over its box."""
        out: list[_Miss] = []
        for pieces in many:
            tr = self.track(i, pieces)
            out.append((tr.rows, tr.cols, tr.q))
        return out

    def track(self, i: int, pieces: np.ndarray) -> _Track:
        e, n = self.positions(i, pieces)
        rows, cols, cx, cy, index = self.footprints[i].cells(self.grid, e, n)
        self.budget.charge(index.size)
        q = np.exp(self.footprints[i].table[index].sum(axis=0)) if index.size else None
        return _Track(e, n, rows, cols, cx, cy, index, q)

    def gradient(self, i: int, pieces: np.ndarray, tr: _Track, others: np.ndarray) -> np.ndarray:
        """d/d pieces of the mass vehicle i's track ``tr`` detects of ``others`` (the belief times
        the other vehicles' no-detection products).

        With S = sum_t log(1 - P_D(r_t^2)) and q = exp(S), that mass is sum_c w (1 - q); moving glimpse t
        east by de changes it by sum_c w q dlog(1 - P_D)/dr^2 * 2 (c_e - e_t) de. How the glimpses move
        with each piece is the track's (eqs. 14-16), by a one-sided difference inward from +-u_max,
        which costs no cell evaluations."""
        grad = np.zeros(len(pieces))
        if tr.q is None:
            return grad
        self.budget.charge(tr.index.size)
        a = self.footprints[i].slope[tr.index] * (others[tr.rows, tr.cols] * tr.q)
        d_east = 2.0 * np.einsum("tc,tc->t", a.sum(axis=1), tr.cx[None, :] - tr.e[:, None])
        d_north = 2.0 * np.einsum("tr,tr->t", a.sum(axis=2), tr.cy[None, :] - tr.n[:, None])
        umax = self.platforms[i].vehicle.max_turn_rate_rad_s
        for j in range(len(pieces)):
            h = -1e-6 if pieces[j] > 0 else 1e-6
            moved = pieces.copy()
            moved[j] = np.clip(moved[j] + h, -umax, umax)
            e2, n2 = self.positions(i, moved)
            grad[j] = (d_east @ (e2 - tr.e) + d_north @ (n2 - tr.n)) / h
        return grad

    def value(self, weights: np.ndarray, miss: _Miss) -> float:
        """Mass of ``weights`` detected by one vehicle's plan (its box's share)."""
        rows, cols, q = miss
        if q is None:
            return 0.0
        return float(np.sum(weights[rows, cols] * (1.0 - q)))

    def full(self, misses: Sequence[_Miss]) -> float:
        """J for one miss product per vehicle."""
        rest = self.pdf.copy()
        for rows, cols, q in misses:
            if q is not None:
                rest[rows, cols] *= q
        return float(self.pdf.sum() - rest.sum()) / self.mass0

    def greedy(self, n_candidates: int) -> np.ndarray:
        """Piecewise means of the coordinated greedy rollout over the horizon (drift frame included)."""
        n = len(self.platforms)
        pdf = self.pdf.copy()
        poses = list(self.poses)
        rates = np.zeros((n, self.n_pieces * self.m))
        for t in range(self.T):
            chosen = []
            for i, p in enumerate(self.platforms):
                u = candidate_rates(p.vehicle.max_turn_rate_rad_s, n_candidates)
                east, north, heading = p.vehicle.step_many(poses[i], u, self.dt_s)
                rows, cols, log_miss = self.footprints[i].log_miss(self.grid, east - self.shift_e[t],
                                                                   north - self.shift_n[t])
                self.budget.charge(log_miss.size)
                miss = np.exp(log_miss)
                k = best_index(np.einsum("kij,ij->k", 1.0 - miss, pdf[rows, cols])) if miss.size else 0
                rates[i, t] = u[k]
                poses[i] = Pose(east_m=float(east[k]), north_m=float(north[k]),
                                heading_rad=float(heading[k]), alt_m=poses[i].alt_m)
                if miss.size:
                    chosen.append((rows, cols, miss[k]))
            for rows, cols, q in chosen:  # the glimpses of step t are simultaneous
                pdf[rows, cols] *= q
        means: np.ndarray = rates.reshape(n, self.n_pieces, self.m).mean(axis=2)
        return means


@dataclass(slots=True)
class HorizonPlanner:
    n_pieces: int = option(12, "piecewise-constant heading rates per vehicle over the horizon", range=(1, 20))
    piece_s: float = option(5.0, "seconds each heading rate is held")
    plan_cell_m: float | None = option(80.0, "cell size the plan is scored on; unset: the grid's")
    plan_min_p_detect: float = option(1e-3, "plans are scored out to where P_D falls below this (the filter: "
                                      "the sensor's own min_p_detect)")
    budget_fraction: float = option(0.5, "compute per step, as a fraction of dt_s / speedup")
    speedup: float = option(1.0, "the clock speed the steps come at (divides the budget)")
    cell_cost_s: float = option(7e-8, "seconds one cell evaluation costs, overheads included "
                                "(bench/planners.py cell-cost)")
    n_candidates: int = option(11, "heading rates per step of the greedy start's rollout", range=(1, 1_000))
    fan: float = option(0.5, "the fan start's first rates, +-fan x u_max")
    starts: tuple[str, ...] = option(HORIZON_STARTS, "where the search starts from: warm, greedy, straight, fan, "
                                     "mirror (the fan turned the other way)")
    search: str = option("gradient", "how each start is improved: gradient (L-BFGS-B on the analytic gradient) "
                         "or pattern (coordinate pattern search)")
    maxiter: int = option(60, "L-BFGS-B iterations per start at most", range=(1, 10_000))
    tol: float = option(0.01, "a local search ends when its step falls below tol x u_max (then the next start)")
    clock: Callable[[], float] | None = field(default=None, repr=False, compare=False)  # injected by adapters
    name: str = "horizon"
    centralised: bool = False
    # each node plans the whole team on its own belief and flies its own first piece: nodes that hold
    # the same belief compute the same joint plan, so they agree without exchanging plans
    runs_on_node: ClassVar[bool] = True
    plans_jointly: ClassVar[bool] = True  # every node plans the team: one belief, one plan (network.team)
    _previous: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    last: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not 1 <= self.n_pieces <= 20 or self.piece_s <= 0:
            raise ValueError("n_pieces must be in 1..20 and piece_s > 0")
        if not 0 < self.budget_fraction <= 10 or self.speedup <= 0 or self.cell_cost_s <= 0:
            raise ValueError("budget_fraction must be in (0, 10], speedup and cell_cost_s > 0")
        if self.plan_cell_m is not None and self.plan_cell_m <= 0:
            raise ValueError("plan_cell_m must be > 0 (or None for the belief's own grid)")
        if self.clock is not None and not callable(self.clock):
            raise ValueError("clock must be a callable returning seconds (it is passed by the program, not a file)")
        if not 0 < self.plan_min_p_detect < 1:
            raise ValueError("plan_min_p_detect must be in (0, 1)")
        if not 0 < self.tol < 1:
            raise ValueError("tol must be in (0, 1)")
        if self.search not in ("gradient", "pattern"):
            raise ValueError(f"search must be gradient or pattern, got {self.search!r}")
        if set(self.starts) - set(HORIZON_STARTS) or not self.starts:
            raise ValueError(f"starts must be a non-empty subset of {HORIZON_STARTS}, got {self.starts}")

    def use_clock(self, clock: Callable[[], float]) -> HorizonPlanner:
        """Also stop each step at its wall-clock deadline (the adapter layer passes its clock)."""
        self.clock = clock
        return self

    def budget_s(self, dt_s: float) -> float:
        return self.budget_fraction * dt_s / self.speedup

    def plan(self, request: PlanRequest) -> Mapping[int, float]:
        sub, original = team_request(request)  # the team still searching: a vehicle sent home is not modelled
        x = self.optimise(sub)
        return {original[i]: float(sub.platforms[i].vehicle.clamp(x[i, 0])) for i in sub.controlled}

    def optimise(self, request: PlanRequest) -> np.ndarray:
        """The best joint plan found within the budget: (vehicles, n_pieces) heading rates."""
        seconds = self.budget_s(request.dt_s)
        clock = self.clock
        budget = StepBudget(max_cells=seconds / self.cell_cost_s, clock=clock,
                            deadline=(clock() + seconds) if clock is not None else math.inf)
        grid = request.belief.grid
        factor = 1 if self.plan_cell_m is None else max(1, int(round(self.plan_cell_m / grid.cell_m)))
        m = max(1, int(round(self.piece_s / request.dt_s)))
        J = _Objective(coarsen(request.belief, factor), request, self.n_pieces, m, budget, self.plan_min_p_detect)
        n = len(request.platforms)
        umax = np.array([p.vehicle.max_turn_rate_rad_s for p in request.platforms])

        starts: dict[str, np.ndarray] = {}
        for name in self.starts:
            if name == "warm" and self._previous is not None and self._previous.shape == (n, self.n_pieces):
                starts[name] = self._shifted(self._previous, m)
            elif name == "straight":
                starts[name] = np.zeros((n, self.n_pieces))
            elif name in ("fan", "mirror"):
                x = np.zeros((n, self.n_pieces))
                x[:, 0] = np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * self.fan * umax
                starts[name] = x if name == "fan" else -x
        if "greedy" in self.starts and not budget.exhausted:  # the costly start, skipped when time is up
            starts["greedy"] = J.greedy(self.n_candidates)
        starts = {name: starts[name] for name in self.starts if name in starts}  # in the option's order
        if not starts:  # only the greedy start asked for, and no time for it
            starts["straight"] = np.zeros((n, self.n_pieces))
        scored = {}
        for name, x in starts.items():
            x = np.clip(x, -umax[:, None], umax[:, None])
            misses = [J.miss(i, x[i:i + 1])[0] for i in range(n)]
            scored[name] = (J.full(misses), x, misses)
        # local search from each start in turn, best-scored first, while the budget lasts
        best_name = max(scored, key=lambda k: scored[k][0])
        j_best, x_best = scored[best_name][0], scored[best_name][1]
        iterations, searched = 0, []
        for name in sorted(scored, key=lambda k: -scored[k][0]):
            if budget.exhausted:
                break
            if self.search == "gradient":
                j, x, done = self._climb(J, scored[name][1], umax, budget)
            else:
                x, misses, done = self._ascend(J, scored[name][1].copy(), list(scored[name][2]), umax, budget)
                j = J.full(misses)
            iterations += done
            searched.append(name)
            if j > j_best + 1e-12:
                j_best, x_best, best_name = j, x, name
        self._previous = x_best
        self.last = {"start": best_name, "starts": {k: v[0] for k, v in scored.items()}, "J": j_best,
                     "searched": searched, "iterations": iterations, "cells": budget.spent_cells,
                     "budget_cells": budget.max_cells}
        return x_best

    def _ascend(self, J: _Objective, x: np.ndarray, misses: list[_Miss], umax: np.ndarray,
                budget: StepBudget) -> tuple[np.ndarray, list[_Miss], int]:
        """Coordinate pattern search from x until delta falls below ``tol`` x u_max or the budget ends."""
        n = x.shape[0]
        delta = 0.25 * umax
        sweeps = 0
        while not budget.exhausted and np.any(delta > self.tol * umax):
            moved = False
            for i in range(n):
                others = self._weights(J.pdf, misses, i)
                base = J.value(others, misses[i])
                for j in range(self.n_pieces):
                    if budget.exhausted:
                        break
                    trial = np.repeat(x[i:i + 1], 2, axis=0)
                    trial[0, j] = min(umax[i], x[i, j] + delta[i])
                    trial[1, j] = max(-umax[i], x[i, j] - delta[i])
                    cand = J.miss(i, trial)
                    vals = [J.value(others, c) for c in cand]
                    k = int(np.argmax(vals))
                    if vals[k] > base + 1e-12:
                        x[i] = trial[k]
                        misses[i] = cand[k]
                        base = vals[k]
                        moved = True
            sweeps += 1
            if not moved:
                delta = delta / 2.0
        return x, misses, sweeps

    def _climb(self, J: _Objective, x0: np.ndarray, umax: np.ndarray, budget: StepBudget
               ) -> tuple[float, np.ndarray, int]:
        """L-BFGS-B on J from x0 with its analytic gradient, until it converges or the budget ends:
        the best J and plan seen, and the number of evaluations."""
        n, k = x0.shape
        best: list[Any] = [-math.inf, x0]
        evaluations = 0

        def negative_j(flat: np.ndarray) -> tuple[float, np.ndarray]:
            nonlocal evaluations
            if budget.exhausted:
                raise _OutOfBudget
            evaluations += 1
            x = flat.reshape(n, k)
            tracks = [J.track(i, x[i]) for i in range(n)]
            misses = [(t.rows, t.cols, t.q) for t in tracks]
            j = J.full(misses)
            if j > best[0]:
                best[0], best[1] = j, x.copy()
            grad = np.stack([J.gradient(i, x[i], tracks[i], self._weights(J.pdf, misses, i)) for i in range(n)])
            return -j, -grad.ravel() / J.mass0

        bounds = [(-u, u) for u in umax for _ in range(k)]
        try:
            minimize(negative_j, x0.ravel(), jac=True, method="L-BFGS-B", bounds=bounds,
                     options={"maxiter": self.maxiter})
        except _OutOfBudget:
            pass
        return best[0], best[1], evaluations

    @staticmethod
    def _weights(pdf: np.ndarray, misses: Sequence[_Miss], i: int) -> np.ndarray:
        """The belief times every other vehicle's no-detection product."""
        w = pdf.copy()
        for k, (rows, cols, q) in enumerate(misses):
            if k != i and q is not None:
                w[rows, cols] *= q
        return w

    @staticmethod
    def _shifted(x: np.ndarray, m: int) -> np.ndarray:
        """The previous plan one step later, re-cut into pieces (the last piece held)."""
        steps = np.repeat(x, m, axis=1)[:, 1:]
        steps = np.concatenate([steps, steps[:, -1:]], axis=1)
        shifted: np.ndarray = steps.reshape(x.shape[0], x.shape[1], m).mean(axis=2)
        return shifted
