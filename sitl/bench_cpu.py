"""CPU cost of the fake vehicles while flying: ``python -m sitl.bench_cpu [--seconds 30]``.

For each (autopilot, airframe, speedup) it starts ``sarplanner sitl --measure-cpu`` in a
subprocess, arms and launches every vehicle over MAVLink from here (copters hover, planes
loiter), and prints the subprocess's JSON report (process CPU time / wall time, per vehicle)
as one line each. Not a test: the numbers depend on the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

SARPLANNER = Path(sys.executable).with_name("sarplanner")


def _launch(conn, sysid: int, autopilot: str, airframe: str) -> None:
    m = mavutil.mavlink
    conn.wait_heartbeat(timeout=15)
    if autopilot == "ardupilot" and airframe == "copter":
        conn.mav.command_long_send(sysid, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
    conn.mav.command_long_send(sysid, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(0.2)
    alt = 488.0 + 30.0 if autopilot == "px4" else 30.0
    conn.mav.command_long_send(sysid, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, alt)


def run(autopilot: str, airframe: str, speedup: float, n: int, seconds: float, base: int) -> dict:
    args = [str(SARPLANNER), "sitl", "--vehicles", str(n), "--autopilot", autopilot, "--airframe", airframe,
            "--speedup", str(speedup), "--measure-cpu", str(seconds), "--any-local-ports",
            "--api-base", str(base), "--gcs-port", "0", "--tcp-base", str(base)]
    conns = []
    if autopilot == "px4":  # bind the API ports before the vehicles start sending
        conns = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + i}", source_system=246,
                                            source_component=190) for i in range(n)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)
        if autopilot == "ardupilot":
            conns = [mavutil.mavlink_connection(f"tcp:127.0.0.1:{base + 10 * i}", source_system=246,
                                                source_component=190) for i in range(n)]
        for i, c in enumerate(conns):
            _launch(c, 1 + i, autopilot, airframe)
        end = time.monotonic() + seconds + 10
        while proc.poll() is None and time.monotonic() < end:
            for c in conns:   # keep the client side drained, like a ground station would
                while c.recv_msg() is not None:
                    pass
            time.sleep(0.05)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for c in conns:
            c.close()
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--vehicles", type=int, default=3)
    ap.add_argument("--base-port", type=int, default=26540)
    a = ap.parse_args()
    for autopilot, airframe in (("px4", "copter"), ("ardupilot", "plane")):
        for speedup in (1.0, 10.0):
            print(json.dumps(run(autopilot, airframe, speedup, a.vehicles, a.seconds, a.base_port)), flush=True)


if __name__ == "__main__":
    main()
