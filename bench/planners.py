"""Every planner on the paper's scenarios, over jittered start poses; prints JSON, writes docs/planners.md.

    nice -n 10 .venv/bin/python bench/planners.py ensemble --mission missions/paper-fig7-two-uav.toml \
        --planner greedy --runs 10 [--cell-m 20]
    nice -n 10 .venv/bin/python bench/planners.py cells          # exact greedy P_60 of fig. 7 at 10/20/40 m
    nice -n 10 .venv/bin/python bench/planners.py docs --runs 10 # every planner x scenario -> docs/planners.md

Ensemble: run 0 starts from the mission's own start poses; runs 1..n-1 from those poses with every
vehicle moved by a uniform +-15 m east and north and turned by a uniform +-2 deg (numpy
default_rng(seed), drawn vehicle by vehicle in that order). Expected mode (no detections), so P_k
is the paper's curve. Planning time per step: the wall time of each planner call (one call per
vehicle per step for decentralised planners, one per step for centralised ones), p95 over the
ensemble, on this shared machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sarplanner.core.bounds import search_bound
from sarplanner.mission import Mission, parse_mission
from sarplanner.network import parse_network_spec
from sarplanner.sim import simulate

ROOT = Path(__file__).resolve().parents[1]


def load(path: str | Path, cell_m: float | None = None) -> Mission:
    data = tomllib.loads(Path(path).read_text())
    if cell_m is not None:
        data["grid"]["cell_m"] = float(cell_m)
    return parse_mission(data, source=str(path))


class TimedPlanner:
    """Wraps a planner and records the wall time of each ``plan`` call (the bench's own clock), and for
    the horizon planner the share of its evaluation budget each call used.

    The horizon planner plans the whole team on its node's belief; with one shared belief (reliable
    links) the simulator calls it once per step (``plans_jointly``, network.team), which is the time
    one node takes."""

    def __init__(self, inner, times: list[float], used: list[float] | None = None):
        self.inner, self.times, self.used = inner, times, used
        self.name, self.centralised = inner.name, inner.centralised
        self.plans_jointly = getattr(inner, "plans_jointly", False)

    def plan(self, request):
        t0 = time.perf_counter()
        out = self.inner.plan(request)
        self.times.append(time.perf_counter() - t0)
        last = getattr(self.inner, "last", None)
        if self.used is not None and last:
            self.used.append(last["cells"] / last["budget_cells"])
        return out


def jittered(mission: Mission, runs: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    base = mission.scenario()
    for r in range(runs):
        poses = []
        for p in base.start_poses:
            if r:
                de, dn = rng.uniform(-15.0, 15.0, 2)
                p = dataclasses.replace(p, east_m=p.east_m + de, north_m=p.north_m + dn,
                                        heading_rad=p.heading_rad + math.radians(rng.uniform(-2.0, 2.0)))
            poses.append(p)
        yield dataclasses.replace(base, start_poses=tuple(poses))


def ensemble(mission: Mission, planner: str, runs: int, seed: int = 0, options: dict | None = None,
             network: str = "reliable", on_run: Callable[[dict], None] | None = None) -> dict:
    """The ensemble's summary; ``on_run`` gets the summary so far after every run (a partial one says
    ``runs_done`` < ``runs``)."""
    finals, curves, times = [], [], []
    opts = {**mission.planner_options.get(planner, {}), **(options or {})}
    from sarplanner.planning import make_planner
    t0 = time.perf_counter()
    used: list[float] = []  # the horizon planner's share of its evaluation budget, per step
    faults = parse_network_spec(network)
    for sc in jittered(mission, runs, seed):
        factory = lambda: TimedPlanner(make_planner(planner, **opts), times, used)  # noqa: E731
        res = simulate(sc, factory, faults=faults, seed=seed)
        curves.append([float(x) for x in res.stats.P])
        finals.append(curves[-1][-1])
        if on_run is not None and len(finals) < runs:
            on_run(summarise(mission, planner, network, runs, opts, finals, curves, times, used, t0))
    out = summarise(mission, planner, network, runs, opts, finals, curves, times, used, t0)
    if on_run is not None:
        on_run(out)
    return out


def summarise(mission: Mission, planner: str, network: str, runs: int, opts: dict, finals: list[float],
              curves: list[list[float]], times: list[float], used: list[float], t0: float) -> dict:
    from sarplanner.planning import make_planner
    probe = make_planner(planner, **opts)
    budget_s = probe.budget_s(mission.dt_s) if hasattr(probe, "budget_s") else None
    f = np.asarray(finals)
    t = np.sort(np.asarray(times)) if times else np.zeros(1)
    sc = mission.scenario()
    bound = search_bound(sc.prior, sc.motion, [(p.sensor, q.alt_m) for p, q in zip(sc.platforms, sc.start_poses,
                                                                                     strict=True)], sc.steps)
    return {"mission": mission.name, "planner": planner, "network": network, "cell_m": mission.grid.cell_m,
            "runs": len(finals), "runs_planned": runs,
            "P_final_mean": float(f.mean()), "P_final_std": float(f.std(ddof=1)) if len(f) > 1 else 0.0,
            "P_final_min": float(f.min()), "P_final_max": float(f.max()), "P_final": finals,
            "P_bound": bound.P, "P_bound_method": bound.method,
            "fraction_of_bound": float(f.mean() / bound.P) if bound.P else None, "bound_effort_cells": bound.effort,
            "plan_time_s": {"median": float(np.median(t)), "p95": float(t[int(0.95 * (len(t) - 1))]),
                            "max": float(t[-1]), "calls": len(times)},
            "budget_s": budget_s, "load_average": list(os.getloadavg()),
            "budget_used": ({"median": float(np.median(used)), "max": float(np.max(used))} if used else None),
            "wall_s": time.perf_counter() - t0, "P_k_mean": np.mean(curves, axis=0).tolist()}


def offline(mission_path: str, summary: dict, options: dict, on_run: Callable[[dict], None] | None = None) -> dict:
    """P at the end of a flown run against 13 offline runs from its start poses (exact, then 12 jittered
    by N(0, 15 m) / N(0, 2 deg)), and whether it is within test_run_e2e's tolerance, min - 0.05 .. max + 0.1.

    The offline planner gets the same ``options`` the run's planner had, minus the clock: the horizon
    planner of ``run --speedup K`` with n vehicles plans with budget_fraction / n at speedup K."""
    from sarplanner.core.vehicle import Pose
    from sarplanner.planning import make_planner
    from sarplanner.sim.campaign import jitter_poses
    m = load(mission_path)
    poses = {n: Pose(**q) for n, q in summary["start_poses"].items()}
    opts = {**m.planner_options.get(summary["planner"], {}), **options}
    factory = lambda: make_planner(summary["planner"], **opts)  # noqa: E731
    # sim.compare.offline_ensemble's runs (same seed, same draws), one at a time so that each is saved
    rng = np.random.default_rng(0)
    exact = tuple(poses[plat.name] for plat in m.scenario().platforms)
    ens: list[float] = []
    P = summary["P_final"]
    for i in range(13):
        start = jitter_poses(exact, rng, 15.0, math.radians(2.0)) if i else exact
        sc = dataclasses.replace(m.scenario(), steps=summary["steps"], start_poses=start)
        ens.append(float(simulate(sc, factory).stats.P[-1]))
        out = {"mission": m.name, "planner": summary["planner"], "options": opts, "P_mavlink": P,
               "P_offline_exact": ens[0], "P_offline_min": min(ens), "P_offline_max": max(ens),
               "P_offline_median": float(np.median(ens)), "P_offline": ens, "runs": len(ens), "runs_planned": 13,
               "within_tolerance": min(ens) - 0.05 <= P <= max(ens) + 0.1,
               "step_latency_ms": summary.get("step_latency_ms"), "step_lateness_s": summary.get("step_lateness_s")}
        if on_run is not None:
            on_run(out)
    return out


SCENARIOS = {"fig7": "missions/paper-fig7-two-uav.toml", "fig8": "missions/paper-fig8-drift.toml",
             "fig9": "missions/paper-fig9-ten-uav.toml"}
PLANNER_ORDER = ("greedy", "cooperative", "horizon", "parallel_track", "creeping_line", "expanding_square",
                 "sector_search", "formation", "quasi_optimal")


def render(cache: Path, out: Path = ROOT / "docs/planners.md") -> None:
    """docs/planners.md and one P_k-vs-time PNG per scenario (a curve per planner) from the cache."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    lines = ["# Planners on the paper's scenarios", "",
             "Generated by `bench/planners.py docs` (see its docstring for the ensemble: run 0 from the mission's",
             "start poses, the others jittered by uniform +-15 m / +-2 deg). P is the probability of detection at",
             "the end (expected mode); 'of bound' is the mean over Stone's bound `P_bound` (core/bounds.py, stationary",
             "targets only); planning time is the wall time of one planner call on this shared 2-core machine",
             "(one call per vehicle per step for decentralised planners), with the machine's 1-minute load average",
             "when the ensemble ended beside it: a budgeted planner's wall time grows with the load, its decisions",
             "do not. Cells: the grid the filter ran on.", "",
             "The horizon planner (planning/horizon.py) is budgeted in cell evaluations here (no clock:",
             "reproducible whatever the load), `budget_fraction x dt_s / speedup` seconds at its measured cost per",
             "cell; 'budget (s)' is that per-step budget. Every node computes the team's joint plan on its own",
             "belief and flies its own piece; with one shared belief (reliable links) the nodes' plans are",
             "identical, so the simulator computes it once per step (`plans_jointly`, network/team.py) and the",
             "bench times that call: the time one node takes.", ""]
    for scen in SCENARIOS:
        rows = [json.loads(p.read_text()) for p in sorted(cache.glob(f"{scen}-*.json"))]
        if not rows:
            continue
        rows.sort(key=lambda r: PLANNER_ORDER.index(r["planner"]) if r["planner"] in PLANNER_ORDER else 99)
        r0 = rows[0]
        bound = f"{r0['P_bound']:.3f}" if r0["P_bound"] is not None else "none"
        lines += [f"## {r0['mission']} ({r0['cell_m']:g} m cells; P_bound {bound}: {r0['P_bound_method']})", "",
                  "| planner | runs | P mean | std | min-max | of bound | plan time median / p95 (s) | budget (s) "
                  "| load | options |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        fig, ax = plt.subplots(figsize=(7, 4))
        for r in rows:
            frac = f"{r['fraction_of_bound']:.3f}" if r["fraction_of_bound"] is not None else "-"
            t = r["plan_time_s"]
            budget = f"{r['budget_s']:.3f}" if r.get("budget_s") is not None else "-"
            load = f"{r['load_average'][0]:.1f}" if r.get("load_average") else "-"
            runs = r["runs"] if r["runs"] == r.get("runs_planned", r["runs"]) else f"{r['runs']} of {r['runs_planned']}"
            lines.append(f"| {r['planner']} | {runs} | {r['P_final_mean']:.3f} | {r['P_final_std']:.3f} | "
                         f"{r['P_final_min']:.3f}-{r['P_final_max']:.3f} | {frac} | {t['median']:.3f} / "
                         f"{t['p95']:.3f} | {budget} | {load} | {json.dumps(r.get('options') or {})} |")
            ax.plot(np.arange(1, len(r["P_k_mean"]) + 1), r["P_k_mean"], label=r["planner"])
        if r0["P_bound"] is not None:
            ax.axhline(r0["P_bound"], color="k", ls="--", lw=0.8, label="P_bound")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("P_k (ensemble mean)")
        ax.set_title(r0["mission"])
        ax.legend(fontsize=7)
        png = out.parent / f"planners-{scen}.png"
        fig.tight_layout()
        fig.savefig(png, dpi=90)
        plt.close(fig)
        lines += ["", f"![P_k against time, {r0['mission']}]({png.name})", ""]
    lines += goals(cache) + [
        "Regenerate (finished scenario x planner pairs are cached in `bench/.planners-cache/`, partial ones",
        "resumed from scratch; a row 'k of n' is an ensemble that had run k of its n runs when this page was",
        "rendered):", "",
        "    nice -n 10 .venv/bin/python bench/planners.py docs --runs 10 --scenarios fig7 --cell-m fig7=40",
        "    nice -n 10 .venv/bin/python bench/planners.py docs --runs 10 --scenarios fig9,fig8 --cell-m fig9=80 \\",
        "        --cell-m fig8=40 --planners greedy,cooperative,horizon,parallel_track,creeping_line,\\",
        "expanding_square,sector_search,formation   # quasi-optimal for ten vehicles: minutes per plan",
        "    nice -n 10 .venv/bin/python bench/planners.py cells",
        "    nice -n 10 .venv/bin/python bench/planners.py open-loop --starts 50 --hops 150 \\",
        "        > bench/.planners-cache/open-loop.json",
        "    nice -n 10 .venv/bin/python bench/planners.py ensemble --mission missions/paper-fig7-two-uav.toml \\",
        "        --planner horizon --runs 5 --cell-m 40 --network lossy:loss=0.3,delay_s=0-3 \\",
        "        > bench/.planners-cache/lossy-fig7-horizon.json",
        "    .venv/bin/python bench/planners.py ensemble --mission missions/paper-fig7-two-uav.toml \\",
        "        --planner horizon --runs 3 --cell-m 40 --wall-clock \\",
        "        > bench/.planners-cache/wallclock-fig7-horizon.json",
        "    .venv/bin/sarplanner run missions/paper-fig7-two-uav.toml --planner horizon --mode expected \\",
        "        --speedup 1 --json --no-rrd --no-journal > run.json",
        "    nice -n 10 .venv/bin/python bench/planners.py offline --mission missions/paper-fig7-two-uav.toml \\",
        "        --summary run.json --option budget_fraction=0.25 --cache bench/.planners-cache",
        "",
        "(`run` gives each of the n vehicles' nodes budget_fraction / n of the step, hence 0.25 offline for",
        "figure 7's two vehicles.)", ""]
    out.write_text("\n".join(lines) + "\n")


def goals(cache: Path) -> list[str]:
    """Issue 12's goals, from whatever the cache holds."""
    def row(name: str) -> dict | None:
        path = cache / f"{name}.json"
        return json.loads(path.read_text()) if path.exists() else None

    def ens(r: dict | None) -> str:
        return (f"{r['P_final_mean']:.3f} +- {r['P_final_std']:.3f} (range {r['P_final_min']:.3f}-"
                f"{r['P_final_max']:.3f}, {r['runs']} runs)") if r else "not measured"

    out = ["## Goals of issue 12", ""]
    h7, h8, h9 = row("fig7-horizon"), row("fig8-horizon"), row("fig9-horizon")
    for label, r, goal in (("figure 7, horizon P_60 >= 0.80", h7, 0.80),
                           ("figure 8, horizon P_150 >= 0.955", h8, 0.955)):
        verdict = (" -> met" if r["P_final_mean"] >= goal else " -> NOT met") if r else ""
        out.append(f"- {label}: {ens(r)}{verdict}")
    patterns = [r for r in (row(f"fig9-{p}") for p in ("parallel_track", "creeping_line", "expanding_square",
                                                        "sector_search")) if r]
    if patterns:
        best = max(patterns, key=lambda r: r["P_final_mean"])
        for name in ("horizon", "greedy"):
            r = row(f"fig9-{name}")
            if r:
                gain = r["P_final_mean"] / best["P_final_mean"] - 1
                out.append(f"- figure 9, {name} >= +30% over the best pattern ({best['planner']} "
                           f"{best['P_final_mean']:.3f}): {ens(r)}, {100 * gain:+.0f}% -> "
                           f"{'met' if gain >= 0.30 else 'NOT met'}")
    for name, r in (("7", h7), ("8", h8), ("9", h9)):
        if r and r.get("budget_s"):
            t, used = r["plan_time_s"], r.get("budget_used") or {}
            out.append(f"- figure {name}, horizon planning time per step: p95 {t['p95']:.3f} s, max {t['max']:.3f} "
                       f"s of wall time against a budget of {r['budget_s']:.3f} s (load average "
                       f"{r['load_average'][0]:.1f} on 2 cores); evaluation budget used per step: median "
                       f"{used.get('median', 0):.2f}, max {used.get('max', 0):.3f}"
                       + (f" ({r['note']})" if r.get("note") else ""))
    ol = row("open-loop")
    if ol:
        hops = ol.get("hops", 0)
        out.append(f"- the best single plan from the start for figure 7 (`bench/planners.py open-loop --starts 50 "
                   f"--hops {hops}`: the horizon's objective over all {ol['n_pieces']} x {ol['piece_s']:g} s pieces, "
                   f"L-BFGS-B from {ol['starts']} starts, then {hops} rounds of basin hopping, no budget): flown "
                   f"through the exact filter P_60 {ol['P_flown']:.3f} (J {ol['J_best']:.4f}; best start "
                   f"{ol['best_start']}, J {ol.get('J_best_of_starts', ol['J_best']):.4f}, the hops raised it "
                   f"{ol.get('hops_kept', 0)} times; J quartiles over the starts "
                   f"{', '.join(f'{q:.3f}' for q in ol['J_quartiles'])}). For a stationary target in expected mode "
                   "a receding horizon cannot beat the best open-loop plan: 0.80 is beyond what this objective's "
                   "local optima reach (Stone's bound, which ignores the kinematics, is "
                   f"{ol['P_bound']:.3f})")
    lossy = row("lossy-fig7-horizon")
    if lossy and h7:
        n = min(len(lossy["P_final"]), len(h7["P_final"]))  # the same start poses: run i is run i in both
        cost = [a - b for a, b in zip(h7["P_final"][:n], lossy["P_final"][:n], strict=True)]
        out.append(f"- figure 7, horizon when the nodes' beliefs differ (lossy links, {lossy['network']}: each node "
                   f"plans the team on its own belief and flies its own piece): {ens(lossy)}; on the same {n} start "
                   f"poses with one shared belief it loses {np.mean(cost):+.4f} on average (from {min(cost):+.4f} "
                   f"to {max(cost):+.4f})")
    w = row("wallclock-fig7-horizon")  # `ensemble ... --wall-clock` output, saved by hand
    if w:
        t = w["plan_time_s"]
        out.append(f"- figure 7, horizon with the wall clock injected (stops at its deadline, as under `run`; "
                   f"`bench/planners.py ensemble --mission missions/paper-fig7-two-uav.toml --planner horizon "
                   f"--runs {w['runs']} --cell-m 40 --wall-clock`): P {w['P_final_mean']:.3f}, planning time per step "
                   f"median {t['median']:.3f} s, p95 {t['p95']:.3f} s, max {t['max']:.3f} s against "
                   f"{w['budget_s']:.3f} s "
                   f"(load average {w['load_average'][0]:.1f} on 2 cores)")
    cells = row("cells")
    if cells:
        by = ", ".join(f"{k} m: {v:.4f}" for k, v in cells["P_60_by_cell_m"].items())
        out.append(f"- exact greedy, figure 7 P_60 by cell size: {by} (spread {cells['spread']:.4f}; "
                   "`bench/planners.py cells`)")
    g8 = row("fig8-greedy")
    out.append(f"- exact greedy, figure 8 P_150: {ens(g8)}")
    for path in sorted(cache.glob("mavlink-*.json")):
        m = json.loads(path.read_text())
        lat = m.get("step_latency_ms") or {}
        command = m.get("command") or f"sarplanner run --planner {m['planner']}"
        out.append(f"- `{command}` ({m['mission']}, bundled fleet): "
                   f"P {m['P_mavlink']:.3f} against the offline ensemble from its start poses ({m['runs']} of "
                   f"{m['runs_planned']} runs) {m['P_offline_min']:.3f}-"
                   f"{m['P_offline_max']:.3f} (exact start {m['P_offline_exact']:.3f}): "
                   f"{'within' if m['within_tolerance'] else 'OUTSIDE'} the run-vs-offline tolerance (min - 0.05, "
                   f"max + 0.1); step latency median {lat.get('median', 0):.0f} ms, p95 {lat.get('p95', 0):.0f} ms")
    return out + [""]


class ReplayPlan:
    """Flies fixed step rates (vehicles, steps): one open-loop plan through the simulator's exact filter."""

    name, centralised = "open_loop", True

    def __init__(self, rates: np.ndarray):
        self.rates = rates

    def plan(self, request):
        return {i: float(self.rates[i, request.step]) for i in request.controlled}


def open_loop(mission_path: str, starts: int, n_pieces: int, seed: int = 0, cell_m: float = 40.0,
              hops: int = 0) -> dict:
    """How good can one plan from the start be? The horizon planner's objective over the whole mission
    (``n_pieces`` pieces), climbed by L-BFGS-B from its standard starts and ``starts`` random ones
    (uniform rates, numpy default_rng(seed)), no budget; then ``hops`` rounds of monotonic basin
    hopping from the best (1-5 random pieces moved by a normal of 0.05, 0.15 or 0.4 u_max, climbed
    again, kept if J rose), to look beyond the local optima the starts reach; the best plan is then
    flown through the simulator's exact filter. A receding-horizon search cannot do better than the
    best open-loop plan for a stationary target in expected mode (no detections: nothing new to react to)."""
    from sarplanner.planning.base import PlanRequest
    from sarplanner.planning.horizon import HorizonPlanner, StepBudget, _Objective
    from sarplanner.planning.quasi_optimal import coarsen
    mission = load(mission_path, cell_m)
    sc = mission.scenario()
    m = max(1, round(sc.steps / n_pieces))
    planner = HorizonPlanner(n_pieces=n_pieces, piece_s=m * sc.dt_s, maxiter=500)
    request = PlanRequest(belief=sc.prior, step=0, dt_s=sc.dt_s, poses=sc.start_poses, platforms=sc.platforms,
                          controlled=tuple(range(len(sc.platforms))), motion=sc.motion, end_step=sc.steps)
    factor = max(1, round((planner.plan_cell_m or sc.grid.cell_m) / sc.grid.cell_m))
    J = _Objective(coarsen(sc.prior, factor), request, n_pieces, m, StepBudget(max_cells=math.inf),
                   planner.plan_min_p_detect)
    umax = np.array([p.vehicle.max_turn_rate_rad_s for p in sc.platforms])
    rng = np.random.default_rng(seed)
    n = len(sc.platforms)
    x0s = {"straight": np.zeros((n, n_pieces)), "greedy": J.greedy(planner.n_candidates)}
    for r in range(starts):
        x0s[f"random{r}"] = rng.uniform(-1.0, 1.0, (n, n_pieces)) * umax[:, None]
    t0 = time.perf_counter()
    found = {}
    for name, x0 in x0s.items():
        j, x, _ = planner._climb(J, x0, umax, J.budget)
        found[name] = (j, x)
    best = max(found, key=lambda k: found[k][0])
    js = sorted(v[0] for v in found.values())
    j_best, x_best = found[best]
    kept = 0
    for _ in range(hops):
        x0 = x_best.copy()
        scale = rng.choice([0.05, 0.15, 0.4])
        for _ in range(rng.integers(1, 6)):
            i, k = rng.integers(n), rng.integers(n_pieces)
            x0[i, k] = np.clip(x0[i, k] + rng.normal() * scale * umax[i], -umax[i], umax[i])
        j, x, _ = planner._climb(J, x0, umax, J.budget)
        if j > j_best + 1e-9:
            j_best, x_best, kept = j, x, kept + 1
    rates = np.repeat(x_best, m, axis=1)[:, :sc.steps]
    flown = simulate(sc, lambda: ReplayPlan(rates))
    return {"mission": mission.name, "n_pieces": n_pieces, "piece_s": m * sc.dt_s, "starts": len(x0s),
            "best_start": best, "J_best_of_starts": js[-1],
            "J_quartiles": [float(np.percentile(js, q)) for q in (25, 50, 75)], "hops": hops, "hops_kept": kept,
            "J_best": j_best, "P_flown": float(flown.stats.P[-1]), "P_bound": flown.bound.get("P_bound"),
            "wall_s": time.perf_counter() - t0}


def cell_cost(mission_path: str, steps: int, options: dict) -> dict:
    """The horizon planner's wall time per charged cell evaluation, overheads included: what its
    ``cell_cost_s`` option should be on this machine (run it idle). The first ``steps`` steps of
    the mission, the plan computed once per step (one shared belief) under its evaluation budget."""
    from sarplanner.planning import make_planner
    mission = load(mission_path, 40.0)
    sc = dataclasses.replace(mission.scenario(), steps=steps)
    times: list[float] = []
    used: list[float] = []
    cells: list[float] = []

    class Counting(TimedPlanner):
        def plan(self, request):
            out = super().plan(request)
            cells.append(self.inner.last["cells"])
            return out
    simulate(sc, lambda: Counting(make_planner("horizon", **options), times, used))
    per_cell = [t / c for t, c in zip(times, cells, strict=True)]
    return {"mission": mission.name, "steps": steps, "options": options,
            "seconds_per_cell_median": float(np.median(per_cell)), "seconds_per_cell_max": float(np.max(per_cell)),
            "plan_time_s_median": float(np.median(times)), "budget_used_median": float(np.median(used)),
            "load_average": list(os.getloadavg())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("ensemble")
    e.add_argument("--mission", required=True)
    e.add_argument("--planner", required=True)
    e.add_argument("--runs", type=int, default=10)
    e.add_argument("--cell-m", type=float)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--network", default="reliable", help="reliable or lossy:loss=0.3,delay_s=0-3 (the node links)")
    e.add_argument("--option", action="append", default=[], help="planner option key=value (JSON value)")
    e.add_argument("--wall-clock", action="store_true",
                   help="the horizon planner also stops at its wall-clock deadline (as under `sarplanner run`)")
    r = sub.add_parser("docs", help="run ensembles into --cache (one JSON per scenario x planner), then render")
    r.add_argument("--runs", type=int, default=10)
    r.add_argument("--scenarios", default="fig7,fig9,fig8")
    r.add_argument("--planners", default=",".join(PLANNER_ORDER))
    r.add_argument("--cell-m", action="append", default=[], help="scenario=cell_m, e.g. fig9=80")
    r.add_argument("--option", action="append", default=[], help="scenario:planner:key=value (JSON value)")
    r.add_argument("--cache", default=str(ROOT / "bench/.planners-cache"))
    r.add_argument("--render-only", action="store_true")
    o = sub.add_parser("offline", help="a `sarplanner run --json` summary against the offline ensemble "
                                       "(tests/service/test_run_e2e.py's tolerance)")
    o.add_argument("--mission", required=True)
    o.add_argument("--summary", required=True, help="the JSON that `sarplanner run ... --json` printed")
    o.add_argument("--option", action="append", default=[], help="planner option key=value (JSON value)")
    o.add_argument("--command", default="", help="the run command, quoted in the docs")
    o.add_argument("--cache", help="also write the result there as mavlink-<mission>.json")
    c = sub.add_parser("cells")
    c.add_argument("--planner", default="greedy")
    c.add_argument("--cache", default=str(ROOT / "bench/.planners-cache"))
    ol = sub.add_parser("open-loop", help="the best one plan from the start (many L-BFGS-B starts, no budget)")
    ol.add_argument("--mission", default=str(ROOT / "missions/paper-fig7-two-uav.toml"))
    ol.add_argument("--starts", type=int, default=50)
    ol.add_argument("--pieces", type=int, default=12)
    ol.add_argument("--seed", type=int, default=0)
    ol.add_argument("--hops", type=int, default=0, help="rounds of basin hopping from the best start")
    cc = sub.add_parser("cell-cost", help="the horizon planner's seconds per cell evaluation (its cell_cost_s)")
    cc.add_argument("--mission", default=str(ROOT / "missions/paper-fig7-two-uav.toml"))
    cc.add_argument("--steps", type=int, default=20)
    cc.add_argument("--option", action="append", default=[], help="planner option key=value (JSON value)")
    args = ap.parse_args(argv)
    if args.cmd == "ensemble":
        opts = {k: json.loads(v) for k, v in (o.split("=", 1) for o in args.option)}
        if args.wall_clock:
            opts["clock"] = time.perf_counter
        out = ensemble(load(args.mission, args.cell_m), args.planner, args.runs, args.seed, opts, args.network)
        out.pop("P_k_mean")
        print(json.dumps(out))
    elif args.cmd == "docs":
        cache = Path(args.cache)
        cache.mkdir(parents=True, exist_ok=True)
        cells = {k: float(v) for k, v in (c.split("=", 1) for c in args.cell_m)}
        extra: dict = {}
        for o in args.option:
            where, kv = o.rsplit(":", 1)
            key, value = kv.split("=", 1)
            extra.setdefault(where, {})[key] = json.loads(value)
        if not args.render_only:
            for scen in args.scenarios.split(","):
                mission = load(ROOT / SCENARIOS[scen], cells.get(scen))
                for planner in args.planners.split(","):
                    out = cache / f"{scen}-{planner}.json"
                    if out.exists() and json.loads(out.read_text()).get("runs") == args.runs:
                        continue
                    opts = extra.get(f"{scen}:{planner}", {})

                    def save(res: dict, out: Path = out, opts: dict = opts) -> None:
                        res["options"] = opts
                        out.write_text(json.dumps(res))
                    res = ensemble(mission, planner, args.runs, options=opts, on_run=save)
                    print(json.dumps({k: v for k, v in res.items() if k not in ("P_k_mean", "P_final")}), flush=True)
        render(cache)
    elif args.cmd == "offline":
        def keep(res: dict) -> None:
            res["command"] = args.command
            if args.cache:
                (Path(args.cache) / f"mavlink-{res['mission']}.json").write_text(json.dumps(res))
        print(json.dumps(offline(args.mission, json.loads(Path(args.summary).read_text()),
                                 {k: json.loads(v) for k, v in (o.split("=", 1) for o in args.option)}, keep)))
    elif args.cmd == "cell-cost":
        print(json.dumps(cell_cost(args.mission, args.steps,
                                   {k: json.loads(v) for k, v in (o.split("=", 1) for o in args.option)})))
    elif args.cmd == "open-loop":
        print(json.dumps(open_loop(args.mission, args.starts, args.pieces, args.seed, hops=args.hops)))
    elif args.cmd == "cells":
        path = ROOT / "missions/paper-fig7-two-uav.toml"
        out = {}
        for cell in (10.0, 20.0, 40.0):
            m = load(path, cell)
            res = simulate(m.scenario(), lambda m=m: m.make_planner(args.planner))
            out[f"{cell:g}"] = float(res.stats.P[-1])
        res = {"mission": "paper-fig7-two-uav", "planner": args.planner, "P_60_by_cell_m": out,
               "spread": max(out.values()) - min(out.values())}
        Path(args.cache).mkdir(parents=True, exist_ok=True)
        (Path(args.cache) / "cells.json").write_text(json.dumps(res))
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
