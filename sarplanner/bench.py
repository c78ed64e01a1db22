"""``sarplanner bench``: per-step cost of predict, update and plan, as ratios to the FFT floor.

Each case builds a synthetic search (a square area, a Gaussian prior, vehicles abreast or on a
lattice) and runs the real simulator for a few steps with a phase timer, once with the shared
belief that reliable links allow and once with one belief per node (what lossy links need). In
the same process it times one bare ``scipy.fft`` rfft2 + irfft2 of the grid (same threads as the
predictor): the floor a drifting step cannot beat, per belief. Every case runs in its own
process so that its peak RSS is its own. Times are medians over steps (p95 for the large
case); compare ratios within one run, not absolute numbers (the machine may be shared).

Goals (issue 13), each reported in ``goals`` with the measured value and met / not met: figure 7
>= 1000 steps/s offline; every drifting case <= 3x the FFT floor per node; 100 vehicles on 1000 x
1000 cells of 10 m, drifting, p95 step < 0.5 s in ``simulate`` (budget 1 s); ``run`` with the
bundled fleet of those 100 vehicles at speedup 1 keeping up (p95 step latency < 1 s, lateness < 1
step); peak RSS of each case. The run goal takes minutes (a fleet of 100 fake PX4 planes flying in
real time): ``run_goal`` measures it (``sarplanner bench --json --run-goal``, or
``bench/perf_run.py``), otherwise the last measurement kept in ``docs/performance-run.json`` is
reported with its date and load average.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import multiprocessing
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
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
from sarplanner.core.belief import FFT_WORKERS
from sarplanner.mission import load_mission
from sarplanner.planning import GreedyPlanner, Platform
from sarplanner.sim import Scenario, simulate

AREA_M = 4000.0
PRIOR_SIGMA_M = 500.0
BUDGET_S = 1.0  # one step of real time (dt = 1 s)
GOALS = {"fig7_steps_per_s": 1000.0, "drifting_step_per_node_over_fft_floor": 3.0, "large_p95_s": 0.5,
         "run_step_latency_p95_ms": 1000.0, "run_lateness_max_steps": 1.0}
ROOT = Path(__file__).resolve().parent.parent
RUN_RESULT = ROOT / "docs" / "performance-run.json"


def fft_floor_ms(shape: tuple[int, int], repeats: int = 20, clock=time.perf_counter) -> float:
    """Median time of one bare rfft2 + irfft2 of the grid, with the predictor's threads."""
    a = np.random.default_rng(0).random(shape)
    scipy.fft.irfft2(scipy.fft.rfft2(a, workers=FFT_WORKERS), s=shape, workers=FFT_WORKERS)
    times = []
    for _ in range(repeats):
        t0 = clock()
        scipy.fft.irfft2(scipy.fft.rfft2(a, workers=FFT_WORKERS), s=shape, workers=FFT_WORKERS)
        times.append(clock() - t0)
    return 1e3 * statistics.median(times)


def bench_scenario(n_cells: int, n_vehicles: int, motion: str, steps: int, cell_m: float | None = None) -> Scenario:
    """``cell_m=None``: the grid covers AREA_M whatever the cell count; else cells of cell_m."""
    area = AREA_M if cell_m is None else n_cells * cell_m
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=area, height_m=area, cell_m=area / n_cells)
    prior = gaussian_prior(grid, east_m=0.0, north_m=0.0, sigma_m=PRIOR_SIGMA_M)
    model = StationaryMotion() if motion == "stationary" else WindDriftMotion(drift_factor=0.2)
    vehicle = ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=1.1607)
    sensor = RangeDetectionSensor()
    platforms = tuple(Platform(name=f"uav{i + 1}", vehicle=vehicle, sensor=sensor) for i in range(n_vehicles))
    # up to ten abreast 200 m apart, 1.25 km south of the prior's centre; more on a square lattice
    per_row = n_vehicles if n_vehicles <= 10 else math.ceil(math.sqrt(n_vehicles))
    spacing = 200.0 if n_vehicles <= 10 else 0.8 * area / per_row
    rows = math.ceil(n_vehicles / per_row)
    poses = tuple(Pose(east_m=(i % per_row - (per_row - 1) / 2) * spacing,
                       north_m=-1250.0 if rows == 1 else (i // per_row - (rows - 1) / 2) * spacing,
                       heading_rad=math.pi / 2, alt_m=250.0) for i in range(n_vehicles))
    return Scenario(name=f"bench-{n_cells}-{n_vehicles}-{motion}", grid=grid, prior=prior, motion=model,
                    dt_s=1.0, steps=steps, platforms=platforms, start_poses=poses)


class PhaseTimer:
    """Wall time per phase, and the process's CPU time (all threads): on a loaded machine the
    CPU time is the better estimate of what the step costs."""

    def __init__(self) -> None:
        self.samples: dict[str, list[float]] = defaultdict(list)
        self.cpu: dict[str, list[float]] = defaultdict(list)

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.samples[name].append(time.perf_counter() - t0)
            self.cpu[name].append(time.process_time() - c0)

    def median_ms(self, name: str) -> float:
        return 1e3 * statistics.median(self.samples[name])


def _peak_rss_mb() -> float:
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def run_case(n_cells: int, n_vehicles: int, motion: str, steps: int = 6, *, shared: bool = True,
             cell_m: float | None = None, plan_threads: int = 1) -> dict:
    """One case; ``plan_threads`` nodes plan at once (1: the CPU times then add up per step)."""
    sc = bench_scenario(n_cells, n_vehicles, motion, steps, cell_m)
    timer = PhaseTimer()
    simulate(sc, lambda: GreedyPlanner(), timer=timer, shared_belief=shared, plan_threads=plan_threads)
    phases = ("predict", "plan", "update")
    per_step = [sum(v) for v in zip(*(timer.samples[p] for p in phases), strict=True)]
    per_step = per_step[1:] or per_step  # the first step builds the FFT plans
    cpu_step = [sum(v) for v in zip(*(timer.cpu[p] for p in phases), strict=True)]
    cpu_step = cpu_step[1:] or cpu_step
    floor = fft_floor_ms(sc.grid.shape)
    floor_cpu = fft_floor_ms(sc.grid.shape, clock=time.process_time)
    nodes = n_vehicles + 1  # one per vehicle, plus the console
    step_ms = 1e3 * statistics.median(per_step)
    step_cpu_ms = 1e3 * statistics.median(cpu_step)
    return {
        "grid": f"{n_cells}x{n_cells}", "cell_m": round(sc.grid.cell_m, 3), "vehicles": n_vehicles, "nodes": nodes,
        "motion": motion, "beliefs": "shared" if shared else "per-node", "steps": steps, "plan_threads": plan_threads,
        "step_ms": round(step_ms, 3), "step_p95_ms": round(1e3 * float(np.percentile(per_step, 95)), 3),
        "step_cpu_ms": round(step_cpu_ms, 3),
        "step_cpu_p95_ms": round(1e3 * float(np.percentile(cpu_step, 95)), 3),
        "predict_ms": round(timer.median_ms("predict"), 3), "update_ms": round(timer.median_ms("update"), 3),
        "plan_ms": round(timer.median_ms("plan"), 3), "fft_floor_ms": round(floor, 3),
        "plan_cpu_p95_ms": round(1e3 * float(np.percentile(timer.cpu["plan"][1:] or timer.cpu["plan"], 95)), 3),
        "plan_cpu_ms": round(1e3 * statistics.median(timer.cpu["plan"][1:] or timer.cpu["plan"]), 3),
        "fft_floor_cpu_ms": round(floor_cpu, 3),
        "step_per_node_over_fft_floor": round(step_ms / nodes / floor, 3),
        # the same ratio on CPU time, both sides: steady on a loaded machine, what the goal uses
        "cpu_step_per_node_over_fft_floor": round(step_cpu_ms / nodes / floor_cpu, 3),
        "filter_per_belief_over_fft_floor": round(
            (timer.median_ms("predict") + timer.median_ms("update")) / (1 if shared else nodes) / floor, 3),
        # predict + update alone, per belief, on CPU time: what the FFT floor bounds (the planner aside)
        "cpu_filter_per_belief_over_fft_floor": round(
            1e3 * (statistics.median(timer.cpu["predict"][1:] or timer.cpu["predict"])
                   + statistics.median(timer.cpu["update"][1:] or timer.cpu["update"]))
            / (1 if shared else nodes) / floor_cpu, 3),
        "peak_rss_mb": _peak_rss_mb(),
    }


def mission_throughput(path: Path, repeats: int = 3) -> dict:
    mission = load_mission(path)
    sc = mission.scenario()
    rates, cpu_rates, plan_shares = [], [], []
    for _ in range(repeats):
        timer = PhaseTimer()
        t0, c0 = time.perf_counter(), time.process_time()
        result = simulate(sc, mission.make_planner, timer=timer)
        cpu = max(time.process_time() - c0, 1e-9)
        rates.append(result.steps / (time.perf_counter() - t0))
        cpu_rates.append(result.steps / cpu)
        plan_shares.append(sum(timer.cpu["plan"]) / cpu)
    return {"mission": mission.name, "steps": result.steps, "repeats": repeats,
            "steps_per_s": round(statistics.median(rates), 1),
            "steps_per_cpu_s": round(statistics.median(cpu_rates), 1),
            "plan_share_of_cpu": round(statistics.median(plan_shares), 3), "peak_rss_mb": _peak_rss_mb()}


def in_subprocess(fn, *args, **kwargs) -> dict:
    """``fn(*args, **kwargs)`` in a forked process of its own: its peak RSS is its own, and the
    fork inherits the imports (2 s of CPU per fresh interpreter, more than most cases)."""
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork")) as pool:
        return pool.submit(fn, *args, **kwargs).result()


def run_all(progress=None, *, run: bool | dict | None = None) -> dict:
    """Every case and goal. ``run``: True measures the run goal now (minutes), a dict is a
    ``run_goal`` result to report, None reports the one kept in ``RUN_RESULT`` (if any)."""
    combos = [(n, v, m, s) for n in (200, 400) for v in (2, 10) for m in ("stationary", "drifting")
              for s in (True, False)]
    fig7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
    total = len(combos) + 2 + (run is True)
    cases = []
    for i, (n, v, m, s) in enumerate(combos):
        cases.append(in_subprocess(run_case, n, v, m, shared=s))
        if progress:
            progress(i + 1, total)
    large = in_subprocess(run_case, 1000, 100, "drifting", steps=6, cell_m=10.0)
    large["budget_ms"] = 1e3 * BUDGET_S
    cpus = len(os.sched_getaffinity(0))
    if cpus > 1:  # the same case with a planning thread per CPU: its wall time is the real-time one
        threaded = in_subprocess(run_case, 1000, 100, "drifting", steps=6, cell_m=10.0, plan_threads=cpus)
        large["threaded"] = {k: threaded[k] for k in ("plan_threads", "step_ms", "step_p95_ms", "step_cpu_ms",
                                                       "step_cpu_p95_ms", "plan_ms")}
    if progress:
        progress(len(combos) + 1, total)
    out: dict = {"load_average_before": _load(), "cases": cases, "large": large}
    if fig7.exists():
        out["fig7"] = in_subprocess(mission_throughput, fig7)
    if progress:
        progress(len(combos) + 2, total)
    out["load_average_after"] = _load()
    measured: dict | None = run if isinstance(run, dict) else None
    if run is True:
        measured = run_goal()
        measured["source"] = "measured by this bench"
        if progress:
            progress(total, total)
    elif run is None and RUN_RESULT.exists():
        measured = json.loads(RUN_RESULT.read_text())
        measured["source"] = f"{RUN_RESULT.relative_to(ROOT)} (bench/perf_run.py, {measured.get('measured_at')})"
    out["run"] = measured
    out["goals"] = goals(out, measured)
    return out


def _gap(measured: float, goal: float, *, higher_is_better: bool = False) -> float:
    """How far from the goal, as a factor (1 or less: met)."""
    if measured <= 0:
        return math.inf
    return round(goal / measured if higher_is_better else measured / goal, 2)


def goals(out: dict, run: dict | None) -> dict:
    """Every goal of issue 13 with its measured value and met / not met. Times are judged on the
    process's CPU time (on a shared machine the wall time mostly measures the wait for a CPU);
    the wall numbers are beside them."""
    cases, large = out["cases"], out["large"]
    drifting = [c for c in [*cases, large] if c["motion"] == "drifting"]
    fig7 = out.get("fig7", {})
    fig7_rate = fig7.get("steps_per_cpu_s", 0.0)
    worst = max(drifting, key=lambda c: c["cpu_step_per_node_over_fft_floor"])
    ratio = worst["cpu_step_per_node_over_fft_floor"]
    large_cpu = large["step_cpu_p95_ms"] / 1e3
    g: dict = {
        "fig7_steps_per_s": {
            "goal": GOALS["fig7_steps_per_s"], "measured_cpu": fig7_rate, "measured_wall": fig7.get("steps_per_s"),
            "plan_share_of_cpu": fig7.get("plan_share_of_cpu"),
            "met": fig7_rate >= GOALS["fig7_steps_per_s"],
            "gap_factor": _gap(fig7_rate, GOALS["fig7_steps_per_s"], higher_is_better=True)},
        "drifting_step_per_node_over_fft_floor": {
            "goal": GOALS["drifting_step_per_node_over_fft_floor"], "worst_cpu": ratio,
            "worst_case": f"{worst['grid']} {worst['vehicles']} vehicles {worst['beliefs']}",
            "worst_cpu_per_node_path": max(c["cpu_step_per_node_over_fft_floor"] for c in drifting
                                           if c["beliefs"] == "per-node"),
            # the worst case's parts: the planner per node (it scales with the sensor's window and the
            # candidates, not with the grid) and the filter (predict + update) per belief
            "worst_case_plan_per_node_over_fft_floor_cpu":
                round(worst["plan_cpu_ms"] / worst["nodes"] / worst["fft_floor_cpu_ms"], 3)
                if "plan_cpu_ms" in worst else None,
            "worst_case_filter_per_belief_over_fft_floor_cpu": worst["cpu_filter_per_belief_over_fft_floor"],
            # the filter alone over every drifting case: what the FFT floor bounds
            "worst_filter_per_belief_over_fft_floor_cpu": max(c["cpu_filter_per_belief_over_fft_floor"]
                                                              for c in drifting),
            "met": ratio <= GOALS["drifting_step_per_node_over_fft_floor"],
            "gap_factor": _gap(ratio, GOALS["drifting_step_per_node_over_fft_floor"])},
        "large_p95_s": {
            "goal": GOALS["large_p95_s"], "budget_s": BUDGET_S, "measured_cpu": round(large_cpu, 3),
            "measured_wall": round(large["step_p95_ms"] / 1e3, 3),
            "plan_cpu_p95_s": round(large.get("plan_cpu_p95_ms", 0.0) / 1e3, 3),
            "met": large_cpu < GOALS["large_p95_s"], "met_wall": large["step_p95_ms"] / 1e3 < GOALS["large_p95_s"],
            "within_budget_cpu": large_cpu < BUDGET_S, "gap_factor": _gap(large_cpu, GOALS["large_p95_s"]),
            **({"threaded_wall": round(large["threaded"]["step_p95_ms"] / 1e3, 3),
                "threaded_plan_threads": large["threaded"]["plan_threads"]} if "threaded" in large else {})},
        "peak_rss_mb": {f"{c['grid']}/{c['vehicles']}/{c['motion']}/{c['beliefs']}": c["peak_rss_mb"]
                        for c in [*cases, large]} | ({"fig7": fig7["peak_rss_mb"]} if fig7 else {}),
    }
    g.update(run_goals(run))
    return g


def run_goals(run: dict | None) -> dict:
    """The run goal from a ``run_goal`` measurement (or None: not measured)."""
    if not run or "summary" not in run.get("run", {}):
        why = "not measured" if not run else "the run gave no summary (see run.stderr_tail)"
        return {"run_step_latency_p95_ms": {"goal": GOALS["run_step_latency_p95_ms"], "measured": None, "met": False,
                                            "note": why},
                "run_lateness_max_steps": {"goal": GOALS["run_lateness_max_steps"], "measured": None, "met": False,
                                           "note": why}}
    s = run["run"]["summary"]
    p95 = (s.get("step_latency_ms") or {}).get("p95")
    late = (s.get("step_lateness_s") or {}).get("max")
    where = {"measured_at": run.get("measured_at"), "load_before": run["run"].get("load_before"),
             "load_after": run["run"].get("load_after"), "pacing": s.get("pacing"), "source": run.get("source")}
    return {
        "run_step_latency_p95_ms": {"goal": GOALS["run_step_latency_p95_ms"], "measured": p95,
                                    "met": p95 is not None and p95 < GOALS["run_step_latency_p95_ms"], **where},
        # on time only counts at the speedup asked: pacing that held the fleet back is not keeping up
        "run_lateness_max_steps": {"goal": GOALS["run_lateness_max_steps"],
                                   "measured": None if late is None else round(late / run["dt_s"], 3),
                                   "met": late is not None and late / run["dt_s"] < GOALS["run_lateness_max_steps"]
                                   and not (s.get("pacing") or {}).get("slowed", False),
                                   **where},
    }


def run_mission_toml(vehicles: int = 100, cells: int = 1000, cell_m: float = 10.0, duration_s: float = 60.0) -> str:
    """The run goal's mission: the large case's search (a Gaussian prior of sigma 500 m in the
    middle, a drifting target, the vehicles on a square lattice over 0.8 of the area, heading
    north) flown by PX4 planes of the bundled fleet."""
    sc = bench_scenario(cells, vehicles, "drifting", 1, cell_m)
    area = cells * cell_m
    motion = sc.motion
    assert isinstance(motion, WindDriftMotion)
    out = [
        "[mission]", f'name = "bench-run-{vehicles}"', f"duration_s = {duration_s}", f"dt_s = {sc.dt_s}",
        'planner = "greedy"', "seed = 0", "", "[datum]", "lat_deg = 50.42", "lon_deg = -6.37", "alt_m = 0.0", "",
        "[grid]", "center_east_m = 0.0", "center_north_m = 0.0", f"width_m = {area}", f"height_m = {area}",
        f"cell_m = {cell_m}", "", "[prior]", 'kind = "gaussian"', "east_m = 0.0", "north_m = 0.0",
        f"sigma_m = {PRIOR_SIGMA_M}", "", "[motion]", 'kind = "wind_drift"', f"a = {motion.a}", f"b = {motion.b}",
        f"v_max_m_s = {motion.v_max_m_s}", f"mean_direction_deg = {90.0 - math.degrees(motion.mean_direction_rad)}",
        f"sigma_direction_deg = {math.degrees(motion.sigma_direction_rad)}", f"drift_factor = {motion.drift_factor}",
        "", "[sensors.radar]", "p_std = 0.8", "d_std_m = 250.0", "alpha_per_m = 0.004", "alpha_std_per_m = 0.004",
        "min_p_detect = 1e-6", "",
    ]
    for plat, pose in zip(sc.platforms, sc.start_poses, strict=True):
        out += ["[[vehicles]]", f'name = "{plat.name}"', f"speed_m_s = {plat.vehicle.speed_m_s}",
                f"max_turn_rate_rad_s = {plat.vehicle.max_turn_rate_rad_s}", f"alt_m = {pose.alt_m}",
                'sensor = "radar"', f"start_east_m = {pose.east_m:.1f}", f"start_north_m = {pose.north_m:.1f}",
                "start_heading_deg = 0.0", 'autopilot = "px4"', 'airframe = "plane"', ""]
    return "\n".join(out)


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _sarplanner() -> str:
    return str(Path(sys.executable).with_name("sarplanner"))


def _run_once(vehicles: int, duration_s: float, timeout_s: float, plan_threads: int | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="sarplanner-bench-run-") as tmp:
        path = Path(tmp) / "bench-run.toml"
        path.write_text(run_mission_toml(vehicles, duration_s=duration_s))
        load0, cpu0, t0 = _load(), _children_cpu_s(), time.monotonic()
        threads = [] if plan_threads is None else ["--plan-threads", str(plan_threads)]
        proc = subprocess.Popen([_sarplanner(), "run", str(path), "--speedup", "1", "--mode", "expected", "--json",
                                 "--no-rrd", "--no-journal", *threads], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, cwd=tmp)
        interrupted = False
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:  # Ctrl-C: the run sends the vehicles home and prints its summary so far
            interrupted = True
            proc.send_signal(signal.SIGINT)
            try:
                stdout, stderr = proc.communicate(timeout=300)
            except subprocess.TimeoutExpired:
                proc.kill()
                stdout, stderr = proc.communicate()
        wall, cpu = time.monotonic() - t0, _children_cpu_s() - cpu0
    run: dict = {"exit_code": proc.returncode, "interrupted_after_s": timeout_s if interrupted else None,
                 "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "cpu_cores_used": round(cpu / wall, 2),
                 "load_before": load0, "load_after": _load()}
    try:
        summary = json.loads(stdout[stdout.index("{"):])
        run["summary"] = {k: summary[k] for k in ("steps", "step_latency_ms", "step_lateness_s", "pacing",
                                                  "P_final", "nodes_identical", "interrupted") if k in summary}
    except ValueError:
        pass
    if proc.returncode != 0 or "summary" not in run:
        run["stderr_tail"] = "\n".join(ln for ln in stderr.splitlines()
                                       if "refused frames" not in ln and "connected to" not in ln)[-2000:]
    return run


def run_goal(vehicles: int = 100, duration_s: float = 60.0, fleet_seconds: float = 20.0,
             timeout_s: float = 1800.0, plan_threads: int | None = None) -> dict:
    """``sarplanner run`` of ``run_mission_toml`` at speedup 1 (expected mode: no detection ends
    it early), its step latency, lateness, pacing and CPU (service and fleet together), then the
    fleet alone, nobody planning (``sarplanner sitl --measure-cpu``); load average around each."""
    for attempt in range(1, 4):
        run = _run_once(vehicles, duration_s, timeout_s, plan_threads)
        run["attempt"] = attempt
        # the bundled fleet picks free ports before it binds them: on a busy machine another
        # process can take one first (the run then stops at once); try again
        if "Address already in use" not in run.get("stderr_tail", ""):
            break
    out = {"vehicles": vehicles, "grid": "1000x1000", "cell_m": 10.0, "dt_s": 1.0, "duration_s": duration_s,
           "speedup": 1.0, "cpus": os.cpu_count(), "plan_threads": plan_threads or "run's default", "run": run,
           "measured_at": f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC"}
    if fleet_seconds > 0:
        load0 = _load()
        fleet = subprocess.run([_sarplanner(), "sitl", "--vehicles", str(vehicles), "--autopilot", "px4",
                                "--airframe", "plane", "--speedup", "1", "--measure-cpu", str(fleet_seconds),
                                "--any-local-ports", "--gcs-port", "0"], capture_output=True, text=True,
                               timeout=fleet_seconds + 300)
        lines = [ln for ln in fleet.stdout.splitlines() if ln.strip().startswith("{")]
        out["fleet_only"] = {"exit_code": fleet.returncode, "load_before": load0, "load_after": _load(),
                             **({"report": json.loads(lines[-1])} if lines else
                                {"output_tail": (fleet.stdout + fleet.stderr)[-2000:]})}
    return out
