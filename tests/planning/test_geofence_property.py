"""The geofence property, on every registered planner: over the steps of the offline simulator, with
randomised geofences, no-fly zones, vehicles and start poses, no vehicle's flown track ever leaves the
geofence or enters a no-fly zone. The track is checked by shapely (not by the module under test) at
points under a metre apart along every flown arc (eqs. 14-18 with the rate flown), not only at the
step ends. A control run without the fence shows the same scenarios do cross the boundaries."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sarplanner.core import ConstantSpeedVehicle, Grid, Pose, RangeDetectionSensor, gaussian_prior
from sarplanner.core.motion import StationaryMotion
from sarplanner.core.vehicle import arc
from sarplanner.planning import PLANNERS, Platform
from sarplanner.planning.geofence import Geofence
from sarplanner.sim.loop import SimResult, simulate
from sarplanner.sim.scenario import Scenario

# small and quick: the fence does not depend on how well a planner searches
OPTIONS = {
    "greedy": {"n_candidates": 9},
    "cooperative": {"n_candidates": 7, "max_sweeps": 2},
    "quasi_optimal": {"n_pieces": 1, "piece_s": 3.0, "maxiter": 3, "starts": ("zero", "fan"), "plan_cell_m": 200.0},
    "horizon": {"n_pieces": 1, "piece_s": 2.0, "budget_fraction": 0.01, "cell_cost_s": 1e-5,
                "starts": ("straight", "fan"), "plan_cell_m": 200.0},
}
STEPS = 40
GRID = Grid.centered(center_east_m=0, center_north_m=0, width_m=2400, height_m=2400, cell_m=100)
SENSOR = RangeDetectionSensor(max_ground_range_m=300.0)  # a small footprint: cheap planners
SAMPLES = 60  # per flown arc: under a metre apart at the speeds drawn
# randomised runs per planner; more with GEOFENCE_EXAMPLES=200 (the "N randomised runs")
EXAMPLES = int(os.environ.get("GEOFENCE_EXAMPLES", "5"))


def _star(draw, centre: tuple[float, float], r_lo: float, r_hi: float, n_lo: int, n_hi: int) -> list:
    """A simple polygon: vertices at increasing angles around a centre (star-shaped)."""
    n = draw(st.integers(n_lo, n_hi))
    jitter = draw(st.lists(st.floats(-0.3, 0.3), min_size=n, max_size=n))
    radii = draw(st.lists(st.floats(r_lo, r_hi), min_size=n, max_size=n))
    return [(centre[0] + r * math.cos(2 * math.pi * (k + j) / n), centre[1] + r * math.sin(2 * math.pi * (k + j) / n))
            for k, (r, j) in enumerate(zip(radii, jitter, strict=True))]


@st.composite
def fenced_scenarios(draw) -> Scenario:
    speed = draw(st.floats(20.0, 40.0))
    vehicle = ConstantSpeedVehicle(speed_m_s=speed, max_turn_rate_rad_s=draw(st.floats(0.25, 0.6)))
    radius = speed / vehicle.max_turn_rate_rad_s
    starts = tuple(Pose(east_m=draw(st.floats(-400, 400)), north_m=draw(st.floats(-400, 400)),
                        heading_rad=draw(st.floats(-math.pi, math.pi)), alt_m=250.0)
                   for _ in range(draw(st.integers(1, 2))))
    zones = []
    for _ in range(draw(st.integers(0, 3))):
        centre = (draw(st.floats(-900, 900)), draw(st.floats(-900, 900)))
        size = draw(st.floats(80, 300))
        # a zone over a start, or too near it to turn away, is refused by the mission loader
        if all(math.hypot(centre[0] - s.east_m, centre[1] - s.north_m) > size + 2 * radius + 20 for s in starts):
            zones.append(_star(draw, centre, 0.5 * size, size, 3, 6))
    fence = Geofence(inclusion=_star(draw, (0.0, 0.0), 900, 1400, 5, 9), no_fly=tuple(zones),
                     margin_m=draw(st.sampled_from([0.0, 10.0])))
    assume(all(shapely.Polygon(z).is_valid for z in (fence.inclusion, *fence.no_fly)))
    assume(all(fence.where(s.east_m, s.north_m) is None and fence.turn_away_clearance_m(vehicle, s, 1.0) >= 0
               for s in starts))
    prior = gaussian_prior(GRID, east_m=draw(st.floats(-800, 800)), north_m=draw(st.floats(-800, 800)),
                           sigma_m=draw(st.floats(200, 600)))
    platforms = tuple(Platform(name=f"uav{i}", vehicle=vehicle, sensor=SENSOR)
                      for i in range(len(starts)))
    return Scenario(name="fenced", grid=GRID, prior=prior, motion=StationaryMotion(), dt_s=1.0, steps=STEPS,
                    platforms=platforms, start_poses=starts, fence=fence)


def _flown_points(sc: Scenario, result: SimResult) -> tuple[np.ndarray, np.ndarray]:
    """Points every fraction 1/SAMPLES of a step along every vehicle's flown arcs."""
    xs, ys = [], []
    for plat in sc.platforms:
        track, rates = result.trajectories[plat.name], result.turn_rates[plat.name]
        assert len(rates) == len(track) - 1 == sc.steps
        for pose, u in zip(track[:-1], rates, strict=True):
            for t in np.linspace(0.0, sc.dt_s, SAMPLES + 1):
                de, dn, _ = arc(pose.heading_rad, u, plat.vehicle.speed_m_s, float(t))
                xs.append(pose.east_m + float(de))
                ys.append(pose.north_m + float(dn))
    return np.asarray(xs), np.asarray(ys)


def violations(sc: Scenario, result: SimResult, fence: Geofence) -> int:
    """Flown points outside the geofence or inside (or on) a no-fly zone."""
    x, y = _flown_points(sc, result)
    assert fence.inclusion is not None
    bad = ~shapely.contains_xy(shapely.Polygon(fence.inclusion), x, y)
    for zone in fence.no_fly:
        bad |= shapely.intersects_xy(shapely.Polygon(zone), x, y)
    return int(np.count_nonzero(bad))


def _planner(name: str):
    return lambda: PLANNERS[name](**OPTIONS.get(name, {}))


@pytest.mark.parametrize("name", sorted(PLANNERS))
@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(sc=fenced_scenarios())
def test_no_planner_ever_flies_out_of_the_fence_or_into_a_no_fly_zone(name, sc):
    result = simulate(sc, _planner(name))
    assert sc.fence is not None
    assert violations(sc, result, sc.fence) == 0


def _wall_ahead() -> Scenario:
    """Two vehicles heading east at a no-fly zone over the prior's peak, in a fence smaller than the
    patterns' search areas (+-2 sigma of the prior)."""
    vehicle = ConstantSpeedVehicle(speed_m_s=30.0, max_turn_rate_rad_s=0.3)
    fence = Geofence(inclusion=[(-900, -700), (700, -700), (700, 700), (-900, 700)],
                     no_fly=([(0, -300), (400, -300), (400, 300), (0, 300)],))
    starts = (Pose(east_m=-500, north_m=0, heading_rad=0.0, alt_m=250.0),
              Pose(east_m=-500, north_m=-400, heading_rad=0.0, alt_m=250.0))
    platforms = tuple(Platform(name=f"uav{i}", vehicle=vehicle, sensor=SENSOR) for i in range(2))
    return Scenario(name="wall", grid=GRID, prior=gaussian_prior(GRID, east_m=200, north_m=0, sigma_m=400),
                    motion=StationaryMotion(), dt_s=1.0, steps=40, platforms=platforms, start_poses=starts,
                    fence=fence)


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_without_the_fence_the_planners_do_cross_and_with_it_they_never_do(name):
    sc = _wall_ahead()
    fence = sc.fence
    assert fence is not None
    unfenced = simulate(Scenario(**{**{f: getattr(sc, f) for f in sc.__dataclass_fields__}, "fence": None}),
                        _planner(name))
    assert violations(sc, unfenced, fence) > 0  # the check can fail: these scenarios do reach the boundaries
    fenced = simulate(sc, _planner(name))
    assert violations(sc, fenced, fence) == 0
