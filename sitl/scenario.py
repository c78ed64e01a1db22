"""The subset of a mission TOML file that the fake vehicles need (``sarplanner sitl --mission``).

sitl may not import the planner's mission loader, so it reads only these keys and ignores the
rest (grid, prior, planner ...). All are optional:

    [datum]    lat_deg, lon_deg, alt_m          -> home of vehicle 0 (alt_m AMSL)
    [truth]    east_m, north_m                  -> the hidden target for the payload simulator
               (or lat_deg, lon_deg); seed
    [motion]   kind = "stationary" | "wind_drift"; a, b, v_max_m_s, mean_direction_deg
               (where the target drifts to, compass degrees), sigma_direction_deg, drift_factor;
               or another kind of MOTION_KINDS (sarplanner/core/motion.py), its fields as keys
    [sensors.NAME] p_std, d_std_m, alpha_per_m, alpha_std_per_m, max_ground_range_m (eq. 20), the
               one vehicles[0].sensor names (or a single [sensor] table); or, with ``kind``,
               another model of SENSOR_KINDS (sarplanner/core/sensor.py), its fields as keys
    [[vehicles]] airframe ("plane" | "copter"), speed_m_s, start_east_m, start_north_m
               -> count, airframe, airspeed, each vehicle's home at its start position
    [sitl]     wind_e_m_s, wind_n_m_s, speedup, battery_full_s
    [sitl.vehicles.NAME] battery_full_s -> that vehicle's own battery (a small one, to test endurance)

A ``[truth]`` table switches the payload simulator on. The planner's loader (mission.py) accepts
the same ``[sitl]`` table and checks its ranges (``sarplanner validate`` names a bad key), and
``sarplanner run``'s bundled fleet flies in its wind and battery, so one file serves both.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

from sarplanner.core.geodesy import LocalFrame, compass_deg_to_enu_rad
from sarplanner.core.motion import MOTION_KINDS, MotionModel, StationaryMotion, WindDriftMotion
from sarplanner.core.sensor import SENSOR_KINDS, RangeDetectionSensor, Sensor
from sitl.payload import PayloadConfig


class ScenarioError(ValueError):
    """A mission file that cannot be read; the message names the file and the key."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_m: float | None = None
    vehicles: int | None = None
    airframe: str | None = None
    airspeed_m_s: float | None = None
    wind_e_m_s: float = 0.0
    wind_n_m_s: float = 0.0
    speedup: float | None = None
    battery_full_s: float | None = None
    battery_full_s_per_vehicle: tuple[float | None, ...] = ()  # by vehicle index ([sitl.vehicles.NAME])
    payload: PayloadConfig | None = None
    home_offsets_m: tuple[tuple[float, float], ...] = ()  # each home (east, north) from the datum


def _num(table: dict, key: str, where: str, default=None):
    v = table.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ScenarioError(f"{where}.{key} must be a finite number, got {v!r}")
    return float(v)


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"mission file not found: {p}") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{p}: not valid TOML: {e}") from None
    datum = doc.get("datum", {})
    lat, lon = _num(datum, "lat_deg", "datum"), _num(datum, "lon_deg", "datum")
    alt = _num(datum, "alt_m", "datum")
    vehicles = doc.get("vehicles", [])
    airframe = None
    airspeed = None
    if vehicles:
        airframe = vehicles[0].get("airframe")
        if airframe not in (None, "plane", "copter"):
            raise ScenarioError(f"{p}: vehicles[0].airframe must be 'plane' or 'copter', got {airframe!r}")
        airspeed = _num(vehicles[0], "speed_m_s", "vehicles[0]")
    offsets = tuple((_num(v, "start_east_m", f"vehicles[{i}]", 0.0), _num(v, "start_north_m", f"vehicles[{i}]", 0.0))
                    for i, v in enumerate(vehicles))
    sitl = doc.get("sitl", {})
    payload = None
    if "truth" in doc:
        payload = _payload(doc, LocalFrame(lat_deg=lat or 0.0, lon_deg=lon or 0.0, alt_m=alt or 0.0), p)
    return Scenario(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt, vehicles=len(vehicles) or None,
                    airframe=airframe, airspeed_m_s=airspeed,
                    wind_e_m_s=_num(sitl, "wind_e_m_s", "sitl", 0.0),
                    wind_n_m_s=_num(sitl, "wind_n_m_s", "sitl", 0.0),
                    speedup=_num(sitl, "speedup", "sitl"),
                    battery_full_s=_num(sitl, "battery_full_s", "sitl"),
                    battery_full_s_per_vehicle=_batteries(sitl, vehicles),
                    payload=payload, home_offsets_m=offsets)


def _batteries(sitl: dict, vehicles: list) -> tuple[float | None, ...]:
    """Each vehicle's own ``[sitl.vehicles.NAME] battery_full_s`` (None: the fleet's)."""
    own = sitl.get("vehicles", {})
    if not isinstance(own, dict) or not own:
        return ()
    names = [v.get("name") for v in vehicles]
    for name in own:
        if name not in names:
            raise ScenarioError(f"sitl.vehicles.{name}: no vehicle of that name")
    return tuple(_num(own[n], "battery_full_s", f"sitl.vehicles.{n}") if n in own else None for n in names)


def _payload(doc: dict, frame: LocalFrame, p: Path) -> PayloadConfig:
    truth = doc["truth"]
    if "lat_deg" in truth:
        east, north, _ = frame.to_local(_num(truth, "lat_deg", "truth"), _num(truth, "lon_deg", "truth", 0.0))
    else:
        east, north = _num(truth, "east_m", "truth", 0.0), _num(truth, "north_m", "truth", 0.0)
    m = doc.get("motion", {})
    kind = m.get("kind", "stationary")
    motion: MotionModel
    if kind == "stationary":
        motion = StationaryMotion()
    elif kind == "wind_drift":
        motion = WindDriftMotion(
            a=_num(m, "a", "motion", 4.0), b=_num(m, "b", "motion", 5.0),
            v_max_m_s=_num(m, "v_max_m_s", "motion", 60.0),
            mean_direction_rad=compass_deg_to_enu_rad(_num(m, "mean_direction_deg", "motion", 90.0)),
            sigma_direction_rad=math.radians(_num(m, "sigma_direction_deg", "motion", 45.0)),
            drift_factor=_num(m, "drift_factor", "motion", 1.0))
    elif isinstance(kind, str) and kind in MOTION_KINDS:
        motion = _registered(MOTION_KINDS[kind], m, "motion", p)
    else:
        raise ScenarioError(f"{p}: motion.kind must be one of {', '.join(MOTION_KINDS)}, got {kind!r}")
    s = doc.get("sensor", {})
    sensors, vehicles = doc.get("sensors", {}), doc.get("vehicles", [])
    if not s and sensors and vehicles and vehicles[0].get("sensor") in sensors:
        s = sensors[vehicles[0]["sensor"]]
    sensor_kind = s.get("kind", "range_detection")
    sensor: Sensor
    if sensor_kind != "range_detection":
        if not (isinstance(sensor_kind, str) and sensor_kind in SENSOR_KINDS):
            raise ScenarioError(f"{p}: sensor kind must be one of {', '.join(SENSOR_KINDS)}, got {sensor_kind!r}")
        sensor = _registered(SENSOR_KINDS[sensor_kind], s, "sensor", p)
    else:
        try:
            sensor = RangeDetectionSensor(**{k: _num(s, k, "sensor") for k in
                                             ("p_std", "d_std_m", "alpha_per_m", "alpha_std_per_m",
                                              "max_ground_range_m") if k in s})
        except ValueError as e:
            raise ScenarioError(f"{p}: [sensor]: {e}") from None
    return PayloadConfig(truth_east_m=east, truth_north_m=north, motion=motion, sensor=sensor,
                         seed=int(_num(truth, "seed", "truth", 0.0)))


def _registered(cls: type[Any], table: dict, where: str, p: Path) -> Any:
    """A registered model (its dataclass fields, numbers) from its table; the loader checked the
    table's keys already, so unknown keys are ignored here as the rest of the file is."""
    if not is_dataclass(cls):
        raise ScenarioError(f"{p}: [{where}]: {cls.__name__} is not a dataclass")
    kwargs = {f.name: _num(table, f.name, where) for f in fields(cls) if f.init and f.name in table}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"{p}: [{where}]: {e}") from None
