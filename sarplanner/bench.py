"""``sarplanner bench``: per-step cost of predict, update and plan, as ratios to the FFT floor.

Each case builds a synthetic search (a 4 km square, a Gaussian prior, vehicles abreast) and
runs the real simulator for a few steps with a phase timer. In the same run it times one bare
``scipy.fft`` rfft2 + irfft2 of the grid: the floor that a drifting step cannot beat, per node.
Times are medians over steps; compare ratios, not absolute numbers (the machine is shared).
"""

from __future__ import annotations

import contextlib
import math
import statistics
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import scipy.fft

from sarplanner.core import (
    ConstantSpeedVehicle,
    Grid,
    Pose,
    RangeDetectionSensor,
    StationaryMotion,
    WindDriftMotion,
    gaussian_prior,
)
from sarplanner.mission import load_mission
from sarplanner.planning import GreedyPlanner, Platform
from sarplanner.sim import Scenario, simulate

AREA_M = 4000.0


def fft_floor_ms(shape: tuple[int, int], repeats: int = 20) -> float:
    a = np.random.default_rng(0).random(shape)
    scipy.fft.irfft2(scipy.fft.rfft2(a), s=shape)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        scipy.fft.irfft2(scipy.fft.rfft2(a), s=shape)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def bench_scenario(n_cells: int, n_vehicles: int, motion: str, steps: int) -> Scenario:
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=AREA_M, height_m=AREA_M,
                         cell_m=AREA_M / n_cells)
    prior = gaussian_prior(grid, east_m=0.0, north_m=0.0, sigma_m=500.0)
    model = StationaryMotion() if motion == "stationary" else WindDriftMotion(drift_factor=0.2)
    vehicle = ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=1.1607)
    sensor = RangeDetectionSensor()
    platforms = tuple(Platform(name=f"uav{i + 1}", vehicle=vehicle, sensor=sensor) for i in range(n_vehicles))
    spacing = 200.0
    poses = tuple(Pose(east_m=(i - (n_vehicles - 1) / 2) * spacing, north_m=-1250.0, heading_rad=math.pi / 2,
                       alt_m=250.0) for i in range(n_vehicles))
    return Scenario(name=f"bench-{n_cells}-{n_vehicles}-{motion}", grid=grid, prior=prior, motion=model,
                    dt_s=1.0, steps=steps, platforms=platforms, start_poses=poses)


class PhaseTimer:
    def __init__(self) -> None:
        self.samples: dict[str, list[float]] = defaultdict(list)

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.samples[name].append(time.perf_counter() - t0)

    def median_ms(self, name: str) -> float:
        return 1e3 * statistics.median(self.samples[name])


def run_case(n_cells: int, n_vehicles: int, motion: str, steps: int = 20) -> dict:
    sc = bench_scenario(n_cells, n_vehicles, motion, steps)
    timer = PhaseTimer()
    simulate(sc, lambda: GreedyPlanner(), timer=timer)
    per_step = [sum(v) for v in zip(*(timer.samples[p] for p in ("predict", "plan", "update")), strict=True)]
    floor = fft_floor_ms(sc.grid.shape)
    nodes = n_vehicles + 1  # one per vehicle, plus the console
    step_ms = 1e3 * statistics.median(per_step)
    return {
        "grid": f"{n_cells}x{n_cells}", "vehicles": n_vehicles, "nodes": nodes, "motion": motion,
        "steps": steps, "step_ms": round(step_ms, 3),
        "predict_ms": round(timer.median_ms("predict"), 3), "update_ms": round(timer.median_ms("update"), 3),
        "plan_ms": round(timer.median_ms("plan"), 3), "fft_floor_ms": round(floor, 3),
        "step_per_node_over_fft_floor": round(step_ms / nodes / floor, 3),
    }


def mission_throughput(path: Path, steps: int | None = None) -> dict:
    mission = load_mission(path)
    sc = mission.scenario()
    t0 = time.perf_counter()
    result = simulate(sc, mission.make_planner)
    elapsed = time.perf_counter() - t0
    return {"mission": mission.name, "steps": result.steps, "seconds": round(elapsed, 3),
            "steps_per_s": round(result.steps / elapsed, 1)}


def run_all(progress=None) -> dict:
    cases = []
    combos = [(n, v, m) for n in (200, 400) for v in (2, 10) for m in ("stationary", "drifting")]
    for i, (n, v, m) in enumerate(combos):
        cases.append(run_case(n, v, m))
        if progress:
            progress(i + 1, len(combos) + 1)
    fig7 = Path(__file__).resolve().parent.parent / "missions" / "paper-fig7-two-uav.toml"
    out = {"cases": cases}
    if fig7.exists():
        out["fig7"] = mission_throughput(fig7)
    if progress:
        progress(len(combos) + 1, len(combos) + 1)
    return out
