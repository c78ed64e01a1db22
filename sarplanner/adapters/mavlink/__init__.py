"""The pymavlink side of the planner service.

    setpoints.py   pure: heading rate -> guided setpoint per autopilot family (no pymavlink)
    link.py        ``PymavlinkVehicle``: one MAVLink link, its reader and setpoint-stream threads

Nothing is imported here, so ``import sarplanner.adapters.mavlink.setpoints`` stays free of
pymavlink and sockets.
"""
