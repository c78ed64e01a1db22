"""Bundled fake autopilots: kinematic UAVs that MAVLink clients accept as PX4 or ArduPilot.

This package is a *vehicle*, not part of the planner: it imports ``sarplanner.core`` (kinematics,
sensor model, geodesy, drift) and ``sarplanner.wire`` (the payload report's TUNNEL format and
MAVLink 2 signing, shared with the planner) and nothing else of sarplanner, so a real SITL or
aircraft can replace it unchanged (tests/test_layering.py checks it).

Layout (pure logic first, I/O last):

    airframe.py        fixed-wing and multicopter kinematics, one guidance command per step
    personality.py     PX4 / ArduPilot heartbeat identity, mode tables and encodings
    autopilot.py       the mode/arming/failsafe state machine (no sockets, no clocks)
    setpoints.py       SET_POSITION_TARGET_* and guided commands -> airframe guidance
    commands.py        COMMAND_LONG / COMMAND_INT -> autopilot calls and MAV_RESULT codes
    telemetry.py       vehicle state -> MAVLink messages, message-interval scheduling
    payload.py         the payload-simulator component: hidden truth + sensor model -> observations
    links.py           UDP and TCP transports with a garbage-tolerant MAVLink parser
    vehicle.py         one simulated vehicle: autopilot + airframe + telemetry + links
    fleet.py           N vehicles on the PX4 or ArduPilot port layout, one thread, start()/stop()
    fleet_process.py   the same fleet in a process of its own (what `sarplanner run` starts)
    scenario.py        the subset of a mission TOML the fake vehicles need
    cli.py             ``sarplanner sitl``
"""

__all__ = ["Fleet", "FleetConfig", "PortLayout"]


def __getattr__(name: str):
    # lazy, so that importing one light module of sitl does not load the fleet (pymavlink, numpy)
    if name in __all__:
        from sitl import fleet

        return getattr(fleet, name)
    raise AttributeError(name)
