"""Keeping the planner in step with the vehicle clocks, and saying when it is not.

A search step falls due when the vehicle clock reaches k * dt. A planner that needs longer than a
step's wall time (a big team at a high ``--speedup``) takes every step late, and the vehicles fly
on under the old heading rates: the search it flies is not the one it planned (the figure-9 run at
10x, unpaced: lateness median 262 s, P_160 0.244 against 0.776 offline).

- With a pacer (the bundled fake fleet: ``sitl.fleet.Fleet.hold_at``, like PX4's lockstep
  simulation waiting for a slow simulator), the vehicles may run at most ``lead_s`` of vehicle
  time past the vehicle time of the laggiest link the service hears (each vehicle's setpoints are
  made from its own link's telemetry, so one starved link steers its vehicle on stale positions).
  The fleet then flies as fast as this machine keeps up with, never further than planned; the
  service says once that it slowed the fleet, and the summary gives the speedup asked and flown.
- Without one (real vehicles, an external SITL), the service warns when a step is taken more than
  a step late, again each time the lateness doubles, and the summary says how late it was.
"""

from __future__ import annotations

from typing import Protocol


class ClockPacer(Protocol):
    """A vehicle clock the service may hold back (``sitl.fleet.Fleet``, or ``sitl.fleet_process.FleetProcess``)."""

    @property
    def speedup(self) -> float: ...

    @property
    def held_wall_s(self) -> float: ...

    def hold_at(self, sim_s: float | None) -> None: ...


class Pacing:
    """One search's pacing: ``follow`` with every look at the vehicles, ``step`` with every step taken."""

    SLOW_FRACTION = 0.9  # flown below this fraction of the asked speedup: say the fleet was slowed

    def __init__(self, pacer: ClockPacer | None, dt_s: float, log, *, lead_steps: float = 0.5):
        self.pacer, self.dt_s, self.log = pacer, dt_s, log
        self.lead_s = lead_steps * dt_s
        self._warned_late_s = 0.0
        self._said_slowed = False
        self._wall0: float | None = None
        self._vehicle0: float | None = None
        self.wall_s = 0.0
        self.vehicle_s = 0.0

    def follow(self, seen_vehicle_s: float | None) -> None:
        """The vehicle time of the laggiest live link the service hears (flights.wait_for_step)."""
        if self.pacer is not None and seen_vehicle_s is not None:
            self.pacer.hold_at(seen_vehicle_s + self.lead_s)

    def release(self) -> None:
        """Let the vehicles fly freely again (the search is over: they fly home on their own)."""
        if self.pacer is not None:
            self.pacer.hold_at(None)

    def step(self, k: int, lateness_s: float, wall_s: float, vehicle_s: float) -> None:
        """Step k was taken ``lateness_s`` of vehicle time after it fell due, at these clock readings."""
        if self._wall0 is None:
            self._wall0, self._vehicle0 = wall_s, vehicle_s
        assert self._vehicle0 is not None
        self.wall_s, self.vehicle_s = wall_s - self._wall0, vehicle_s - self._vehicle0
        if self.pacer is None:
            if lateness_s > max(self.dt_s, 2.0 * self._warned_late_s):
                self._warned_late_s = lateness_s
                self.log("warning", f"falling behind: step {k} taken {lateness_s:.1f} s of vehicle time late (the "
                                    f"planner needs longer than a step of {self.dt_s:g} s); the vehicles fly on under "
                                    "the last heading rates meanwhile", k * self.dt_s)
            return
        flown = self.flown_speedup()
        if (not self._said_slowed and self.wall_s >= 2.0 and flown is not None
                and flown < self.SLOW_FRACTION * self.pacer.speedup):
            self._said_slowed = True
            self.log("warning", f"the planner cannot keep up at {self.pacer.speedup:g}x: the bundled fleet's clock is "
                                f"held back to keep it in step (flying at {flown:.1f}x)", k * self.dt_s)

    def flown_speedup(self) -> float | None:
        return self.vehicle_s / self.wall_s if self.wall_s > 0 else None

    def summary(self) -> dict:
        flown = self.flown_speedup()
        return {"paced": self.pacer is not None,
                "speedup_asked": self.pacer.speedup if self.pacer is not None else None,
                "speedup_flown": flown,
                "held_wall_s": self.pacer.held_wall_s if self.pacer is not None else 0.0,
                "slowed": bool(self.pacer is not None and flown is not None
                               and flown < self.SLOW_FRACTION * self.pacer.speedup)}
