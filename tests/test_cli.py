"""Smoke tests of every CLI command, through the installed console script's code path."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sarplanner.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_validate_accepts_a_paper_mission():
    r = cli("validate", str(FIG7))
    assert r.returncode == 0, r.stderr
    assert "ok" in r.stdout and "2 vehicle(s)" in r.stdout


def test_validate_rejects_a_bad_mission_with_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(FIG7.read_text().replace("speed_m_s = 50.0", "speed_m_s = -50.0", 1))
    r = cli("validate", str(bad))
    assert r.returncode == 2
    assert "vehicles[0].speed_m_s" in r.stderr and "must be > 0" in r.stderr


def test_simulate_json_summary():
    r = cli("simulate", str(FIG7), "--json", "--planner", "greedy")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["steps"] == 60 and len(s["P_k"]) == 60 and s["detected"] is False
    assert 0.5 < s["P_k"][-1] < 0.9 and s["mttd_s"] > 0


def test_simulate_human_summary_and_truth_mode():
    r = cli("simulate", str(FIG7), "--mode", "truth", "--seed", "3")
    assert r.returncode == 0, r.stderr
    assert "P_60" in r.stdout or "target detected" in r.stdout


def test_simulate_says_how_often_the_geofence_changed_a_planned_rate():
    """The formation ignores the demo's no-fly zone: the fence moved copter2's rates, and both summaries say so."""
    no_fly = ROOT / "missions" / "demo-no-fly.toml"
    text = cli("simulate", str(no_fly), "--planner", "formation")
    counts = json.loads(cli("simulate", str(no_fly), "--planner", "formation", "--json").stdout)["fence_overruled"]
    assert text.returncode == 0, text.stderr
    moved = counts["copter2"]["moved"]
    assert moved > 0 and counts["copter1"] == {"moved": 0, "turned_away": 0}
    assert f"geofence: moved {moved} of copter2's heading rates to the nearest allowed one" in text.stdout


def test_simulate_unknown_planner_is_a_clear_error():
    r = cli("simulate", str(FIG7), "--planner", "random_walk")
    assert r.returncode == 2 and "unknown planner 'random_walk'" in r.stderr


@pytest.mark.slow
def test_bench_json_has_every_case_and_the_fft_floor():
    r = cli("bench", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    cases = out["cases"]
    assert {(c["grid"], c["vehicles"], c["motion"]) for c in cases} == {
        (g, v, m) for g in ("200x200", "400x400") for v in (2, 10) for m in ("stationary", "drifting")}
    for c in cases:
        assert c["step_ms"] > 0 and c["fft_floor_ms"] > 0 and c["nodes"] == c["vehicles"] + 1
    assert out["fig7"]["steps_per_s"] > 0


def test_node_refuses_a_centralised_planner_and_an_unknown_vehicle():
    r = cli("node", "--mission", str(FIG7), "--vehicle", "uav1", "--connect", "udpin:127.0.0.1:1",
            "--planner", "quasi_optimal")
    assert r.returncode == 2 and "quasi_optimal" in r.stderr
    r = cli("node", "--mission", str(FIG7), "--vehicle", "uav9", "--connect", "udpin:127.0.0.1:1")
    assert r.returncode == 2 and "uav9" in r.stderr


def test_planner_help_names_every_registered_planner():
    from sarplanner.cli import PLANNER_HELP
    from sarplanner.planning.registry import PLANNERS
    assert set(PLANNER_HELP.split(" (")[0].split(" | ")) == set(PLANNERS)


def test_node_planner_help_names_the_planners_that_run_on_a_node():
    from sarplanner.cli import NODE_PLANNER_HELP
    from sarplanner.service.node_runtime import node_planners
    assert set(NODE_PLANNER_HELP.split(" (")[0].split(" | ")) == set(node_planners())
