"""Issue 11: ``sarplanner sitl --mission M --speedup K`` in one process and ``sarplanner run M
--connect ... --connect ...`` in another fly the search (the vehicles once ended 30 km away with
P 0: the fakes flew a 50 m/s plane at a 45 deg bank and said nothing, the planner planned for 6 g).
The fake now reports its limits in its parameters (FW_AIRSPD_*, FW_R_LIM), the planner plans with
them, and the result matches an offline run of those limits from the same start poses."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sarplanner.mission import load_mission
from sarplanner.service.launch import RunRequest, fly
from sarplanner.sim.compare import offline_ensemble
from tests.sitl.conftest import free_port

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
STEPS = 30


# the unpaced fleet flies in vehicle time (about 150 s of wall time at 1x); the timeout leaves the
# service the time to say what went wrong (a transit gives up after 600 s of vehicle time)
@pytest.mark.timeout(900)
def test_sitl_mission_then_run_connect_flies_the_search():
    base = free_port(span=1)
    log: list[str] = []
    # speedup 1: the external fleet is not paced, so a busy machine starved the planner long enough for a
    # vehicle to count as lost: at 5x with two busy loops beside the suite (lost_count 1-4), at 2x at a
    # load average of 6-7 (lost_count 1)
    proc = subprocess.Popen([sys.executable, "-m", "sarplanner.cli", "sitl", "--mission", str(FIG7), "--speedup", "1",
                             "--api-base", str(base), "--gcs-port", "0", "--any-local-ports"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True, cwd=ROOT)
    try:
        assert "connect with" in proc.stdout.readline().decode()
        m = dataclasses.replace(load_mission(FIG7), duration_s=float(STEPS))
        try:
            r = fly(RunRequest(mission=m, mode="expected", observations="virtual",
                               connect=(f"udpin:127.0.0.1:{base}", f"udpin:127.0.0.1:{base + 1}")),
                    on_status=lambda line: log.append(f"{time.monotonic():.1f} {line}"))
        except Exception as exc:  # what the service said up to the failure
            raise AssertionError("\n".join(log[-30:])) from exc
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=20)
        proc.stdout.close()
    assert r.steps == STEPS and not r.interrupted, log[-30:]
    for v in r.vehicles:
        assert v.took_off and v.flew_guided and v.lost_count == 0 and v.final_mode == "RTL", (v.summary(), log[-30:])
    for spec in m.vehicles:   # the transit ended near the start, not 30 km away
        p = r.start_poses[spec.name]
        assert abs(p.east_m - spec.start.east_m) < 200 and abs(p.north_m - spec.start.north_m) < 200
    # the vehicles say what they fly (50 m/s, FW_R_LIM 50 deg: 0.23 rad/s); offline with those limits
    planned = {name: pv.planned for name, pv in r.planned.items()}
    assert all(pv.max_turn_rate_rad_s < 0.3 for pv in planned.values()), planned
    flown = dataclasses.replace(m, vehicles=tuple(
        dataclasses.replace(v, platform=dataclasses.replace(v.platform, vehicle=planned[v.name])) for v in m.vehicles))
    offline = offline_ensemble(flown.scenario(), flown.make_planner, r.start_poses, r.steps)
    assert min(offline) - 0.05 <= r.P[-1] <= max(offline) + 0.1, (r.P[-1], offline)
