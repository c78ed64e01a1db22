"""The `run` goal of issue 13: the bundled fleet of 100 vehicles at speedup 1 keeping up on a
1000 x 1000 grid of 10 m cells with a drifting target (p95 step latency < 1 s, lateness < 1 step).

``python bench/perf_run.py [--duration-s 60] [--out docs/performance-run.json]`` writes the mission
(``sarplanner.bench.run_mission_toml``: 100 PX4 planes on a 10 x 10 lattice, the bench's large case)
into a temporary directory, runs ``sarplanner run MISSION --speedup 1 --mode expected --json`` on it
and prints one JSON object: the run's step latency, lateness and pacing against the goals, the
CPU time of the run (service and bundled fleet) and, separately, of the fleet alone (``sarplanner
sitl --measure-cpu``, the same 100 vehicles with nobody planning), with the load average before
and after each. ``sarplanner bench --json`` reports the result kept in docs/performance-run.json.
Not a test: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sarplanner.bench import run_goal, run_goals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--fleet-seconds", type=float, default=20.0, help="the fleet-only CPU measurement (0: skip)")
    ap.add_argument("--timeout-s", type=float, default=1800.0,
                    help="stop the run with Ctrl-C after this long and keep its summary so far")
    ap.add_argument("--plan-threads", type=int, default=None, help="run's --plan-threads (default: run's own)")
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()
    result = run_goal(args.vehicles, args.duration_s, args.fleet_seconds, args.timeout_s, args.plan_threads)
    result["goals"] = run_goals(result)
    text = json.dumps(result, indent=1)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
