"""What the closed loop over MAVLink costs the search: P at the end of a ``sarplanner run``
against the offline simulation from the same start poses (exactly, and the median of 12 runs
from those poses give or take 15 m / 2 deg: greedy search is chaotic in its start poses), for
every autopilot, airframe and backend, with the planner's step latency (telemetry in to
setpoint out).

    .venv/bin/python bench/mavlink_vs_offline.py     # prints JSON, one row per run

Runs the bundled fake autopilots on loopback (ports 34540+ for PX4, any free TCP port for
ArduPilot), in expected mode so that every run goes to the horizon.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
from pathlib import Path

from sarplanner.mission import load_mission
from sarplanner.service.launch import RunRequest, fly
from sarplanner.sim.compare import offline_ensemble

ROOT = Path(__file__).resolve().parent.parent
CASES = [("px4", "plane", "pymavlink", "paper-fig7-two-uav", 10.0),
         ("px4", "plane", "mavsdk", "paper-fig7-two-uav", 10.0),
         ("ardupilot", "plane", "pymavlink", "paper-fig7-two-uav", 10.0),
         ("px4", "copter", "pymavlink", "demo-two-copters", 20.0),
         ("px4", "copter", "mavsdk", "demo-two-copters", 20.0),
         ("ardupilot", "copter", "pymavlink", "demo-two-copters", 20.0)]


def main() -> None:
    rows = []
    for i, (autopilot, airframe, backend, name, speedup) in enumerate(CASES):
        m = load_mission(ROOT / "missions" / f"{name}.toml")
        m = dataclasses.replace(m, vehicles=tuple(dataclasses.replace(v, autopilot=autopilot, airframe=airframe)
                                                  for v in m.vehicles))
        r = fly(RunRequest(mission=m, mode="expected", backend=backend, speedup=speedup, api_base=34540 + 10 * i,
                           tcp_base=0))
        ensemble = offline_ensemble(m.scenario(), m.make_planner, r.start_poses, r.steps)
        offline, typical = ensemble[0], statistics.median(ensemble)
        rows.append({"mission": name, "autopilot": autopilot, "airframe": airframe, "backend": backend,
                     "speedup": speedup, "steps": r.steps, "P_mavlink": round(r.P[-1], 4),
                     "P_offline": round(offline, 4), "ratio": round(r.P[-1] / offline, 3),
                     "P_offline_median": round(typical, 4), "P_offline_range": [round(min(ensemble), 4),
                                                                               round(max(ensemble), 4)],
                     "ratio_to_median": round(r.P[-1] / typical, 3),
                     "latency_ms_median": round(statistics.median(r.latencies_ms), 2),
                     "latency_ms_p95": round(sorted(r.latencies_ms)[int(0.95 * (len(r.latencies_ms) - 1))], 2),
                     "lateness_s_median": round(statistics.median(r.lateness_s), 3)})
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
