"""The offline simulator: expected and truth modes, seeds, events, and the truth/expectation link."""

from __future__ import annotations

import numpy as np
import pytest

from sarplanner.events import SearchEnded, SearchStarted, StepRecorded, TargetDetected
from sarplanner.planning import GreedyPlanner
from sarplanner.sim import simulate
from tests.scenarios import small_scenario


def test_expected_mode_runs_to_the_horizon_with_a_non_decreasing_P_k():
    sc = small_scenario(steps=40)
    r = simulate(sc, lambda: GreedyPlanner())
    assert r.steps == 40 and not r.detected
    assert np.all(np.diff(r.stats.P) >= 0) and 0 < r.stats.P[-1] < 1
    assert all(len(t) == 41 for t in r.trajectories.values())
    s = r.summary()
    assert set(s) >= {"P_k", "mttd_s", "detected", "steps"} and len(s["P_k"]) == 40


def test_truth_mode_is_reproducible_per_seed_and_ends_at_the_first_detection():
    sc = small_scenario(steps=120)
    runs = [simulate(sc, lambda: GreedyPlanner(), mode="truth", seed=s) for s in (1, 1, 2)]
    assert runs[0].summary() == runs[1].summary()
    assert runs[0].truth_track == runs[1].truth_track
    for r in runs:
        if r.detected:
            assert r.steps == r.detection_step and r.detected_by in {"uav1", "uav2"}


def test_a_target_right_under_the_vehicles_is_found_at_once():
    sc = small_scenario(steps=30, truth=(0.0, -1200.0))
    r = simulate(sc, lambda: GreedyPlanner(), mode="truth", seed=0)
    assert r.detected and r.detection_step <= 5


@pytest.mark.parametrize("drifting", [False, True])
def test_truth_detection_frequency_matches_the_expected_P_K(drifting):
    """Until a detection every report is a miss, so the truth run flies the expected-mode path:
    the fraction of seeded truth runs that detect by step K estimates P_K (eqs. 7-9)."""
    sc = small_scenario(steps=25, drifting=drifting, cell_m=80.0)
    expected = simulate(sc, lambda: GreedyPlanner()).stats.P[-1]
    n = 300
    hits = sum(simulate(sc, lambda: GreedyPlanner(), mode="truth", seed=s).detected for s in range(n))
    sigma = np.sqrt(expected * (1 - expected) / n)
    assert abs(hits / n - expected) < 4 * sigma


def test_events_come_in_order_with_the_statistics():
    sc = small_scenario(steps=10, truth=(0.0, -1200.0))
    events = []
    r = simulate(sc, lambda: GreedyPlanner(), mode="truth", seed=0, on_event=events.append)
    assert isinstance(events[0], SearchStarted) and isinstance(events[-1], SearchEnded)
    steps = [e for e in events if isinstance(e, StepRecorded)]
    assert [e.step for e in steps] == list(range(1, r.steps + 1))
    assert [e.P for e in steps] == pytest.approx(list(r.stats.P))
    assert any(isinstance(e, TargetDetected) for e in events)
    assert set(steps[0].contributions) == {"uav1", "uav2"}


def test_unknown_mode_is_rejected():
    with pytest.raises(ValueError, match="mode must be one of"):
        simulate(small_scenario(), lambda: GreedyPlanner(), mode="bogus")
