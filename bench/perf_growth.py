"""How the step cost grows: against vehicles (2-100) and cells (200^2-1000^2), stationary and
drifting, one shared belief and one belief per node. Writes docs/performance.md and its log-log
plot docs/performance.png (regenerate: ``python bench/perf_growth.py``; needs matplotlib).

Every point is ``sarplanner.bench.run_case`` in its own process (cells of 10 m, a Gaussian prior
of sigma 500 m, the greedy planner), the median over its steps after the first. Both wall and
CPU time are kept: on a shared machine the CPU time of the process is the steadier measure.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sarplanner.bench import GOALS, in_subprocess, run_all, run_case  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
VEHICLES = (2, 10, 30, 100)
CELLS = (200, 400, 700, 1000)
SERIES = [(m, b) for m in ("stationary", "drifting") for b in ("shared", "per-node")]


def point(n_cells: int, vehicles: int, motion: str, beliefs: str, steps: int) -> dict:
    return in_subprocess(run_case, n_cells, vehicles, motion, steps=steps, shared=beliefs == "shared", cell_m=10.0)


def plot(sweeps: dict, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, (key, xlabel) in zip(axes, (("vehicles", "vehicles (400 x 400 cells)"),
                                        ("cells", "cells (10 vehicles)")), strict=True):
        for motion, beliefs in SERIES:
            rows = sweeps[key][f"{motion}/{beliefs}"]
            x = [r["vehicles"] if key == "vehicles" else int(r["grid"].split("x")[0]) ** 2 for r in rows]
            ax.loglog(x, [r["step_cpu_ms"] for r in rows], marker="o",
                      linestyle="-" if beliefs == "shared" else "--", label=f"{motion}, {beliefs}")
        floors = sweeps[key]["drifting/shared"]
        x = [r["vehicles"] if key == "vehicles" else int(r["grid"].split("x")[0]) ** 2 for r in floors]
        ax.loglog(x, [r["fft_floor_cpu_ms"] for r in floors], color="grey", linestyle=":", label="one FFT (floor)")
        ax.axhline(1000.0, color="red", linewidth=0.8, label="1 s budget")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("CPU ms per step (median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("sarplanner: step cost (greedy planner, 10 m cells)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def table(rows: list[dict], first: str) -> list[str]:
    out = [f"| {first} | motion | beliefs | wall ms | CPU ms | predict | update | plan | FFT floor CPU ms | "
           "per node / floor (CPU) | peak RSS MB |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['vehicles'] if first == 'vehicles' else r['grid']} | {r['motion']} | {r['beliefs']} | "
                   f"{r['step_ms']:.1f} | {r['step_cpu_ms']:.1f} | {r['predict_ms']:.1f} | {r['update_ms']:.1f} | "
                   f"{r['plan_ms']:.1f} | {r['fft_floor_cpu_ms']:.2f} | {r['cpu_step_per_node_over_fft_floor']:.3f} | "
                   f"{r['peak_rss_mb']:.0f} |")
    return out


def goals_section(bench: dict, load_before: tuple[float, ...], load_after: tuple[float, ...]) -> list[str]:
    g = bench["goals"]
    run_src = g["run_step_latency_p95_ms"].get("source") or "not measured"

    def met(x: dict) -> str:
        return "met" if x["met"] else "**not met**"

    fig7, drift, large = g["fig7_steps_per_s"], g["drifting_step_per_node_over_fft_floor"], g["large_p95_s"]
    lat, late = g["run_step_latency_p95_ms"], g["run_lateness_max_steps"]
    return [
        "## The goals of issue 13 (`sarplanner bench --json`)",
        "",
        f"Measured right after the sweeps, load average {load_before[0]:.1f} before and {load_after[0]:.1f} after; "
        "judged on CPU time. The run goal: " + run_src + ".",
        "",
        "| goal | target | measured | |",
        "|---|---|---|---|",
        f"| figure 7 offline, steps per CPU s | >= {GOALS['fig7_steps_per_s']:.0f} | {fig7['measured_cpu']} "
        f"(wall {fig7['measured_wall']}; planning {100 * (fig7['plan_share_of_cpu'] or 0):.0f}% of the CPU) | "
        f"{met(fig7)} |",
        f"| worst drifting step per node / FFT floor (CPU) | <= {GOALS['drifting_step_per_node_over_fft_floor']} | "
        f"{drift['worst_cpu']} ({drift['worst_case']}: the planner per node "
        f"{drift.get('worst_case_plan_per_node_over_fft_floor_cpu')}, the filter per belief "
        f"{drift.get('worst_case_filter_per_belief_over_fft_floor_cpu')}; the filter's worst over the drifting "
        f"cases {drift['worst_filter_per_belief_over_fft_floor_cpu']}) | {met(drift)} |",
        f"| 100 vehicles, 1000 x 1000, drifting: step p95 (CPU s) | < {GOALS['large_p95_s']} (budget 1 s) | "
        f"{large['measured_cpu']} (wall {large['measured_wall']}; planning p95 {large['plan_cpu_p95_s']}) | "
        f"{met(large)} |",
        f"| `run`, 100 vehicles at speedup 1: step latency p95 (ms) | < {GOALS['run_step_latency_p95_ms']:.0f} | "
        f"{lat['measured']} | {met(lat)} |",
        f"| `run`: lateness, max (steps) | < {GOALS['run_lateness_max_steps']:.0f} | {late['measured']} "
        f"(pacing: {lat.get('pacing')}) | {met(late)} |",
        "",
        "Peak RSS per case (MB): " + ", ".join(f"{k} {v:.0f}" for k, v in g["peak_rss_mb"].items()) + ".",
        "",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--commit", default="", help="the commit measured, for the page's header")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "performance.md")
    ap.add_argument("--no-goals", action="store_true", help="skip the goals section (sarplanner bench's run_all)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    sweeps: dict = {"vehicles": {}, "cells": {}}
    for motion, beliefs in SERIES:
        key = f"{motion}/{beliefs}"
        sweeps["vehicles"][key] = [point(400, v, motion, beliefs, args.steps) for v in VEHICLES]
        sweeps["cells"][key] = [point(n, 10, motion, beliefs, args.steps) for n in CELLS]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    png = args.out.with_suffix(".png")
    plot(sweeps, png)
    load = os.getloadavg()
    bench = None if args.no_goals else run_all()
    load_goals = os.getloadavg()
    args.out.with_suffix(".json").write_text(json.dumps({"sweeps": sweeps, "bench": bench}, indent=1))
    lines = [
        "# Performance: how the step cost grows",
        "",
        f"Generated by `python bench/perf_growth.py` (commit {args.commit or '?'}) on "
        f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"{platform.machine()}, {os.cpu_count()} CPUs (shared by six engineers), load average (1 min) "
        f"{load_before[0]:.1f} before the sweeps and {load[0]:.1f} after them "
        "(wall times are inflated by waiting for a CPU, the CPU times are steadier: compare ratios within "
        "this page, not with other runs). Raw numbers: `performance.json`.",
        "",
        "Each point: the offline simulator (`sarplanner.bench.run_case`, greedy planner, cells of 10 m, Gaussian "
        f"prior of sigma 500 m), medians over {args.steps - 1} steps, in its own process. *shared*: one belief for "
        "every node (reliable links); *per-node*: one belief per vehicle plus the console (lossy links). The FFT "
        "floor is one bare rfft2 + irfft2 of the grid; *per node / floor* is the step CPU time divided by the number "
        "of nodes and by the floor's CPU time. predict, update and plan are wall ms.",
        "",
        f"![step cost, log-log]({png.name})",
        "",
        "## Against vehicles (400 x 400 cells)",
        "",
        *table([r for k in sweeps["vehicles"] for r in sweeps["vehicles"][k]], "vehicles"),
        "",
        "## Against cells (10 vehicles)",
        "",
        *table([r for k in sweeps["cells"] for r in sweeps["cells"][k]], "grid"),
        "",
        *([] if bench is None else goals_section(bench, load, load_goals)),
    ]
    args.out.write_text("\n".join(lines))
    print(json.dumps({"wrote": [str(args.out), str(png)]}))


if __name__ == "__main__":
    main()
