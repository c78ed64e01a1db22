"""N fake vehicles side by side on the usual port layout, driven by one thread.

PX4 layout (like ``sitl_multiple_run.sh``): vehicle i (sysid 1+i) binds UDP 14580+i and sends to
the API port 14540+i (instances above 9 share 14549), and binds 18570+i and sends to the GCS
port 14550 (shared by all vehicles, told apart by sysid). ArduPilot layout (like
``sim_vehicle.py -I i``): vehicle i listens on TCP 5760+10i. ``PortLayout`` moves every base,
and a local base or TCP base of 0 means "any free port" (tests); ``Fleet.endpoints`` says where
each vehicle ended up.

The thread runs a fixed-rate loop on the vehicle clock, which runs ``speedup`` times faster than
the wall clock; every vehicle steps its physics up to ``sim_s`` at ``physics_hz``, then the loop
waits in ``select`` for input until the next step is due. A failure while handling one message
is logged and the loop goes on.

``hold_at(t)`` stops the vehicle clock at vehicle time t until it is moved on, as PX4's lockstep
simulation waits for a slow simulator: a planner that cannot keep up at the asked speedup slows
the bundled fleet instead of finding its vehicles further on than it planned. While a hold is set,
the clock also runs at most ``SETPOINT_LEAD_S`` past the newest setpoint of any vehicle flying
guided: a ground station starved of CPU streams its setpoints late, and a plane chasing a stale
position target overshoots it (figure 9 at 10x on a busy machine: P_160 0.36-0.42 against
0.64-0.77 offline). While held the vehicles still send heartbeats (on the wall clock), so a
ground station does not think them gone.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from dataclasses import dataclass, field, replace

from sitl.links import Link, TcpServerLink, UdpLink
from sitl.payload import PayloadConfig
from sitl.vehicle import SimVehicle, VehicleConfig

log = logging.getLogger("sitl")

# vehicle seconds past the newest guided setpoint a held fleet may run: three of the PX4 fixed wing's
# 5 Hz stream, well inside PX4's 1 s offboard loss timeout
SETPOINT_LEAD_S = 0.6


@dataclass(frozen=True, slots=True, kw_only=True)
class PortLayout:
    host: str = "127.0.0.1"
    api_base: int = 14540               # PX4: vehicle i sends to api_base + min(i, 9)
    api_local_base: int = 14580         # PX4: vehicle i binds api_local_base + i (0: any free port)
    gcs_port: int | None = 14550        # PX4: every vehicle also sends here (None: no GCS link)
    gcs_local_base: int = 18570         # (0: any free port)
    tcp_base: int = 5760                # ArduPilot: vehicle i listens on tcp_base + tcp_stride * i (0: any)
    tcp_stride: int = 10
    api_ports: tuple[int, ...] = ()     # PX4: vehicle i sends to api_ports[i] instead (any ports)

    @classmethod
    def free(cls, api_base: int, gcs_port: int | None = None) -> PortLayout:
        """A layout for tests: given remote ports, every local port picked by the OS."""
        return cls(api_base=api_base, api_local_base=0, gcs_port=gcs_port, gcs_local_base=0, tcp_base=0)

    @classmethod
    def any_free(cls, vehicles: int) -> PortLayout:
        """Nothing fixed: works beside QGroundControl, MAVProxy, a PX4 SITL or another run. PX4
        vehicles send to ports free right now (the planner then binds them), no GCS link; every
        local port and ArduPilot's TCP port picked by the OS."""
        return cls(api_ports=free_udp_ports(vehicles), api_local_base=0, gcs_port=None, gcs_local_base=0,
                   tcp_base=0)

    def api_port(self, i: int) -> int:
        if self.api_ports:
            return self.api_ports[i]
        return self.api_base + min(i, 9) if self.api_base == 14540 else self.api_base + i


def free_udp_ports(n: int) -> tuple[int, ...]:
    """n distinct loopback UDP ports that are free now (held together while choosing)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", 0))
        return tuple(s.getsockname()[1] for s in socks)
    finally:
        for s in socks:
            s.close()


@dataclass(frozen=True, slots=True, kw_only=True)
class Endpoint:
    """Where a client reaches vehicle ``sysid`` (MAVSDK and pymavlink spellings)."""

    sysid: int
    mavsdk_url: str
    pymavlink_url: str


@dataclass(frozen=True, slots=True, kw_only=True)
class FleetConfig:
    vehicles: int = 1
    autopilot: str = "px4"
    airframe: str = "copter"
    speedup: float = 1.0
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    spacing_m: float = 5.0              # vehicle i starts (and has its home) i * spacing_m east
    first_sysid: int = 1
    physics_hz: float = 50.0
    wind_e_m_s: float = 0.0
    wind_n_m_s: float = 0.0
    airspeed_m_s: float | None = None
    battery_full_s: float | None = None
    battery_full_s_per_vehicle: tuple[float | None, ...] = ()  # vehicle i's own (None: battery_full_s)
    payload: PayloadConfig | None = None
    ready_scale: float = 1.0            # x the real boot-to-ready times (0: ready to arm at once)
    ports: PortLayout = field(default_factory=PortLayout)
    per_vehicle: tuple[VehicleConfig, ...] = ()  # each vehicle's own config (then `vehicles` must match)
    home_offsets_m: tuple[tuple[float, float], ...] = ()  # (east, north) of each home from vehicle 0's

    def __post_init__(self) -> None:
        if not 1 <= self.vehicles <= 254 - self.first_sysid + 1:
            raise ValueError(f"vehicles must be in 1..{255 - self.first_sysid}, got {self.vehicles}")
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speedup must be a positive number, got {self.speedup}")
        if self.per_vehicle and len(self.per_vehicle) != self.vehicles:
            raise ValueError(f"per_vehicle has {len(self.per_vehicle)} configs for {self.vehicles} vehicles")

    def vehicle_config(self, i: int) -> VehicleConfig:
        if self.per_vehicle:
            return self.per_vehicle[i]
        from sarplanner.core.geodesy import LocalFrame

        de, dn = self.home_offsets_m[i] if i < len(self.home_offsets_m) else (i * self.spacing_m, 0.0)
        lat, lon, _ = LocalFrame(lat_deg=self.home_lat_deg, lon_deg=self.home_lon_deg,
                                 alt_m=self.home_alt_m).to_geodetic(de, dn, 0.0)
        payload = self.payload
        if payload is not None:  # every vehicle sees the same truth, from its own home
            payload = replace(payload, truth_east_m=payload.truth_east_m - de, truth_north_m=payload.truth_north_m - dn,
                              detector_seed=i)
        return VehicleConfig(sysid=self.first_sysid + i, autopilot=self.autopilot, airframe=self.airframe,
                             home_lat_deg=lat, home_lon_deg=lon, home_alt_m=self.home_alt_m,
                             physics_hz=self.physics_hz, wind_e_m_s=self.wind_e_m_s,
                             wind_n_m_s=self.wind_n_m_s, airspeed_m_s=self.airspeed_m_s,
                             battery_full_s=self._battery_of(i), payload=payload, ready_scale=self.ready_scale)

    def _battery_of(self, i: int) -> float | None:
        own = self.battery_full_s_per_vehicle
        return own[i] if i < len(own) and own[i] is not None else self.battery_full_s


class Fleet:
    """Start N vehicles with ``start()`` (or ``with Fleet(cfg):``), end them with ``stop()``."""

    def __init__(self, config: FleetConfig) -> None:
        self.config = config
        self.vehicles: list[SimVehicle] = []
        self._owner: dict = {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._sim = 0.0                 # vehicle seconds since start(), as of wall time _wall
        self._wall = 0.0
        self._hold_s = math.inf         # the vehicle clock does not run past this
        self.held_wall_s = 0.0          # wall seconds the clock stood still at a hold
        self.errors = 0

    # -- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> Fleet:
        if self._thread is not None:
            raise RuntimeError("fleet already started")
        try:
            for i in range(self.config.vehicles):
                vc = self.config.vehicle_config(i)
                self.vehicles.append(SimVehicle(config=vc, links=self._links(i)))
        except Exception:
            self._close_links()
            raise
        self._stop.clear()
        self._wall = time.monotonic()
        self._sim = 0.0
        self._thread = threading.Thread(target=self._run, name="sitl-fleet", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_links()

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def wait(self) -> None:
        """Block until ``stop()`` (from another thread or a signal handler)."""
        while self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=0.5)

    def kill(self, sysid: int) -> None:
        """Switch one vehicle off at once, as if it crashed or lost power: it sends nothing more."""
        victims = [v for v in self.vehicles if v.config.sysid == sysid]
        if not victims:
            raise ValueError(f"no vehicle with system id {sysid}")
        self.vehicles = [v for v in self.vehicles if v.config.sysid != sysid]  # the loop takes the new list
        for v in victims:
            for link in v.links:
                link.close()

    def refused_unsigned(self) -> int:
        """Frames the vehicles dropped for want of a valid signature (when signing is on)."""
        return sum(v.refused_unsigned for v in self.vehicles)

    @property
    def speedup(self) -> float:
        return self.config.speedup

    @property
    def sim_s(self) -> float:
        return self._sim

    def hold_at(self, sim_s: float | None) -> None:
        """Let the vehicle clock run to ``sim_s`` and no further (None: run freely). Called from
        another thread: one float assignment, which the loop reads once per pass."""
        if sim_s is not None and not math.isfinite(sim_s):
            raise ValueError(f"hold time must be finite or None, got {sim_s}")
        self._hold_s = math.inf if sim_s is None else float(sim_s)

    def _tick(self, now: float) -> float:
        """Move the vehicle clock on to wall time ``now``, stopping at the hold."""
        free = self._sim + (now - self._wall) * self.config.speedup
        hold = self._hold_s
        if math.isfinite(hold):
            for v in self.vehicles:
                sp = v.ap.guided_setpoint_sim_s()
                if sp is not None:
                    hold = min(hold, sp + SETPOINT_LEAD_S)
        sim = max(self._sim, min(free, hold))
        self.held_wall_s += (free - sim) / self.config.speedup
        self._sim, self._wall = sim, now
        return sim

    def endpoints(self) -> list[Endpoint]:
        out = []
        for v in self.vehicles:
            link = v.links[0]
            host = self.config.ports.host
            if isinstance(link, TcpServerLink):
                port = link.local_port
                out.append(Endpoint(sysid=v.config.sysid, mavsdk_url=f"tcpout://{host}:{port}",
                                    pymavlink_url=f"tcp:{host}:{port}"))
            else:
                port = link.remote[1]
                out.append(Endpoint(sysid=v.config.sysid, mavsdk_url=f"udpin://{host}:{port}",
                                    pymavlink_url=f"udpin:{host}:{port}"))
        return out

    # -- internals ---------------------------------------------------------------------------------
    def _links(self, i: int) -> list[Link]:
        p = self.config.ports
        links: list[Link] = []
        try:
            if self.config.vehicle_config(i).autopilot == "ardupilot":
                port = p.tcp_base + p.tcp_stride * i if p.tcp_base else 0
                links.append(TcpServerLink(host=p.host, port=port))
            else:
                api = p.api_port(i)
                local = p.api_local_base + i if p.api_local_base else 0
                links.append(UdpLink(remote=(p.host, api), local=(p.host, local)))
                if p.gcs_port is not None:
                    local = p.gcs_local_base + i if p.gcs_local_base else 0
                    links.append(UdpLink(remote=(p.host, p.gcs_port), local=(p.host, local)))
        except OSError:
            for link in links:
                link.close()
            raise
        return links

    def _close_links(self) -> None:
        for v in self.vehicles:
            for link in v.links:
                link.close()
        self.vehicles = []

    def _run(self) -> None:
        dt_wall = max(1.0 / (self.config.physics_hz * self.config.speedup), 0.001)
        while not self._stop.is_set():
            now = time.monotonic()
            sim = self._tick(now)
            owner = {}
            for v in self.vehicles:
                try:
                    v.advance(sim, now)
                except Exception:  # noqa: BLE001 - keep the other vehicles flying
                    self.errors += 1
                    log.exception("vehicle %d: step failed", v.config.sysid)
                for link in v.links:
                    for s in link.sockets():
                        owner[s] = (v, link)
            try:
                readable, _, _ = select.select(list(owner), [], [], dt_wall)
            except (OSError, ValueError):
                continue  # a socket closed under us (stop() or a client drop)
            for s in readable:
                v, link = owner[s]
                try:
                    for msg, addr in link.on_readable(s):
                        v.handle(msg, link, addr, time.monotonic())
                except Exception:  # noqa: BLE001 - one bad message must not stop the fleet
                    self.errors += 1
                    log.exception("vehicle %d: message handling failed", v.config.sysid)
