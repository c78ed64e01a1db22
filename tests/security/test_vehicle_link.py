"""The attacks of issue 10 on the planner's vehicle links, replayed: none gets in, each is counted.

Frames go into the link's frame-in point (``PymavlinkVehicle.receive_frame``, what the reader
thread does with every parsed frame, with the address it came from), so the outcome does not
depend on thread timing. The service-level attacks (a mode changed from outside, a vehicle
disarmed in flight) run the service against the in-memory vehicles of tests/service/fakes.py.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import os
import time
import types
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sarplanner.adapters.mavlink.link import MAX_PAYLOAD_QUEUE, PymavlinkVehicle  # noqa: E402
from sarplanner.errors import VehicleError  # noqa: E402
from sarplanner.events import LogMessage, StepRecorded  # noqa: E402
from sarplanner.mission import load_mission  # noqa: E402
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.observations import MAX_AHEAD_KEPT, PayloadObservations, VirtualSensor  # noqa: E402
from sarplanner.service.runtime import run_search  # noqa: E402
from sarplanner.vehicle_port import PayloadReport  # noqa: E402
from sarplanner.wire import payload_format as pf  # noqa: E402
from sarplanner.wire.mavlink_frames import FrameParser  # noqa: E402
from sarplanner.wire.signing import enable_signing  # noqa: E402
from tests.service.fakes import VirtualClock, fakes_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ("127.0.0.1", 14580)     # where the genuine autopilot sends from
ATTACKER = ("127.0.0.1", 40000)
PX4_OFFBOARD = (6 << 16)
PX4_RTL = (4 << 16) | (5 << 24)
KEY = bytes(range(32))


def encoder(sysid: int, compid: int, key: bytes | None = None) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        enable_signing(mav, key)
    return mav


def parsed(mav: mavlink.MAVLink, msg) -> object:
    [m] = FrameParser().feed(msg.pack(mav), datagram=True)
    return m


def heartbeat(mav, custom_mode: int = PX4_OFFBOARD, armed: bool = True):
    return parsed(mav, mavlink.MAVLink_heartbeat_message(2, 12, 1 | (128 if armed else 0), custom_mode, 4, 3))


def report(mav, seq: int, *, detected: bool, time_usec: int = 10_000_000, plen: int | None = None):
    obs = pf.ObservationPayload(seq=seq, time_usec=time_usec, detected=detected, lat_e7=504_200_000,
                                lon_e7=-63_700_000, alt_amsl_mm=60_000, rel_alt_mm=60_000, heading_cdeg=0)
    ptype, length, data = pf.tunnel_fields(obs)
    return parsed(mav, mavlink.MAVLink_tunnel_message(0, 0, ptype, length if plen is None else plen, data))


def bound_link(key: bytes | None = None, sysid: int | None = 1) -> PymavlinkVehicle:
    link = PymavlinkVehicle("udpin:127.0.0.1:14540", name="uav1", sysid=sysid, signing_key=key)
    link.receive_frame(heartbeat(encoder(1, 1, key)), VEHICLE)
    assert link.identity is not None and link.identity.sysid == 1
    return link


def test_a_forged_tunnel_detection_and_forged_misses_do_not_get_in():
    link = bound_link()
    forger = encoder(1, 25)  # claims to be uav1's payload, from another socket
    link.receive_frame(report(forger, 1, detected=True), ATTACKER)
    for seq in range(2, 62):
        link.receive_frame(report(forger, seq, detected=False), ATTACKER)
    link.receive_frame(report(encoder(1, 25), 7, detected=False), VEHICLE)   # the genuine payload
    assert [(r.seq, r.detected) for r in link.drain_payload()] == [(7, False)]
    assert link.rejected_frames["other_address"] == 61


def test_a_spoofed_heartbeat_as_sysid_1_does_not_change_the_mode():
    link = bound_link()
    link.receive_frame(heartbeat(encoder(1, 1), custom_mode=PX4_RTL, armed=False), ATTACKER)
    assert link.mode == "OFFBOARD" and link.proto.armed
    link.receive_frame(heartbeat(encoder(1, 99), custom_mode=PX4_RTL, armed=False), VEHICLE)  # another component
    assert link.mode == "OFFBOARD" and link.proto.armed
    assert link.rejected_frames["other_address"] == 1 and link.rejected_frames["other_component"] == 1


def test_a_heartbeat_from_sysid_42_first_does_not_bind_the_link():
    named = PymavlinkVehicle("udpin:127.0.0.1:14540", name="uav1", sysid=1)
    named.receive_frame(heartbeat(encoder(42, 1)), ATTACKER)
    named.receive_frame(heartbeat(encoder(1, 1)), VEHICLE)
    assert named.identity.sysid == 1 and named.rejected_frames["other_system"] == 1

    unnamed = PymavlinkVehicle("udpin:127.0.0.1:14540", name="uav1")
    unnamed.guard.discovery_s = 3600.0   # the listening window (wall time): both speak within it ...
    unnamed.receive_frame(heartbeat(encoder(42, 1)), ATTACKER)
    unnamed.receive_frame(heartbeat(encoder(1, 1)), VEHICLE)
    assert unnamed.identity is None
    unnamed.guard.discovery_s = 0.0      # ... and when it closes, two systems: refuse to guess
    unnamed.receive_frame(heartbeat(encoder(1, 1)), VEHICLE)
    assert unnamed.identity is None and unnamed.guard.ambiguous == (1, 42)
    with pytest.raises(VehicleError, match=r"several autopilots .*systems 1, 42"):
        asyncio.run(_connect_without_socket(unnamed, 0.05))

    alone = PymavlinkVehicle("udpin:127.0.0.1:14540", name="uav1")
    alone.guard.discovery_s = 0.0
    alone.receive_frame(heartbeat(encoder(1, 1)), VEHICLE)
    assert alone.identity.sysid == 1 and "only autopilot heard" in alone.guard.warning


async def _connect_without_socket(link: PymavlinkVehicle, timeout_s: float):
    link._open = lambda: None
    return await link.connect(timeout_s)


def test_a_far_future_tunnel_flood_is_bounded_on_the_link_and_in_the_observation_source():
    link = bound_link()
    payload = encoder(1, 25)
    for seq in range(3 * MAX_PAYLOAD_QUEUE):   # (9 M in the issue; the bound is what matters)
        link.receive_frame(report(payload, seq, detected=False, time_usec=2**63 - 1 - seq), VEHICLE)
    assert len(link._payload) == MAX_PAYLOAD_QUEUE
    assert link.rejected_frames["payload_queue_full"] == 2 * MAX_PAYLOAD_QUEUE
    # the source keeps no report stamped more than a few steps ahead, and only so many of those
    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    source = PayloadObservations(m)
    source.start({}, {"uav1": 0.0})

    class Link:
        def __init__(self, reports, vehicle_time_s=None):
            self.reports, self.vehicle_time_s = reports, vehicle_time_s

        def drain_payload(self):
            out, self.reports = self.reports, []
            return out

        def telemetry(self):
            return None if self.vehicle_time_s is None else types.SimpleNamespace(time_s=self.vehicle_time_s)

    far = [PayloadReport(seq=i, time_s=1e12 + i, detected=True, lat_deg=50.42, lon_deg=-6.37, rel_alt_m=60.0)
           for i in range(500)]
    near = [PayloadReport(seq=i, time_s=(2 + i % 3) * m.dt_s, detected=False, lat_deg=50.42, lon_deg=-6.37,
                          rel_alt_m=60.0) for i in range(MAX_AHEAD_KEPT + 200)]
    assert source.observe(1, {}, {"uav1": Link(far + near)}) == []
    assert source.refused_ahead == 500 + 200 and len(source._ahead["uav1"]) == MAX_AHEAD_KEPT


def test_a_search_running_late_keeps_its_vehicles_genuine_reports_for_the_steps_ahead():
    """Ahead is judged on the vehicle's own clock: a search 20 steps behind its vehicle still gets
    the vehicle's reports for those steps (before, everything past step + 5 was thrown away)."""
    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    source = PayloadObservations(m)
    source.start({}, {"uav1": 0.0})

    class Late:
        def __init__(self):
            self.reports = [PayloadReport(seq=k, time_s=k * m.dt_s, detected=False, lat_deg=50.42, lon_deg=-6.37,
                                          rel_alt_m=60.0) for k in range(1, 22)]

        def drain_payload(self):
            out, self.reports = self.reports, []
            return out

        def telemetry(self):
            return types.SimpleNamespace(time_s=21 * m.dt_s)

    link = Late()
    got = [k for step in range(1, 22) for _, k, _, _ in source.observe(step, {}, {"uav1": link})]
    assert got == list(range(1, 22)) and source.refused_ahead == 0


def test_malformed_tunnel_frames_are_counted_without_a_traceback(caplog):
    link = bound_link()
    payload = encoder(1, 25)
    with caplog.at_level(logging.DEBUG, logger="sarplanner.mavlink"):
        for i in range(1026):
            link.receive_frame(report(payload, i, detected=False, plen=(i % 35) + 1), VEHICLE)
    assert link.rejected_frames["payload_invalid"] == 1026 and link.drain_payload() == []
    assert link.handler_errors == 0
    assert not any(r.exc_info for r in caplog.records) and len(caplog.records) <= 1


def test_a_signed_link_refuses_unsigned_and_wrongly_signed_frames_and_signs_what_it_sends():
    link = bound_link(key=KEY)
    link.receive_frame(heartbeat(encoder(1, 1), custom_mode=PX4_RTL), VEHICLE)              # unsigned
    link.receive_frame(heartbeat(encoder(1, 1, bytes(32)), custom_mode=PX4_RTL), VEHICLE)   # another key
    link.receive_frame(report(encoder(1, 25), 1, detected=True), VEHICLE)
    assert link.mode == "OFFBOARD" and link.drain_payload() == []
    assert link.rejected_frames["unsigned"] == 2 and link.rejected_frames["bad_signature"] == 1
    link.receive_frame(report(encoder(1, 25, KEY), 2, detected=True), VEHICLE)
    assert [r.seq for r in link.drain_payload()] == [2]
    frame = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(link._enc)
    assert frame[2] & 1 and len(frame) == 12 + 9 + 13   # the signed flag, 13 bytes of signature


def test_the_fake_autopilot_refuses_unsigned_commands_when_a_key_is_set():
    from sitl.vehicle import SimVehicle, VehicleConfig

    class Capture:
        def __init__(self):
            self.sent = []

        def send(self, data):
            pass

        def send_to(self, addr, data):
            self.sent.append(data)

    cap = Capture()
    v = SimVehicle(config=VehicleConfig(sysid=1, signing_key=KEY), links=[cap])
    arm = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    v.handle(parsed(encoder(246, 190), arm), cap, ATTACKER, 0.0)
    assert v.refused_unsigned == 1 and cap.sent == [] and not v.ap.armed
    v.handle(parsed(encoder(246, 190, KEY), arm), cap, ATTACKER, 0.0)
    acks = [m for d in cap.sent for m in FrameParser().feed(d, datagram=True) if m.get_type() == "COMMAND_ACK"]
    assert v.refused_unsigned == 1 and len(acks) == 1 and cap.sent[0][2] & 1   # answered, signed


def small_mission(steps: int = 20):
    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    return dataclasses.replace(m, duration_s=float(steps))


def fake_fleet(m):
    clock = VirtualClock()
    return clock, fakes_for(m, clock, speedup=40.0)


def fly(m, links, options, at_step: int, attack):
    events = []

    def on_event(e):
        events.append(e)
        if isinstance(e, StepRecorded) and e.step == at_step:
            attack(links)

    result = asyncio.run(run_search(m, links, observations=VirtualSensor(m, expected=True), options=options,
                                    on_event=on_event))
    return result, [e.text for e in events if isinstance(e, LogMessage)]


def test_a_mode_changed_from_outside_is_reported_and_taken_back():
    m = small_mission()
    clock, links = fake_fleet(m)
    r, log = fly(m, links, ServiceOptions(transit=False, clock=clock), 5, lambda ls: setattr(ls[0], "mode", "HOLD"))
    uav1 = r.vehicles[0]
    assert r.steps == 20 and uav1.take_backs == 1 and uav1.lost_count == 0
    assert links[0].commands.count("guided") == 2 and links[0].mode == "RTL"
    assert any("uav1: mode changed to HOLD, not by the planner: taking it back" in t for t in log)


def test_a_mode_changed_from_outside_marks_the_vehicle_lost_when_asked_to():
    m = small_mission()
    clock, links = fake_fleet(m)
    r, log = fly(m, links, ServiceOptions(transit=False, on_mode_change="lost", clock=clock), 5,
                 lambda ls: setattr(ls[0], "mode", "HOLD"))
    assert r.vehicles[0].lost_count >= 1 and r.vehicles[0].take_backs == 0
    assert any("mode changed to HOLD, not by the planner (--on-mode-change lost)" in t for t in log)


def test_a_node_whose_vehicle_is_taken_out_of_its_control_stops_and_says_so():
    from sarplanner.service.node_runtime import NodeOptions, run_node
    from tests.service.test_journal_node import LatePeer

    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    clock = VirtualClock()
    link = fakes_for(m, clock, speedup=40.0)[0]
    said: list[str] = []

    def hold_at_5_s(t_s: float) -> None:
        if t_s == 5.0:
            link.mode = "HOLD"

    opts = NodeOptions(service=ServiceOptions(clock=clock, transit=False, on_mode_change="lost"), quiet_s=0.0,
                       max_quiet_s=0.0)
    r = asyncio.run(run_node(m, "uav1", link, LatePeer(m), source=VirtualSensor(m, expected=True), options=opts,
                             on_status=said.append, on_clock=hold_at_5_s))
    assert r.steps == 4 and "HOLD" in r.error and "is down" not in r.error   # it was not disarmed nor landed
    assert r.error == ("uav1: out of the planner's control: mode changed to HOLD, not by the planner "
                       "(--on-mode-change lost)")


def test_a_vehicle_disarmed_in_flight_is_lost_for_good():
    m = small_mission()
    clock, links = fake_fleet(m)

    def disarm(ls):
        ls[1].armed = ls[1].in_air = False

    r, log = fly(m, links, ServiceOptions(transit=False, clock=clock), 5, disarm)
    uav2 = r.vehicles[1]
    assert r.steps == 20 and uav2.status == "lost" and uav2.lost_count == 1
    assert links[1].commands.count("guided") == 1   # never "rejoined"
    assert any("uav2: disarmed in flight" in t for t in log)


def test_a_restarted_vehicle_is_followed_to_its_new_address_only_after_its_old_one_went_silent():
    link = bound_link()
    restarted = ("127.0.0.1", 14999)
    gpi = mavlink.MAVLink_global_position_int_message(1000, 504_200_000, -63_700_000, 60_000, 0, 0, 0, 0, 0)
    link.receive_frame(parsed(encoder(1, 1), gpi), restarted)        # the old address spoke just now: refused
    assert link.proto.gpi is None and link.rejected_frames["other_address"] == 1
    link.guard._last_ok -= link.guard.rebind_after_s                  # ... silent for rebind_after_s
    link.receive_frame(parsed(encoder(1, 1), gpi), restarted)
    assert link.proto.gpi is not None and link.guard.bound[2] == restarted and link.guard.rebinds == 1
    link.receive_frame(heartbeat(encoder(1, 1), custom_mode=PX4_RTL), VEHICLE)   # the old address is now refused
    assert link.mode == "OFFBOARD" and link.rejected_frames["other_address"] == 2


def test_reports_from_off_the_grid_do_not_take_a_step_from_the_real_report():
    m = load_mission(ROOT / "missions" / "paper-fig7-two-uav.toml")
    source = PayloadObservations(m)
    source.start({}, {"uav1": 0.0})
    lat, lon, _ = m.datum.to_geodetic(0.0, 0.0, 0.0)

    class Link:
        def drain_payload(self):
            return [PayloadReport(seq=1, time_s=m.dt_s, detected=False, lat_deg=lat + 1.0, lon_deg=lon, rel_alt_m=60.0),
                    PayloadReport(seq=2, time_s=m.dt_s, detected=False, lat_deg=lat, lon_deg=lon, rel_alt_m=60.0)]

    [(name, step, pose, detected)] = source.observe(1, {}, {"uav1": Link()})
    assert (name, step, detected) == ("uav1", 1, False) and abs(pose.north_m) < 1.0   # the real one, on the grid
    assert source.refused_off_grid == 1


def test_a_listening_link_sends_only_to_the_vehicle_it_bound_to_not_to_every_sender():
    import socket

    vehicle, attacker = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (vehicle, attacker):
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.2)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = PymavlinkVehicle(f"udpin:127.0.0.1:{port}", name="uav1", sysid=1)

    def drain(s) -> int:
        n = 0
        while True:
            try:
                s.recvfrom(65535)
                n += 1
            except (TimeoutError, BlockingIOError):
                return n

    try:
        link._open()
        hb = heartbeat(encoder(1, 1)).get_msgbuf()
        attacker.sendto(heartbeat(encoder(42, 1)).get_msgbuf(), ("127.0.0.1", port))  # heard, never bound
        for _ in range(50):                              # until the link has bound to the vehicle
            vehicle.sendto(hb, ("127.0.0.1", port))
            if link.guard.bound is not None:
                break
            time.sleep(0.05)
        assert link.guard.bound is not None and link.guard.bound[2] == vehicle.getsockname()
        attacker.sendto(heartbeat(encoder(1, 1)).get_msgbuf(), ("127.0.0.1", port))   # a spoofed sysid 1
        time.sleep(0.2)
        drain(vehicle), drain(attacker)
        for _ in range(5):
            link._send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        assert drain(vehicle) == 5 and drain(attacker) == 0
    finally:
        asyncio.run(link.close())
        vehicle.close()
        attacker.close()


def unknown_id_frame(sysid: int, compid: int, key: bytes | None = None, msgid: int = 410):
    """A frame of a standard message the ardupilotmega dialect does not define (PX4 1.16's EVENT, 410)."""
    frame = bytearray(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(encoder(sysid, compid, key)))
    frame[7:10] = msgid.to_bytes(3, "little")
    if key is not None:  # sign it again over the new id
        from sarplanner.wire.signing import signature_of
        frame[-6:] = signature_of(key, bytes(frame))
    [m] = FrameParser().feed(bytes(frame), datagram=True, keep_unknown=True)
    return m


def test_the_vehicles_own_frames_of_ids_the_dialect_lacks_are_counted_apart_not_as_malformed():
    # a real PX4 sends EVENT, LINK_NODE_STATUS, CURRENT_MODE...: before, ~460 "malformed" per run
    link = bound_link()
    for _ in range(3):
        link.receive_frame(unknown_id_frame(1, 1), VEHICLE)
    link.receive_frame(unknown_id_frame(1, 1), ATTACKER)         # the same ids from another socket
    link.receive_frame(unknown_id_frame(42, 1), VEHICLE)         # and from another system
    refused = link.rejected_frames
    assert refused["unknown_message"] == 3 and refused["malformed"] == 0
    assert refused["other_address"] == 1 and refused["other_system"] == 1
    assert link.mode == "OFFBOARD" and link.proto.armed          # nothing read from them

    signed = bound_link(KEY)
    signed.receive_frame(unknown_id_frame(1, 1, KEY), VEHICLE)
    signed.receive_frame(unknown_id_frame(1, 1), VEHICLE)        # unsigned on a signed link
    signed.receive_frame(unknown_id_frame(1, 1, bytes(32)), VEHICLE)  # signed with another key
    assert signed.rejected_frames["unknown_message"] == 1
    assert signed.rejected_frames["unsigned"] == 1 and signed.rejected_frames["bad_signature"] == 1


def test_the_summary_warns_of_suspect_refusals_only():
    from sarplanner.service.flights import send_home

    def flight(name, refused):
        return types.SimpleNamespace(name=name, link=types.SimpleNamespace(rejected_frames=refused), lost=False,
                                     launching=False, outcome=types.SimpleNamespace(took_off=False, rejected_frames={}))

    lines = []
    flights = [flight("uav1", {"before_binding": 42, "unknown_message": 460, "malformed": 0}),
               flight("uav2", {"unknown_message": 5, "malformed": 2, "other_address": 1})]
    asyncio.run(send_home(flights, lambda level, text, *a: lines.append((level, text))))
    assert flights[0].outcome.rejected_frames == {"before_binding": 42, "unknown_message": 460}  # still reported
    assert lines == [("warning", "uav2: refused frames on its link: 2 malformed, 1 other_address")]
