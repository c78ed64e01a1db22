"""MAVSDK-Python 4.x (native binding, asyncio) flies the fake PX4 vehicles over loopback UDP."""

from __future__ import annotations

import asyncio
import math
import threading
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from sitl import Fleet, FleetConfig, PortLayout
from tests.sitl.conftest import Gcs, free_port


async def _wait_for(predicate, timeout_s: float, poll_s: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = await predicate()
        if value:
            return value
        await asyncio.sleep(poll_s)
    return None


def test_mavsdk_discovers_arms_takes_off_flies_offboard_and_returns():
    port = free_port()
    fleet = Fleet(FleetConfig(vehicles=1, ports=PortLayout.free(api_base=port))).start()

    async def scenario():
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mv:
            await mv.add_any_connection(f"udpin://127.0.0.1:{port}")
            drone = await mv.first_autopilot(timeout_s=15.0)
            assert drone is not None
            tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
            health = await _wait_for(lambda: _all_ok(tel), 15.0)
            assert health, "health_all_ok never became true"
            async def position_known():
                p = await tel.position()
                return p if math.isfinite(p.latitude_deg) else None

            pos = await _wait_for(position_known, 15.0)  # health can be ok before the first position lands
            assert pos is not None, "no position within 15 s"
            home = await tel.home()
            assert math.isclose(pos.latitude_deg, 47.397742, abs_tol=1e-6)
            assert math.isclose(home.absolute_altitude_m, 488.0, abs_tol=0.01)
            assert await tel.armed() is False and await tel.flight_mode() == FlightMode.HOLD
            await tel.set_rate_position(5.0)                      # needs a 511 ACK
            await act.arm()
            assert await _wait_for(tel.armed, 5.0)
            await act.takeoff()
            assert await _wait_for(tel.in_air, 20.0)
            assert await _wait_for(lambda: _mode_is(tel, FlightMode.HOLD), 20.0)  # takeoff done
            start = await tel.position_velocity_ned()
            await off.set_velocity_ned(VelocityNedYaw(2.0, -1.0, 0.0, 0.0))  # north 2 m/s, west 1 m/s
            await off.start()
            assert await _wait_for(lambda: _mode_is(tel, FlightMode.OFFBOARD), 5.0)
            await asyncio.sleep(4.0)
            assert await off.is_active()
            end = await tel.position_velocity_ned()
            dn = end.position.north_m - start.position.north_m
            de = end.position.east_m - start.position.east_m
            assert dn > 4.0 and de < -2.0 and abs(dn / de + 2.0) < 0.5, (dn, de)
            await off.stop()
            await act.return_to_launch()
            assert await _wait_for(lambda: _mode_is(tel, FlightMode.RETURN_TO_LAUNCH), 5.0)
            back = await _wait_for(lambda: _near_home(tel), 60.0)
            assert back, "did not come back home"

    try:
        asyncio.run(asyncio.wait_for(scenario(), 180.0))
        assert fleet.errors == 0
    finally:
        fleet.stop()


async def _all_ok(tel):
    return await tel.health_all_ok()


async def _mode_is(tel, mode):
    return await tel.flight_mode() == mode


async def _near_home(tel):
    p = await tel.position_velocity_ned()
    return math.hypot(p.position.north_m, p.position.east_m) < 2.0


def test_three_vehicles_at_speedup_10_move_as_commanded_in_vehicle_time():
    api, gcs_port = free_port(), free_port()
    ports = PortLayout.free(api_base=api, gcs_port=gcs_port)
    fleet = Fleet(FleetConfig(vehicles=3, speedup=10.0, ports=ports)).start()
    commanded = {1: (3.0, 0.0), 2: (0.0, 3.0), 3: (-2.0, -2.0)}   # (north, east) m/s per sysid
    samples: dict[int, list] = {1: [], 2: [], 3: []}
    stop = threading.Event()
    gcs = Gcs(f"udpin:127.0.0.1:{gcs_port}")

    def listen():   # the shared GCS link: (vehicle time, north, east) per sysid
        while not stop.is_set():
            m = gcs.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() in samples:
                samples[m.get_srcSystem()].append((m.time_boot_ms / 1000.0, m.x, m.y))

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()

    async def scenario():
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mv:
            for i in range(3):
                await mv.add_any_connection(f"udpin://127.0.0.1:{api + i}")
            systems = await _wait_for(lambda: _systems(mv, 3), 20.0)
            assert systems, "not all three vehicles were discovered"
            by_id = {await s.get_system_id(): s for s in systems}
            assert set(by_id) == {1, 2, 3}
            plugins = {k: (TelemetryAsync(s), ActionAsync(s), OffboardAsync(s)) for k, s in by_id.items()}
            for _tel, act, _off in plugins.values():
                await act.arm()
                await act.takeoff()
            for tel, _act, _off in plugins.values():
                assert await _wait_for(lambda t=tel: _mode_is(t, FlightMode.HOLD), 30.0)
                await _wait_for(tel.in_air, 10.0)
            for k, (_tel, _act, off) in plugins.items():
                vn, ve = commanded[k]
                await off.set_velocity_ned(VelocityNedYaw(vn, ve, 0.0, 0.0))
                await off.start()
                mark[k] = fleet.sim_s + 3.0   # vehicle time once the velocity is reached (4 m/s^2)
            await asyncio.sleep(3.0)   # ~30 s of vehicle time
            for tel, _act, off in plugins.values():
                assert await off.is_active()
                assert await tel.flight_mode() == FlightMode.OFFBOARD
            mark["end"] = fleet.sim_s

    mark: dict = {}
    try:
        asyncio.run(asyncio.wait_for(scenario(), 180.0))
    finally:
        stop.set()
        listener.join(timeout=2.0)
        gcs.close()
        fleet.stop()
    for k, (vn, ve) in commanded.items():
        s = [x for x in samples[k] if mark[k] <= x[0] <= mark["end"]]
        assert len(s) > 10, f"sysid {k}: too few samples on the GCS link"
        (t0, n0, e0), (t1, n1, e1) = s[0], s[-1]
        assert t1 - t0 > 10.0
        assert math.isclose((n1 - n0) / (t1 - t0), vn, abs_tol=0.3), (k, (n1 - n0) / (t1 - t0))
        assert math.isclose((e1 - e0) / (t1 - t0), ve, abs_tol=0.3), (k, (e1 - e0) / (t1 - t0))


async def _systems(mv, n):
    systems = await mv.get_systems()
    ready = [s for s in systems if await s.has_autopilot() and await s.is_connected()]
    return ready if len(ready) >= n else None
