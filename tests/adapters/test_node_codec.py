"""Node messages on MAVLink: every message round-trips through a real TUNNEL frame."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from sarplanner.adapters.mavlink.node_codec import MAX_ADVERT_PAIRS, NodeCodec, NodeCodecError  # noqa: E402
from sarplanner.core.vehicle import Pose  # noqa: E402
from sarplanner.network import Advert, Observation, Request  # noqa: E402

NAMES = {i + 1: f"uav{i + 1}" for i in range(40)} | {250: "console"}


def through_mavlink(payload_type: int, data: bytes):
    """Pack into a TUNNEL frame, parse it back, return (type, payload bytes of the used length)."""
    mav = mavlink2.MAVLink(None, srcSystem=3, srcComponent=191)
    msg = mav.tunnel_encode(0, 0, payload_type, len(data), list(data) + [0] * (128 - len(data)))
    frame = msg.pack(mav)
    parsed = mavlink2.MAVLink(None).parse_char(frame)
    return parsed.payload_type, bytes(parsed.payload[:parsed.payload_length]), len(frame)


def test_an_observation_round_trips_bit_exactly():
    codec = NodeCodec(NAMES)
    obs = Observation(sender="uav3", seq=42, step=40, sensor_id="uav3", detected=True,
                      pose=Pose(east_m=-1234.5678901234, north_m=987.654321, alt_m=250.125, heading_rad=1.2345678))
    [(t, data)] = codec.encode(obs)
    t2, data2, size = through_mavlink(t, data)
    back, to = codec.decode(t2, data2)
    assert back == obs and to is None
    assert size < 80  # MAVLink 2 trims the unused tail of the 128-byte payload


def test_adverts_split_and_requests_carry_their_target():
    codec = NodeCodec(NAMES)
    summary = {f"uav{i}": i * 7 for i in range(1, 31)}
    parts = codec.encode(Advert(sender="uav1", summary=summary))
    assert len(parts) == 2
    merged = {}
    for t, data in parts:
        msg, to = codec.decode(*through_mavlink(t, data)[:2])
        assert msg.sender == "uav1" and to is None
        merged |= dict(msg.summary)
    assert merged == summary and len(parts[0][1]) == 3 + 5 * MAX_ADVERT_PAIRS
    req = Request(sender="uav2", ids=(("uav1", 3), ("uav4", 9)))
    [(t, data)] = codec.encode(req, to="uav1")
    back, to = codec.decode(*through_mavlink(t, data)[:2])
    assert back == req and to == "uav1"


@pytest.mark.parametrize(("ptype", "data", "message"), [
    (0xA5A1, b"\x01\x00\x03", "truncated"),
    (0xA5A1, b"\x02" + bytes(43), "version 2"),
    (0xA5A2, b"\x01\x63\x00", "system id 99 is not a node"),
    (0xA5A0, b"\x01" + bytes(40), "not a node message"),
    (0xA5A3, b"", "version None"),
])
def test_garbage_payloads_are_clear_errors(ptype, data, message):
    with pytest.raises(NodeCodecError, match=message):
        NodeCodec(NAMES).decode(ptype, data)
