"""pymavlink against the fake autopilots: every command ACKed right, garbage ignored, GCS protocols."""

from __future__ import annotations

import math
import socket

from sarplanner.wire import payload_format as pf
from sitl import Fleet, FleetConfig, PortLayout
from sitl.payload import PayloadConfig
from tests.sitl.conftest import Gcs, M, free_port

NAN = math.nan


def test_px4_commands_are_acked_with_the_right_results(px4_fleet_factory, gcs_factory):
    fleet, port = px4_fleet_factory(autopilot="px4", airframe="copter", speedup=2.0)
    gcs = gcs_factory(f"udpin:127.0.0.1:{port}")
    hb = gcs.heartbeat()
    assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 50593792  # HOLD
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    av = gcs.wait("AUTOPILOT_VERSION")
    assert av is not None and av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("HOME_POSITION") is not None
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 12345) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 200000) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 4242, 200000) == M.MAV_RESULT_DENIED
    assert gcs.command(31000) == M.MAV_RESULT_UNSUPPORTED                       # unknown command
    assert gcs.command(M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 90, 5) == M.MAV_RESULT_UNSUPPORTED  # Plane only
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_DENIED  # disarmed
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, *[NAN] * 6) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, *[NAN] * 6) == M.MAV_RESULT_ACCEPTED  # retransmit
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == M.MAV_RESULT_DENIED   # OFFBOARD, no setpoint
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 129, 77, 0) == M.MAV_RESULT_DENIED  # no such mode
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 488.0 + 10.0) == M.MAV_RESULT_ACCEPTED
    hb = gcs.heartbeat()
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 33816576  # TAKEOFF
    assert gcs.wait("GLOBAL_POSITION_INT", 30, lambda m: m.relative_alt > 9000) is not None
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_DENIED  # in the air
    assert gcs.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, NAN,
                           int(47.3980 * 1e7), int(8.5456 * 1e7), 15.0) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 5.0, -1) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT", 5, lambda m: m.custom_mode == 84148224) is not None  # RTL
    assert gcs.command(M.MAV_CMD_NAV_LAND, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("EXTENDED_SYS_STATE", 5, lambda m: m.landed_state == M.MAV_LANDED_STATE_LANDING)
    assert fleet.errors == 0


def test_garbage_and_truncated_frames_are_ignored(px4_fleet_factory, gcs_factory):
    fleet, port = px4_fleet_factory()
    gcs = gcs_factory(f"udpin:127.0.0.1:{port}")
    assert gcs.heartbeat() is not None
    good = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    frame = good.pack(M.MAVLink(None, srcSystem=246, srcComponent=190))
    bad_crc = frame[:-2] + bytes([frame[-2] ^ 0xFF, frame[-1]])
    for junk in (b"\x00" * 40, bytes(range(256)), frame[: len(frame) // 2], bad_crc,
                 b"\xfd\xff" + b"\x01" * 9,
                 frame[:10] + b"\xfe" + frame[10:]):
        gcs.conn.write(junk)
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    v = fleet.vehicles[0]
    assert v.ap.armed and fleet.errors == 0 and v.links[0].bad_frames > 0


def test_param_and_mission_protocols(px4_fleet_factory, gcs_factory):
    fleet, port = px4_fleet_factory()
    gcs = gcs_factory(f"udpin:127.0.0.1:{port}")
    assert gcs.heartbeat() is not None
    gcs.conn.mav.param_request_list_send(1, 1)
    first = gcs.wait("PARAM_VALUE")
    names = {first.param_id}
    while len(names) < first.param_count:
        pv = gcs.wait("PARAM_VALUE", 3)
        assert pv is not None
        names.add(pv.param_id)
    assert {"MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "COM_OF_LOSS_T"} <= names
    gcs.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 12.5, M.MAV_PARAM_TYPE_REAL32)
    pv = gcs.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert pv.param_value == 12.5
    gcs.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    gcs.conn.mav.param_request_read_send(1, 1, b"RTL_RETURN_ALT", -1)
    pv = gcs.wait("PARAM_VALUE", 5, lambda m: m.param_id in ("RTL_RETURN_ALT", "NO_SUCH_PARAM"))
    assert pv.param_id == "RTL_RETURN_ALT" and pv.param_value == 30.0
    for mission_type in (0, 1, 2):
        gcs.conn.mav.mission_request_list_send(1, 1, mission_type)
        mc = gcs.wait("MISSION_COUNT", 5, lambda m, t=mission_type: m.mission_type == t)
        assert mc is not None and mc.count == 0
    gcs.conn.mav.ping_send(1234, 7, 0, 0)
    assert gcs.wait("PING", 5, lambda m: m.seq == 7 and m.target_system == 246) is not None


def test_ardupilot_plane_over_tcp_guided_heading_and_payload():
    port = free_port(kind=socket.SOCK_STREAM)
    payload = PayloadConfig(truth_east_m=0.0, truth_north_m=200.0)
    fleet = Fleet(FleetConfig(autopilot="ardupilot", airframe="plane", speedup=10.0, payload=payload,
                              ports=PortLayout(tcp_base=port), ready_scale=0.0)).start()
    gcs = Gcs(f"tcp:127.0.0.1:{port}")
    try:
        hb = gcs.heartbeat()
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == M.MAV_TYPE_FIXED_WING
        assert gcs.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_UNSUPPORTED            # no LAND in Plane
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        # not a quadplane: NAV_TAKEOFF is FAILED; TAKEOFF mode climbs to TKOFF_ALT (50 m) and stays
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 60.0) == M.MAV_RESULT_FAILED
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 13) == M.MAV_RESULT_ACCEPTED
        up = gcs.wait("GLOBAL_POSITION_INT", 60, lambda m: m.relative_alt > 49_000)
        assert up is not None and gcs.heartbeat().custom_mode == 13
        gcs.conn.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15)       # SET_MODE GUIDED
        assert gcs.wait("COMMAND_ACK", 5, lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE).result == 0
        assert gcs.command(M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 360.0, 5) == M.MAV_RESULT_DENIED
        assert gcs.command(M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 270.0, 5) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 100.0) == M.MAV_RESULT_DENIED  # above max
        west = gcs.wait("GLOBAL_POSITION_INT", 30, lambda m: 26500 < m.hdg < 27500 and m.vy < -2000)
        assert west is not None   # flying west (vy is east velocity in cm/s)
        tunnel = gcs.wait("TUNNEL", 10, lambda m: m.get_srcComponent() == pf.PAYLOAD_COMPONENT_ID)
        obs = pf.decode(tunnel.payload_type, tunnel.payload_length, tunnel.payload)
        assert obs.rel_alt_m > 40.0 and obs.time_s > 0
    finally:
        gcs.close()
        fleet.stop()
