"""Planning some of the vehicles in other processes, for a team that shares one belief.

Planning threads (``plan_threads``) share the interpreter lock: with 100 vehicles on 1000 x 1000
cells a step's planning took 476 ms of wall time in ``sarplanner run`` with one thread and about
as long with two (the per-candidate Python between numpy calls serialises them). Each process
here holds the team's vehicles, fence and motion model and its own planners for the vehicles it
is given (vehicle i goes to process i % (n + 1) - 1; the rest, i % (n + 1) == 0, stay with the
team), and gets, per step, the step, the poses, who is searching and the predicted belief (its
cells as bytes over a pipe: about 15 ms for 1000 x 1000). It builds its own score fields from
that belief and decides exactly as the team would (the same code on the same numbers: a test
compares the decisions bit for bit), while the team plans its own share.

A process ends when its pipe closes (``close``, or the parent gone): none is left running.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sarplanner.child_processes import ignore_terminal_signals, start_resource_tracker
from sarplanner.core.belief import Belief
from sarplanner.core.grid import Grid
from sarplanner.core.motion import MotionModel
from sarplanner.core.vehicle import Pose
from sarplanner.network.team import own_decision
from sarplanner.planning.base import Planner, PlanRequest, Platform
from sarplanner.planning.geofence import Geofence
from sarplanner.planning.score_field import ScoreFields

START_TIMEOUT_S = 120.0   # spawning a process and importing numpy, scipy and the planners
# a process costs a few seconds to start and a copy of the belief a step: worth it for big teams
PROCESSES_FROM_VEHICLES = 10


def default_processes(vehicles: int, cpus: int | None = None) -> int:
    """One process per CPU but one (the service's own), for teams of ``PROCESSES_FROM_VEHICLES`` or more."""
    cpus = os.cpu_count() if cpus is None else cpus
    return max(0, (cpus or 1) - 1) if vehicles >= PROCESSES_FROM_VEHICLES else 0


@dataclass(frozen=True, slots=True)
class TeamSetup:
    """What every process needs of the team, sent once (picklable: ``make_planner`` too)."""

    grid: Grid
    platforms: tuple[Platform, ...]
    dt_s: float
    motion: MotionModel
    fence: Geofence | None
    end_step: int | None
    make_planner: Callable[[], Planner]


def _serve(conn: Any, setup: TeamSetup, indices: tuple[int, ...]) -> None:
    """A process's loop: ("plan", step, poses, searching, outside_mass) then the belief's bytes, answered
    with ("ok", [(i, rate, overruled counts)]) or ("error", (what failed, its traceback)); ends when the pipe closes."""
    ignore_terminal_signals()   # the service stops this process by closing its pipe
    try:
        planners = {i: setup.make_planner() for i in indices}
        conn.send(("ready", None))
    except Exception as exc:  # noqa: BLE001 - the parent raises it
        conn.send(("error", (f"{type(exc).__name__}: {exc}", traceback.format_exc())))
        return
    shape = setup.grid.shape
    while True:
        try:
            message = conn.recv()
            cells = conn.recv_bytes()
        except (EOFError, OSError):
            return
        try:
            _, step, poses, searching, outside = message
            pdf = np.frombuffer(cells, dtype=np.float64).reshape(shape)
            belief = Belief(grid=setup.grid, pdf=pdf, outside_mass=outside)
            fields = ScoreFields(belief, [(setup.platforms[i].sensor, poses[i].alt_m) for i in searching])
            out = []
            for i in indices:
                if i not in searching:
                    continue
                rate, overruled = own_decision(planners[i], i, PlanRequest(
                    belief=belief, step=step, dt_s=setup.dt_s, poses=poses, platforms=setup.platforms, controlled=(i,),
                    motion=setup.motion, fence=setup.fence, end_step=setup.end_step, searching=searching,
                    fields=fields))
                out.append((i, rate, dict(overruled)))
            conn.send(("ok", out))
        except Exception as exc:  # noqa: BLE001 - the parent raises it
            conn.send(("error", (f"{type(exc).__name__}: {exc}", traceback.format_exc())))


class PlanProcesses:
    """``processes`` planning processes for a team of ``len(setup.platforms)`` vehicles; the team's
    ``remote`` (network/team.py: ``start`` then ``results`` each step)."""

    def __init__(self, setup: TeamSetup, processes: int):
        if processes < 1:
            raise ValueError(f"processes must be >= 1, got {processes}")
        n = len(setup.platforms)
        ctx = multiprocessing.get_context("spawn")  # not fork: the parent has threads (links, viewer)
        start_resource_tracker()
        self._procs: list[Any] = []
        self._conns: list[Any] = []
        self._owned: list[tuple[int, ...]] = []
        try:
            for j in range(processes):
                owned = tuple(i for i in range(n) if i % (processes + 1) == j + 1)
                if not owned:
                    continue
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(child, setup, owned), name=f"sarplanner-plan-{j}", daemon=True)
                proc.start()
                child.close()
                self._procs.append(proc)
                self._conns.append(parent)
                self._owned.append(owned)
            for conn in self._conns:
                self._answer(conn, START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise
        self.indices = frozenset(i for owned in self._owned for i in owned)
        self._pending = False

    @staticmethod
    def _answer(conn: Any, timeout_s: float | None = None) -> Any:
        if timeout_s is not None and not conn.poll(timeout_s):
            raise RuntimeError(f"a planning process did not start within {timeout_s:g} s")
        try:
            kind, value = conn.recv()
        except (EOFError, OSError) as exc:
            raise RuntimeError("a planning process ended unexpectedly") from exc
        if kind == "error":
            what, where = value
            error = RuntimeError(f"a planning process failed: {what}")
            error.add_note(where)   # the process's traceback, for a bug report
            raise error
        return value

    def start(self, step: int, poses: Sequence[Pose], searching: Sequence[int], belief: Belief) -> None:
        """Send the step to every process (they plan while the caller plans its own share)."""
        message = ("plan", step, tuple(poses), tuple(searching), float(belief.outside_mass))
        cells = np.ascontiguousarray(belief.pdf, dtype=np.float64)
        for conn in self._conns:
            conn.send(message)
            conn.send_bytes(cells)
        self._pending = True

    def results(self) -> list[tuple[int, float, Counter[tuple[int, str]]]]:
        """Every process's decisions for the step started."""
        if not self._pending:
            raise RuntimeError("no step started")
        self._pending = False
        out = []
        for conn in self._conns:
            out += [(i, rate, Counter(overruled)) for i, rate, overruled in self._answer(conn)]
        return out

    def close(self) -> None:
        """End every process (closing its pipe ends its loop) and wait for it."""
        for conn in self._conns:
            conn.close()
        for proc in self._procs:
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        self._conns, self._procs = [], []

    def __enter__(self) -> PlanProcesses:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

