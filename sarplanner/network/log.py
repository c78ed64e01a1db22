"""The observation log each node keeps, and the summaries peers compare to find what is missing.

Every sender numbers its observations 1, 2, 3, ... A log's summary is, per sender, the highest
sequence number up to which it holds every observation (its contiguous prefix). A node that
sees a peer's summary asks that peer for the ids it lacks below the peer's prefix, so lost
packets are recovered by whoever has them (the sender or any relay), and a partition heals as
soon as any link across it carries a summary and the answers.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Iterable, Mapping

from sarplanner.network.observation import Entry


class ObservationLog:
    def __init__(self) -> None:
        self._by_id: dict[tuple[str, int], Entry] = {}
        self._by_step: dict[int, list[Entry]] = defaultdict(list)
        self._prefix: dict[str, int] = {}

    def __len__(self) -> int:
        return len(self._by_id)

    def __contains__(self, obs_id: tuple[str, int]) -> bool:
        return obs_id in self._by_id

    def add(self, obs: Entry) -> bool:
        """Keep an observation (or an operator input); False if its id is already held (a duplicate)."""
        if obs.id in self._by_id:
            return False
        self._by_id[obs.id] = obs
        self._by_step[obs.step].append(obs)
        p = self._prefix.get(obs.sender, 0)
        while (obs.sender, p + 1) in self._by_id:
            p += 1
        self._prefix[obs.sender] = p
        return True

    def at_step(self, step: int) -> list[Entry]:
        return self._by_step.get(step, [])

    def get(self, obs_id: tuple[str, int]) -> Entry | None:
        return self._by_id.get(obs_id)

    def ids(self) -> set[tuple[str, int]]:
        return set(self._by_id)

    def summary(self) -> dict[str, int]:
        """Per sender, the highest sequence number up to which every observation is held."""
        return dict(self._prefix)

    def missing_from(self, peer_summary: Mapping[str, int], limit: int | None = None) -> list[tuple[str, int]]:
        """Ids the peer holds (within its contiguous prefixes) that this log lacks, the first
        ``limit`` of them. Lazy: a summary claiming a huge prefix costs only what is returned
        (each sender's scan starts above the prefix held here)."""
        lacking = ((sender, seq) for sender, top in sorted(peer_summary.items())
                   for seq in range(self._prefix.get(sender, 0) + 1, top + 1) if (sender, seq) not in self._by_id)
        return list(itertools.islice(lacking, limit))

    def lookup(self, ids: Iterable[tuple[str, int]]) -> list[Entry]:
        return [self._by_id[i] for i in ids if i in self._by_id]
