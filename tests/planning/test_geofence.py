"""planning.geofence: the rule (arc clear, and a turning circle clear at its end), the one hook
(planning.base.decide) and the mission's [geofence] table with its errors."""

from __future__ import annotations

import copy
import math
from collections import Counter

import numpy as np
import pytest
import shapely

from sarplanner.core import ConstantSpeedVehicle, Pose, RangeDetectionSensor
from sarplanner.core.vehicle import arc
from sarplanner.errors import MissionError
from sarplanner.mission import parse_mission
from sarplanner.planning import GreedyPlanner, PlanRequest, Platform
from sarplanner.planning.base import allowed_candidates, decide
from sarplanner.planning.geofence import Geofence

SQUARE = [(-1000.0, -1000.0), (1000.0, -1000.0), (1000.0, 1000.0), (-1000.0, 1000.0)]
VEH = ConstantSpeedVehicle(speed_m_s=30.0, max_turn_rate_rad_s=0.3)  # turning radius 100 m
R = 100.0


def _pose(e, n, heading_rad=0.0):
    return Pose(east_m=e, north_m=n, heading_rad=heading_rad, alt_m=250.0)


def test_clearance_is_the_signed_distance_to_the_nearest_boundary():
    f = Geofence(inclusion=SQUARE, no_fly=[[(200, -100), (400, -100), (400, 100), (200, 100)]])
    c = f.clearance_m([0.0, 900.0, 1100.0, 300.0, 150.0], [0.0, 0.0, 0.0, 0.0, 0.0])
    assert c == pytest.approx([200.0, 100.0, -100.0, -100.0, 50.0])
    assert f.where(300.0, 0.0) == "inside no-fly zone 0"
    assert f.where(1100.0, 0.0) == "outside the geofence"
    assert f.where(0.0, 0.0) is None
    assert Geofence().clearance_m([0.0], [0.0])[0] == math.inf


def test_circle_clearance_is_exact_for_a_circle_near_an_edge():
    f = Geofence(inclusion=SQUARE)
    # circles of radius 100 centred 850, 900, 950 m east: 50 m clear, touching, crossing
    c = f.circle_clearance_m([850.0, 900.0, 950.0], [0.0, 0.0, 0.0], R)
    assert c == pytest.approx([50.0, 0.0, -50.0])
    # a no-fly zone wholly inside a loiter circle is not crossed by it
    g = Geofence(no_fly=[[(-10, -10), (10, -10), (10, 10), (-10, 10)]])
    assert g.circle_clearance_m([0.0], [0.0], R)[0] == pytest.approx(100.0 - math.hypot(10, 10))


def test_an_arc_that_ends_pointing_at_a_wall_closer_than_its_turning_circle_is_a_trap():
    f = Geofence(inclusion=SQUARE)
    # heading straight at the east wall. 160 m from it, straight on ends 130 m from it, where the
    # turning circles (radius 100 m, centred 100 m to each side) come within 30 m of it: allowed
    assert f.allowed(VEH, _pose(1000.0 - 160.0, 0.0), [0.0], 1.0)[0]
    # 120 m from it, straight on ends 90 m from it: the arc is clear, but both circles there reach
    # 10 m past the wall: a trap, refused
    close = _pose(1000.0 - 120.0, 0.0)
    de, dn, _ = arc(0.0, 0.0, 30.0, 1.0)
    assert f.clearance_m([close.east_m + de], [close.north_m + dn])[0] == pytest.approx(90.0)
    assert not f.allowed(VEH, close, [0.0], 1.0)[0]
    # from there the vehicle can still turn away: its own circles are 20 m clear, and the full turn
    # onto one of them is allowed
    assert f.turn_away_clearance_m(VEH, close, 1.0) == pytest.approx(20.0 - 2.5)  # less h/2 = 2.5 m
    assert f.allowed(VEH, close, [0.3, -0.3], 1.0).all()


def test_holding_the_full_rate_of_a_clear_circle_stays_allowed_forever():
    f = Geofence(inclusion=SQUARE, no_fly=[[(0, 0), (300, 0), (300, 300), (0, 300)]])
    pose = _pose(-300.0, -300.0, heading_rad=math.pi / 2)
    assert f.turn_away_clearance_m(VEH, pose, 1.0) >= 0
    for _ in range(300):  # more than four full circles
        assert f.allowed(VEH, pose, [0.3], 1.0)[0] or f.allowed(VEH, pose, [-0.3], 1.0)[0]
        pose = VEH.step(pose, f.safe_rate(VEH, pose, 0.0, 1.0), 1.0)
        assert f.where(pose.east_m, pose.north_m) is None


def test_safe_rate_keeps_an_allowed_rate_moves_a_refused_one_and_turns_away_when_trapped():
    f = Geofence(inclusion=SQUARE)
    free = _pose(0.0, 0.0)
    assert f.safe_rate(VEH, free, 0.1, 1.0) == 0.1
    assert f.safe_rate(VEH, free, 5.0, 1.0) == pytest.approx(0.3)  # clamped to u_max first
    close = _pose(1000.0 - 120.0, 0.0)  # straight on is a trap (above)
    u = f.safe_rate(VEH, close, 0.0, 1.0)
    assert u != 0.0 and f.allowed(VEH, close, [u], 1.0)[0]
    # nearest allowed: a rate of the same sign the planner asked for, when one is allowed
    assert f.safe_rate(VEH, close, 0.01, 1.0) > 0 and f.safe_rate(VEH, close, -0.01, 1.0) < 0
    # trapped (20 m from the wall heading at it): nothing is allowed; the hardest turn away is flown
    trapped = _pose(1000.0 - 20.0, 0.0)
    assert not f.allowed(VEH, trapped, np.linspace(-0.3, 0.3, 41), 1.0).any()
    assert abs(f.safe_rate(VEH, trapped, 0.0, 1.0)) == pytest.approx(0.3)
    # and checked_rate says which of the three it did
    assert [f.checked_rate(VEH, p, 0.0, 1.0)[1] for p in (free, close, trapped)] == ["allowed", "moved", "turned_away"]


def test_decide_counts_what_the_fence_overruled_per_vehicle(grid, prior):
    """A planner that ignores the fence (straight on) near the wall: decide counts each rate it changed."""
    class Straight:
        name, centralised, runs_on_node = "straight", True, False

        def plan(self, request):
            return dict.fromkeys(request.controlled, 0.0)

    f = Geofence(inclusion=SQUARE)
    plat = Platform(name="a", vehicle=VEH, sensor=RangeDetectionSensor())
    poses = (_pose(0.0, 0.0), _pose(1000.0 - 120.0, 0.0), _pose(1000.0 - 20.0, 0.0))
    req = PlanRequest(belief=prior, step=0, dt_s=1.0, poses=poses, platforms=(plat,) * 3, controlled=(0, 1, 2),
                      fence=f)
    overruled = Counter()
    rates = decide(Straight(), req, overruled)
    assert overruled == Counter({(1, "moved"): 1, (2, "turned_away"): 1})
    assert rates[0] == 0.0 and rates[1] != 0.0 and abs(rates[2]) == pytest.approx(0.3)


def test_decide_passes_every_decision_through_the_fence_and_greedy_chooses_among_the_allowed(grid, prior):
    plat = Platform(name="a", vehicle=VEH, sensor=RangeDetectionSensor())
    # a no-fly zone straight ahead over the prior's peak: greedy would fly into it
    zone = [(50.0, -400.0), (800.0, -400.0), (800.0, 400.0), (50.0, 400.0)]
    fence = Geofence(no_fly=[zone])
    pose = _pose(-60.0, 0.0)
    free = PlanRequest(belief=prior, step=0, dt_s=1.0, poses=(pose,), platforms=(plat,), controlled=(0,))
    fenced = PlanRequest(belief=prior, step=0, dt_s=1.0, poses=(pose,), platforms=(plat,), controlled=(0,),
                         fence=fence)
    assert decide(GreedyPlanner(), free)[0] == 0.0  # straight at the peak
    rates = np.linspace(-0.3, 0.3, 21)
    kept = allowed_candidates(fenced, 0, rates)
    assert 0 < len(kept) < len(rates) and 0.0 not in kept
    u = decide(GreedyPlanner(), fenced)[0]
    assert u in kept and fence.allowed(VEH, pose, [u], 1.0)[0]
    assert len(allowed_candidates(free, 0, rates)) == len(rates)


def test_polygons_must_be_usable():
    with pytest.raises(ValueError, match="at least 3"):
        Geofence(inclusion=[(0, 0), (1, 0)])
    with pytest.raises(ValueError, match="distinct"):
        Geofence(no_fly=[[(0, 0), (1, 0), (1, 0), (0, 1)]])
    with pytest.raises(ValueError, match="margin_m"):
        Geofence(inclusion=SQUARE, margin_m=-1)
    closed = Geofence(inclusion=[*SQUARE, SQUARE[0]])
    assert closed.inclusion is not None and len(closed.inclusion) == 4


# -- the mission's [geofence] table -----------------------------------------------------------

def _mission(**geofence) -> dict:
    return {
        "mission": {"name": "t", "duration_s": 10},
        "grid": {"width_m": 2000, "height_m": 2000, "cell_m": 50},
        "prior": {"kind": "gaussian", "east_m": 0, "north_m": 0, "sigma_m": 300},
        "sensors": {"radar": {"p_std": 0.8, "d_std_m": 250, "alpha_per_m": 0.004, "alpha_std_per_m": 0.004}},
        "vehicles": [{"name": "a", "speed_m_s": 30, "max_turn_rate_rad_s": 0.3, "alt_m": 250, "sensor": "radar",
                      "start_east_m": 0, "start_north_m": -500, "start_heading_deg": 0}],
        "geofence": geofence,
    }


def test_a_geofence_in_metres_and_a_no_fly_zone_in_lat_lon_load_into_the_scenario():
    d = _mission(vertices_east_north_m=[list(p) for p in SQUARE], margin_m=20,
                 no_fly=[{"name": "wind farm", "vertices_lat_lon_deg": [[0.001, 0.001], [0.001, 0.003],
                                                                       [0.003, 0.003], [0.003, 0.001]]}])
    m = parse_mission(d)
    f = m.geofence
    assert f is not None and m.scenario().fence is f and f.margin_m == 20.0
    assert np.allclose(f.inclusion, SQUARE)
    e, n, _ = m.datum.to_local(0.002, 0.002)
    assert f.where(e, n) == "inside the no-fly zone geofence.no_fly[0] ('wind farm')"
    assert shapely.Polygon(f.no_fly[0]).area == pytest.approx(222.6 ** 2, rel=0.02)  # 0.002 deg a side


@pytest.mark.parametrize(("edit", "key", "message"), [
    (lambda g: g.update(vertices_east_north_m=[[0, 0], [1, 0]]), "geofence.vertices_east_north_m",
     "at least 3 positions"),
    (lambda g: g.update(vertices_east_north_m=[[0, 0], [1, 0], [0, 0]]), "geofence.vertices_east_north_m",
     "at least 3 distinct points"),
    (lambda g: g.update(vertices_east_north_m=[[-1000, -1000], [1000, 1000], [1000, -1000], [-1000, 1000]]),
     "geofence.vertices_east_north_m", "Self-intersection"),
    (lambda g: g.update(vertices_east_north_m=[[0, 0], [1, 1], [2, 2]]), "geofence.vertices_east_north_m",
     "not a simple polygon"),
    (lambda g: g.update(vertices_east_north_m=[[0, 0]], vertices_lat_lon_deg=[[0, 0]]), "geofence",
     "give either"),
    (lambda g: g.update(no_fly=[{"vertices_lat_lon_deg": [[0, 0], [0, 1], [95, 1]]}]),
     "geofence.no_fly[0].vertices_lat_lon_deg", "out of range"),
    (lambda g: g.update(no_fly=[{"name": "x", "vertices_east_north_m": [[0, 0], [1, 0], ["a", 1]]}]),
     "geofence.no_fly[0].vertices_east_north_m", "finite numbers"),
    (lambda g: g.update(no_fly=[{"vertices_east_north_m": [[0, 0], [1, 0], [1, 1]], "radius_m": 3}]),
     "geofence.no_fly[0].radius_m", "unknown key"),
    (lambda g: g.update(margin_m=-5), "geofence.margin_m", "must be >= 0"),
    (lambda g: g.update(margn_m=5), "geofence.margn_m", "did you mean 'margin_m'"),
    (lambda g: None, "geofence", "an empty geofence"),
    # the start pose (0, -500) heading north
    (lambda g: g.update(vertices_east_north_m=[[-100, -100], [100, -100], [100, 100], [-100, 100]]),
     "vehicles[0].start_east_m", "starts outside the geofence"),
    (lambda g: g.update(no_fly=[{"name": "range", "vertices_east_north_m": [[-50, -550], [50, -550], [0, -450]]}]),
     "vehicles[0].start_east_m", "starts inside the no-fly zone geofence.no_fly[0] ('range')"),
    (lambda g: g.update(no_fly=[{"vertices_east_north_m": [[-50, -420], [50, -420], [0, -380]]}]),
     "vehicles[0].start_east_m", "too close to a boundary to turn away"),
    (lambda g: g.update(vertices_east_north_m=[[-1000, -560], [1000, -560], [1000, 1000], [-1000, 1000]]),
     "vehicles[0].start_east_m", "too close to a boundary to turn away"),
])
def test_bad_geofences_name_the_key(edit, key, message):
    d = _mission()
    edit(d["geofence"])
    with pytest.raises(MissionError) as info:
        parse_mission(copy.deepcopy(d), source="bad.toml")
    assert info.value.key == key, str(info.value)
    assert message in str(info.value) and "bad.toml" in str(info.value)


def test_a_start_beside_a_no_fly_zone_heading_along_it_is_accepted():
    # 150 m west of a zone's edge heading north: its left circle (away from the zone) is clear
    d = _mission(no_fly=[{"vertices_east_north_m": [[150, -1000], [900, -1000], [900, 0], [150, 0]]}])
    assert parse_mission(d).geofence is not None
