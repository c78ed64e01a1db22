"""QGroundControl ``.plan`` files (JSON; QGC developer guide, "Plan File Format"): one per
vehicle, with the mission's geofence as an inclusion polygon (the mission area, the grid's outline,
when the mission has none), its no-fly zones as exclusion polygons (plus any extra fences given),
the vehicles' start points as rally points, and the planned next segment as waypoints.

Rally points are written in version 2 (``[lat, lon, alt]`` relative to home), which every QGC
release loads; polygons are wound clockwise as the format asks.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from sarplanner.core.vehicle import Pose

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
FIRMWARE = {"px4": 12, "ardupilot": 3}      # MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA
VEHICLE_TYPE = {"plane": 1, "copter": 2}    # MAV_TYPE_FIXED_WING, MAV_TYPE_QUADROTOR


def _lat_lon(mission, east_m: float, north_m: float) -> list[float]:
    lat, lon, _ = mission.datum.to_geodetic(east_m, north_m, 0.0)
    return [lat, lon]


def area_polygon_east_north(grid) -> list[tuple[float, float]]:
    """The grid's outline, clockwise seen from above: NW, NE, SE, SW."""
    return [(grid.west_m, grid.north_m), (grid.east_m, grid.north_m), (grid.east_m, grid.south_m),
            (grid.west_m, grid.south_m)]


def _clockwise(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(points, points[1:] + points[:1], strict=True))
    return points if area2 < 0 else points[::-1]  # shoelace: negative is clockwise (east, north axes)


def _item(seq: int, command: int, lat_lon: list[float], alt_m: float, params4=(0, 0, 0, None)) -> dict:
    return {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": seq,
            "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "AMSLAltAboveTerrain": None, "Altitude": alt_m,
            "AltitudeMode": 1, "params": [*params4, lat_lon[0], lat_lon[1], alt_m]}


def mission_fences(mission) -> list[tuple[list[tuple[float, float]], bool]]:
    """(east/north polygon, inclusion) of the mission: its geofence (else the grid's outline) to stay
    inside, and every no-fly zone to stay out of."""
    fence = mission.geofence
    if fence is None:
        return [(area_polygon_east_north(mission.grid), True)]
    inside = fence.inclusion if fence.inclusion is not None else area_polygon_east_north(mission.grid)
    return [([(float(e), float(n)) for e, n in inside], True),
            *(([(float(e), float(n)) for e, n in zone], False) for zone in fence.no_fly)]


def plan_document(mission, vehicle, planned: list[Pose], *,
                  fences: Sequence[tuple[list[tuple[float, float]], bool]] = ()) -> dict:
    """The .plan JSON of one vehicle. ``fences``: extra (east/north polygon, inclusion) pairs."""
    start = vehicle.start
    home = _lat_lon(mission, start.east_m, start.north_m)
    items = [_item(1, MAV_CMD_NAV_TAKEOFF, home, start.alt_m, (15, 0, 0, None))]
    for pose in planned[1:]:
        items.append(_item(len(items) + 1, MAV_CMD_NAV_WAYPOINT, _lat_lon(mission, pose.east_m, pose.north_m),
                           pose.alt_m))
    polygons = [*mission_fences(mission), *fences]
    speed = vehicle.platform.vehicle.speed_m_s
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "sarplanner",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE[vehicle.autopilot],
            "vehicleType": VEHICLE_TYPE[vehicle.airframe],
            "globalPlanAltitudeMode": 1,
            "cruiseSpeed": speed,
            "hoverSpeed": speed,
            "plannedHomePosition": [home[0], home[1], mission.datum.alt_m],
            "items": items,
        },
        "geoFence": {
            "version": 2,
            "circles": [],
            "polygons": [{"version": 1, "inclusion": bool(inclusion),
                          "polygon": [_lat_lon(mission, e, n) for e, n in _clockwise(list(poly))]}
                         for poly, inclusion in polygons],
        },
        "rallyPoints": {
            "version": 2,
            "points": [[*_lat_lon(mission, v.start.east_m, v.start.north_m), v.start.alt_m]
                       for v in mission.vehicles],
        },
    }


def write_plans(out_dir: Path, mission, planned: dict[str, list[Pose]], *, fences=()) -> dict[str, Path]:
    """One ``<mission>-<vehicle>.plan`` per vehicle; returns {vehicle: path}."""
    paths = {}
    for v in mission.vehicles:
        p = Path(out_dir) / f"{mission.name}-{v.name}.plan"
        p.write_text(json.dumps(plan_document(mission, v, planned.get(v.name, [v.start]), fences=list(fences)),
                                indent=2), encoding="utf-8")
        paths[v.name] = p
    return paths
