"""What the greedy planner's score field costs and saves (planning/score_field.py).

    .venv/bin/python bench/score_field.py [--cases 400:50,1000:100] [--steps 6] [--rounds 2]   # prints JSON

- ``cost``: per grid size (10 m cells, the paper's sensor at 250 m), the CPU time of one field of
  the grid and of one around a vehicle's 21 candidates, against the float32 bracket of those
  candidates, and their ratios per padded cell against per cell and candidate: the
  ``FIELD_CELL_COST`` that decides when (and which) field is built.
- ``cases``: the bench's drifting cases (``run_case``, shared belief) with the field and without
  it (``ScoreFields.get`` returning None), interleaved ``--rounds`` times: step and planning CPU
  time, median and p95, and the share of vehicles' decisions the field settled on its own.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from collections import Counter
from unittest import mock

import numpy as np

from sarplanner.bench import in_subprocess, run_case
from sarplanner.core import Grid, gaussian_prior
from sarplanner.core.sensor import RangeDetectionSensor
from sarplanner.planning import greedy
from sarplanner.planning.reward import ExpectedDetection
from sarplanner.planning.score_field import LOCAL_NODES, ScoreField, ScoreFields, kernels_for


def cost(cells: int, repeats: int = 5) -> dict:
    sensor = RangeDetectionSensor()
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=cells * 10.0, height_m=cells * 10.0, cell_m=10.0)
    belief = gaussian_prior(grid, east_m=0, north_m=0, sigma_m=500)
    kernels = kernels_for(sensor, 250.0, 10.0)
    assert kernels is not None
    ScoreField(belief, kernels)  # the kernels' FFTs
    reward = ExpectedDetection(belief, sensor, 250.0)
    east, north = np.linspace(0, 40, 21), np.linspace(0, 20, 21)

    def cpu(call) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.process_time()
            call()
            times.append(time.process_time() - t0)
        return min(times)
    ScoreField.around(belief, kernels, east, north)  # the kernels' FFTs for a local box
    field_s = cpu(lambda: ScoreField(belief, kernels))
    local_s = cpu(lambda: ScoreField.around(belief, kernels, east, north))
    direct_s = cpu(lambda: reward.bounds_many(east, north))
    rk = kernels.radius_cells
    window = min(2 * rk - 3, cells) ** 2
    padded, padded_local = (cells + 2 * rk) ** 2, (LOCAL_NODES + 2 * rk) ** 2
    per_cell = direct_s / 21 / window
    return {"grid": f"{cells}x{cells}", "field_cpu_ms": round(1e3 * field_s, 2),
            "local_field_cpu_ms": round(1e3 * local_s, 2),
            "float32_bracket_of_21_cpu_ms": round(1e3 * direct_s, 2),
            "field_cost_in_cells_of_eq20_per_padded_cell": round((field_s / padded) / per_cell, 1),
            "local_field_cost_in_cells_of_eq20_per_padded_cell": round((local_s / padded_local) / per_cell, 1)}


def case(cells: int, vehicles: int, steps: int, with_field: bool) -> dict:
    """``run_case`` with or without the field; counts the decisions the field settled alone."""
    settled: Counter[str] = Counter()
    best = greedy.best_candidate

    def counted(reward, east, north):
        bounds = reward.field_bounds_many(east, north)
        if bounds is not None:
            lo, hi = bounds
            floor = float(np.max(lo))
            settled["by_field"] += int(np.sum(hi >= floor - greedy.TIE_RTOL * abs(floor)) == 1)
        settled["decisions"] += 1
        return best(reward, east, north)

    with contextlib.ExitStack() as patches:
        patches.enter_context(mock.patch.object(greedy, "best_candidate", counted))
        if not with_field:
            patches.enter_context(mock.patch.object(ScoreFields, "get", lambda self, *a: None))
        r = run_case(cells, vehicles, "drifting", steps=steps, cell_m=10.0)
    keys = ("step_cpu_ms", "step_cpu_p95_ms", "plan_cpu_ms", "plan_cpu_p95_ms")
    return {k: r[k] for k in keys} | {"settled_by_field": round(settled["by_field"] / max(1, settled["decisions"]), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="400:50,1000:100", help="cells:vehicles, comma-separated")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    out: dict = {"cost": [cost(n) for n in (200, 400, 1000)], "cases": []}
    for spec in args.cases.split(","):
        cells, vehicles = (int(x) for x in spec.split(":"))
        runs: dict[str, list[dict]] = {"field": [], "direct": []}
        for _ in range(args.rounds):
            for name, flag in (("field", True), ("direct", False)):
                runs[name].append(in_subprocess(case, cells, vehicles, args.steps, flag))
        out["cases"].append({"grid": f"{cells}x{cells}", "vehicles": vehicles, "steps": args.steps, **runs})
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
