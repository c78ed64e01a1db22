"""PX4 fixed wing: the fake (sitl/) and the real SIH plane (../shared/sitl) fly the same heading-rate
sequence through the planner's own link (offboard position carrots on the commanded arc) and must
turn alike. Where they differ the real one is right and the fake gets fixed.

Found this way: within 3 loiter radii of an offboard position setpoint the fake circled it
clockwise (as ArduPlane does round a guided point), so every tight turn to the left came out as a
right turn; the real PX4 flies at the point whatever its distance.
"""

from __future__ import annotations

import asyncio
import contextlib

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sarplanner.adapters.mavlink.link import PymavlinkVehicle
from sitl import Fleet, FleetConfig, PortLayout
from sitl.vehicle import VehicleConfig
from tests.real_autopilots import launch
from tests.turns import achieved_rate_rad_s, fly_turn

pytestmark = [pytest.mark.realsitl, pytest.mark.timeout(900)]

ALT_M = 60.0
# left and right at most of the turn rate the real defaults allow (g tan(FW_R_LIM 50 deg) / 15 m/s
# = 0.78 rad/s), and a gentle one after a hard reversal
LEGS = (0.6, -0.6, 0.1)
LEG_S = 10.0


@contextlib.contextmanager
def fake_px4_plane():
    # at 1x like the real PX4 SIH: PX4's offboard loss timeout is 1 vehicle s, which at 10x is 0.1 s
    # of wall time, less than a busy machine's scheduler can stall the fake's and the link's threads
    fleet = Fleet(FleetConfig(vehicles=1, speedup=1.0, ports=PortLayout.any_free(1), per_vehicle=(
        VehicleConfig(sysid=1, autopilot="px4", airframe="plane", ready_scale=0.0),))).start()
    try:
        yield fleet.endpoints()[0].pymavlink_url
    finally:
        fleet.stop()


@contextlib.contextmanager
def real_px4_plane():
    with launch("px4_plane") as ap:
        yield ap.url


def fly_legs(url: str) -> tuple[list[float], dict[str, int]]:
    """The achieved turn rates, and the frames of each stream the link asked off (UNREAD_PX4_STREAMS)
    heard during the legs, with GLOBAL_POSITION_INT's for scale."""
    v = PymavlinkVehicle(url, name="uav1")

    async def flight() -> tuple[list[float], dict[str, int]]:
        await v.connect(60.0)
        await v.wait_ready(120.0)
        speed = (await v.read_params(["FW_AIRSPD_TRIM"]))["FW_AIRSPD_TRIM"]
        await v.take_off(ALT_M)
        await v.start_guided(speed, ALT_M)
        settle_until = v.telemetry().time_s + 8.0
        while v.telemetry().time_s < settle_until:
            await asyncio.sleep(0.01)
        before = dict(v.proto.frames_by_id)
        rates = []
        for u in LEGS:
            turned, elapsed, _ = await fly_turn(v, u, LEG_S)
            rates.append(achieved_rate_rad_s(turned, elapsed))
            assert v.telemetry().mode == "OFFBOARD", (u, v.telemetry().mode, v.drain_status_text())
        heard = {mavlink.mavlink_map[i].msgname: v.proto.frames_by_id[i] - before.get(i, 0)
                 for i in (*v.proto.asked_off, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)}
        await v.return_to_launch()
        return rates, heard

    try:
        return asyncio.run(flight())
    finally:
        v.close_sync()


def test_fake_and_real_px4_planes_turn_alike_on_offboard_carrots():
    with fake_px4_plane() as url:
        fake, fake_heard = fly_legs(url)
    with real_px4_plane() as url:
        real, real_heard = fly_legs(url)
    # the streams the planner does not read, asked off at connection (interval -1), stay off on the
    # real PX4 as on the fake: a few frames at most (a stream that starts with offboard control, asked
    # off when first heard), against 10 Hz of positions over the 30 s of legs
    for name, heard in (("fake", fake_heard), ("real", real_heard)):
        unread = {k: n for k, n in heard.items() if k != "GLOBAL_POSITION_INT"}
        assert {"ATTITUDE", "LOCAL_POSITION_NED"} <= set(unread), (name, heard)
        assert heard["GLOBAL_POSITION_INT"] >= 200 and all(n <= 5 for n in unread.values()), (name, heard)
    for u, f, r in zip(LEGS, fake, real, strict=True):
        # the real SIH plane flew 0.88-0.89 of every rate on an idle machine, 0.76 with the machine
        # loaded 20 on 2 cores (its physics runs on wall time, our setpoints come late); the fake
        # 0.91-0.93. Before the fake was fixed it flew -0.13 and -0.46 of +-0.6: the wrong way.
        assert 0.6 <= r / u <= 1.05, ("real", u, r)
        assert 0.6 <= f / u <= 1.05, ("fake", u, f)
        assert abs(f / u - r / u) <= 0.2, (u, f, r)
