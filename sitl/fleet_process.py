"""The fleet of ``fleet.Fleet`` in a process of its own, as real autopilots are.

In the ground station's process the fleet's thread competes for the interpreter lock with the
planner and the links: with 100 vehicles at 1x it held it for most of the take-off, its telemetry
came late and fake PX4s failed over to HOLD ("offboard signal lost"). In its own process it has a
core to itself, and the ground station sees it only through its sockets.

``FleetProcess`` offers what the service and the tests use of a ``Fleet``: ``start``, ``stop``,
``endpoints``, ``kill`` and ``refused_unsigned`` (over a pipe), and the clock hold of pacing
(``speedup``, ``hold_at``, ``held_wall_s``, ``sim_s``), the hold and the clock shared through a few
numbers in shared memory, which a thread of the child copies to and from its fleet every
``MIRROR_S``. The child stops with ``stop()``, and by itself when its parent is gone (it is never
left running, holding its ports).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import threading
from typing import Any

from sarplanner.child_processes import ignore_terminal_signals, start_resource_tracker
from sitl.fleet import Endpoint, Fleet, FleetConfig

MIRROR_S = 0.002      # how often the child copies the hold in and the clock out (wall seconds)
START_TIMEOUT_S = 60.0


class FleetProcess:
    """Start with ``start()`` (or ``with FleetProcess(cfg):``), end with ``stop()``."""

    def __init__(self, config: FleetConfig) -> None:
        self.config = config
        ctx = multiprocessing.get_context("spawn")  # not fork: the parent has threads (links, viewer)
        self._ctx = ctx
        start_resource_tracker()   # before the Event below registers its semaphore with it
        self._hold = ctx.Value("d", math.nan, lock=False)   # NaN: no hold
        self._held = ctx.Value("d", 0.0, lock=False)
        self._sim = ctx.Value("d", 0.0, lock=False)
        self._stop = ctx.Event()
        self._proc: Any = None
        self._endpoints: list[Endpoint] = []
        self._conn: Any = None
        self._conn_lock = threading.Lock()

    def start(self) -> FleetProcess:
        if self._proc is not None:
            raise RuntimeError("fleet already started")
        parent, child = self._ctx.Pipe()
        self._stop.clear()
        self._proc = self._ctx.Process(target=_serve, name="sitl-fleet",
                                       args=(self.config, self._hold, self._held, self._sim, self._stop, child,
                                             os.getpid()), daemon=True)
        self._proc.start()
        child.close()
        try:
            if parent.poll(START_TIMEOUT_S):
                kind, value = parent.recv()
            else:
                kind, value = "error", RuntimeError(f"the fleet process did not start within {START_TIMEOUT_S:g} s")
        except EOFError:
            kind, value = "error", RuntimeError(f"the fleet process ended at start (exit code {self._proc.exitcode})")
        if kind == "error":
            parent.close()
            self.stop()
            raise value
        self._conn, self._endpoints = parent, value
        return self

    def _ask(self, *request: Any) -> Any:
        if self._conn is None:
            raise RuntimeError("the fleet is not running")
        with self._conn_lock:
            self._conn.send(request)
            kind, value = self._conn.recv()
        if kind == "error":
            raise value
        return value

    def kill(self, sysid: int) -> None:
        """As ``Fleet.kill``: switch one vehicle off at once, as if it crashed."""
        self._ask("kill", sysid)

    def refused_unsigned(self) -> int:
        """As ``Fleet.refused_unsigned``: frames its vehicles dropped for want of a valid signature."""
        return int(self._ask("refused_unsigned"))

    def stop(self) -> None:
        self._stop.set()
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        proc.join(timeout=10.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=5.0)
        if proc.is_alive():
            proc.kill()
            proc.join()

    def __enter__(self) -> FleetProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def endpoints(self) -> list[Endpoint]:
        return list(self._endpoints)

    @property
    def speedup(self) -> float:
        return self.config.speedup

    @property
    def sim_s(self) -> float:
        return float(self._sim.value)

    @property
    def held_wall_s(self) -> float:
        return float(self._held.value)

    def hold_at(self, sim_s: float | None) -> None:
        """As ``Fleet.hold_at``: the vehicle clock runs to ``sim_s`` and no further (None: freely)."""
        if sim_s is not None and not math.isfinite(sim_s):
            raise ValueError(f"hold time must be finite or None, got {sim_s}")
        self._hold.value = math.nan if sim_s is None else float(sim_s)


def _serve(config: FleetConfig, hold, held, sim, stop, conn, parent_pid: int) -> None:
    """The child: the fleet, its hold and clock mirrored through shared memory, until told to stop."""
    ignore_terminal_signals()   # the ground station sends the vehicles home through this fleet first
    fleet = Fleet(config)
    try:
        fleet.start()
    except Exception as exc:  # noqa: BLE001 - the parent raises it (a port taken, a bad config)
        conn.send(("error", exc))
        conn.close()
        return
    conn.send(("started", fleet.endpoints()))

    def answer() -> None:
        while True:
            try:
                request = conn.recv()
            except (EOFError, OSError):
                return
            try:
                if request[0] == "kill":
                    fleet.kill(request[1])
                    conn.send(("ok", None))
                elif request[0] == "refused_unsigned":
                    conn.send(("ok", fleet.refused_unsigned()))
                else:
                    conn.send(("error", ValueError(f"unknown request {request[0]!r}")))
            except Exception as exc:  # noqa: BLE001 - the caller raises it
                conn.send(("error", exc))

    threading.Thread(target=answer, name="sitl-fleet-requests", daemon=True).start()

    def mirror() -> None:
        while not stop.wait(MIRROR_S):
            h = hold.value
            fleet.hold_at(None if math.isnan(h) else h)
            held.value, sim.value = fleet.held_wall_s, fleet.sim_s

    threading.Thread(target=mirror, name="sitl-fleet-mirror", daemon=True).start()
    try:
        while not stop.wait(0.5):
            if os.getppid() != parent_pid:  # the ground station is gone: so is its fleet
                break
    finally:
        stop.set()
        fleet.stop()
