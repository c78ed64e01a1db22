"""Pure decentralised logic: search nodes, their logs and messages, in-memory networks (no I/O)."""

from sarplanner.network.bus import InMemoryBus, LinkFaults, Partition, parse_network_spec
from sarplanner.network.log import ObservationLog
from sarplanner.network.node import SearchNode
from sarplanner.network.observation import LikelihoodCache, Observation, canonical_order
from sarplanner.network.sync import Advert, Endpoint, Request

__all__ = ["Advert", "Endpoint", "InMemoryBus", "LikelihoodCache", "LinkFaults", "Observation",
           "ObservationLog", "Partition", "Request", "SearchNode", "canonical_order", "parse_network_spec"]
