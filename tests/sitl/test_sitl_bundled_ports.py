"""Issue 11: the bundled fleet works whatever else is running. With UDP 14540 and 14550 and TCP
5760 held (as QGroundControl, MAVProxy or a PX4/ArduPilot SITL would), a bundled search flies on
ports the OS picks for both sides."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import socket
from pathlib import Path

import pytest

from sarplanner.mission import load_mission
from sarplanner.service.bundled import bundled_fleet
from sarplanner.service.launch import RunRequest, fly

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
HELD = ((socket.SOCK_DGRAM, 14540), (socket.SOCK_DGRAM, 14541), (socket.SOCK_DGRAM, 14550),
        (socket.SOCK_STREAM, 5760), (socket.SOCK_STREAM, 5770))


@contextlib.contextmanager
def hold_usual_ports():
    """Bind the usual MAVLink ports; one already bound by someone else is held just as well."""
    socks = []
    try:
        for kind, port in HELD:
            s = socket.socket(socket.AF_INET, kind)
            try:
                s.bind(("0.0.0.0", port))
                if kind == socket.SOCK_STREAM:
                    s.listen()
                socks.append(s)
            except OSError as e:
                s.close()
                assert e.errno == errno.EADDRINUSE, e
        yield
    finally:
        for s in socks:
            s.close()


def mission(autopilot: str, airframe: str, steps: int):
    m = load_mission(FIG7)
    vehicles = tuple(dataclasses.replace(v, autopilot=autopilot, airframe=airframe) for v in m.vehicles)
    return dataclasses.replace(m, vehicles=vehicles, duration_s=float(steps))


def test_bundled_fleet_picks_free_ports_for_both_sides():
    m = mission("px4", "plane", 5)
    a, b = bundled_fleet(m, payload=False), bundled_fleet(m, payload=False)
    pa, pb = a.fleet.config.ports, b.fleet.config.ports
    assert pa.gcs_port is None and pa.tcp_base == 0 and pa.api_local_base == 0
    assert len(set(pa.api_ports)) == 2 and 14540 not in pa.api_ports and 14550 not in pa.api_ports
    assert not set(pa.api_ports) & set(pb.api_ports)


@pytest.mark.parametrize(("autopilot", "airframe"), [("px4", "copter"), ("ardupilot", "copter")])
def test_a_bundled_search_flies_while_the_usual_ports_are_taken(autopilot, airframe):
    with hold_usual_ports():
        r = fly(RunRequest(mission=mission(autopilot, airframe, 10), mode="expected", speedup=5.0))
    assert r.steps == 10 and len(r.P) == 10
    assert all(v.took_off and v.flew_guided for v in r.vehicles), [v.summary() for v in r.vehicles]
    assert r.P[-1] > 0.0


def test_a_free_port_taken_before_the_link_binds_it_starts_the_fleet_again(monkeypatch):
    # the race a busy machine runs: ports chosen free, then another process binds one before the
    # planner's link does (seen 3 times in 5 runs of 100 vehicles)
    import sarplanner.service.launch as launch
    from sitl.fleet import PortLayout

    squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    squatter.bind(("127.0.0.1", 0))
    taken = squatter.getsockname()[1]
    layouts = []

    def ports(request, vehicles):
        layout = PortLayout.any_free(vehicles)
        if not layouts:   # the first choice: vehicle 2's port is taken by the time it is bound
            layout = dataclasses.replace(layout, api_ports=(layout.api_ports[0], taken))
        layouts.append(layout)
        return layout

    monkeypatch.setattr(launch, "_bundled_ports", ports)
    try:
        r = fly(RunRequest(mission=mission("px4", "copter", 5), mode="expected", speedup=5.0))
    finally:
        squatter.close()
    assert len(layouts) == 2 and taken not in layouts[1].api_ports
    assert r.steps == 5 and all(v.took_off and v.flew_guided for v in r.vehicles), [v.summary() for v in r.vehicles]


def test_a_taken_tcp_base_is_a_clear_error_not_a_traceback(tmp_path):
    """The bundled ArduPilots' TCP servers bind in the fleet's own process: a base another program holds
    (an ArduPilot SITL, MAVProxy) comes back as one line naming the option."""
    import subprocess
    import sys

    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "sarplanner.cli", "run", str(ROOT / "missions" / "demo-no-fly.toml"),
                            "--speedup", "10", "--sitl-tcp-base", str(port), "--no-rrd", "--no-journal"],
                           capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    said = f"the bundled fleet cannot start: [Errno {errno.EADDRINUSE}] cannot listen on TCP 127.0.0.1:{port}"
    assert said in r.stderr, r.stderr
    assert "--sitl-tcp-base" in r.stderr
