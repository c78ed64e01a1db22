"""The bundled fleet in a process of its own (sitl/fleet_process.py): it flies like the in-process
fleet, a failure to start reaches the caller, and it never outlives the ground station."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time

import pytest
from pymavlink import mavutil

from sarplanner.mission import load_mission
from sarplanner.service.bundled import bundled_fleet
from sitl.fleet import FleetConfig, PortLayout
from sitl.fleet_process import FleetProcess
from tests.service.test_run_e2e import FIG7, free_udp_base


def _alive(pid: int) -> bool:
    """Running (a zombie, ended but not yet reaped by whoever adopted it, counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def test_run_starts_its_bundled_fleet_in_another_process_that_talks_mavlink():
    fleet = bundled_fleet(load_mission(FIG7), speedup=5.0, payload=False).fleet
    assert isinstance(fleet, FleetProcess)
    with fleet:
        assert fleet.pid is not None and fleet.pid != os.getpid() and _alive(fleet.pid)
        eps = fleet.endpoints()
        assert [e.sysid for e in eps] == [1, 2]
        conn = mavutil.mavlink_connection(eps[1].pymavlink_url, source_system=255)
        try:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=30)
            assert hb is not None and hb.get_srcSystem() == 2
        finally:
            conn.close()
        t0 = fleet.sim_s
        deadline = time.monotonic() + 30
        while fleet.sim_s < t0 + 2.0 and time.monotonic() < deadline:  # its clock is seen from here
            time.sleep(0.02)
        assert fleet.sim_s >= t0 + 2.0
        pid = fleet.pid
    assert not _alive(pid) or _wait_gone(pid)


def _wait_gone(pid: int, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        try:
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            pass
        time.sleep(0.05)
    return not _alive(pid)


def test_a_fleet_that_cannot_start_says_why_in_the_caller():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        cfg = FleetConfig(vehicles=1, ports=PortLayout(api_base=free_udp_base(1), api_local_base=port,
                                                       gcs_port=None))
        fleet = FleetProcess(cfg)
        with pytest.raises(OSError):
            fleet.start()
        assert fleet.pid is None


def test_the_fleet_process_ends_when_the_ground_station_dies():
    """A ground station killed outright (no stop()): its fleet must not go on holding its ports."""
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {os.getcwd()!r})
        from sitl.fleet import FleetConfig, PortLayout
        from sitl.fleet_process import FleetProcess
        f = FleetProcess(FleetConfig(vehicles=1, ports=PortLayout.any_free(1))).start()
        print(f.pid, flush=True)
        os._exit(0)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    child = int(out.stdout.split()[0])
    deadline = time.monotonic() + 20
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(child)


def test_a_vehicle_of_the_fleet_process_can_be_switched_off_and_a_wrong_one_is_refused():
    cfg = FleetConfig(vehicles=2, ports=PortLayout.any_free(2))
    with FleetProcess(cfg) as fleet:
        url = fleet.endpoints()[1].pymavlink_url
        conn = mavutil.mavlink_connection(url, source_system=255)
        try:
            assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=30) is not None
            fleet.kill(2)
            time.sleep(0.5)
            while conn.recv_match(blocking=False) is not None:  # what was on its way
                pass
            assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.5) is None
            with pytest.raises(ValueError, match="no vehicle with system id 7"):
                fleet.kill(7)
            assert fleet.refused_unsigned() == 0  # no signing: nothing refused for it
        finally:
            conn.close()
