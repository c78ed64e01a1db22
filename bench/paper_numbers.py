"""The paper's headline numbers (figs. 7 and 9) with hand-built scenarios; prints one JSON object.

    .venv/bin/python bench/paper_numbers.py [--seeds 0 1 2] [--skip-fig9]

Setups (the paper leaves start positions open; these are the issue-2 choices):

fig. 7 (two UAVs, stationary target): 4 km x 4 km grid on 10 m cells (400 x 400) centred on the
  prior, Gaussian prior sigma 500 m at the origin; V = 50 m/s, h = 250 m, u_max = 1.1607 rad/s,
  dt = 1 s, eq. 20 sensor (P_std 0.8, d_std 250 m, alpha = alpha_std = 1/250); the vehicles side by
  side 100 m apart at (-50, -1250) and (50, -1250) m, heading north (towards the prior centre);
  60 steps. Greedy with 21 and 41 candidate heading rates; cooperative with 21; quasi-optimal
  with 6 pieces of 10 s, J on a 40 m planning grid, starts zero/greedy/fan.
fig. 7 one UAV, 120 s: the same, one vehicle at (0, -1250) m heading north; quasi-optimal with
  12 pieces of 10 s.
fig. 9 (ten UAVs): 8 km x 8 km grid on 20 m cells (400 x 400) centred on the origin; a mixture
  prior from ``fig9_components(seed)``: K = 12 components, centres uniform in [-3.5, 3.5] km^2,
  weights uniform in [0.5, 1.5], sigmas uniform in [400, 1200] m, drawn in that order from
  ``numpy.random.default_rng(seed)``; ten vehicles abreast 800 m apart on the south edge
  (east = -3600, -2800, ..., 3600 m; north = -4000 m), heading north; 160 steps (one 8 km pass).
  Coordinated greedy (21 candidates) against the formation with lanes 800 m apart (the swath
  spans the area) and with the default lanes one sweep width apart (524 m). A formation flying
  the whole area at spacing S finds about W / S of a prior spread over it (0.65 at 800 m): its
  lane spacing decides its score.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from sarplanner.core import (
    ConstantSpeedVehicle,
    Grid,
    Pose,
    RangeDetectionSensor,
    StationaryMotion,
    gaussian_prior,
    mixture_prior,
)
from sarplanner.planning import Platform, make_planner
from sarplanner.planning.patterns import effective_sweep_width_m
from sarplanner.sim import Scenario, simulate

U_MAX = 1.1607


def _platforms(n: int) -> tuple[Platform, ...]:
    veh = ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=U_MAX)
    return tuple(Platform(name=f"uav{i}", vehicle=veh, sensor=RangeDetectionSensor()) for i in range(n))


def fig7_scenario(n_vehicles: int = 2, steps: int = 60, cell_m: float = 10.0) -> Scenario:
    g = Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=4000, cell_m=cell_m)
    east = [-50.0, 50.0] if n_vehicles == 2 else [0.0]
    poses = tuple(Pose(east_m=e, north_m=-1250.0, heading_rad=math.pi / 2, alt_m=250.0) for e in east)
    return Scenario(
        name=f"fig7-{n_vehicles}",
        grid=g,
        prior=gaussian_prior(g, east_m=0, north_m=0, sigma_m=500),
        motion=StationaryMotion(),
        dt_s=1.0,
        steps=steps,
        platforms=_platforms(n_vehicles),
        start_poses=poses,
    )


def fig9_components(seed: int, k: int = 12) -> list[tuple[float, float, float, float]]:
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-3500.0, 3500.0, size=(k, 2))
    weights = rng.uniform(0.5, 1.5, size=k)
    sigmas = rng.uniform(400.0, 1200.0, size=k)
    return [
        (float(w), float(c[0]), float(c[1]), float(s))
        for w, c, s in zip(weights, centres, sigmas, strict=True)
    ]


def fig9_scenario(seed: int) -> Scenario:
    g = Grid.centered(center_east_m=0, center_north_m=0, width_m=8000, height_m=8000, cell_m=20.0)
    poses = tuple(
        Pose(east_m=-3600.0 + 800.0 * i, north_m=-4000.0, heading_rad=math.pi / 2, alt_m=250.0)
        for i in range(10)
    )
    return Scenario(
        name=f"fig9-seed{seed}",
        grid=g,
        prior=mixture_prior(g, fig9_components(seed)),
        motion=StationaryMotion(),
        dt_s=1.0,
        steps=160,
        platforms=_platforms(10),
        start_poses=poses,
    )


def run(scenario: Scenario, planner: str, **options) -> dict:
    t0 = time.perf_counter()
    r = simulate(scenario, lambda: make_planner(planner, **options))
    return {
        "scenario": scenario.name,
        "planner": planner,
        "options": options,
        "steps": r.steps,
        "P_final": round(float(r.stats.P[-1]), 4),
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4])
    ap.add_argument("--skip-fig9", action="store_true")
    args = ap.parse_args()
    out: dict = {"sweep_width_m": round(effective_sweep_width_m(RangeDetectionSensor(), 250.0, 50.0, 1.0), 1)}
    two, one = fig7_scenario(2, 60), fig7_scenario(1, 120)
    out["fig7_two_uav_P60"] = [
        run(two, "greedy", n_candidates=21),
        run(two, "greedy", n_candidates=41),
        run(two, "cooperative", n_candidates=21),
        run(two, "quasi_optimal"),
    ]
    out["fig7_one_uav_P120"] = [
        run(one, "greedy", n_candidates=21),
        run(one, "greedy", n_candidates=41),
        run(one, "quasi_optimal", n_pieces=12),
    ]
    if not args.skip_fig9:
        out["fig9_ten_uav_P160"] = []
        for seed in args.seeds:
            sc = fig9_scenario(seed)
            out["fig9_ten_uav_P160"] += [
                {**run(sc, "greedy", n_candidates=21), "seed": seed},
                {**run(sc, "formation", lane_spacing_m=800.0), "seed": seed},
                {**run(sc, "formation"), "seed": seed},
            ]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
