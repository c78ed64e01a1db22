"""The operator's input on the node network (NODE_OPERATOR, 0xA5A4): round trips through a real
TUNNEL frame, and garbage is refused field by field."""

from __future__ import annotations

import os
import struct

os.environ["MAVLINK20"] = "1"

import pytest  # noqa: E402

from sarplanner.adapters.mavlink.node_codec import OPERATOR_TYPE, NodeCodec, NodeCodecError, NodeLimits  # noqa: E402
from sarplanner.core.reports import MAX_POLYGON_VERTICES, ClearedArea, Datum, Sighting  # noqa: E402
from sarplanner.network import Advert, Request  # noqa: E402
from sarplanner.network.observation import OPERATOR, OperatorInput  # noqa: E402
from tests.adapters.test_node_codec import through_mavlink  # noqa: E402

NAMES = {1: "uav1", 2: "uav2"}
LIMITS = NodeLimits(max_step=600, east_m=(-5e3, 5e3), north_m=(-5e3, 5e3))


@pytest.mark.parametrize("report", [
    Sighting(east_m=-1234.5678901234, north_m=987.654321, sigma_m=150.25, reliability=0.7),
    Datum(east_m=10.0, north_m=-20.5, sigma_m=800.0, weight=0.3),
    ClearedArea.rounded([(0.1, 0.2), (1000.3, 0.0), (1000.0, 999.9), (-3.3, 1000.0)], 0.85),
    ClearedArea.rounded([(float(i), float(i * i % 7)) for i in range(MAX_POLYGON_VERTICES)], 0.5),
])
def test_every_kind_round_trips_bit_exactly(report):
    codec = NodeCodec(NAMES, LIMITS)
    entry = OperatorInput(sender=OPERATOR, seq=3, step=41, report=report)
    [(t, data)] = codec.encode(entry)
    assert t == OPERATOR_TYPE and len(data) <= 128
    back, to = codec.decode(*through_mavlink(t, data)[:2])
    assert back == entry and to is None


def test_the_operator_is_named_in_adverts_and_requests():
    codec = NodeCodec(NAMES, LIMITS)
    advert = Advert(sender="uav1", summary={"uav1": 4, OPERATOR: 2})
    [(t, data)] = codec.encode(advert)
    assert codec.decode(t, data)[0] == advert
    req = Request(sender="uav2", ids=((OPERATOR, 1), ("uav1", 3)))
    [(t, data)] = codec.encode(req, to="uav1")
    assert codec.decode(t, data) == (req, "uav1")
    with pytest.raises(ValueError, match="operator"):
        NodeCodec({1: "uav1", 255: "gcs"})


def test_unrounded_vertices_are_not_sent():
    area = ClearedArea(vertices_east_north_m=((0.1, 0.0), (1.0, 0.0), (0.0, 1.0)), pod=0.5)  # 0.1 is not a float32
    with pytest.raises(NodeCodecError, match="float32"):
        NodeCodec(NAMES).encode(OperatorInput(sender=OPERATOR, seq=1, step=1, report=area))


def head(kind=1, origin=255, count=0, seq=1, step=1):
    return struct.pack("<BBBBII", 1, kind, origin, count, seq, step)


FOUR = struct.Struct("<dddd")


@pytest.mark.parametrize(("data", "message"), [
    (head() + FOUR.pack(0, 0, 10, float("nan")), "reliability"),
    (head() + FOUR.pack(float("inf"), 0, 10, 0.5), "not finite"),
    (head() + FOUR.pack(9e3, 0, 10, 0.5), "not near the grid"),
    (head() + FOUR.pack(0, 0, 0.0, 0.5), "sigma"),
    (head() + FOUR.pack(0, 0, 10, 1.0), "reliability"),
    (head(kind=3) + FOUR.pack(0, 0, 10, 0.0), "weight"),
    (head() + FOUR.pack(0, 0, 10, 0.5)[:-1], "body"),
    (head(count=2) + FOUR.pack(0, 0, 10, 0.5), "vertices"),
    (head(kind=9) + FOUR.pack(0, 0, 10, 0.5), "kind 9"),
    (head(origin=1) + FOUR.pack(0, 0, 10, 0.5), "system id 1"),
    (head(seq=0) + FOUR.pack(0, 0, 10, 0.5), "sequence number 0"),
    (head(seq=100_000) + FOUR.pack(0, 0, 10, 0.5), "sequence number"),
    (head(step=601) + FOUR.pack(0, 0, 10, 0.5), "step 601"),
    (head(kind=2, count=200) + struct.pack("<d", 0.5) + bytes(8 * 14), "200 vertices"),
    (head(kind=2, count=3) + struct.pack("<d", 0.5) + bytes(8 * 2), "3 vertices"),
    (head(kind=2, count=3) + struct.pack("<d", 1.5) + bytes(8 * 3), "probability of detection"),
    (head(kind=2, count=3) + struct.pack("<d", 0.5) + struct.pack("<ff", 0, float("nan")) + bytes(16), "finite"),
    (head()[:5], "truncated"),
])
def test_garbage_operator_inputs_are_refused_with_the_field(data, message):
    with pytest.raises(NodeCodecError, match=message):
        NodeCodec(NAMES, LIMITS).decode(OPERATOR_TYPE, data)
