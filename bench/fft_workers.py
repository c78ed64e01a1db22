"""How many threads the prediction's FFTs should use: one thread against all of them, per grid
size, the prediction (``Predictor.predict`` on a Gaussian belief with the paper's drift kernel)
and the bare rfft2 + irfft2, interleaved so that both see the same load.

    .venv/bin/python bench/fft_workers.py [--cells 200,400,700,1000] [--rounds 15]   # prints JSON

For each size and thread count: the median CPU and wall milliseconds of one call. Threads pay
when they cut the wall time by more than the CPU time they add costs the rest of the machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import scipy.fft

from sarplanner.core import Grid, WindDriftMotion
from sarplanner.core.belief import Belief, Predictor


def measure(cells: int, rounds: int, calls: int = 5) -> dict:
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=cells * 10.0, height_m=cells * 10.0, cell_m=10.0)
    north, east = np.meshgrid(grid.centers_north(), grid.centers_east(), indexing="ij")
    belief = Belief.from_density(grid, np.exp(-0.5 * (east**2 + north**2) / (cells * 10.0 / 8) ** 2))
    kernel = WindDriftMotion().kernel(grid.cell_m, 1.0)
    bare = np.random.default_rng(0).random(grid.shape)
    predictors = {w: Predictor(grid, kernel, workers=w) for w in (1, -1)}
    calls_of = {
        "predict": lambda w: predictors[w].predict(belief),
        "fft": lambda w: scipy.fft.irfft2(scipy.fft.rfft2(bare, workers=w), s=grid.shape, workers=w),
    }
    samples: dict[str, list[tuple[float, float]]] = {}
    for r in range(rounds + 1):  # round 0 builds the FFT plans and caches: not counted
        for w in (1, -1):
            for what, call in calls_of.items():
                c0, t0 = time.process_time(), time.perf_counter()
                for _ in range(calls):
                    call(w)
                if r:
                    samples.setdefault(f"{what} workers={w}", []).append(
                        (1e3 * (time.process_time() - c0) / calls, 1e3 * (time.perf_counter() - t0) / calls))
    return {"cells": f"{cells}x{cells}"} | {
        key: {"cpu_ms": round(statistics.median(cpu for cpu, _ in v), 2),
              "wall_ms": round(statistics.median(wall for _, wall in v), 2)}
        for key, v in samples.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", default="200,400,700,1000", help="grid sides, comma-separated")
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args()
    print(json.dumps([measure(int(c), args.rounds) for c in args.cells.split(",")], indent=1))


if __name__ == "__main__":
    main()
