"""Endurance: how long each vehicle can still fly, and when it must be sent home.

The mission's ``[endurance]`` table (mission.EnduranceSettings) switches it on; without it no vehicle is
sent home for endurance and only the autopilots' own battery failsafes act.

**Time left.** Two estimates, and the one that leaves less usable time wins (the output says which):

* ``battery``: the vehicle's remaining battery (SYS_STATUS / BATTERY_STATUS ``battery_remaining``, or
  MAVSDK's ``telemetry.battery``; percent) and its drain rate, the least-squares slope of the reports
  over the last ``drain_window_s`` of *vehicle* time (``DrainEstimator``). Time left = percent /
  drain rate; a full battery lasts 100 / drain rate. No estimate until the reports span
  ``MIN_SPAN_S`` and the percentage has moved (a steady or rising battery: no estimate).
* ``endurance_s``: the mission's flight time from take-off, minus the vehicle time flown since its
  launch (for vehicles that report no battery, or a fuel gauge the planner does not trust).

**Reserve.** ``reserve_s + reserve_fraction x`` the full endurance (a full battery, or ``endurance_s``).

**Decision** (``must_go_home``, pure): home when time left <= time home + reserve, where time home =
the straight distance to its launch point / the speed it is planned with + ``climb_land_s``. The runtime
then sends it home on the existing RTL path, stops steering it (its node's decisions are not sent, its
last observations stay in every belief) and the others search on.

Everything here takes times as arguments: no clock, no I/O, so it is tested on made-up time series.

It watches from take-off: the transit to the start (a vehicle sent home there does not search) and the
search. What it does not know: the wind (the reserve covers it), and a home other than where the vehicle
was when ready to take off (a vehicle joined in flight: where and when it was first watched). Real PX4
SIH's simulated battery stops draining at ``SIM_BAT_MIN_PCT`` (50 % by default): its drain rate then
falls to nothing and nobody is sent home, as it should be for a battery that no longer drains.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from sarplanner.core.vehicle import Pose
from sarplanner.errors import CommandError, VehicleError
from sarplanner.events import EventSink, LogMessage, VehicleSentHome
from sarplanner.mission import EnduranceSettings, EnduranceSpec, Mission
from sarplanner.vehicle_port import Telemetry

MIN_SPAN_S = 10.0       # vehicle seconds of battery reports before a drain rate is fitted
MAX_SAMPLES = 4096      # battery samples kept per vehicle (a step each; the window trims them first)


class DrainEstimator:
    """Battery percent against vehicle time -> drain rate (percent per second), fitted by least squares on
    the last ``window_s``. A clock that runs backwards (the autopilot rebooted) starts the fit afresh."""

    def __init__(self, window_s: float = 60.0, min_span_s: float = MIN_SPAN_S):
        self.window_s, self.min_span_s = window_s, min_span_s
        self.samples: collections.deque[tuple[float, float]] = collections.deque(maxlen=MAX_SAMPLES)

    def add(self, t_s: float, pct: float) -> None:
        if not (math.isfinite(t_s) and math.isfinite(pct)):
            return
        if self.samples and t_s < self.samples[-1][0]:
            self.samples.clear()
        if self.samples and t_s == self.samples[-1][0]:
            self.samples.pop()
        self.samples.append((t_s, pct))
        while self.samples[0][0] < t_s - self.window_s:
            self.samples.popleft()

    @property
    def latest_pct(self) -> float | None:
        return self.samples[-1][1] if self.samples else None

    def rate_pct_s(self) -> float | None:
        """The drain rate (> 0), or None: too short a span, or a battery that does not drain."""
        s = self.samples
        if len(s) < 3 or s[-1][0] - s[0][0] < self.min_span_s:
            return None
        n = len(s)
        mt = sum(t for t, _ in s) / n
        mp = sum(p for _, p in s) / n
        stt = sum((t - mt) ** 2 for t, _ in s)
        slope = sum((t - mt) * (p - mp) for t, p in s) / stt
        return -slope if slope < 0 else None


@dataclass(frozen=True, slots=True, kw_only=True)
class TimeLeft:
    """What one estimate says: seconds of flight left, the reserve to keep, and where it came from."""

    source: str            # "battery" | "endurance_s"
    time_left_s: float
    reserve_s: float
    battery_pct: float | None = None
    drain_pct_s: float | None = None

    @property
    def usable_s(self) -> float:
        return self.time_left_s - self.reserve_s


def battery_time_left(spec: EnduranceSpec, pct: float, drain_pct_s: float) -> TimeLeft:
    full_s = 100.0 / drain_pct_s
    return TimeLeft(source="battery", time_left_s=pct / drain_pct_s,
                    reserve_s=spec.reserve_s + spec.reserve_fraction * full_s, battery_pct=pct, drain_pct_s=drain_pct_s)


def mission_time_left(spec: EnduranceSpec, flown_s: float) -> TimeLeft | None:
    if spec.endurance_s is None:
        return None
    return TimeLeft(source="endurance_s", time_left_s=spec.endurance_s - flown_s,
                    reserve_s=spec.reserve_s + spec.reserve_fraction * spec.endurance_s)


def least(*estimates: TimeLeft | None) -> TimeLeft | None:
    """The estimate that leaves the least usable time (time left - reserve); None if there is none."""
    known = [e for e in estimates if e is not None]
    return min(known, key=lambda e: e.usable_s) if known else None


def time_home_s(distance_m: float, speed_m_s: float, climb_land_s: float) -> float:
    return distance_m / speed_m_s + climb_land_s


def must_go_home(left: TimeLeft, home_s: float) -> bool:
    """What is left only just covers the way home plus the reserve."""
    return left.time_left_s <= home_s + left.reserve_s


@dataclass(frozen=True, slots=True, kw_only=True)
class SentHome:
    """The decision to send one vehicle home, with the numbers that made it."""

    vehicle: str
    time_s: float              # search time
    left: TimeLeft
    distance_home_m: float
    speed_m_s: float
    time_home_s: float

    def summary(self) -> dict:
        return {"time_s": self.time_s, "source": self.left.source, "time_left_s": round(self.left.time_left_s, 1),
                "time_home_s": round(self.time_home_s, 1), "reserve_s": round(self.left.reserve_s, 1),
                "distance_home_m": round(self.distance_home_m, 1), "speed_m_s": self.speed_m_s,
                "battery_pct": self.left.battery_pct,
                "drain_pct_s": None if self.left.drain_pct_s is None else round(self.left.drain_pct_s, 4)}

    def text(self) -> str:
        battery = (f", battery {self.left.battery_pct:.0f}% draining {self.left.drain_pct_s:.3f} %/s"
                   if self.left.battery_pct is not None and self.left.drain_pct_s is not None else "")
        return (f"{self.vehicle}: sent home for endurance at t={self.time_s:.0f} s: {self.left.time_left_s:.0f} s "
                f"left ({self.left.source}{battery}) <= {self.time_home_s:.0f} s home ({self.distance_home_m:.0f} m "
                f"at {self.speed_m_s:g} m/s + climb/landing) + {self.left.reserve_s:.0f} s reserve; "
                "the others search on")


@dataclass(slots=True)
class _Vehicle:
    spec: EnduranceSpec
    drain: DrainEstimator
    launch_s: float | None = None
    home_east_north_m: tuple[float, float] | None = None
    last: TimeLeft | None = None


@dataclass(slots=True)
class EnduranceWatch:
    """Each vehicle's estimates over the search; ``check`` says when one must go home. Times are vehicle
    seconds (battery fit, flight time) and search seconds (the decision's time stamp), passed in."""

    settings: EnduranceSettings
    vehicles: dict[str, _Vehicle] = field(default_factory=dict)

    def _of(self, name: str) -> _Vehicle:
        v = self.vehicles.get(name)
        if v is None:
            v = self.vehicles[name] = _Vehicle(self.settings.of(name), DrainEstimator(self.settings.drain_window_s))
        return v

    def launched(self, name: str, vehicle_time_s: float, east_m: float, north_m: float) -> None:
        """Where and when it took off (its home, and the start of its ``endurance_s``)."""
        v = self._of(name)
        v.launch_s, v.home_east_north_m = vehicle_time_s, (east_m, north_m)

    def check(self, name: str, *, vehicle_time_s: float, battery_pct: float | None, east_m: float,
              north_m: float, speed_m_s: float, search_time_s: float) -> SentHome | None:
        v = self._of(name)
        if v.launch_s is None or v.home_east_north_m is None:  # joined in flight: home and flight time from here
            self.launched(name, vehicle_time_s, east_m, north_m)
        assert v.launch_s is not None and v.home_east_north_m is not None
        if battery_pct is not None:
            v.drain.add(vehicle_time_s, battery_pct)
        rate = v.drain.rate_pct_s()
        pct = v.drain.latest_pct
        from_battery = battery_time_left(v.spec, pct, rate) if rate is not None and pct is not None else None
        v.last = left = least(from_battery, mission_time_left(v.spec, vehicle_time_s - v.launch_s))
        if left is None:
            return None
        distance = math.hypot(east_m - v.home_east_north_m[0], north_m - v.home_east_north_m[1])
        home_s = time_home_s(distance, speed_m_s, v.spec.climb_land_s)
        if not must_go_home(left, home_s):
            return None
        return SentHome(vehicle=name, time_s=search_time_s, left=left, distance_home_m=distance, speed_m_s=speed_m_s,
                        time_home_s=home_s)

    def latest(self, name: str) -> dict | None:
        """The latest estimate of a vehicle, for the summary."""
        v = self.vehicles.get(name)
        if v is None or v.last is None:
            return None
        return {"source": v.last.source, "time_left_s": round(v.last.time_left_s, 1),
                "reserve_s": round(v.last.reserve_s, 1), "battery_pct": v.last.battery_pct}


def watch_for(mission: Mission, flights: Sequence[Any]) -> EnduranceWatch | None:
    """The search's watch (None without an ``[endurance]`` table), each vehicle's launch point and time
    taken from the telemetry heard when it was ready to take off (``Flight.launch``), if any."""
    if mission.endurance is None:
        return None
    watch = EnduranceWatch(mission.endurance)
    for f in flights:
        t = getattr(f, "launch", None)
        if t is not None:
            east, north, _ = mission.datum.to_local(t.lat_deg, t.lon_deg, 0.0)
            watch.launched(f.name, t.time_s, east, north)
    return watch


async def check_flight(watch: EnduranceWatch, f: Any, t: Telemetry, pose: Pose, search_time_s: float,
                       emit: EventSink, say: Callable[[str], None]) -> bool:
    """Send this searching vehicle home (the runtime's RTL path) when its endurance says so; it is then out of
    the search for good (``lost`` and ``grounded``: not steered, not taken back, not rejoined). True if sent."""
    speed = f.spec.platform.vehicle.speed_m_s
    decision = watch.check(f.name, vehicle_time_s=t.time_s, battery_pct=t.battery_pct, east_m=pose.east_m,
                           north_m=pose.north_m, speed_m_s=speed, search_time_s=search_time_s)
    f.outcome.endurance = watch.latest(f.name)
    if decision is None:
        return False
    try:
        await f.link.return_to_launch()
    except (CommandError, VehicleError) as exc:
        say(f"{f.name}: must go home for endurance but RTL failed ({exc}); trying again next step")
        emit(LogMessage(time_s=search_time_s, level="error", text=f"{f.name}: endurance RTL failed: {exc}"))
        return False
    f.lost = f.grounded = True
    f.heard_wall_lost = t.received_wall_s
    f.outcome.status, f.outcome.returned = "returning", "endurance"
    f.outcome.endurance = decision.summary()
    emit(VehicleSentHome(time_s=search_time_s, vehicle=f.name, reason="endurance", text=decision.text(),
                         numbers=decision.summary()))
    say(decision.text())
    return True
