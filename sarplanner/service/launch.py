"""``sarplanner run`` put together: the bundled fake fleet (unless endpoints are given), one link
per vehicle on the chosen backend, an observation source, and the search service."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import errno
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sarplanner.errors import VehicleError
from sarplanner.events import EventSink
from sarplanner.mission import Mission
from sarplanner.network import LinkFaults
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.observations import ObservationSource, PayloadObservations, VirtualSensor
from sarplanner.service.runtime import ServiceResult, run_search
from sarplanner.vehicle_port import Vehicle

log = logging.getLogger("sarplanner.service")

BACKENDS = ("pymavlink", "mavsdk")
OBSERVATIONS = ("auto", "payload", "virtual")


@dataclass(frozen=True, slots=True, kw_only=True)
class RunRequest:
    mission: Mission
    planner: str | None = None
    seed: int = 0
    mode: str = "truth"                 # "truth" or "expected" (every report a miss)
    connect: tuple[str, ...] = ()       # endpoints; empty: the mission's, else the bundled fleet
    backend: str = "pymavlink"
    speedup: float = 1.0                # of the bundled fleet
    observations: str = "auto"          # auto: the payload of the bundled fleet, virtual for others
    faults: LinkFaults | None = None
    options: ServiceOptions = ServiceOptions()
    api_base: int | None = None         # where the bundled PX4 vehicles send (None: free ports)
    tcp_base: int | None = None         # where the bundled ArduPilot vehicles listen (None/0: free)
    signing_key: bytes | None = None    # MAVLink 2 signing on the vehicle links (and the bundled fleet)
    pace: bool = True                   # hold the bundled fleet's clock when the planner falls behind


def endpoints_for(request: RunRequest) -> tuple[str, ...]:
    m = request.mission
    if request.connect:
        if len(request.connect) != len(m.vehicles):
            raise VehicleError(f"--connect given {len(request.connect)} times for {len(m.vehicles)} vehicles "
                               "(one endpoint per vehicle, in mission order)")
        return request.connect
    given = [v.connect for v in m.vehicles]
    if all(given):
        return tuple(given)  # type: ignore[arg-type]
    if any(given):
        missing = [v.name for v in m.vehicles if not v.connect]
        raise VehicleError(f"vehicles {', '.join(missing)} have no 'connect' in the mission; give every vehicle "
                           "one, or none to fly the bundled fake autopilots")
    return ()


def _bundled_ports(request: RunRequest, vehicles: int):
    """Free ports unless a base was asked for; local ports always free (clients learn the address)."""
    from sitl.fleet import PortLayout

    free = PortLayout.any_free(vehicles)
    if request.api_base is None and not request.tcp_base:
        return free
    return PortLayout(api_ports=free.api_ports if request.api_base is None else (),
                      api_base=request.api_base or 14540, tcp_base=request.tcp_base or 0,
                      api_local_base=0, gcs_port=None, gcs_local_base=0)


def make_link(backend: str, url: str, name: str, sysid: int | None, signing_key: bytes | None = None) -> Vehicle:
    if backend == "pymavlink":
        from sarplanner.adapters.mavlink.link import PymavlinkVehicle

        return PymavlinkVehicle(url, name=name, sysid=sysid, signing_key=signing_key)
    if signing_key is not None:
        raise VehicleError(f"--signing-key: the {backend} backend does not sign; use pymavlink", vehicle=name)
    if backend == "mavsdk":
        from sarplanner.adapters.mavsdk import MavsdkVehicle

        return MavsdkVehicle(name, url, sysid=sysid)
    raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")


def fly(request: RunRequest, *, on_event: EventSink | None = None,
        on_status: Callable[[str], None] | None = None) -> ServiceResult:
    """Run the search to its end (or Ctrl-C) and return what happened; nothing is left running."""
    m = request.mission
    if request.backend not in BACKENDS:
        raise ValueError(f"unknown backend {request.backend!r}; choose one of {', '.join(BACKENDS)}")
    urls = endpoints_for(request)
    with contextlib.ExitStack() as stack:
        sysids: Sequence[int | None] = [None] * len(m.vehicles)
        options = request.options
        payload = request.observations == "payload" or (request.observations == "auto" and not urls)
        if urls:
            links = [make_link(request.backend, url, v.name, sid, request.signing_key)
                     for url, v, sid in zip(urls, m.vehicles, sysids, strict=True)]
        else:
            fleet, links = _start_bundled(request, payload, stack)
            if request.pace:
                options = dataclasses.replace(options, pacer=fleet)
            if on_status:
                urls = tuple(e.pymavlink_url for e in fleet.endpoints())
                on_status(f"bundled fake autopilots up at speedup {request.speedup:g}: {', '.join(urls)}")
        source: ObservationSource
        if request.mode == "expected":
            source = VirtualSensor(m, expected=True)
        elif payload:
            source = PayloadObservations(m)
        else:
            source = VirtualSensor(m, seed=request.seed)
        return asyncio.run(_fly(m, links, request, options, source, on_event, on_status))


BUNDLED_PORT_TRIES = 5


def _start_bundled(request: RunRequest, payload: bool, stack: contextlib.ExitStack):
    """Start the bundled fleet and one link per vehicle. Free ports are chosen before the links bind
    them, so on a busy machine another process can take one in between (seen 3 times in 5 runs of
    100 vehicles): then the fleet starts again on newly chosen ports."""
    from sarplanner.adapters.mavlink.link import PymavlinkVehicle
    from sarplanner.service.bundled import bundled_fleet

    m = request.mission
    for attempt in range(BUNDLED_PORT_TRIES):
        bundled = bundled_fleet(m, speedup=request.speedup, payload=payload and request.mode == "truth",
                                seed=request.seed, ports=_bundled_ports(request, len(m.vehicles)),
                                signing_key=request.signing_key)
        try:
            bundled.fleet.start()
        except OSError as exc:  # a port of the fleet's own taken (its TCP servers bind in the fleet's process)
            taken = exc.errno == errno.EADDRINUSE
            if taken and not request.tcp_base and attempt < BUNDLED_PORT_TRIES - 1:
                continue  # free ports were chosen, and another process took one first: choose again
            raise VehicleError(f"the bundled fleet cannot start: {exc}" + (
                " (--sitl-tcp-base: choose a free base, or leave it out for free ports)" if taken else "")) from exc
        except RuntimeError as exc:  # its process ended or hung at start
            raise VehicleError(f"the bundled fleet did not start: {exc}") from exc
        links: list[Vehicle] = []
        try:
            for e, v in zip(bundled.fleet.endpoints(), m.vehicles, strict=True):
                links.append(make_link(request.backend, e.pymavlink_url, v.name, e.sysid, request.signing_key))
                if isinstance(links[-1], PymavlinkVehicle):   # bind now (MAVSDK's server binds on its own)
                    links[-1].open()
        except VehicleError as exc:
            for link in links:
                with contextlib.suppress(Exception):
                    asyncio.run(link.close())
            bundled.fleet.stop()
            taken = isinstance(exc.__cause__, OSError) and exc.__cause__.errno == errno.EADDRINUSE
            if not taken or request.api_base is not None or attempt == BUNDLED_PORT_TRIES - 1:
                raise
            log.info("a port chosen free was taken before it was bound (%s); choosing again", exc)
            continue
        stack.callback(bundled.fleet.stop)
        return bundled.fleet, links
    raise AssertionError("unreachable")


async def _fly(mission, links, request: RunRequest, options, source, on_event, on_status) -> ServiceResult:
    try:
        return await run_search(mission, links, planner=request.planner, observations=source,
                                options=options, on_event=on_event, on_status=on_status,
                                faults=request.faults, seed=request.seed)
    finally:
        for link in links:
            with contextlib.suppress(Exception):
                await link.close()
