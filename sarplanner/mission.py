"""Mission files: TOML -> a typed, validated ``Mission`` -> the simulator's ``Scenario``.

Every key carries its unit in its name (``speed_m_s``, ``alt_m``, ``start_heading_deg``).
Headings and directions in files are compass degrees (clockwise from north), as pilots write
them; the core works counter-clockwise from east. Errors name the file and the key path
(``vehicles[1].speed_m_s``) and suggest the nearest valid key for a typo. The format is
documented in missions/README.md.
"""

from __future__ import annotations

import difflib
import inspect
import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, get_type_hints, overload

import numpy as np

from sarplanner.core.belief import Belief
from sarplanner.core.geodesy import LocalFrame, compass_deg_to_enu_rad
from sarplanner.core.grid import Grid
from sarplanner.core.motion import MOTION_KINDS, MotionModel, StationaryMotion, WindDriftMotion
from sarplanner.core.priors import gaussian_prior, mixture_prior
from sarplanner.core.sensor import SENSOR_KINDS, RangeDetectionSensor, Sensor
from sarplanner.core.vehicle import ConstantSpeedVehicle, Pose
from sarplanner.errors import MissionError
from sarplanner.network.observation import OPERATOR
from sarplanner.planning.base import Planner, Platform
from sarplanner.planning.geofence import Geofence
from sarplanner.planning.registry import PLANNERS
from sarplanner.sim.scenario import Scenario
from sarplanner.sources import MOTION_SOURCES, PRIOR_SOURCES, SourceContext, SourceError, reader_class
from sarplanner.sources.polygons import area_ring

AUTOPILOTS = ("px4", "ardupilot")
AIRFRAMES = ("plane", "copter")

# Limits that bound memory and time before a search starts. They are checked on estimates
# computed from the file (nothing is allocated first), and a refusal prints the estimate.
MAX_CELLS = 4_000_000              # belief cells (32 MB a copy)
MAX_STEPS = 100_000                # a bit more than a day of 1 s steps
MAX_VEHICLES = 254                 # MAVLink system ids are 1..254 (vehicle i is system i + 1)
MAX_KERNEL_CELLS = 4_000_000       # the drift kernel, (2 R + 1)^2 cells
MAX_WINDOW_CELLS = 4_000_000       # a sensor's footprint stencil, (2 R / cell + 1)^2 cells
MAX_SENSORS = 255                  # node messages carry the sensor id in one byte (0 is not an id)
MAX_COMPONENTS = 1_000             # Gaussian components of a prior
MAX_MEMORY_BYTES = 8 * 2**30       # estimated beliefs of every node (see memory_estimate_bytes)
MAX_CELL_UPDATES = 1e12            # steps x nodes x cells: the search's work, hours at ~1e8 per s
MAX_WIND_M_S = 100.0               # [sitl] wind components (a hurricane is ~70 m/s)
MAX_DISTANCE_M = 1e7               # positions, sizes and ranges in the local frame (m)
MAX_NO_FLY_ZONES = 1_000           # [[geofence.no_fly]] tables
MAX_FENCE_VERTICES = 100_000       # over the geofence and every no-fly zone (each step checks every edge)
# Planner options: each planner declares its own (planning.base.option: a description, and a range
# for an integer with a cost); an integer declared without one is taken in 0..1e6.
DEFAULT_INT_OPTION_RANGE = (0, 1_000_000)


class _Table:
    """A TOML table being read: typed getters that name the key path, and a check for leftovers."""

    def __init__(self, data: Any, path: str, source: str | None):
        if not isinstance(data, dict):
            raise MissionError(f"expected a table, got {type(data).__name__}", key=path or None, source=source)
        self.data, self.path, self.source = data, path, source
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str | None, message: str) -> MissionError:
        return MissionError(message, key=self.key(name) if name else (self.path or None), source=self.source)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = ..., ) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is ...:
                unread = [k for k in self.data if k not in self.used]
                hint = difflib.get_close_matches(name, unread, n=1, cutoff=0.75)
                extra = f"; found {hint[0]!r} (did you mean {name!r}?)" if hint else ""
                raise self.error(name, f"missing required key{extra}")
            return default
        return self.data[name]

    # a default of None gives None for a missing key; any other default (or none: required) a float
    @overload
    def number(self, name: str, default: float = ..., *, min: float | None = None, max: float | None = None,
               positive: bool = False) -> float: ...
    @overload
    def number(self, name: str, default: None, *, min: float | None = None, max: float | None = None,
               positive: bool = False) -> float | None: ...
    def number(self, name: str, default: Any = ..., *, min: float | None = None, max: float | None = None,
               positive: bool = False) -> float | None:
        v = self.raw(name, default)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.error(name, f"expected a finite number, got {_short(v)}")
        if positive and v <= 0:
            raise self.error(name, f"must be > 0, got {v}")
        if min is not None and v < min:
            raise self.error(name, f"must be >= {min}, got {v}")
        if max is not None and v > max:
            raise self.error(name, f"must be <= {max}, got {v}")
        return float(v)

    def integer(self, name: str, default: Any = ..., *, min: int | None = None, max: int | None = None) -> int:
        v = self.raw(name, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(name, f"expected an integer, got {_short(v)}")
        if min is not None and v < min:
            raise self.error(name, f"must be >= {min}, got {v}")
        if max is not None and v > max:
            raise self.error(name, f"must be <= {max}, got {_short(v)}")
        return v

    @overload
    def string(self, name: str, default: str = ..., *, choices: tuple[str, ...] | None = None) -> str: ...
    @overload
    def string(self, name: str, default: None, *, choices: tuple[str, ...] | None = None) -> str | None: ...
    def string(self, name: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str | None:
        v = self.raw(name, default)
        if v is None:
            return v
        if not isinstance(v, str):
            raise self.error(name, f"expected a string, got {_short(v)}")
        if choices is not None and v not in choices:
            hint = difflib.get_close_matches(v, choices, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise self.error(name, f"must be one of {', '.join(choices)}, got {_short(v)}{extra}")
        return v

    def table(self, name: str, default: Any = ...) -> _Table:
        v = self.raw(name, default)
        return _Table(v, self.key(name), self.source)

    def tables(self, name: str) -> list[_Table]:
        v = self.raw(name)
        if not isinstance(v, list) or not v:
            got = "an empty array" if v == [] else f"{type(v).__name__} {_short(v)}"
            raise self.error(name, f"expected at least one [[{name}]] table, got {got}")
        return [_Table(item, f"{self.key(name)}[{i}]", self.source) for i, item in enumerate(v)]

    def finish(self) -> None:
        """Reject keys nobody read: they are typos or options that do not exist."""
        for k in self.data:
            if k not in self.used:
                hint = difflib.get_close_matches(k, sorted(self.used), n=1)
                extra = f" (did you mean {hint[0]!r}?)" if hint else ""
                raise self.error(k, f"unknown key{extra}")


def _short(v: Any, limit: int = 60) -> str:
    """repr(v), cut: a 5000-character value in an error message helps nobody."""
    text = repr(v)
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleSpec:
    name: str
    platform: Platform
    start: Pose
    autopilot: str = "px4"
    airframe: str = "plane"
    connect: str | None = None
    sensor: str = ""  # the name of its [sensors.NAME] table


@dataclass(frozen=True, slots=True, kw_only=True)
class SitlSettings:
    """The ``[sitl]`` table: the world the bundled fake autopilots fly in (``sarplanner run``
    without ``--connect``, and ``sarplanner sitl --mission``, which reads it with sitl/scenario.py).
    Real vehicles ignore it."""

    wind_e_m_s: float = 0.0                # a constant wind the fake fixed wings drift in
    wind_n_m_s: float = 0.0
    speedup: float | None = None           # ``sarplanner sitl``'s clock speed unless --speedup
    battery_full_s: float | None = None    # full-to-empty battery time (vehicle s)
    # per vehicle name, its own full-to-empty time ([sitl.vehicles.NAME] battery_full_s)
    battery_full_s_by_vehicle: dict[str, float] = field(default_factory=dict)

    def battery_of(self, vehicle: str) -> float | None:
        """The bundled fleet's battery for this vehicle: its own, else the fleet's."""
        return self.battery_full_s_by_vehicle.get(vehicle, self.battery_full_s)


@dataclass(frozen=True, slots=True, kw_only=True)
class EnduranceSpec:
    """One vehicle's ``[endurance]`` settings (its ``[endurance.vehicles.NAME]`` over the table's own);
    service/endurance.py decides with them when it goes home."""

    endurance_s: float | None = None       # flight seconds from take-off (None: its battery reports only)
    reserve_s: float = 0.0                 # kept in hand on arrival home, seconds ...
    reserve_fraction: float = 0.2          # ... plus this fraction of a full battery (or of endurance_s)
    climb_land_s: float = 30.0             # on top of the straight flight home: climb, descent, landing


@dataclass(frozen=True, slots=True, kw_only=True)
class EnduranceSettings:
    """The ``[endurance]`` table: without it no vehicle is sent home for endurance (the autopilots'
    own battery failsafes still act)."""

    default: EnduranceSpec = field(default_factory=EnduranceSpec)
    vehicles: dict[str, EnduranceSpec] = field(default_factory=dict)
    drain_window_s: float = 60.0           # vehicle seconds of battery reports the drain rate is fitted on

    def of(self, vehicle: str) -> EnduranceSpec:
        return self.vehicles.get(vehicle, self.default)


@dataclass(frozen=True, slots=True, kw_only=True)
class Mission:
    name: str
    description: str
    datum: LocalFrame
    grid: Grid
    prior: Belief
    motion: MotionModel
    dt_s: float
    duration_s: float
    planner: str
    planner_options: dict[str, dict[str, Any]]
    vehicles: tuple[VehicleSpec, ...]
    truth_east_north_m: tuple[float, float] | None = None
    seed: int = 0
    source: str | None = field(default=None, compare=False)
    sensors: dict[str, Sensor] = field(default_factory=dict)  # by name, in file order
    sitl: SitlSettings = field(default_factory=SitlSettings)
    endurance: EnduranceSettings | None = None  # the [endurance] table; None: nobody sent home for it
    geofence: Geofence | None = field(default=None, compare=False)  # [geofence]: where vehicles may fly

    @property
    def sensor_wire_ids(self) -> dict[int, str]:
        """The sensor ids node messages carry: 1, 2, ... for the [sensors.NAME] tables in file order."""
        return {i + 1: name for i, name in enumerate(self.sensors)}

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / self.dt_s))

    def scenario(self) -> Scenario:
        return Scenario(name=self.name, grid=self.grid, prior=self.prior, motion=self.motion, dt_s=self.dt_s,
                        steps=self.steps, platforms=tuple(v.platform for v in self.vehicles),
                        start_poses=tuple(v.start for v in self.vehicles),
                        truth_east_north_m=self.truth_east_north_m, fence=self.geofence)

    def make_planner(self, name: str | None = None) -> Planner:
        """A fresh planner (the mission's default unless named), with the mission's options for it."""
        name = name or self.planner
        if name not in PLANNERS:
            raise MissionError(f"unknown planner {name!r}; choose one of {', '.join(sorted(PLANNERS))}",
                               key="mission.planner", source=self.source)
        return PLANNERS[name](**self.planner_options.get(name, {}))


MAX_FILE_BYTES = 4 * 2**20  # a mission is a few kB; anything this big is not one


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; raises MissionError naming the file and the key."""
    p = Path(path)
    source = str(p)
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise MissionError(f"cannot read the mission file: {exc.strerror or exc}", source=source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise MissionError(f"the file is larger than {MAX_FILE_BYTES // 2**20} MiB: not a mission file",
                           source=source)
    return parse_mission_bytes(raw, source=source)


def parse_mission_bytes(raw: bytes, *, source: str | None = None) -> Mission:
    """A mission from the bytes of a TOML file (UTF-8); MissionError for anything unusable."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise MissionError(f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at line {line} (offset {exc.start}); "
                           "save the file as UTF-8", source=source) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"not valid TOML: {exc}", source=source) from None
    except RecursionError:  # tomllib recurses per nesting level: a 100,000-deep array
        raise MissionError("not a usable TOML file: values nested too deeply", source=source) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise MissionError(f"not a usable TOML file: {exc}", source=source) from None
    return parse_mission(data, source=source)


def parse_mission(data: dict[str, Any], *, source: str | None = None) -> Mission:
    root = _Table(data, "", source)
    m = root.table("mission")
    name = m.string("name")
    description = m.string("description", "")
    duration_s = m.number("duration_s", positive=True)
    dt_s = m.number("dt_s", 1.0, positive=True)
    planner = m.string("planner", "greedy", choices=tuple(sorted(PLANNERS)))
    seed = m.integer("seed", 0, min=0, max=2**64 - 1)
    m.finish()
    steps = duration_s / dt_s
    if steps > MAX_STEPS:
        raise MissionError(f"duration_s {duration_s:g} / dt_s {dt_s:g} is {steps:.3g} steps, more than the "
                           f"limit of {MAX_STEPS} (each step updates every node's belief)",
                           key="mission.dt_s" if dt_s < 1.0 else "mission.duration_s", source=source)
    if round(steps) < 1:
        raise MissionError(f"duration_s {duration_s:g} is shorter than one step of dt_s {dt_s:g}",
                           key="mission.duration_s", source=source)

    d = root.table("datum", {"lat_deg": 0.0, "lon_deg": 0.0})
    datum = LocalFrame(lat_deg=d.number("lat_deg", min=-90, max=90), lon_deg=d.number("lon_deg", min=-180, max=180),
                       alt_m=d.number("alt_m", 0.0, min=-1e4, max=1e5))
    d.finish()

    grid = _grid(root.table("grid"), datum)
    ctx = SourceContext(grid=grid, frame=datum, base_dir=Path(source).parent if source else Path("."))
    prior = _prior(root.table("prior"), grid, ctx)
    motion = _motion(root.table("motion", {"kind": "stationary"}), ctx)
    kernel_r = _check_kernel(motion, grid, dt_s, source)

    sensors: dict[str, Sensor] = {}
    st = root.table("sensors")
    if not st.data:
        raise st.error(None, "no sensor: give at least one [sensors.NAME] table (e.g. [sensors.radar])")
    if len(st.data) > MAX_SENSORS:
        raise st.error(None, f"{len(st.data)} sensors, more than the limit of {MAX_SENSORS} (node messages "
                             "carry a sensor id of one byte)")
    for sname in st.data:
        s = st.table(sname)
        st.used.add(sname)
        sensors[sname] = _sensor(s)

    fence = _geofence(root.table("geofence"), ctx) if root.has("geofence") else None

    vehicles = []
    tables = root.tables("vehicles")
    if len(tables) > MAX_VEHICLES:
        raise root.error("vehicles", f"{len(tables)} vehicles, more than the limit of {MAX_VEHICLES} (MAVLink "
                                     "system ids 1..254: vehicle i is system i + 1)")
    for v in tables:
        vname = v.string("name")
        if not vname.strip() or len(vname) > 64:
            raise v.error("name", f"expected 1 to 64 characters, got {_short(vname)}")
        if vname == OPERATOR:
            raise v.error("name", f"{OPERATOR!r} is the sender of the operator's reports; choose another name")
        sensor_name = v.string("sensor", choices=tuple(sensors))
        speed = v.number("speed_m_s", positive=True, max=1000.0)
        platform = Platform(name=vname, vehicle=ConstantSpeedVehicle(
            speed_m_s=speed, max_turn_rate_rad_s=v.number("max_turn_rate_rad_s", positive=True, max=100.0)),
            sensor=sensors[sensor_name])
        start_east, start_north = _east_north(v, datum, "start_", "start_east_m", "start_north_m")
        start = Pose(east_m=start_east, north_m=start_north,
                     heading_rad=compass_deg_to_enu_rad(v.number("start_heading_deg", min=-360, max=360)),
                     alt_m=v.number("alt_m", positive=True, max=1e5))
        _check_footprint(v, platform.sensor, start.alt_m, grid)
        _check_start_reaches_grid(v, start, platform.sensor.footprint_radius_m(start.alt_m), grid)
        if fence is not None:
            _check_start_in_fence(v, start, platform.vehicle, fence, dt_s)
        vehicles.append(VehicleSpec(name=vname, platform=platform, start=start,
                                    autopilot=v.string("autopilot", "px4", choices=AUTOPILOTS),
                                    airframe=v.string("airframe", "plane", choices=AIRFRAMES),
                                    connect=v.string("connect", None), sensor=sensor_name))
        v.finish()
    names = [v.name for v in vehicles]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise MissionError(f"duplicate vehicle name {n!r}", key=f"vehicles[{i}].name", source=source)
    _check_budget(grid, kernel_r, len(vehicles), int(round(steps)), source)

    truth = None
    if root.has("truth"):
        t = root.table("truth")
        truth = _east_north(t, datum)
        t.finish()

    sitl = SitlSettings()
    if root.has("sitl"):
        t = root.table("sitl")
        wind: dict[str, Any] = {"min": -MAX_WIND_M_S, "max": MAX_WIND_M_S}
        sitl = SitlSettings(wind_e_m_s=t.number("wind_e_m_s", 0.0, **wind),
                            wind_n_m_s=t.number("wind_n_m_s", 0.0, **wind),
                            speedup=t.number("speedup", None, min=0.01, max=1000.0),
                            battery_full_s=t.number("battery_full_s", None, min=1.0, max=1e7),
                            battery_full_s_by_vehicle=_sitl_vehicles(t, names))
        t.finish()
    endurance = _endurance(root.table("endurance"), names) if root.has("endurance") else None

    options: dict[str, dict[str, Any]] = {}
    if root.has("planner_options"):
        po = root.table("planner_options")
        for pname in po.data:
            if pname not in PLANNERS:
                hint = difflib.get_close_matches(pname, sorted(PLANNERS), n=1)
                extra = f" (did you mean {hint[0]!r}?)" if hint else ""
                raise po.error(pname, f"unknown planner{extra}; choose one of {', '.join(sorted(PLANNERS))}")
            options[pname] = _planner_options(po.table(pname), PLANNERS[pname])
            try:  # the planner checks its own option values (ranges, types) when built
                PLANNERS[pname](**options[pname])
            except (TypeError, ValueError) as exc:
                raise po.error(pname, str(exc)) from None
            po.used.add(pname)
        po.finish()
    root.finish()
    return Mission(name=name, description=description, datum=datum, grid=grid, prior=prior, motion=motion,
                   dt_s=dt_s, duration_s=duration_s, planner=planner, planner_options=options,
                   vehicles=tuple(vehicles), truth_east_north_m=truth, seed=seed, source=source, sensors=sensors,
                   sitl=sitl, endurance=endurance, geofence=fence)


def _vehicle_tables(t: _Table, names: list[str]) -> dict[str, _Table]:
    """The ``[T.vehicles.NAME]`` tables of table ``t``, each naming a mission vehicle."""
    if not t.has("vehicles"):
        return {}
    vt = t.table("vehicles")
    out = {}
    for vname in vt.data:
        if vname not in names:
            hint = difflib.get_close_matches(vname, names, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise vt.error(vname, f"no vehicle of that name{extra}; the vehicles are {', '.join(names)}")
        out[vname] = vt.table(vname)
    vt.finish()
    return out


def _sitl_vehicles(t: _Table, names: list[str]) -> dict[str, float]:
    out = {}
    for vname, v in _vehicle_tables(t, names).items():
        out[vname] = v.number("battery_full_s", min=1.0, max=1e7)
        v.finish()
    return out


def _endurance_spec(t: _Table, base: EnduranceSpec) -> EnduranceSpec:
    day = 86400.0 * 30
    return EnduranceSpec(endurance_s=t.number("endurance_s", base.endurance_s, positive=True, max=day),
                         reserve_s=t.number("reserve_s", base.reserve_s, min=0.0, max=day),
                         reserve_fraction=t.number("reserve_fraction", base.reserve_fraction, min=0.0, max=0.95),
                         climb_land_s=t.number("climb_land_s", base.climb_land_s, min=0.0, max=day))


def _endurance(t: _Table, names: list[str]) -> EnduranceSettings:
    """``[endurance]``: defaults for every vehicle, ``[endurance.vehicles.NAME]`` one vehicle's own."""
    default = _endurance_spec(t, EnduranceSpec())
    window = t.number("drain_window_s", 60.0, min=5.0, max=3600.0)
    own = {}
    for vname, v in _vehicle_tables(t, names).items():
        own[vname] = _endurance_spec(v, default)
        v.finish()
    t.finish()
    return EnduranceSettings(default=default, vehicles=own, drain_window_s=window)


def _grid(g: _Table, datum: LocalFrame) -> Grid:
    ce, cn = _east_north(g, datum, "center_", "center_east_m", "center_north_m", default=0.0)
    width, height = g.number("width_m", positive=True, max=MAX_DISTANCE_M), g.number("height_m", positive=True,
                                                                                   max=MAX_DISTANCE_M)
    cell = g.number("cell_m", positive=True)
    g.finish()
    if (width / cell) * (height / cell) > MAX_CELLS:  # floats: may be inf for a tiny cell
        raise g.error("cell_m", f"grid of {width / cell:.3g} x {height / cell:.3g} cells is too large (at most "
                                f"{MAX_CELLS / 1e6:g} million cells, {MAX_CELLS * 8 // 2**20} MiB a copy)")
    nx, ny = round(width / cell), round(height / cell)
    if cell > min(width, height):
        raise g.error("cell_m", f"cell_m {cell:g} is larger than the grid ({width:g} x {height:g} m): "
                                f"{nx} x {ny} cells")
    if nx * ny > MAX_CELLS:
        raise g.error("cell_m", f"grid of {nx} x {ny} = {nx * ny:.3g} cells is too large (at most "
                                f"{MAX_CELLS / 1e6:g} million cells, {MAX_CELLS * 8 // 2**20} MiB a copy)")
    return Grid.centered(center_east_m=ce, center_north_m=cn, width_m=width, height_m=height, cell_m=cell)


def _check_kernel(motion: MotionModel, grid: Grid, dt_s: float, source: str | None) -> int:
    """The drift kernel's half-side R in cells (0 for none), refused before it is built if too large."""
    if not isinstance(motion, WindDriftMotion):
        return 0
    reach = motion.drift_factor * motion.v_max_m_s * dt_s / grid.cell_m  # cells; may be huge, even inf
    side = 2.0 * (math.ceil(reach) + 1) + 1 if math.isfinite(reach) else math.inf
    if side * side > MAX_KERNEL_CELLS or (side - 1) / 2 > max(grid.nx, grid.ny):
        raise MissionError(f"the target drifts up to {reach * grid.cell_m:.3g} m in one step of {dt_s:g} s: a drift "
                           f"kernel of {side:.6g} x {side:.6g} cells ({side * side * 8 / 2**20:.3g} MiB), wider than "
                           f"the grid ({grid.nx} x {grid.ny} cells) or than {MAX_KERNEL_CELLS / 1e6:g} million "
                           "cells; lower v_max_m_s or dt_s", key="motion.v_max_m_s", source=source)
    r = int((side - 1) / 2)
    return r


def _sensor(s: _Table) -> Sensor:
    """One [sensors.NAME] table: a model of SENSOR_KINDS, its keys checked before it is built."""
    kind = s.string("kind", "range_detection", choices=tuple(SENSOR_KINDS))
    if kind != "range_detection":
        registered: Sensor = _from_fields(s, SENSOR_KINDS[kind])
        return registered
    try:
        sensor = RangeDetectionSensor(
            p_std=s.number("p_std", positive=True, max=1.0), d_std_m=s.number("d_std_m", positive=True,
                                                                              max=MAX_DISTANCE_M),
            alpha_per_m=s.number("alpha_per_m", min=0.0, max=1.0),
            alpha_std_per_m=s.number("alpha_std_per_m", min=0.0, max=1.0),
            max_ground_range_m=s.number("max_ground_range_m", None, positive=True),
            min_p_detect=s.number("min_p_detect", 1e-6, min=1e-12, max=0.5))
    except (ValueError, OverflowError) as exc:
        raise s.error(None, str(exc)) from None
    s.finish()
    if 2.0 * sensor.alpha_std_per_m * sensor.d_std_m > 700.0:  # exp() of eq. 20 overflows
        raise s.error("alpha_std_per_m", "alpha_std_per_m x d_std_m must be at most 350 (eq. 20 has "
                                         "exp(2 alpha_std d_std))")
    return sensor


def _from_fields(s: _Table, cls: type[Any]) -> Any:
    """A registered model (sensor, motion) from its dataclass fields (finite numbers within the
    mission's distances); its own __post_init__ checks the rest, and its errors name the table."""
    if not is_dataclass(cls):
        raise s.error("kind", f"kind {cls.__name__} is not a dataclass: a mission cannot build it")
    hints = get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        if not f.init:
            continue
        required = f.default is MISSING and f.default_factory is MISSING
        if not required and not s.has(f.name):
            continue
        if hints[f.name] in (int, int | None):
            kwargs[f.name] = s.integer(f.name, min=-2**31, max=2**31)
        else:
            kwargs[f.name] = s.number(f.name, min=-MAX_DISTANCE_M, max=MAX_DISTANCE_M)
    s.finish()
    try:
        return cls(**kwargs)
    except (TypeError, ValueError, OverflowError) as exc:
        raise s.error(None, str(exc)) from None


def _check_footprint(v: _Table, sensor: Sensor, alt_m: float, grid: Grid) -> None:
    """Refuse a footprint whose stencil could not be allocated (alpha = 0, a tiny min_p_detect)."""
    radius = sensor.footprint_radius_m(alt_m)
    side = 2 * math.floor(radius / grid.cell_m) + 1
    if side * side > MAX_WINDOW_CELLS or radius > MAX_DISTANCE_M / 10:
        if isinstance(sensor, RangeDetectionSensor):
            why, fix = f" (P_D above min_p_detect {sensor.min_p_detect:g})", \
                "raise min_p_detect or alpha_per_m, or set max_ground_range_m"
        else:
            why, fix = "", "make its footprint smaller"
        raise v.error("sensor", f"the sensor's footprint at {alt_m:g} m reaches {radius:.3g} m{why}: a stencil of "
                                f"{side} x {side} cells ({side * side * 8 / 2**30:.3g} GiB), more than "
                                f"{MAX_WINDOW_CELLS / 1e6:g} million cells; {fix}")


def _check_start_reaches_grid(v: _Table, start: Pose, radius_m: float, grid: Grid) -> None:
    """A vehicle whose sensor cannot reach the grid from its start would search blind (and the
    planners need the footprint to touch the grid): refuse it, naming how far off it is."""
    dx = max(grid.west_m - start.east_m, 0.0, start.east_m - grid.east_m)
    dy = max(grid.south_m - start.north_m, 0.0, start.north_m - grid.north_m)
    off = math.hypot(dx, dy)
    if off > radius_m:
        raise v.error("start_north_m" if dy >= dx else "start_east_m",
                      f"the vehicle starts {off:.0f} m off the grid, beyond its sensor's reach ({radius_m:.0f} m): "
                      "start it on the grid or within that reach of it")


_VERTEX_KEYS = ("vertices_east_north_m", "vertices_lat_lon_deg")


def _geofence(g: _Table, ctx: SourceContext) -> Geofence:
    """The [geofence] table: the polygon every vehicle stays inside (its own ``vertices_east_north_m``
    or ``vertices_lat_lon_deg``, optional), ``margin_m`` kept from every boundary, and zero or more
    [[geofence.no_fly]] zones (``name`` optional, and vertices the same way)."""
    counter = [0]
    inclusion = None
    if any(g.has(k) for k in _VERTEX_KEYS):
        inclusion = _fence_polygon(g, ctx, counter)
    margin = g.number("margin_m", 0.0, min=0.0, max=MAX_DISTANCE_M)
    zones, names = [], []
    if g.has("no_fly"):
        tables = g.tables("no_fly")
        if len(tables) > MAX_NO_FLY_ZONES:
            raise g.error("no_fly", f"{len(tables)} no-fly zones, more than the limit of {MAX_NO_FLY_ZONES}")
        for z in tables:
            name = z.string("name", "")
            zones.append(_fence_polygon(z, ctx, counter))
            names.append(f"the no-fly zone {z.path}" + (f" ({name!r})" if name else ""))
            z.finish()
    g.finish()
    if inclusion is None and not zones:
        raise g.error(None, "an empty geofence: give its vertices_east_north_m or vertices_lat_lon_deg (the polygon "
                            "to stay inside), or at least one [[geofence.no_fly]] zone")
    return Geofence(inclusion=inclusion, no_fly=tuple(zones), margin_m=margin, names=tuple(names))


def _fence_polygon(t: _Table, ctx: SourceContext, counter: list[int]) -> np.ndarray:
    """One polygon of the geofence, checked with shapely: at least 3 distinct points, simple, an area."""
    import shapely
    from shapely.geometry import Polygon

    t.used.update(_VERTEX_KEYS)
    key = next((k for k in _VERTEX_KEYS if t.has(k)), _VERTEX_KEYS[0])
    try:
        ring = area_ring(t.data, t.path, ctx, counter)
    except SourceError as exc:
        raise MissionError(str(exc), key=exc.key, source=t.source) from None
    if counter[0] > MAX_FENCE_VERTICES:
        raise t.error(key, f"more than {MAX_FENCE_VERTICES} vertices over the geofence and its no-fly zones")
    points = [p for i, p in enumerate(ring) if p != ring[i - 1]]  # a closing or repeated point adds nothing
    if len(points) < 3:
        raise t.error(key, f"a polygon needs at least 3 distinct points, got {len(points)}")
    poly = Polygon(points)
    if not poly.is_valid:
        raise t.error(key, f"not a simple polygon: {shapely.is_valid_reason(poly)} (its edges must not cross "
                           "or touch)")
    if poly.area <= 0:
        raise t.error(key, "the polygon has no area")
    return np.asarray(points, float)


def _check_start_in_fence(v: _Table, start: Pose, vehicle: ConstantSpeedVehicle, fence: Geofence,
                          dt_s: float) -> None:
    """A start in free space from which the vehicle can turn away (planning.geofence's rule): from
    anywhere else no planner could keep it clear."""
    key = "start_lat_deg" if v.has("start_lat_deg") else "start_east_m"
    why = fence.where(start.east_m, start.north_m)
    if why is not None:
        raise v.error(key, f"the vehicle starts {why}")
    spare = fence.turn_away_clearance_m(vehicle, start, dt_s)
    if spare < 0:
        radius = vehicle.speed_m_s / vehicle.max_turn_rate_rad_s
        need = fence.margin_m + fence.spacing_m(vehicle, dt_s)[1] / 2
        raise v.error(key, f"the vehicle starts too close to a boundary to turn away: neither of its turning circles "
                           f"(radius {radius:.0f} m, speed_m_s / max_turn_rate_rad_s) keeps {need:.1f} m clear of "
                           f"the geofence and its no-fly zones (it lacks {-spare:.0f} m); start it further "
                           "from the boundary or heading along it")


def memory_estimate_bytes(grid: Grid, kernel_r: int, vehicles: int) -> int:
    """What the beliefs need: per node (one per vehicle plus the truth/team view) the PDF and two
    working copies (8 B a cell) and the FFT of the padded grid (16 B a cell)."""
    padded = (grid.nx + 2 * kernel_r) * (grid.ny + 2 * kernel_r) if kernel_r else 0
    return (vehicles + 1) * (3 * 8 * grid.nx * grid.ny + 16 * padded)


def _check_budget(grid: Grid, kernel_r: int, vehicles: int, steps: int, source: str | None) -> None:
    mem = memory_estimate_bytes(grid, kernel_r, vehicles)
    if mem > MAX_MEMORY_BYTES:
        raise MissionError(f"{vehicles} vehicles on a {grid.nx} x {grid.ny} grid need about {mem / 2**30:.3g} GiB "
                           f"for the beliefs, more than the limit of {MAX_MEMORY_BYTES / 2**30:g} GiB; use "
                           "fewer vehicles or a coarser grid.cell_m", key="vehicles", source=source)
    work = float(steps) * (vehicles + 1) * grid.nx * grid.ny
    if work > MAX_CELL_UPDATES:
        raise MissionError(f"{steps} steps x {vehicles + 1} nodes x {grid.nx * grid.ny} cells = {work:.3g} cell "
                           f"updates, more than the limit of {MAX_CELL_UPDATES:.0e} (hours of work); shorten "
                           "duration_s or coarsen grid.cell_m", key="mission.duration_s", source=source)


def _prior(p: _Table, grid: Grid, ctx: SourceContext) -> Belief:
    kind = p.string("kind", choices=("gaussian", "mixture", "random_mixture", *PRIOR_SOURCES))
    if kind in PRIOR_SOURCES:
        return _from_source(p, PRIOR_SOURCES, kind, ctx, "prior")
    sigma: dict[str, Any] = {"min": 1e-3, "max": MAX_DISTANCE_M}  # a sigma of 1e-300 overflows the Gaussian's exponent
    if kind == "gaussian":
        east, north = _east_north(p, ctx.frame)
        comps = [(1.0, east, north, p.number("sigma_m", **sigma))]
    elif kind == "mixture":
        tables = p.tables("components")
        if len(tables) > MAX_COMPONENTS:
            raise p.error("components", f"{len(tables)} components, more than the limit of {MAX_COMPONENTS}")
        comps = []
        for c in tables:
            east, north = _east_north(c, ctx.frame)
            comps.append((c.number("weight", positive=True, max=1e6), east, north, c.number("sigma_m", **sigma)))
            c.finish()
    else:
        count = p.integer("count", min=1, max=MAX_COMPONENTS)
        seed = p.integer("seed", min=0, max=2**64 - 1)
        lo, hi = p.number("sigma_min_m", **sigma), p.number("sigma_max_m", **sigma)
        if hi < lo:
            raise p.error("sigma_max_m", f"must be >= sigma_min_m ({lo:g}), got {hi:g}")
        margin = p.number("margin_m", 0.0, min=0.0)
        half = min(grid.nx, grid.ny) * grid.cell_m / 2
        if margin >= half:
            raise p.error("margin_m", f"must be less than half the grid's smaller side ({half:g} m), got {margin:g}: "
                                      "no room is left for the centres")
        comps = random_mixture_components(grid, seed=seed, count=count, sigma_min_m=lo, sigma_max_m=hi,
                                          margin_m=margin)
    p.finish()
    try:
        return mixture_prior(grid, comps) if kind != "gaussian" else gaussian_prior(
            grid, east_m=comps[0][1], north_m=comps[0][2], sigma_m=comps[0][3])
    except ValueError:  # no mass on the grid (every density underflowed)
        raise p.error(None, f"the prior puts no probability on the grid ([{grid.west_m:g}, {grid.east_m:g}] E x "
                            f"[{grid.south_m:g}, {grid.north_m:g}] N m): is its centre off the grid?") from None


def random_mixture_components(grid: Grid, *, seed: int, count: int, sigma_min_m: float, sigma_max_m: float,
                              margin_m: float = 0.0) -> list[tuple[float, float, float, float]]:
    """A seeded random multimodal prior (figure 9): from ``numpy.random.default_rng(seed)``, in
    this order, centres uniform inside the grid less a margin (count x (east, north)), weights
    uniform in [0.5, 1.5], sigmas uniform in [sigma_min, sigma_max]."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform([grid.west_m + margin_m, grid.south_m + margin_m],
                          [grid.east_m - margin_m, grid.north_m - margin_m], size=(count, 2))
    w = rng.uniform(0.5, 1.5, count)
    s = rng.uniform(sigma_min_m, sigma_max_m, count)
    return [(float(w[i]), float(centres[i, 0]), float(centres[i, 1]), float(s[i])) for i in range(count)]


def _motion(t: _Table, ctx: SourceContext) -> MotionModel:
    kind = t.string("kind", choices=(*MOTION_KINDS, *MOTION_SOURCES))
    if kind in MOTION_SOURCES:
        motion = _from_source(t, MOTION_SOURCES, kind, ctx, "motion")
        t.finish()
        return motion
    if kind == "stationary":
        t.finish()
        return StationaryMotion()
    if kind != "wind_drift":
        registered: MotionModel = _from_fields(t, MOTION_KINDS[kind])
        return registered
    motion = WindDriftMotion(
        a=t.number("a", positive=True, max=1e3), b=t.number("b", positive=True, max=1e3),
        v_max_m_s=t.number("v_max_m_s", positive=True),
        mean_direction_rad=compass_deg_to_enu_rad(t.number("mean_direction_deg", min=-360, max=360)),
        sigma_direction_rad=math.radians(t.number("sigma_direction_deg", positive=True, max=360)),
        drift_factor=t.number("drift_factor", min=0.0, max=10.0))
    t.finish()
    return motion


def _east_north(t: _Table, frame: LocalFrame, prefix: str = "", east: str = "east_m",
                north: str = "north_m", default: Any = ...) -> tuple[float, float]:
    """A position written either as east/north metres or as ``lat_deg``/``lon_deg`` (with the prefix)."""
    lat_key, lon_key = f"{prefix}lat_deg", f"{prefix}lon_deg"
    if t.has(lat_key) or t.has(lon_key):
        if t.has(east) or t.has(north):
            raise t.error(lat_key, f"give either {east}/{north} or {lat_key}/{lon_key}, not both")
        e, n, _ = frame.to_local(t.number(lat_key, min=-90, max=90), t.number(lon_key, min=-180, max=180))
        return e, n
    far: dict[str, Any] = {"min": -MAX_DISTANCE_M, "max": MAX_DISTANCE_M}
    return t.number(east, default, **far), t.number(north, default, **far)


def _from_source(t: _Table, registry: dict[str, str], kind: str, ctx: SourceContext, what: str):
    """``reader.prior(ctx)`` or ``reader.motion(ctx)`` of a reader of sarplanner.sources, built from
    the table (its dataclass fields are its keys); its errors name the mission key."""
    cls = reader_class(kind, registry)
    hints = get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    t.used.update(f.name for f in fields(cls))
    t.finish()  # a typo is named as such before the key it misspells is missed
    for f in fields(cls):
        if f.name not in t.data:
            if f.default is MISSING:
                raise t.error(f.name, "missing required key")
            continue
        hint = hints[f.name]
        if hint in (float, float | None):
            kwargs[f.name] = t.number(f.name)
        elif hint in (int, int | None):
            kwargs[f.name] = t.integer(f.name)
        elif hint in (str, str | None):
            kwargs[f.name] = t.string(f.name)
        else:  # lists and tables: the reader checks them
            kwargs[f.name] = t.raw(f.name)
    try:
        return getattr(cls(**kwargs), what)(ctx)
    except SourceError as exc:
        raise t.error(exc.key, str(exc)) from None
    except OSError as exc:  # a path the OS refuses outright (too long, a device, ...)
        raise t.error("path" if "path" in t.data else None, f"cannot read it: {exc.strerror or exc}") from None


def _planner_options(t: _Table, factory) -> dict[str, Any]:
    """The options of one planner, each checked against the type and range the planner declares
    (planning.base.option), then the planner built once: what validate accepts, runs."""
    meta: dict[str, Any] = {}
    if is_dataclass(factory):
        init = [f for f in fields(factory) if f.init and f.name not in ("name", "centralised")]
        declared = {f.name: f.type for f in init}
        meta = {f.name: f.metadata for f in init}
    else:
        declared = {n: p.annotation for n, p in inspect.signature(factory).parameters.items()
                    if n not in ("name", "centralised")}
    out = {}
    for k in t.data:
        if k not in declared:
            hint = difflib.get_close_matches(k, sorted(declared), n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            listed = ", ".join(f"{n} ({meta[n]['help']})" if meta.get(n, {}).get("help") else n
                               for n in sorted(declared))
            raise t.error(k, f"unknown option for this planner{extra}; options: {listed}")
        out[k] = _option_value(t, k, declared[k], meta.get(k, {}).get("range"))
    try:
        factory(**out)
    except (TypeError, ValueError) as exc:
        raise t.error(None, str(exc)) from None
    return out


def _option_value(t: _Table, k: str, annotation: Any, declared_range: tuple[int, int] | None = None) -> Any:
    kind = (annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation)))
    kind = kind.replace(" ", "").replace("|None", "").replace("None|", "")  # TOML has no None: omit the key
    if kind == "int":
        lo, hi = declared_range or DEFAULT_INT_OPTION_RANGE
        return t.integer(k, min=lo, max=hi)
    if kind == "float":
        return t.number(k, min=-MAX_DISTANCE_M, max=MAX_DISTANCE_M)
    if kind == "str":
        return t.string(k)
    if kind == "bool":
        v = t.raw(k)
        if not isinstance(v, bool):
            raise t.error(k, f"expected true or false, got {_short(v)}")
        return v
    if kind.startswith("tuple[str"):
        v = t.raw(k)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v) or len(v) > 100:
            raise t.error(k, f"expected an array of strings, got {_short(v)}")
        return tuple(v)
    return t.raw(k)  # a type this reader does not know: the planner's own checks apply
