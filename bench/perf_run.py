"""The `run` goal of issue 13: the bundled fleet of 100 vehicles at speedup 1 keeping up on a
1000 x 1000 grid of 10 m cells with a drifting target (p95 step latency < 1 s, lateness < 1 step).

``python bench/perf_run.py [--duration-s 60] [--out docs/performance-run.json]`` writes the mission
(100 PX4 planes on a 10 x 10 lattice, the same layout as ``sarplanner.bench``'s large case) into a
temporary directory, runs ``sarplanner run MISSION --speedup 1 --mode expected --json`` on it and
prints one JSON object: the run's step latency and lateness against the goals, its pacing (the
speedup flown when the service had to hold the fleet back), the CPU time of the run (service and
bundled fleet are one process tree) and, separately, of the fleet alone (``sarplanner sitl
--measure-cpu``, the same 100 vehicles with nobody planning), with the load average before and
after each. Not a test: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SARPLANNER = Path(sys.executable).with_name("sarplanner")
GOALS = {"run_step_latency_p95_ms": 1000.0, "run_lateness_max_steps": 1.0}


def mission_toml(vehicles: int = 100, cells: int = 1000, cell_m: float = 10.0, duration_s: float = 60.0) -> str:
    """A mission like the bench's large case: a Gaussian prior (sigma 500 m) in the middle of the
    grid, a drifting target, planes on a square lattice over 0.8 of the area, heading north."""
    area = cells * cell_m
    per_row = math.ceil(math.sqrt(vehicles))
    spacing = 0.8 * area / per_row
    rows = math.ceil(vehicles / per_row)
    out = [
        "[mission]", 'name = "bench-run-100"', f"duration_s = {duration_s}", "dt_s = 1.0", 'planner = "greedy"',
        "seed = 0", "", "[datum]", "lat_deg = 50.42", "lon_deg = -6.37", "alt_m = 0.0", "",
        "[grid]", "center_east_m = 0.0", "center_north_m = 0.0", f"width_m = {area}", f"height_m = {area}",
        f"cell_m = {cell_m}", "", "[prior]", 'kind = "gaussian"', "east_m = 0.0", "north_m = 0.0",
        "sigma_m = 500.0", "", "[motion]", 'kind = "wind_drift"', "a = 4.0", "b = 5.0", "v_max_m_s = 60.0",
        "mean_direction_deg = 90.0", "sigma_direction_deg = 45.0", "drift_factor = 0.2", "",
        "[sensors.radar]", "p_std = 0.8", "d_std_m = 250.0", "alpha_per_m = 0.004", "alpha_std_per_m = 0.004",
        "min_p_detect = 1e-6", "",
    ]
    for i in range(vehicles):
        east = (i % per_row - (per_row - 1) / 2) * spacing
        north = (i // per_row - (rows - 1) / 2) * spacing
        out += ["[[vehicles]]", f'name = "uav{i + 1}"', "speed_m_s = 50.0", "max_turn_rate_rad_s = 1.1607",
                "alt_m = 250.0", 'sensor = "radar"', f"start_east_m = {east:.1f}", f"start_north_m = {north:.1f}",
                "start_heading_deg = 0.0", 'autopilot = "px4"', 'airframe = "plane"', ""]
    return "\n".join(out)


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_mission(path: Path, timeout_s: float) -> dict:
    load0, cpu0, t0 = _load(), _children_cpu_s(), time.monotonic()
    proc = subprocess.run([str(SARPLANNER), "run", str(path), "--speedup", "1", "--mode", "expected", "--json",
                           "--no-rrd", "--no-journal"], capture_output=True, text=True, timeout=timeout_s)
    wall, cpu = time.monotonic() - t0, _children_cpu_s() - cpu0
    out: dict = {"exit_code": proc.returncode, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
                 "cpu_cores_used": round(cpu / wall, 2), "load_before": load0, "load_after": _load()}
    try:
        summary = json.loads(proc.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        out["stderr_tail"] = proc.stderr[-2000:]
        return out
    out["summary"] = {k: summary.get(k) for k in ("steps", "step_latency_ms", "step_lateness_s", "pacing",
                                                  "P_final", "nodes_identical") if k in summary}
    return out


def fleet_only(vehicles: int, seconds: float) -> dict:
    """The fake fleet's own CPU, nobody planning (sitl's --measure-cpu report)."""
    load0 = _load()
    proc = subprocess.run([str(SARPLANNER), "sitl", "--vehicles", str(vehicles), "--autopilot", "px4", "--airframe",
                           "plane", "--speedup", "1", "--measure-cpu", str(seconds), "--any-local-ports",
                           "--gcs-port", "0"], capture_output=True, text=True, timeout=seconds + 120)
    report: dict = {"exit_code": proc.returncode, "load_before": load0, "load_after": _load()}
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("{")]
    if lines:
        report["report"] = json.loads(lines[-1])
    else:
        report["output_tail"] = (proc.stdout + proc.stderr)[-2000:]
    return report


def goals(run: dict, dt_s: float = 1.0) -> dict:
    s = run.get("summary") or {}
    p95 = (s.get("step_latency_ms") or {}).get("p95")
    late = (s.get("step_lateness_s") or {}).get("max")
    return {
        "run_step_latency_p95_ms": {"goal": GOALS["run_step_latency_p95_ms"], "measured": p95,
                                    "met": p95 is not None and p95 < GOALS["run_step_latency_p95_ms"]},
        "run_lateness_max_steps": {"goal": GOALS["run_lateness_max_steps"],
                                   "measured": None if late is None else round(late / dt_s, 3),
                                   "met": late is not None and late / dt_s < GOALS["run_lateness_max_steps"]},
        "pacing": s.get("pacing"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--fleet-seconds", type=float, default=20.0, help="the fleet-only CPU measurement (0: skip)")
    ap.add_argument("--timeout-s", type=float, default=1800.0)
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="sarplanner-perf-run-") as tmp:
        path = Path(tmp) / "bench-run-100.toml"
        path.write_text(mission_toml(args.vehicles, duration_s=args.duration_s))
        run = run_mission(path, args.timeout_s)
    result = {"vehicles": args.vehicles, "grid": "1000x1000", "cell_m": 10.0, "duration_s": args.duration_s,
              "speedup": 1.0, "run": run, "goals": goals(run), "cpus": os.cpu_count()}
    if args.fleet_seconds > 0:
        result["fleet_only"] = fleet_only(args.vehicles, args.fleet_seconds)
    text = json.dumps(result, indent=1)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
