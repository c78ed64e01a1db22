"""``sarplanner bench``'s goal report (no timing here: the numbers are made up, the logic is not)."""

from __future__ import annotations

import tomllib

from sarplanner.bench import GOALS, bench_scenario, goals, run_goals, run_mission_toml
from sarplanner.mission import load_mission


def _case(grid: str, vehicles: int, motion: str, beliefs: str, ratio: float, rss: float = 100.0) -> dict:
    return {"grid": grid, "vehicles": vehicles, "motion": motion, "beliefs": beliefs, "peak_rss_mb": rss,
            "cpu_step_per_node_over_fft_floor": ratio, "filter_per_belief_over_fft_floor": ratio / 2,
            "cpu_filter_per_belief_over_fft_floor": ratio / 3,
            "step_cpu_p95_ms": 400.0, "step_p95_ms": 900.0, "plan_cpu_p95_ms": 300.0}


def _run(p95_ms: float, late_s: float) -> dict:
    return {"dt_s": 1.0, "measured_at": "2026-12-16 08:00 UTC", "source": "test",
            "run": {"load_before": [1.0, 1.0, 1.0], "load_after": [2.0, 1.0, 1.0],
                    "summary": {"step_latency_ms": {"median": 10.0, "p95": p95_ms},
                                "step_lateness_s": {"median": 0.0, "max": late_s}, "pacing": {"paced": True}}}}


def test_every_goal_is_reported_with_its_measure_and_verdict():
    out = {"cases": [_case("200x200", 2, "drifting", "shared", 2.0), _case("200x200", 2, "drifting", "per-node", 3.5),
                     _case("200x200", 2, "stationary", "shared", 9.0, rss=222.0)],
           "large": _case("1000x1000", 100, "drifting", "shared", 0.4),
           "fig7": {"steps_per_cpu_s": 1200.0, "steps_per_s": 800.0, "plan_share_of_cpu": 0.5, "peak_rss_mb": 90.0}}
    g = goals(out, _run(p95_ms=1500.0, late_s=0.2))
    assert set(g) == {*GOALS, "peak_rss_mb"}
    assert g["fig7_steps_per_s"]["met"] and g["fig7_steps_per_s"]["measured_cpu"] == 1200.0
    drift = g["drifting_step_per_node_over_fft_floor"]
    assert not drift["met"] and drift["worst_cpu"] == 3.5 and "per-node" in drift["worst_case"]  # stationary ignored
    assert drift["gap_factor"] == round(3.5 / 3.0, 2) and drift["worst_filter_per_belief_over_fft_floor_cpu"] == 3.5 / 3

    assert g["large_p95_s"]["met"] and not g["large_p95_s"]["met_wall"] and g["large_p95_s"]["measured_cpu"] == 0.4
    assert not g["run_step_latency_p95_ms"]["met"] and g["run_step_latency_p95_ms"]["measured"] == 1500.0
    assert g["run_lateness_max_steps"]["met"] and g["run_lateness_max_steps"]["measured"] == 0.2
    held = _run(p95_ms=500.0, late_s=0.2)
    held["run"]["summary"]["pacing"] = {"paced": True, "slowed": True, "speedup_flown": 0.2}
    assert not run_goals(held)["run_lateness_max_steps"]["met"]  # on time only because the fleet was held back
    assert g["peak_rss_mb"]["200x200/2/stationary/shared"] == 222.0 and g["peak_rss_mb"]["fig7"] == 90.0


def test_an_unmeasured_or_failed_run_is_not_met():
    for run in (None, {"dt_s": 1.0, "run": {"exit_code": 1, "stderr_tail": "boom"}}):
        g = run_goals(run)
        assert g["run_step_latency_p95_ms"]["measured"] is None and not g["run_step_latency_p95_ms"]["met"]
        assert not g["run_lateness_max_steps"]["met"]


def test_the_run_goals_mission_is_the_large_case(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(run_mission_toml(vehicles=100, duration_s=30.0))
    tomllib.loads(path.read_text())
    mission = load_mission(path)
    sc, bench = mission.scenario(), bench_scenario(1000, 100, "drifting", 30, 10.0)
    assert sc.grid == bench.grid and sc.steps == 30 and len(sc.platforms) == 100
    assert sc.motion == bench.motion
    for got, want in zip(sc.start_poses, bench.start_poses, strict=True):
        assert abs(got.east_m - want.east_m) < 0.1 and abs(got.north_m - want.north_m) < 0.1
        assert abs(got.heading_rad - want.heading_rad) < 1e-9 and got.alt_m == want.alt_m
