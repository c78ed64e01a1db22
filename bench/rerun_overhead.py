"""Rerun recording overhead per step and .rrd size for the figure-8 mission; prints JSON.

Usage: ``.venv/bin/python bench/rerun_overhead.py [--mission missions/paper-fig8-drift.toml]
[--pdf-every 1 5] [--repeat 2]``

For each ``pdf_every`` the same scenario is simulated with a recorder writing an .rrd (time
inside the recorder's calls and in ``close()`` is measured in that run, so the ratio is free of
run-to-run noise) and without one (the baseline). ``overhead_ratio`` = recorder ms per step /
simulator ms per step without the recorder's time. The process CPU time includes Rerun's
background encoder threads, which wall-clock time inside the calls does not see.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time

from sarplanner.adapters.rerun import make_recorder
from sarplanner.sim import Scenario, simulate


def fig8_scenario(path: str) -> tuple[Scenario, object, str]:
    """The mission file if it loads; otherwise figure 8 built by hand (same numbers)."""
    try:
        from sarplanner.mission import load_mission

        m = load_mission(path)
        return m.scenario(), m.make_planner, path
    except (ImportError, OSError) as exc:
        print(f"mission file unavailable ({exc}); building figure 8 by hand", file=sys.stderr)
    from sarplanner.core import (
        ConstantSpeedVehicle,
        Grid,
        Pose,
        RangeDetectionSensor,
        WindDriftMotion,
        gaussian_prior,
    )
    from sarplanner.planning import GreedyPlanner, Platform

    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=8000, height_m=8000, cell_m=20)
    low = RangeDetectionSensor()
    high = RangeDetectionSensor(d_std_m=500.0, alpha_per_m=1 / 500, alpha_std_per_m=1 / 500)
    fast = ConstantSpeedVehicle(speed_m_s=55, max_turn_rate_rad_s=1.0691)
    slow = ConstantSpeedVehicle(speed_m_s=40, max_turn_rate_rad_s=1.47)
    ne = math.pi / 4
    sc = Scenario(
        name="fig8-by-hand", grid=grid, prior=gaussian_prior(grid, east_m=-1500, north_m=-1500, sigma_m=500),
        motion=WindDriftMotion(mean_direction_rad=ne), dt_s=1.0, steps=150,
        platforms=(Platform(name="uav1", vehicle=fast, sensor=low),
                   Platform(name="uav2", vehicle=slow, sensor=high),
                   Platform(name="uav3", vehicle=fast, sensor=low)),
        start_poses=(Pose(east_m=-2596, north_m=-2172, heading_rad=ne, alt_m=250),
                     Pose(east_m=-2384, north_m=-2384, heading_rad=ne, alt_m=600),
                     Pose(east_m=-2172, north_m=-2596, heading_rad=ne, alt_m=250)))
    return sc, lambda: GreedyPlanner(n_candidates=21), "by hand"


class TimedSink:
    def __init__(self, recorder):
        self.recorder, self.seconds = recorder, 0.0

    def __call__(self, event) -> None:
        t = time.perf_counter()
        self.recorder(event)
        self.seconds += time.perf_counter() - t


def run(sc: Scenario, make_planner, rrd: str | None, pdf_every: int) -> dict:
    cpu0, t0 = time.process_time(), time.perf_counter()
    if rrd is None:
        result = simulate(sc, make_planner)
        rec_s = 0.0
    else:
        sink = TimedSink(make_recorder(rrd_path=rrd, pdf_every=pdf_every))
        result = simulate(sc, make_planner, on_event=sink)
        t = time.perf_counter()
        sink.recorder.close()
        rec_s = sink.seconds + time.perf_counter() - t
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return {"steps": result.steps, "wall_s": wall, "cpu_s": cpu, "recorder_s": rec_s,
            "P_final": float(result.stats.P[-1])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="missions/paper-fig8-drift.toml")
    ap.add_argument("--pdf-every", type=int, nargs="+", default=[1, 5])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    sc, make_planner, source = fig8_scenario(args.mission)
    out: dict = {"mission": sc.name, "source": source, "grid": [sc.grid.ny, sc.grid.nx],
                 "vehicles": len(sc.platforms), "steps": sc.steps, "cpus": os.cpu_count(), "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        simulate(sc, make_planner)  # warm-up: FFT plans, kernels, imports
        for every in args.pdf_every:
            rows = []
            for i in range(args.repeat):
                base = run(sc, make_planner, None, every)
                path = os.path.join(tmp, f"fig8-every{every}-{i}.rrd")
                rec = run(sc, make_planner, path, every)
                rows.append((base, rec, os.path.getsize(path)))
            steps = rows[0][1]["steps"]
            rec_ms = statistics.median(r["recorder_s"] for _, r, _ in rows) * 1e3 / steps
            sim_ms = statistics.median(r["wall_s"] - r["recorder_s"] for _, r, _ in rows) * 1e3 / steps
            base_ms = statistics.median(b["wall_s"] for b, _, _ in rows) * 1e3 / steps
            cpu_extra = statistics.median(r["cpu_s"] - b["cpu_s"] for b, r, _ in rows) * 1e3 / steps
            out["runs"].append({
                "pdf_every": every,
                "recorder_ms_per_step": round(rec_ms, 3),
                "simulator_ms_per_step_same_run": round(sim_ms, 3),
                "overhead_ratio": round(rec_ms / sim_ms, 4),
                "baseline_ms_per_step_separate_run": round(base_ms, 3),
                "extra_process_cpu_ms_per_step": round(cpu_extra, 3),
                "rrd_mb": round(statistics.median(s for _, _, s in rows) / 1e6, 2),
                "P_final": rows[0][1]["P_final"],
            })
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
