"""The sans-I/O vehicle protocol state: hand-made frames in, state and frames out, no sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as L

from sarplanner.adapters.mavlink.protocol import (
    EKF_POS_HORIZ_ABS,
    GPS,
    PREARM,
    TELEMETRY_HZ,
    UNREAD_PX4_STREAMS,
    VehicleProtocol,
    mode_name,
)

ENC = L.MAVLink(None, srcSystem=1, srcComponent=1)


def frame(msg, sysid=1, compid=1):
    """Through the codec and back, as the driver's parser hands it over."""
    enc = L.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return L.MAVLink(None).decode(bytearray(msg.pack(enc)))


def hb(autopilot=3, mav_type=2, custom_mode=0, armed=False, **kw):
    return frame(L.MAVLink_heartbeat_message(mav_type, autopilot, 1 | (128 if armed else 0), custom_mode, 4, 3), **kw)


def gpi(t_ms, rel_alt_mm=0, sysid=1):
    return frame(L.MAVLink_global_position_int_message(t_ms, 473977420, 85455940, 488000 + rel_alt_mm, rel_alt_mm,
                                                       1000, 0, 0, 9000), sysid=sysid)


def sys_status(prearm_ok: bool):
    sensors = 0x1 | 0x2 | GPS | PREARM
    health = sensors if prearm_ok else sensors & ~PREARM
    return frame(L.MAVLink_sys_status_message(sensors, sensors, health, 500, 12000, -1, 90, 0, 0, 0, 0, 0, 0))


def gps_raw(fix):
    return frame(L.MAVLink_gps_raw_int_message(0, fix, 473977420, 85455940, 488000, 80, 120, 0, 0, 12))


def ekf(flags):
    return frame(L.MAVLink_ekf_status_report_message(flags, 0.1, 0.1, 0.1, 0.1, 0.1))


def test_the_first_autopilot_heartbeat_names_the_vehicle_and_others_are_ignored():
    p = VehicleProtocol(want_sysid=2)
    assert not p.receive(hb(sysid=1), 0.0)                   # not the one we want
    assert not p.receive(frame(L.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), sysid=2), 0.0)  # a GCS
    assert p.receive(hb(autopilot=12, mav_type=1, sysid=2), 0.0)
    assert (p.identity.sysid, p.identity.autopilot, p.identity.airframe) == (2, "px4", "plane")
    assert not p.receive(gpi(1000, sysid=3), 0.1) and p.gpi is None


def test_a_frame_filter_refuses_frames_before_they_touch_the_state():
    p = VehicleProtocol(frame_filter=lambda m: m.get_srcComponent() == 1)
    assert not p.receive(hb(compid=99), 0.0) and p.identity is None and p.refused == 1
    assert p.receive(hb(), 0.0) and p.identity is not None


def test_position_feeds_the_vehicle_clock_and_telemetry():
    p = VehicleProtocol()
    p.receive(hb(), 0.0)
    for i in range(101):                 # 10 vehicle s per wall s: a simulator at speedup 10
        p.receive(gpi(10_000 + 1000 * i, rel_alt_mm=50_000), 0.1 * i)
    assert p.clock.ratio == pytest.approx(10.0, rel=0.01)
    assert p.vehicle_now(10.05) == pytest.approx(110.5, abs=0.02)
    assert p.vehicle_now(100.0) == pytest.approx(113.0, abs=0.1)   # a silent vehicle's clock stops after
    assert p.vehicle_now(10.25) == pytest.approx(112.5, abs=0.1)   # three sample gaps (0.1 s of wall time)
    assert p.clock.silence_s(12.0) == pytest.approx(20.0, rel=0.01)
    t = p.telemetry()
    assert t.time_s == 110.0 and t.rel_alt_m == 50.0 and t.vn_m_s == 10.0 and t.heading_deg == 90.0


def test_telemetry_is_built_once_per_frame_taken_and_follows_every_change():
    p = VehicleProtocol(frame_filter=lambda m: m.get_srcComponent() == 1)
    p.receive(hb(custom_mode=4), 0.0)
    p.receive(gpi(1000, rel_alt_mm=50_000), 0.0)
    t = p.telemetry()
    assert p.telemetry() is t                                   # looked at often, built once
    p.receive(hb(custom_mode=4, compid=99), 0.1)                # refused: nothing changed
    assert p.telemetry() is t
    p.receive(hb(custom_mode=15, armed=True), 0.2)              # mode and arming
    t2 = p.telemetry()
    assert t2 is not t and t2.armed and not t.armed and t2.mode != t.mode and t2.received_wall_s == 0.2
    p.receive(gpi(2000, rel_alt_mm=60_000), 0.3)                # a new position
    assert p.telemetry().time_s == 2.0 and p.telemetry().rel_alt_m == 60.0


def test_ardupilot_is_ready_only_with_a_3d_fix_an_ekf_position_and_prearm_ok():
    p = VehicleProtocol()
    p.receive(hb(), 0.0)
    p.receive(gpi(1000), 0.0)
    assert {"no SYS_STATUS", "no GPS_RAW_INT", "no EKF_STATUS_REPORT"} <= set(p.not_ready())
    p.receive(sys_status(prearm_ok=False), 0.0)
    p.receive(gps_raw(fix=2), 0.0)
    p.receive(ekf(0), 0.0)
    assert set(p.not_ready()) == {"pre-arm checks", "GPS fix 2 (< 3-D)", "EKF has no absolute position"}
    p.receive(gps_raw(fix=3), 0.0)
    p.receive(ekf(EKF_POS_HORIZ_ABS), 0.0)
    assert p.not_ready() == ["pre-arm checks"]
    p.receive(sys_status(prearm_ok=True), 0.0)
    assert p.not_ready() == []


def test_px4_needs_no_ekf_report():
    p = VehicleProtocol()
    p.receive(hb(autopilot=12), 0.0)
    p.receive(gpi(1000), 0.0)
    p.receive(sys_status(prearm_ok=True), 0.0)
    assert p.not_ready() == []
    p.receive(gps_raw(fix=1), 0.0)
    assert p.not_ready() == ["GPS fix 1 (< 3-D)"]


def test_acks_reach_only_the_command_in_flight_and_only_ours():
    p = VehicleProtocol(source_system=246, source_component=190)
    p.receive(hb(), 0.0)
    assert p.begin_command(400) and not p.begin_command(400)
    p.receive(frame(L.MAVLink_command_ack_message(400, 4, 0, 0, 245, 190)), 0.0)   # someone else's
    assert p.ack(400) is None
    p.receive(frame(L.MAVLink_command_ack_message(400, 4, 0, 0, 246, 190)), 0.0)
    assert p.ack(400) == 4
    p.receive(frame(L.MAVLink_command_ack_message(176, 0, 0, 0, 246, 190)), 0.0)   # nobody waits
    assert p.stray_acks["ACCEPTED"] == 1
    p.end_command(400)
    assert p.begin_command(400)


def test_status_text_is_kept_bounded_and_recent_text_goes_into_errors():
    p = VehicleProtocol()
    p.receive(hb(), 0.0)
    for i in range(600):
        p.receive(frame(L.MAVLink_statustext_message(4, f"msg {i}".encode())), 0.0)
    p.receive(frame(L.MAVLink_statustext_message(3, b"Arm: Need Position Estimate")), 0.0)
    assert "Arm: Need Position Estimate" in p.recent_status_text()
    texts = p.drain_status_text()
    assert len(texts) == 500 and texts[-1] == (3, "Arm: Need Position Estimate")
    assert p.drain_status_text() == []


def chunked(text: str, text_id: int, severity: int = 3) -> list:
    """A STATUSTEXT as PX4 sends a long one: 50-character chunks of one id, the last shorter."""
    pieces = [text[i:i + 50] for i in range(0, len(text), 50)]
    if len(pieces[-1]) == 50:
        pieces.append("")  # a text of exactly 50 n characters ends with an empty chunk
    return [frame(L.MAVLink_statustext_message(severity, p.encode(), text_id, k)) for k, p in enumerate(pieces)]


def test_a_long_statustext_sent_in_chunks_is_given_as_one_text():
    said = "Arming denied: Resolve system health failures first"      # 51 characters: two chunks
    p = VehicleProtocol()
    p.receive(hb(), 0.0)
    for f in chunked(said + "\t", 7):                                   # PX4 ends a text with a tab
        assert p.drain_status_text() == []                            # not half a sentence
        p.receive(f, 0.0)
    p.receive(frame(L.MAVLink_statustext_message(6, b"Takeoff detected")), 0.0)   # id 0: one chunk
    long = "x" * 100 + " ends here"                                   # three chunks
    for f in chunked(long, 8, severity=4):
        p.receive(f, 0.1)
    for f in chunked("y" * 100, 9):                                   # exactly two chunks, then an empty one
        p.receive(f, 0.2)
    assert p.drain_status_text() == [(3, said), (6, "Takeoff detected"), (4, long), (3, "y" * 100)]
    assert said in p.recent_status_text()


def test_a_chunked_statustext_whose_last_chunk_is_lost_is_still_given():
    p = VehicleProtocol()
    p.receive(hb(), 0.0)
    first, _, last = chunked("a" * 100 + "b", 3)
    p.receive(first, 0.0)
    p.receive(last, 0.0)                                              # the middle chunk was lost
    first2, _ = chunked("c" * 60, 4)
    p.receive(first2, 0.5)                                            # ... and this one's last chunk
    p.receive(frame(L.MAVLink_statustext_message(2, b"Emergency landing", 5, 0)), 0.6)   # another text begins
    assert p.drain_status_text() == [(3, "a" * 50 + "[...]b"), (3, "c" * 50), (2, "Emergency landing")]
    for f in chunked("d" * 80, 6)[:1]:
        p.receive(f, 1.0)
    assert p.drain_status_text() == []                                # may still come
    p.receive(hb(), 2.5)                                              # 1.5 s later, nothing more came
    assert p.drain_status_text() == [(3, "d" * 50)]
    for k in range(20):                                               # a text that never ends is bounded
        p.receive(frame(L.MAVLink_statustext_message(4, b"z" * 50, 11, k)), 3.0)
    assert p.drain_status_text() == [(4, "z" * 400), (4, "[...]" + "z" * 400)]


def test_only_the_parameters_asked_for_are_kept():
    p = VehicleProtocol()
    p.receive(hb(), 0.0)
    req = p.param_request_msg("AIRSPEED_CRUISE")
    assert req.param_id in ("AIRSPEED_CRUISE", b"AIRSPEED_CRUISE") and req.param_index == -1
    for name, v in (("AIRSPEED_CRUISE", 22.0), ("SOMETHING_ELSE", 1.0), ("AIRSPEED_CRUISE", math.nan)):
        p.receive(frame(L.MAVLink_param_value_message(name.encode(), v, 9, 100, 1)), 0.0)
    assert p.params == {"AIRSPEED_CRUISE": 22.0}


def test_telemetry_is_requested_by_interval_and_for_ardupilot_by_stream_too():
    ap, px4 = VehicleProtocol(), VehicleProtocol()
    ap.receive(hb(), 0.0)
    px4.receive(hb(autopilot=12), 0.0)
    a, x = ap.telemetry_requests(), px4.telemetry_requests()
    ids = {m.param1: m.param2 for m in a if m.get_type() == "COMMAND_LONG"}
    assert ids[L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] == pytest.approx(1e5)            # 10 Hz
    assert L.MAVLINK_MSG_ID_EKF_STATUS_REPORT in ids
    assert {m.req_stream_id for m in a if m.get_type() == "REQUEST_DATA_STREAM"} == {2, 6, 12}
    assert all(m.get_type() == "COMMAND_LONG" for m in x)
    assert L.MAVLINK_MSG_ID_EKF_STATUS_REPORT not in {m.param1 for m in x}
    px4.receive(gpi(1000), 0.0)          # PX4 already streams it: not asked for (nor slowed down)
    assert L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT not in {m.param1 for m in px4.telemetry_requests()}
    ap.receive(gpi(1000), 0.0)           # ArduPilot's default rates are too low: always asked
    assert L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT in {getattr(m, "param1", None) for m in ap.telemetry_requests()}


def test_px4_is_asked_to_stop_the_streams_nobody_reads_once_heard_and_ardupilot_never():
    ap, px4 = VehicleProtocol(), VehicleProtocol()
    ap.receive(hb(), 0.0)
    px4.receive(hb(autopilot=12), 0.0)
    attitude = frame(L.MAVLink_attitude_message(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    def off(p):
        return {m.param1 for m in p.telemetry_requests() if m.get_type() == "COMMAND_LONG" and m.param2 == -1}

    assert off(px4) == set()                                  # not heard yet: nothing asked off
    px4.receive(attitude, 0.0)
    ap.receive(attitude, 0.0)
    assert off(px4) == {L.MAVLINK_MSG_ID_ATTITUDE}
    assert off(ap) == set()                                   # ArduPilot's streams are asked by group and rate
    assert px4.frames_by_id[L.MAVLINK_MSG_ID_ATTITUDE] == 1
    assert not set(UNREAD_PX4_STREAMS) & set(TELEMETRY_HZ)    # never one the planner reads


@pytest.mark.parametrize(("autopilot", "mav_type", "kinds"), [
    (12, 2, ["arm", "command"]), (12, 1, ["arm", "command"]),
    (3, 2, ["mode", "arm", "command"]), (3, 1, ["param", "arm", "mode"])])
def test_take_off_per_family(autopilot, mav_type, kinds):
    p = VehicleProtocol()
    p.receive(hb(autopilot=autopilot, mav_type=mav_type), 0.0)
    p.receive(gpi(1000), 0.0)
    steps = p.takeoff_steps(80.0)
    assert [s.kind for s in steps] == kinds
    if (autopilot, mav_type) == (3, 1):       # ArduPlane: TKOFF_ALT + TAKEOFF mode, never NAV_TAKEOFF
        assert (steps[0].name, steps[0].value, steps[2].name) == ("TKOFF_ALT", 80.0, "TAKEOFF")
    elif autopilot == 12:                     # PX4: AMSL altitude
        assert steps[1].params[6] == pytest.approx(488.0 + 80.0)
    else:
        assert steps[0].name == "GUIDED" and steps[2].params[6] == 80.0


def test_px4_take_off_is_not_built_without_a_position():
    # its altitude is AMSL: without GLOBAL_POSITION_INT it would go out as NaN and PX4 would climb
    # to MIS_TAKEOFF_ALT (2.5 m) instead (seen in CI when the first position came late)
    p = VehicleProtocol()
    p.receive(hb(autopilot=12, mav_type=2), 0.0)
    with pytest.raises(ValueError, match="position"):
        p.takeoff_steps(10.0)


def test_arduplane_take_off_is_done_when_takeoff_mode_ends_even_below_the_altitude():
    p = VehicleProtocol()
    p.receive(hb(mav_type=1, custom_mode=13, armed=True), 0.0)
    p.receive(gpi(1000, rel_alt_mm=50_000), 0.0)
    assert not p.takeoff_done(250.0)          # still in TAKEOFF
    p.receive(hb(mav_type=1, custom_mode=12, armed=True), 0.0)   # LOITER at TKOFF_ALT
    assert p.takeoff_done(250.0) and not p.climbed(250.0)


def test_mode_names_per_family():
    assert mode_name("px4", "copter", 393216) == "OFFBOARD"
    assert mode_name("px4", "plane", 84148224) == "RTL"
    assert mode_name("ardupilot", "plane", 13) == "TAKEOFF"
    p = VehicleProtocol()
    p.receive(hb(autopilot=12, custom_mode=84148224), 0.0)
    assert p.mode == "RTL" and p.set_mode_params("OFFBOARD") == (1, 6, 0)
