"""The messages nodes exchange and how a node answers each: observations, adverts, requests.

- ``Observation``: published by its sender when made; relayed on request by anyone holding it
  (an ``OperatorInput`` travels the same way).
- ``Advert``: a node's log summary (per sender, its contiguous prefix), sent periodically.
- ``Request``: the ids a node lacks that an advert showed the advertiser holds, sent to it.

``Endpoint`` wraps a node: it turns each incoming message into the node's state change and the
replies to send, so the same logic runs over the in-memory bus and over MAVLink.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from sarplanner.network.node import SearchNode
from sarplanner.network.observation import Observation, OperatorInput

MAX_IDS_PER_REQUEST = 64


@dataclass(frozen=True, slots=True, kw_only=True)
class Advert:
    sender: str
    summary: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True, kw_only=True)
class Request:
    sender: str
    ids: tuple[tuple[str, int], ...]


Message = Observation | OperatorInput | Advert | Request


@dataclass(frozen=True, slots=True)
class Outgoing:
    """A reply to send: to one node (``to``) or, with ``to=None``, to everyone."""

    message: Message
    to: str | None = None


class Endpoint:
    def __init__(self, node: SearchNode):
        self.node = node
        self.duplicates = 0

    @property
    def name(self) -> str:
        return self.node.name

    def advert(self) -> Advert:
        return Advert(sender=self.node.name, summary=self.node.log.summary())

    def handle(self, message: Message, source: str) -> list[Outgoing]:
        if isinstance(message, Observation | OperatorInput):
            if not self.node.receive(message):
                self.duplicates += 1
            return []
        if isinstance(message, Advert):
            missing = self.node.log.missing_from(message.summary, limit=MAX_IDS_PER_REQUEST)
            return [Outgoing(Request(sender=self.node.name, ids=tuple(missing)), to=message.sender)] if missing else []
        if isinstance(message, Request):
            return [Outgoing(obs, to=message.sender) for obs in self.node.log.lookup(message.ids)]
        raise TypeError(f"unknown message {type(message).__name__}")
