"""Pure decision making: planners that turn a belief into heading rates (no I/O)."""

from sarplanner.planning.base import Planner, PlanRequest, Platform
from sarplanner.planning.greedy import GreedyPlanner
from sarplanner.planning.registry import PLANNERS, make_planner

__all__ = ["GreedyPlanner", "PLANNERS", "PlanRequest", "Planner", "Platform", "make_planner"]
