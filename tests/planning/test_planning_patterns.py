"""The formation ("combing") pattern of fig. 9e and the sweep width that spaces its lanes."""

import math

import numpy as np
import pytest
from planning_helpers import platforms

from sarplanner.core import Grid, Pose, RangeDetectionSensor, StationaryMotion, gaussian_prior
from sarplanner.planning import FormationPlanner, effective_sweep_width_m
from sarplanner.sim import Scenario, simulate


def test_sweep_width_of_the_paper_sensor():
    w = effective_sweep_width_m(RangeDetectionSensor(), 250.0, 50.0, 1.0)
    assert w == pytest.approx(523.6, abs=0.5)


def test_sweep_width_grows_with_the_sensor_and_the_glimpse_rate():
    base = effective_sweep_width_m(RangeDetectionSensor(), 250.0, 50.0, 1.0)
    assert effective_sweep_width_m(RangeDetectionSensor(p_std=1.0), 250.0, 50.0, 1.0) > base
    assert effective_sweep_width_m(RangeDetectionSensor(), 250.0, 100.0, 1.0) < base
    assert base < 2 * RangeDetectionSensor().footprint_radius_m(250.0)


def _fly(n, spacing, steps, *, heading=math.pi / 2, width_m=4000.0):
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=width_m, height_m=4000, cell_m=40)
    start = tuple(Pose(east_m=-150.0 + 170.0 * i, north_m=-1900.0, heading_rad=heading + 0.2 * i, alt_m=250)
                  for i in range(n))
    sc = Scenario(name="f", grid=grid, prior=gaussian_prior(grid, east_m=0, north_m=0, sigma_m=500),
                  motion=StationaryMotion(), dt_s=1.0, steps=steps, platforms=platforms(n), start_poses=start)
    return simulate(sc, lambda: FormationPlanner(lane_spacing_m=spacing, heading_rad=math.pi / 2))


def test_lanes_are_parallel_and_spaced_as_configured():
    r = _fly(3, 300.0, 60)
    last = [r.trajectories[f"uav{i}"][-1] for i in range(3)]
    for p in last:
        assert math.remainder(p.heading_rad - math.pi / 2, math.tau) == pytest.approx(0.0, abs=1e-3)
    east = sorted(p.east_m for p in last)
    assert np.diff(east) == pytest.approx([300.0, 300.0], abs=1.0)
    assert np.mean(east) == pytest.approx(np.mean([-150.0, 20.0, 190.0]), abs=1.0)  # centred on the start


def test_lawnmower_turns_into_the_next_block_of_lanes():
    r = _fly(2, 400.0, 150)
    tracks = [r.trajectories[f"uav{i}"] for i in range(2)]
    assert max(p.north_m for p in tracks[0]) > 2000.0 - 1e-6  # flew to the end of the area
    last = [t[-1] for t in tracks]
    for p in last:  # now flying south, the other way
        assert math.remainder(p.heading_rad + math.pi / 2, math.tau) == pytest.approx(0.0, abs=1e-3)
    first_pass = sorted(t[60].east_m for t in tracks)
    second_pass = sorted(p.east_m for p in last)
    assert np.diff(second_pass) == pytest.approx([400.0], abs=1.0)
    shift = abs(np.mean(second_pass) - np.mean(first_pass))
    assert shift == pytest.approx(2 * 400.0, abs=1.0)  # the swath of the formation
    for rates in r.turn_rates.values():
        assert max(abs(u) for u in rates) == pytest.approx(1.1607)  # the turn is at the maximum rate


def test_default_spacing_is_the_sweep_width():
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=4000, cell_m=40)
    start = (Pose(east_m=0, north_m=-1900, heading_rad=math.pi / 2, alt_m=250),
             Pose(east_m=10, north_m=-1900, heading_rad=math.pi / 2, alt_m=250))
    sc = Scenario(name="f", grid=grid, prior=gaussian_prior(grid, east_m=0, north_m=0, sigma_m=500),
                  motion=StationaryMotion(), dt_s=1.0, steps=60, platforms=platforms(2), start_poses=start)
    r = simulate(sc, FormationPlanner)
    gap = abs(r.trajectories["uav1"][-1].east_m - r.trajectories["uav0"][-1].east_m)
    assert gap == pytest.approx(effective_sweep_width_m(RangeDetectionSensor(), 250.0, 50.0, 1.0), abs=1.0)
    assert r.trajectories["uav1"][-1].east_m > r.trajectories["uav0"][-1].east_m  # ranks kept
