"""The operator in the loop: reports that come in while ``run`` flies (issue 15).

The HTTP API (adapters/http_api.py, its own thread) turns each request into a report
(core/reports.py: a sighting, a cleared area, a new datum) with ``OperatorInbox.sighting`` /
``cleared`` / ``datum``, which check it against the mission (positions in its frame, east/north
metres or lat/lon) and queue it, bounded; what cannot be taken is refused and counted by reason.
At each step the search loop (runtime.py) hands what is queued to the team with
``apply_operator_inputs``: the console makes each an ``OperatorInput`` of that step and sends it
to every node like an observation, and every node applies it after the step's observations.
Every input is logged with the wall time it was received, the step and vehicle time it was
applied at, and goes to the recording (``OperatorReported``) and the journal.
"""

from __future__ import annotations

import queue
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sarplanner.core.grid import Grid
from sarplanner.core.reports import ClearedArea, Datum, Report, Sighting
from sarplanner.errors import OperatorInputError, OperatorRefused
from sarplanner.events import EventSink, OperatorReported, StepRecorded
from sarplanner.network.observation import MAX_OPERATOR_INPUTS, OperatorInput
from sarplanner.network.team import SearchTeam
from sarplanner.service.journal import SearchJournal
from sarplanner.service.operator_format import report_fields, report_kind

MAX_PENDING = 64
"""Reports waiting for the next step at most; more are refused (``queue_full``)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Pending:
    report: Report
    received_wall: str   # ISO 8601 UTC, when the API took it
    number: int          # the order it was accepted in (1, 2, ...)


class OperatorInbox:
    """Between the API's thread and the search loop: a bounded queue, counters, the log of what was
    applied and the search's latest state (for ``GET /status``). Thread-safe."""

    def __init__(self, grid: Grid, to_local: Callable[[float, float], tuple[float, float]] | None = None,
                 max_pending: int = MAX_PENDING, steps: int | None = None):
        self.grid = grid
        self._to_local = to_local
        self._queue: queue.Queue[Pending] = queue.Queue(maxsize=max_pending)
        self._lock = threading.Lock()
        self._accepted = 0
        self._closed = False
        self.refused: Counter[str] = Counter()
        self.applied: list[dict] = []
        self._status: dict = {"state": "starting", "step": 0, "steps": steps, "P_k": None, "vehicles": []}

    # -- the API's side ----------------------------------------------------------------------
    def position(self, where: str, east_m: float | None, north_m: float | None, lat_deg: float | None,
                 lon_deg: float | None, *, on_grid: bool = False) -> tuple[float, float]:
        """(east, north) m in the mission frame from either pair; OperatorInputError naming the field."""
        local = east_m is not None or north_m is not None
        if local == (lat_deg is not None or lon_deg is not None):
            raise OperatorInputError(where, "give either east_m and north_m or lat_deg and lon_deg")
        if local:
            if east_m is None or north_m is None:
                raise OperatorInputError(where, "give both east_m and north_m")
            e, n = float(east_m), float(north_m)
        else:
            if lat_deg is None or lon_deg is None:
                raise OperatorInputError(where, "give both lat_deg and lon_deg")
            if self._to_local is None:
                raise OperatorInputError(where, "this mission has no geodetic datum: give east_m and north_m")
            e, n = self._to_local(float(lat_deg), float(lon_deg))
        g = self.grid
        margin = 0.0 if on_grid else max(g.east_m - g.west_m, g.north_m - g.south_m)
        if not (g.west_m - margin <= e <= g.east_m + margin and g.south_m - margin <= n <= g.north_m + margin):
            what = "on the grid" if on_grid else "within one grid size of the grid"
            raise OperatorInputError(where, f"({e:.1f} E, {n:.1f} N) m is not {what} [{g.west_m:g}, {g.east_m:g}] x "
                                    f"[{g.south_m:g}, {g.north_m:g}] m")
        return e, n

    def sighting(self, *, sigma_m: float, reliability: float, east_m: float | None = None,
                 north_m: float | None = None, lat_deg: float | None = None, lon_deg: float | None = None) -> int:
        e, n = self.position("position", east_m, north_m, lat_deg, lon_deg)
        return self.submit(_build("sighting", lambda: Sighting(east_m=e, north_m=n, sigma_m=sigma_m,
                                                                reliability=reliability)))

    def cleared(self, *, pod: float, vertices_east_north_m: Sequence[Sequence[float]] | None = None,
                vertices_lat_lon_deg: Sequence[Sequence[float]] | None = None) -> int:
        if (vertices_east_north_m is None) == (vertices_lat_lon_deg is None):
            raise OperatorInputError("vertices", "give either vertices_east_north_m or vertices_lat_lon_deg")
        if vertices_east_north_m is not None:
            points = [self.position(f"vertices_east_north_m[{i}]", v[0], v[1], None, None)
                      for i, v in enumerate(vertices_east_north_m)]
        else:
            points = [self.position(f"vertices_lat_lon_deg[{i}]", None, None, v[0], v[1])
                      for i, v in enumerate(vertices_lat_lon_deg or [])]
        return self.submit(_build("vertices", lambda: ClearedArea.rounded(points, pod)))

    def datum(self, *, sigma_m: float, weight: float = 1.0, east_m: float | None = None,
              north_m: float | None = None, lat_deg: float | None = None, lon_deg: float | None = None) -> int:
        e, n = self.position("position", east_m, north_m, lat_deg, lon_deg, on_grid=True)
        return self.submit(_build("datum", lambda: Datum(east_m=e, north_m=n, sigma_m=sigma_m, weight=weight)))

    def submit(self, report: Report, received_wall: str | None = None) -> int:
        """Queue a report for the next step; its number (1, 2, ...), or ``Refused`` (counted)."""
        with self._lock:
            if self._closed:
                self.refused["search_over"] += 1
                raise OperatorRefused("search_over", "the search is over: no more reports are taken")
            if self._accepted >= MAX_OPERATOR_INPUTS:
                self.refused["too_many"] += 1
                raise OperatorRefused("too_many", f"{MAX_OPERATOR_INPUTS} reports taken already, "
                                                  "the most one search takes")
            try:
                self._queue.put_nowait(Pending(report=report, received_wall=received_wall or _utc_now(),
                                               number=self._accepted + 1))
            except queue.Full:
                self.refused["queue_full"] += 1
                raise OperatorRefused("queue_full", f"{self._queue.maxsize} reports wait for the next step already; "
                                            "try again in a step") from None
            self._accepted += 1
            return self._accepted

    def status(self) -> dict:
        with self._lock:
            return {**self._status, "reports": {"accepted": self._accepted, "applied": len(self.applied),
                                                "pending": self._queue.qsize(), "refused": dict(self.refused)}}

    # -- the search's side -------------------------------------------------------------------
    def drain(self) -> list[Pending]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def record_applied(self, record: dict) -> None:
        with self._lock:
            self.applied.append(record)

    def on_event(self, event: object) -> None:
        """Follow the search's events (an ``EventSink``) for ``GET /status``."""
        if isinstance(event, StepRecorded):
            with self._lock:
                self._status = {"state": "searching", "step": event.step, "time_s": event.time_s,
                                "steps": self._status.get("steps"), "P_k": event.P,
                                "vehicles": [{"name": v.name, "status": v.status, "east_m": v.pose.east_m,
                                              "north_m": v.pose.north_m, "alt_m": v.pose.alt_m}
                                             for v in event.vehicles]}

    def close(self) -> None:
        """The search is over: later reports are refused; what was still queued is counted as refused."""
        with self._lock:
            self._closed = True
            self._status = {**self._status, "state": "ended"}
            left = len(self.drain())
            if left:
                self.refused["search_over"] += left

    def summary(self) -> dict:
        with self._lock:
            return {"accepted": self._accepted, "applied": list(self.applied), "refused": dict(self.refused)}


def apply_operator_inputs(inbox: OperatorInbox, team: SearchTeam, step: int, emit: EventSink, log,
                          journal: SearchJournal | None = None) -> list[OperatorInput]:
    """Hand what the operator sent since the last step to the team, for this step (the search loop
    calls this before the step's observations are applied), journaled before they are; returns the
    entries made."""
    made = []
    t_s = step * team.dt_s
    for p in inbox.drain():
        entry = team.operator_input(p.report, now_s=t_s)
        kind = report_kind(p.report)
        record = {"kind": kind, "id": list(entry.id), "number": p.number, "step": entry.step,
                  "vehicle_time_s": t_s, "received_wall": p.received_wall, **report_fields(p.report)}
        inbox.record_applied(record)
        emit(OperatorReported(step=entry.step, time_s=t_s, seq=entry.seq, received_wall=p.received_wall,
                              report=p.report))
        log("info", f"operator {kind} #{entry.seq} (received {p.received_wall}) applied at step {entry.step}: "
                    + ", ".join(f"{k} {v}" for k, v in report_fields(p.report).items()), t_s)
        made.append(entry)
    if journal is not None and made:
        journal.operated(step, made)
    return made


def _build(field: str, make: Callable[[], Report]) -> Report:
    try:
        return make()
    except ValueError as exc:
        raise OperatorInputError(field, str(exc)) from None


def _utc_now() -> str:
    import datetime

    return datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")
