"""The in-memory network between nodes: reliable broadcast (lossy links come with issue 6)."""

from __future__ import annotations

from sarplanner.network.node import SearchNode
from sarplanner.network.observation import Observation


class InMemoryBus:
    """Delivers every published observation to every attached node, immediately and once."""

    def __init__(self) -> None:
        self._nodes: list[SearchNode] = []
        self.published = 0

    def attach(self, node: SearchNode) -> None:
        self._nodes.append(node)

    def publish(self, obs: Observation) -> None:
        self.published += 1
        for node in self._nodes:
            node.receive(obs)
