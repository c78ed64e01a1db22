"""Pure decentralised logic: search nodes, observations, the in-memory bus (no I/O)."""

from sarplanner.network.bus import InMemoryBus
from sarplanner.network.node import SearchNode
from sarplanner.network.observation import LikelihoodCache, Observation, canonical_order

__all__ = ["InMemoryBus", "LikelihoodCache", "Observation", "SearchNode", "canonical_order"]
