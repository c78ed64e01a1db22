"""``sarplanner sitl`` as users run it: a fleet on the ArduPilot layout until SIGTERM; --measure-cpu."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from tests.sitl.conftest import Gcs, free_port

SARPLANNER = Path(sys.executable).with_name("sarplanner")


def test_cli_runs_two_ardupilot_vehicles_until_sigterm():
    base = free_port(kind=socket.SOCK_STREAM, span=10)
    proc = subprocess.Popen([str(SARPLANNER), "sitl", "--vehicles", "2", "--autopilot", "ardupilot",
                             "--airframe", "plane", "--speedup", "5", "--home", "-33.9,151.2,20",
                             "--tcp-base", str(base)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        line = proc.stdout.readline().decode()
        assert f"tcpout://127.0.0.1:{base}" in line
        for i, sysid in enumerate((1, 2)):
            gcs = Gcs(f"tcp:127.0.0.1:{base + 10 * i}", target=sysid)
            try:
                hb = gcs.heartbeat(timeout=15)
                assert hb is not None and hb.type == 1 and hb.autopilot == 3
                pos = gcs.wait("GLOBAL_POSITION_INT", 10)
                assert abs(pos.lat / 1e7 + 33.9) < 1e-3 and abs(pos.lon / 1e7 - 151.2) < 1e-3
                assert abs(pos.alt / 1000 - 20.0) < 0.5
            finally:
                gcs.close()
        os.killpg(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        proc.stdout.close()
        proc.stderr.close()


def test_cli_measure_cpu_prints_json_and_rejects_bad_options():
    api = free_port()
    out = subprocess.run([str(SARPLANNER), "sitl", "--vehicles", "2", "--api-base", str(api),
                          "--gcs-port", "0", "--any-local-ports", "--speedup", "10", "--measure-cpu", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["vehicles"] == 2 and report["errors"] == 0 and report["cpu_s"] > 0
    assert report["vehicle_clock_s"] > 5.0   # ~10 s of vehicle time in ~1 s
    bad = subprocess.run([str(SARPLANNER), "sitl", "--autopilot", "inav"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode != 0 and "px4 or ardupilot" in (bad.stderr + bad.stdout)
