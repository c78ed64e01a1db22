"""Transit guidance brings a vehicle from anywhere onto its start pose, on the start heading."""

from __future__ import annotations

import math

import pytest

from sarplanner.core.geodesy import wrap_pi
from sarplanner.core.vehicle import ConstantSpeedVehicle, Pose
from sarplanner.planning.transit import TransitGuidance


@pytest.mark.parametrize(("east", "north", "heading"), [
    (0.0, 2500.0, math.pi / 2),      # past the start, flying away from it
    (-3000.0, -2000.0, 0.0),
    (1500.0, -1250.0, math.pi),      # beside the start, flying towards it
    (200.0, -1000.0, -math.pi / 2),
])
def test_transit_arrives_near_the_start_on_its_heading(east, north, heading):
    vehicle = ConstantSpeedVehicle(speed_m_s=50.0, max_turn_rate_rad_s=1.1607)
    start = Pose(east_m=0.0, north_m=-1250.0, heading_rad=math.pi / 2, alt_m=250.0)
    g = TransitGuidance()
    pose, entered = Pose(east_m=east, north_m=north, heading_rad=heading, alt_m=250.0), False
    for _ in range(600):
        entered = entered or g.entered(pose, start)
        if entered and g.arrived(pose, start):
            break
        pose = vehicle.step(pose, g.turn_rate(pose, start, vehicle, entered=entered), 1.0)
    else:
        pytest.fail("never arrived")
    assert math.hypot(pose.east_m - start.east_m, pose.north_m - start.north_m) < 150.0
    assert abs(wrap_pi(pose.heading_rad - start.heading_rad)) < math.radians(20)
