"""Observations: the only thing search nodes exchange (DESIGN.md, "The decentralised network").

An observation is a small value: who made it (sender, seq), when (step), from where (pose), with
which sensor model (sensor_id), and what it saw (detected). Its id is (sender, seq); a node
applies each id once, so duplicates and network cycles cannot double-count.

An operator's input (a sighting, a cleared area, a new datum: core/reports.py) is the other kind
of entry in the same log: ``OperatorInput``, numbered in the sender ``OPERATOR``'s own sequence,
for the step it is applied at. It travels, is recovered when lost and is re-filtered when late
exactly as an observation is; each node applies it after the step's observations (q_k is the
vehicles' own: what an operator says is not a detection by the team).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TypeVar

from sarplanner.core.grid import Grid
from sarplanner.core.reports import Report
from sarplanner.core.sensor import Likelihood, Sensor
from sarplanner.core.vehicle import Pose


@dataclass(frozen=True, slots=True, kw_only=True)
class Observation:
    sender: str
    seq: int
    step: int
    pose: Pose
    sensor_id: str
    detected: bool

    @property
    def id(self) -> tuple[str, int]:
        return (self.sender, self.seq)


OPERATOR = "operator"
"""The sender of every operator input (no vehicle may take this name: the mission loader refuses it)."""

MAX_OPERATOR_INPUTS = 1024
"""Operator inputs in one search at most (the highest sequence number a node accepts for them)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class OperatorInput:
    sender: str
    seq: int
    step: int
    report: Report

    @property
    def id(self) -> tuple[str, int]:
        return (self.sender, self.seq)


Entry = Observation | OperatorInput


E = TypeVar("E", Observation, OperatorInput, Entry)


def canonical_order(entries: Iterable[E]) -> list[E]:
    """The one order in which every node applies a step's entries (bit-identical beliefs)."""
    return sorted(entries, key=lambda o: (o.sender, o.seq))


class LikelihoodCache:
    """Memo of each observation's likelihood window, shared by nodes running in one process.

    The likelihood is a pure function of the observation and the grid, so sharing it changes no
    result; it saves every node recomputing eq. 20 for every peer's observation. Bounded in
    entries and in bytes (least recently used out first), so a long search stays flat in memory.
    """

    def __init__(self, sensors: Mapping[str, Sensor], max_entries: int = 4096,
                 max_bytes: int = 64 * 2**20):
        self._sensors = dict(sensors)
        self._max = max_entries
        self._max_bytes = max_bytes
        self._bytes = 0
        self._memo: OrderedDict[tuple[Observation, Grid], Likelihood] = OrderedDict()

    def sensor(self, sensor_id: str) -> Sensor:
        try:
            return self._sensors[sensor_id]
        except KeyError:
            raise KeyError(f"unknown sensor model {sensor_id!r}; known: {sorted(self._sensors)}") from None

    def likelihood(self, obs: Observation, grid: Grid) -> Likelihood:
        key = (obs, grid)
        hit = self._memo.get(key)
        if hit is not None:
            self._memo.move_to_end(key)
            return hit
        return self._keep(key, self._compute(obs, grid))

    def prefetch(self, observations: Iterable[Observation], grid: Grid,
                 map_fn: Callable[..., Iterable[Likelihood]] = map) -> None:
        """Compute the likelihoods of these observations that are not held yet, with ``map_fn`` (a thread
        pool's map: eq. 20 is pure and numpy releases the GIL), and keep them in the observations' order:
        the same entries, and the same values, as asking for them one by one."""
        todo = [o for o in dict.fromkeys(observations) if (o, grid) not in self._memo]
        for obs, lk in zip(todo, map_fn(lambda o: self._compute(o, grid), todo), strict=True):
            self._keep((obs, grid), lk)

    def _compute(self, obs: Observation, grid: Grid) -> Likelihood:
        return self.sensor(obs.sensor_id).likelihood(grid, obs.pose.east_m, obs.pose.north_m,
                                                     obs.pose.alt_m, obs.detected)

    def _keep(self, key: tuple[Observation, Grid], lk: Likelihood) -> Likelihood:
        self._memo[key] = lk
        self._bytes += lk.values.nbytes
        while len(self._memo) > 1 and (len(self._memo) > self._max or self._bytes > self._max_bytes):
            self._bytes -= self._memo.popitem(last=False)[1].values.nbytes
        return lk
