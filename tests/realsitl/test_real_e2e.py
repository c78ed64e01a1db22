"""End to end with the real autopilots of ../shared/sitl through the pymavlink backend: take off the
way each family does, transit, guided search with virtual observations, RTL; P at the end within
the run-vs-offline tolerance of tests/service/test_run_e2e.py of an offline run planned with the
vehicle limits the run read from the autopilots (its clamp); a vehicle killed mid-search is marked
lost within a few seconds of vehicle time and the other goes on.

ArduPilot runs at speedup 4, the plane at 2 (paced by the vehicle clock; at 10 the planner, about 0.1 s
a step on a busy 2-core machine, falls behind the vehicles and the comparison is void); PX4 SIH runs
in real time. Missions are
the shipped ones cut short (tests/realsitl/harness.py). Parallel-safe (pytest -n auto): every
autopilot gets its own instance, ports and directory.
"""

from __future__ import annotations

import pytest

from tests.realsitl.harness import fly_real

# generous: PX4 SIH runs in real time, and a busy machine slows the lockstep further
pytestmark = [pytest.mark.realsitl, pytest.mark.slow, pytest.mark.timeout(900)]


def check_flew(run, kind):
    r = run.result
    autopilot = "px4" if kind.startswith("px4") else "ardupilot"
    assert r.steps == round(run.mission.duration_s / run.mission.dt_s) and not r.interrupted, run.log[-20:]
    for v in r.vehicles:
        assert v.identity.autopilot == autopilot, v
        assert v.took_off and v.flew_guided and v.lost_count == 0 and v.observations == r.steps, (v, run.log[-20:])
        assert v.guided_modes == {"OFFBOARD" if autopilot == "px4" else "GUIDED"}
        assert v.final_mode == "RTL", v
    for name, p in r.planned.items():   # planned with what the autopilot said it can do
        assert p.limits is not None and p.summary()["source"]["speed"] != "mission", (name, p)
    # (a ground station that stalls for seconds lets the vehicles fly on between steps: the lateness says so)
    assert run.within_tolerance(), (r.P[-1], run.offline, r.summary()["step_lateness_s"])


@pytest.mark.parametrize(("kind", "n", "steps", "speedup"), [
    ("arducopter", 2, 40, 4.0),
    # a plane does not wait for a late step: at 4x two busy loops beside the suite made a step 2.4 s
    # late (of vehicle time) and the search fell below tolerance; at 2x the planner has twice the time
    ("arduplane", 2, 40, 2.0),
    ("px4_quad", 1, 40, 1.0),
    ("px4_plane", 1, 40, 1.0),
])
def test_real_autopilots_fly_the_search_close_to_offline(real_autopilot, kind, n, steps, speedup):
    run = fly_real(real_autopilot, kind, steps=steps, n_vehicles=n, speedup=speedup)
    check_flew(run, kind)


def test_a_real_copter_killed_mid_search_is_lost_in_vehicle_time_and_the_other_goes_on(real_autopilot):
    run = fly_real(real_autopilot, "arducopter", steps=30, n_vehicles=2, kill_at_step=10)
    r = run.result
    assert r.steps == 30
    alive, killed = r.vehicles
    assert alive.lost_count == 0 and alive.observations == 30 and alive.final_mode == "RTL"
    assert killed.lost_count == 1 and killed.status == "lost"
    # killed at step 10: lost after 3 s of vehicle time (3 steps), well before the end
    assert 10 <= killed.observations <= 16, killed
    assert any("copter2: no telemetry for 3 s of vehicle time" in line for line in run.log)
