"""Offline simulation: truth target, simulated detector, the fast loop (no sockets, no clocks)."""

from sarplanner.sim.loop import MODES, SimResult, simulate
from sarplanner.sim.scenario import Scenario

__all__ = ["MODES", "Scenario", "SimResult", "simulate"]
