"""Planner names as the CLI and mission files spell them."""

from __future__ import annotations

from collections.abc import Callable

from sarplanner.planning.base import Planner
from sarplanner.planning.greedy import GreedyPlanner

PLANNERS: dict[str, Callable[..., Planner]] = {
    "greedy": GreedyPlanner,
}


def make_planner(name: str, **options) -> Planner:
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; choose one of {', '.join(sorted(PLANNERS))}") from None
    return factory(**options)
