"""Fly a heading rate through a vehicle link and measure the course change (vehicle time)."""

from __future__ import annotations

import asyncio
import math


def course_deg(t) -> float:
    return math.degrees(math.atan2(t.ve_m_s, t.vn_m_s))


async def fly_turn(v, u: float, duration_s: float) -> tuple[float, float, list[float]]:
    """Decide u once per vehicle second for duration_s; returns (course change deg, elapsed s, altitudes)."""
    t0 = v.telemetry()
    prev, total, alts, next_decision = course_deg(t0), 0.0, [], t0.time_s
    while True:
        t = v.telemetry()
        if t.time_s >= next_decision:
            v.set_heading_rate(u)
            next_decision += 1.0
        c = course_deg(t)
        total += (c - prev + 180.0) % 360.0 - 180.0
        prev = c
        alts.append(t.rel_alt_m)
        if t.time_s - t0.time_s >= duration_s:
            return total, t.time_s - t0.time_s, alts
        await asyncio.sleep(0.005)


def achieved_rate_rad_s(turned_deg: float, elapsed_s: float) -> float:
    """The heading rate flown, in the planner's sign (CCW positive; a compass course decreases)."""
    return -math.radians(turned_deg) / elapsed_s
