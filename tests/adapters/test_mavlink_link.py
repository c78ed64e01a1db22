"""PymavlinkVehicle against the bundled fake autopilots (sitl/), on free loopback ports."""

from __future__ import annotations

import asyncio
import math
import socket
import time

import pytest

from sarplanner.adapters.mavlink.link import FrameParser, PymavlinkVehicle, mode_name, parse_connection
from sarplanner.adapters.mavlink.link_io import shared_link_io
from sarplanner.errors import CommandError, ConnectionLostError, VehicleError
from sitl import Fleet, FleetConfig, PortLayout
from sitl.payload import PayloadConfig
from tests.turns import fly_turn

SPEEDUP = 10.0


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def layout(autopilot: str, port: int | None = None) -> PortLayout:
    if autopilot == "px4":
        return PortLayout.free(api_base=port or free_port())
    return PortLayout(tcp_base=port or free_port(socket.SOCK_STREAM))


@pytest.fixture
def cleanup():
    things = []
    yield things.append
    for t in reversed(things):
        (t.close_sync if isinstance(t, PymavlinkVehicle) else t.stop)()


def start_fleet(cleanup, autopilot, airframe, port=None, **kw):
    fleet = Fleet(FleetConfig(autopilot=autopilot, airframe=airframe, speedup=SPEEDUP,
                              ports=layout(autopilot, port), **kw)).start()
    cleanup(fleet)
    return fleet


def make_vehicle(cleanup, url, **kw) -> PymavlinkVehicle:
    v = PymavlinkVehicle(url, name="uav1", **kw)
    cleanup(v)
    return v


# -- pure helpers ----------------------------------------------------------------------------------
def test_connection_strings_as_users_write_them():
    assert parse_connection("udpin:0.0.0.0:14540").kind == "udpin"
    assert parse_connection("udp://:14540".replace("//:", "//0.0.0.0:")).port == 14540
    s = parse_connection("udpout:127.0.0.1:14550")
    assert (s.kind, s.host, s.port) == ("udpout", "127.0.0.1", 14550)
    assert parse_connection("tcp:127.0.0.1:5760").kind == "tcp"
    assert parse_connection("tcpin:0.0.0.0:5760").kind == "tcpin"
    s = parse_connection("/dev/ttyUSB0:57600")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyUSB0", 57600)
    assert parse_connection("serial:/dev/ttyACM0:115200").baud == 115200
    assert parse_connection("/dev/ttyUSB1").baud == 57600
    for bad in ("udpin:14540", "tcp:host:notaport", "bogus", "http://x:1"):
        with pytest.raises(ValueError):
            parse_connection(bad)


def test_mode_names_per_family():
    assert mode_name("px4", "copter", 393216) == "OFFBOARD"
    assert mode_name("px4", "plane", 84148224) == "RTL"
    assert mode_name("px4", "copter", 50593792) == "HOLD"
    assert mode_name("ardupilot", "copter", 4) == "GUIDED"
    assert mode_name("ardupilot", "plane", 15) == "GUIDED"
    assert mode_name("ardupilot", "plane", 11) == "RTL"


def test_frame_parser_drops_garbage_and_keeps_good_frames():
    from pymavlink.dialects.v20 import ardupilotmega as L

    enc = L.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = L.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(enc)
    p = FrameParser()
    assert p.feed(bytes(range(256)) + b"\xfd\xff" + b"\x01" * 9, datagram=True) == []
    assert p.feed(frame[:-2] + bytes([frame[-2] ^ 0xFF, frame[-1]]), datagram=True) == []
    assert p.bad_frames >= 2
    msgs = p.feed(frame, datagram=True)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]


# -- the flight, per family ------------------------------------------------------------------------
FAMILIES = [("px4", "copter"), ("px4", "plane"), ("ardupilot", "copter"), ("ardupilot", "plane")]


@pytest.mark.parametrize("autopilot,airframe", FAMILIES)
@pytest.mark.parametrize("u", [0.1, -0.1])
def test_guided_turn_follows_heading_rate(cleanup, autopilot, airframe, u):
    plane = airframe == "plane"
    fleet = start_fleet(cleanup, autopilot, airframe, airspeed_m_s=30.0 if plane else None)
    v = make_vehicle(cleanup, fleet.endpoints()[0].pymavlink_url)
    alt, speed = (80.0, 30.0) if plane else (15.0, 6.0)

    async def flight():
        ident = await v.connect(10.0)
        assert (ident.sysid, ident.autopilot, ident.airframe) == (1, autopilot, airframe)
        await v.wait_ready(60.0)   # vehicle s: ArduCopter uses GPS after ~41 s, as the real one
        assert v.telemetry().healthy and not v.telemetry().armed
        await v.take_off(alt)
        t = v.telemetry()
        assert t.armed and t.in_air and t.rel_alt_m >= alt - max(1.0, 0.1 * alt)
        await v.start_guided(speed, alt)
        settle_until = v.telemetry().time_s + 8.0
        while v.telemetry().time_s < settle_until:   # level out at the search altitude
            await asyncio.sleep(0.01)
        t = v.telemetry()
        assert t.mode == ("OFFBOARD" if autopilot == "px4" else "GUIDED")
        turned, elapsed, alts = await fly_turn(v, u, 12.0)
        expected = -math.degrees(u) * elapsed          # CCW positive u: compass course decreases
        assert math.copysign(1.0, turned) == -math.copysign(1.0, u)
        assert turned == pytest.approx(expected, rel=0.2)
        assert max(abs(a - alt) for a in alts) < 3.0
        await v.return_to_launch()
        await asyncio.sleep(0.3)
        deadline = time.monotonic() + 5.0
        while v.telemetry().mode != "RTL" and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        assert v.telemetry().mode == "RTL"
        texts = [text for _, text in v.drain_status_text()]
        assert any("RTL" in x for x in texts)
        return turned / elapsed

    rate = asyncio.run(flight())
    print(f"{autopilot} {airframe}: commanded {u:+.3f} rad/s, achieved {-math.radians(rate):+.4f} rad/s")
    assert fleet.errors == 0


def test_joins_a_vehicle_that_is_already_flying(cleanup):
    fleet = start_fleet(cleanup, "ardupilot", "copter")
    url = fleet.endpoints()[0].pymavlink_url
    first = make_vehicle(cleanup, url)
    asyncio.run(first.connect(10.0))
    asyncio.run(first.take_off(10.0))
    first.close_sync()
    first.close_sync()                                 # idempotent
    second = make_vehicle(cleanup, url)

    async def join():
        await second.connect(10.0)
        await second.wait_ready(10.0)
        sent_before = fleet.vehicles[0].messages_in
        await second.take_off(10.0)                    # already armed and in the air: nothing sent
        return fleet.vehicles[0].messages_in - sent_before

    extra = asyncio.run(join())
    assert extra <= 2                                  # at most our own GCS heartbeats
    assert second.telemetry().armed and second.telemetry().in_air


# -- failures --------------------------------------------------------------------------------------
def test_a_vehicle_that_never_answers_times_out(cleanup):
    v = make_vehicle(cleanup, f"udpin:127.0.0.1:{free_port()}")
    t0 = time.monotonic()
    with pytest.raises(ConnectionLostError) as e:
        asyncio.run(v.connect(1.0))
    assert time.monotonic() - t0 < 3.0 and "uav1" in str(e.value)
    assert v.telemetry() is None
    with pytest.raises(VehicleError):
        asyncio.run(v.take_off(10.0))


def test_denied_and_unsupported_commands_raise_with_command_and_result(cleanup):
    fleet = start_fleet(cleanup, "px4", "copter")
    v = make_vehicle(cleanup, fleet.endpoints()[0].pymavlink_url, command_timeout_s=0.5)

    async def run():
        await v.connect(10.0)
        with pytest.raises(CommandError) as denied:       # OFFBOARD with no setpoint stream
            await v.command(176, 1, 6, 0, name="DO_SET_MODE OFFBOARD")
        t0 = time.monotonic()
        with pytest.raises(CommandError) as unsupported:
            await v.command(31000)
        return denied.value, unsupported.value, time.monotonic() - t0

    denied, unsupported, took = asyncio.run(run())
    assert denied.command == "DO_SET_MODE OFFBOARD" and denied.result == "DENIED"
    assert denied.params == (1.0, 6.0, 0.0) and denied.vehicle == "uav1"
    assert unsupported.result == "UNSUPPORTED" and unsupported.command == "WAYPOINT_USER_1"
    assert took < 0.5                                     # UNSUPPORTED is final at once: no retries


def test_timeout_when_nobody_acks(cleanup):
    port = free_port()
    v = make_vehicle(cleanup, f"udpout:127.0.0.1:{port}", command_timeout_s=0.2, command_tries=2)
    v._open()
    with pytest.raises(CommandError) as e:
        asyncio.run(v.command(400, 1))
    assert e.value.result == "TIMEOUT" and e.value.command == "COMPONENT_ARM_DISARM"


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_silence_is_visible_and_a_restarted_vehicle_is_seen_again(cleanup, autopilot):
    fleet = start_fleet(cleanup, autopilot, "copter")
    url = fleet.endpoints()[0].pymavlink_url
    port = parse_connection(url).port
    v = make_vehicle(cleanup, url)
    asyncio.run(v.connect(10.0))
    asyncio.run(v.take_off(10.0))
    fleet.stop()
    time.sleep(0.3)
    stale = v.telemetry().received_wall_s
    time.sleep(1.5)
    assert v.telemetry().received_wall_s == stale
    assert time.monotonic() - v.telemetry().received_wall_s > 1.5
    start_fleet(cleanup, autopilot, "copter", port=port)
    deadline = time.monotonic() + 10.0
    while v.telemetry().received_wall_s == stale and time.monotonic() < deadline:
        time.sleep(0.05)
    t = v.telemetry()
    assert t.received_wall_s > stale and time.monotonic() - t.received_wall_s < 1.0
    # armed comes with the next heartbeat; the new position once the link asked again for telemetry
    # (a restarted ArduPilot streams nothing until asked)
    deadline = time.monotonic() + 10.0
    while (v.telemetry().armed or v.telemetry().rel_alt_m >= 1.0) and time.monotonic() < deadline:
        time.sleep(0.05)
    t = v.telemetry()
    assert not t.armed and t.rel_alt_m < 1.0                 # the new vehicle, on the ground


def test_garbage_on_the_socket_does_not_kill_the_reader(cleanup):
    port = free_port()
    fleet = start_fleet(cleanup, "px4", "copter", port=port)
    v = make_vehicle(cleanup, fleet.endpoints()[0].pymavlink_url)
    asyncio.run(v.connect(10.0))
    from pymavlink.dialects.v20 import ardupilotmega as L

    frame = L.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(L.MAVLink(None, srcSystem=1, srcComponent=1))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for junk in (b"\x00" * 40, bytes(range(256)), frame[: len(frame) // 2], b"\xfd\xff" + b"\x01" * 9,
                     frame[:-2] + b"\x00\x00", b"\xfe" * 300, frame[:10] + b"\xfe" + frame[10:]):
            s.sendto(junk, ("127.0.0.1", port))
    time.sleep(0.5)
    before = v.telemetry().received_wall_s
    time.sleep(0.5)
    assert v.bad_frames_dropped > 0
    assert v.telemetry().received_wall_s > before
    assert asyncio.run(v.wait_ready(5.0)) is None
    assert v.identity.sysid == 1                             # the fake heartbeat in the junk was partial
    assert shared_link_io().serves(v) and all(t.is_alive() for t in shared_link_io().threads)


def test_payload_observations_are_decoded(cleanup):
    fleet = start_fleet(cleanup, "ardupilot", "plane",
                        payload=PayloadConfig(truth_east_m=0.0, truth_north_m=200.0))
    v = make_vehicle(cleanup, fleet.endpoints()[0].pymavlink_url)

    async def run():
        await v.connect(10.0)
        await v.take_off(60.0)
        assert v.drain_payload()                      # observed on the way up
        deadline = time.monotonic() + 5.0
        reports = []
        while len(reports) < 3 and time.monotonic() < deadline:
            reports += v.drain_payload()
            await asyncio.sleep(0.05)
        return reports

    reports = asyncio.run(run())
    assert len(reports) >= 3 and reports[0].seq > 0
    assert [r.seq for r in reports] == sorted(r.seq for r in reports)
    assert all(r.rel_alt_m > 10.0 and r.time_s > 0 and abs(r.lat_deg - 47.397742) < 0.1 for r in reports)


def test_close_stops_serving_the_link_and_frees_the_port(cleanup):
    """A datagram link is read and streamed by the process's shared threads (link_io.py), not by
    threads of its own; close() takes it off them, and its port is free again."""
    port = free_port()
    v = PymavlinkVehicle(f"udpin:127.0.0.1:{port}")
    with pytest.raises(ConnectionLostError):
        asyncio.run(v.connect(0.2))
    io = shared_link_io()
    assert v._threads == [] and io.serves(v)
    assert all(t.is_alive() for t in io.threads) and {t.name for t in io.threads} == {"mavlink-reader",
                                                                                        "mavlink-streamer"}
    ticks = io.ticks
    asyncio.run(v.close())
    asyncio.run(v.close())
    assert not io.serves(v) and ticks > 0                  # it was streamed (our heartbeat) until then
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))                         # the port is free again
    assert all(t.is_alive() for t in io.threads)            # still serving the process's other links


def test_the_streams_nobody_reads_stop_on_our_link_and_the_position_goes_on(cleanup):
    """PX4 streams ATTITUDE, LOCAL_POSITION_NED and VFR_HUD unasked; the link asks them off once heard
    (UNREAD_PX4_STREAMS) and the fake, like the real PX4 (tests/realsitl/test_fake_vs_real_px4_plane.py),
    stops them while GLOBAL_POSITION_INT goes on at 10 Hz."""
    from pymavlink.dialects.v20 import ardupilotmega as L

    fleet = start_fleet(cleanup, "px4", "plane")
    v = make_vehicle(cleanup, fleet.endpoints()[0].pymavlink_url)
    asyncio.run(v.connect(10.0))
    unread = (L.MAVLINK_MSG_ID_ATTITUDE, L.MAVLINK_MSG_ID_LOCAL_POSITION_NED, L.MAVLINK_MSG_ID_VFR_HUD)
    deadline = time.monotonic() + 30.0
    while v.telemetry_requests_sent < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert all(i in v.proto.seen_ids for i in unread)       # they did stream before
    t0 = v.telemetry().time_s
    while v.telemetry().time_s < t0 + 1.0 and time.monotonic() < deadline:   # the last ask's answer in flight
        time.sleep(0.05)
    before = dict(v.proto.frames_by_id)
    t1 = v.telemetry().time_s
    while v.telemetry().time_s < t1 + 3.0 and time.monotonic() < deadline + 30.0:
        time.sleep(0.05)
    grew = {i: v.proto.frames_by_id[i] - before.get(i, 0) for i in (*unread, L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)}
    assert all(grew[i] == 0 for i in unread), grew
    assert grew[L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] >= 20, grew   # 10 Hz for 3 vehicle s
