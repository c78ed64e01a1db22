"""The small sub-protocols ground stations run on connect: parameters, missions, FTP, time sync.

* Parameters: PARAM_REQUEST_LIST sends the whole (small, REAL32) table; PARAM_REQUEST_READ by
  name or index; PARAM_SET of a known name updates and echoes it (unknown names are ignored,
  as PX4 and ArduPilot do).
* Missions: no mission is ever stored. MISSION_REQUEST_LIST (any mission_type) -> MISSION_COUNT 0,
  so a download completes at once; clearing or uploading an empty list is ACKed; uploading a
  non-empty list is refused with MAV_MISSION_UNSUPPORTED.
* MAVFTP: every request gets a NAK (FileNotFound / UnknownCommand), so MAVProxy falls back to
  the parameter protocol without waiting for its FTP timeout.
* TIMESYNC requests and PING requests are answered with the vehicle clock.

Each function is pure: it takes the request and returns the reply messages.
"""

from __future__ import annotations

import struct

from sitl.mav import mavlink as L

FTP_NAK, FTP_OPEN_FILE_RO, FTP_LIST_DIRECTORY = 129, 4, 3
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10


def _pid(name: str) -> bytes:
    return name.encode("ascii")[:16]


def param_value(params: dict[str, float], name: str):
    names = list(params)
    return L.MAVLink_param_value_message(_pid(name), float(params[name]), L.MAV_PARAM_TYPE_REAL32,
                                         len(names), names.index(name))


def param_request_list(params: dict[str, float]) -> list:
    return [param_value(params, n) for n in params]


def param_request_read(params: dict[str, float], msg) -> list:
    name = _name(msg.param_id)
    if msg.param_index >= 0:
        names = list(params)
        if msg.param_index >= len(names):
            return []
        name = names[msg.param_index]
    return [param_value(params, name)] if name in params else []


def param_set(params: dict[str, float], msg) -> list:
    name = _name(msg.param_id)
    if name not in params:
        return []
    params[name] = float(msg.param_value)
    return [param_value(params, name)]


def _name(param_id) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\x00", 1)[0]


def mission(msg) -> list:
    src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
    mtype = getattr(msg, "mission_type", 0)
    t = msg.get_type()
    if t == "MISSION_REQUEST_LIST":
        return [L.MAVLink_mission_count_message(src_sys, src_comp, 0, mtype)]
    if t == "MISSION_CLEAR_ALL":
        return [L.MAVLink_mission_ack_message(src_sys, src_comp, L.MAV_MISSION_ACCEPTED, mtype)]
    if t == "MISSION_COUNT":
        result = L.MAV_MISSION_ACCEPTED if msg.count == 0 else L.MAV_MISSION_UNSUPPORTED
        return [L.MAVLink_mission_ack_message(src_sys, src_comp, result, mtype)]
    if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
        return [L.MAVLink_mission_ack_message(src_sys, src_comp, L.MAV_MISSION_INVALID_SEQUENCE, mtype)]
    return []


def ftp_nak(msg) -> list:
    payload = bytes(msg.payload)
    if len(payload) < 12:
        return []
    seq, session, opcode = struct.unpack_from("<HBB", payload)
    opens = (FTP_OPEN_FILE_RO, FTP_LIST_DIRECTORY)
    err = FTP_ERR_FILE_NOT_FOUND if opcode in opens else FTP_ERR_UNKNOWN_COMMAND
    reply = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, FTP_NAK, 1, opcode, 0, 0, 0) + bytes([err])
    reply += bytes(251 - len(reply))
    return [L.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                     list(reply))]


def timesync(msg, now_ns: int) -> list:
    if msg.tc1 != 0:
        return []
    return [L.MAVLink_timesync_message(now_ns, msg.ts1)]


def ping(msg) -> list:
    if msg.target_system != 0:
        return []
    return [L.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())]
