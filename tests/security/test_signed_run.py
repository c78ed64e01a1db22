"""MAVLink 2 signing on the vehicle links, end to end with the bundled fake autopilots: with the
key on both sides the search flies; a planner without the key cannot command them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from sarplanner.errors import SarplannerError
from sarplanner.mission import load_mission
from sarplanner.service.bundled import bundled_fleet
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.launch import RunRequest, fly
from sitl.fleet import PortLayout
from tests.service.test_run_e2e import free_udp_base

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(100, 132))


def copters(steps: int):
    m = load_mission(ROOT / "missions" / "demo-two-copters.toml")
    return dataclasses.replace(m, duration_s=float(steps))


def test_a_signed_fleet_flies_with_the_key_and_refuses_a_planner_without_it():
    m = copters(10)
    bundled = bundled_fleet(m, speedup=20.0, payload=False, ports=PortLayout.free(api_base=free_udp_base()),
                            signing_key=KEY)
    fleet = bundled.fleet.start()
    try:
        urls = tuple(e.pymavlink_url for e in fleet.endpoints())
        # without the key its telemetry requests and commands are refused: it never gets to fly
        with pytest.raises(SarplannerError, match="not ready after|not accepted"):
            fly(RunRequest(mission=m, connect=urls, mode="expected",
                           options=ServiceOptions(connect_timeout_s=10.0)))
        refused_unsigned = fleet.refused_unsigned()
        r = fly(RunRequest(mission=m, connect=urls, mode="expected", signing_key=KEY))
    finally:
        fleet.stop()
    assert refused_unsigned > 0   # the unsigned planner's commands (and heartbeats) were dropped
    assert r.steps == 10 and all(v.took_off and v.flew_guided and v.final_mode == "RTL" for v in r.vehicles)
    for v in r.vehicles:  # every frame the planner took was signed by the fleet: nothing refused as unsigned
        assert v.rejected_frames.get("unsigned", 0) == 0 and v.rejected_frames.get("bad_signature", 0) == 0


def test_a_long_running_sender_is_not_taken_for_a_recording():
    """pymavlink adds 10 us per signed frame; a sender that has run for minutes must still look
    fresh to a receiver that meets its stream only now (keep_timestamp_current before packing)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from sarplanner.wire.signing import FrameAuthenticator, enable_signing, keep_timestamp_current

    t0 = 1.8e9
    stale, current = (mavlink.MAVLink(None, srcSystem=s, srcComponent=1) for s in (1, 2))
    for mav in (stale, current):
        enable_signing(mav, KEY, now_s=t0)
    later = t0 + 600.0                         # ten minutes on, a receiver starts listening
    keep_timestamp_current(current, now_s=later)
    receiver = FrameAuthenticator(KEY, clock=lambda: later)
    parse = mavlink.MAVLink(None)
    parse.robust_parsing = True

    def frame(mav):
        return parse.parse_char(mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav))

    assert receiver.check(frame(stale)) == "replayed"
    assert receiver.check(frame(current)) is None
