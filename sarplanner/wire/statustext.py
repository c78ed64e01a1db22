"""STATUSTEXT in chunks, joined: MAVLink 2 sends a text longer than 50 characters as several
STATUSTEXT messages. ``id`` != 0 names the text, ``chunk_seq`` counts from 0, and a chunk with a
NUL in it (pymavlink: shorter than 50 characters) is the last; ``id`` 0 is a text of one chunk.
PX4 does this ("Arming denied: Resolve system health failures first" came as "...firs" and "t").
"""

from __future__ import annotations


class StatusTextChunks:
    """Joins chunked STATUSTEXTs (module docstring). Bounded: one text in progress, at most
    ``MAX_CHUNKS`` chunks. A text whose last chunk never comes is given as it stands (a lost chunk
    shown as "[...]") when another text begins, at ``MAX_CHUNKS``, or once ``OVERDUE_S`` passed
    without a chunk (``overdue``): nothing the vehicle said is dropped."""

    TEXT = 50
    MAX_CHUNKS = 8
    OVERDUE_S = 1.0   # wall seconds without the next chunk: the rest was lost

    def __init__(self) -> None:
        self._id: int | None = None
        self._severity = 0
        self._parts: dict[int, str] = {}
        self._since_wall = 0.0                  # when the text in progress got its latest chunk

    def add(self, severity: int, text: str, text_id: int, chunk_seq: int, wall_s: float) -> list[tuple[int, str]]:
        """The texts complete after this chunk, as (severity, text)."""
        out = self.flush() if self._id is not None and text_id != self._id else []
        if text_id == 0:
            return [*out, (severity, text.rstrip())]  # PX4 ends its texts with a tab
        self._id, self._severity, self._since_wall = text_id, severity, wall_s
        if len(self._parts) < self.MAX_CHUNKS:
            self._parts.setdefault(chunk_seq, text)
        if len(text) < self.TEXT or len(self._parts) >= self.MAX_CHUNKS:
            out += self.flush()
        return out

    def overdue(self, wall_s: float) -> list[tuple[int, str]]:
        """The text in progress, given as it stands if its next chunk is ``OVERDUE_S`` late at ``wall_s``."""
        return self.flush() if wall_s - self._since_wall >= self.OVERDUE_S else []

    def flush(self) -> list[tuple[int, str]]:
        """The text in progress as it stands (none: [])."""
        if self._id is None:
            return []
        parts, self._id, self._parts = self._parts, None, {}
        first = min(parts)  # > 0: its start was lost, or given already (at MAX_CHUNKS)
        text = "[...]" * (first > 0) + "".join(parts.get(k, "[...]") for k in range(first, max(parts) + 1))
        return [(self._severity, text.rstrip())]
