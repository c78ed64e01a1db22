"""An operator's input crosses the signed UDP node network (``sarplanner node``'s peers), relayed by
any team member like an observation; a forged or unsigned one is refused."""

from __future__ import annotations

from sarplanner.adapters.mavlink.node_codec import NodeCodec, NodeLimits
from sarplanner.adapters.mavlink.peers import UdpPeers, node_mavlink, tunnel_frames
from sarplanner.core.reports import ClearedArea, Sighting
from sarplanner.mission import load_mission
from sarplanner.network import Endpoint
from sarplanner.network.observation import OPERATOR, OperatorInput
from sarplanner.network.sync import Advert
from sarplanner.service.node_runtime import node_for
from tests.service.test_operator_journal import FIG7

KEY = bytes(range(32))
NAMES = {1: "uav1", 2: "uav2"}
LIMITS = NodeLimits(max_seq=76, max_step=60, east_m=(-6000.0, 6000.0), north_m=(-6000.0, 6000.0))
AREA = OperatorInput(sender=OPERATOR, seq=1, step=3,
                     report=ClearedArea.rounded([(-2000.0, -2000.0), (0.0, -2000.0), (0.0, 2000.0)], 0.8))
SIGHTING = OperatorInput(sender=OPERATOR, seq=2, step=3,
                         report=Sighting(east_m=100.0, north_m=0.0, sigma_m=150.0, reliability=0.5))


def test_a_node_takes_relayed_operator_inputs_and_refuses_unsigned_ones():
    codec = NodeCodec(NAMES, LIMITS)
    with UdpPeers("uav1", codec, "127.0.0.1:0", [], key=KEY) as uav1:
        relay = node_mavlink(2, KEY)  # uav2 relays what the operator said
        for f in tunnel_frames(codec, relay, AREA, None) + tunnel_frames(codec, relay, SIGHTING, None):
            uav1.receive_datagram(f, ("127.0.0.1", 5000))
        forged = node_mavlink(2, None)
        for f in tunnel_frames(codec, forged, SIGHTING, None):
            uav1.receive_datagram(f, ("127.0.0.1", 5001))
        got = [m for m, _ in uav1.poll()]
        assert got == [AREA, SIGHTING]
        assert uav1.counters()["rejected_frames"]["unsigned"] == 1
    node = node_for(load_mission(FIG7), "uav1")
    endpoint = Endpoint(node)
    for m in got + got:
        endpoint.handle(m, "uav2")
    assert endpoint.duplicates == 2 and len(node.log) == 2
    assert endpoint.advert() == Advert(sender="uav1", summary={OPERATOR: 2})
    for _ in range(3):
        node.apply_observations()
    expected = SIGHTING.report.apply(AREA.report.apply(load_mission(FIG7).prior))
    assert (node.belief.pdf == expected.pdf).all()
