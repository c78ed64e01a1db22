"""Helpers for the sitl integration tests: free loopback ports and a pymavlink ground station."""

from __future__ import annotations

import os
import socket
import time

os.environ["MAVLINK20"] = "1"

import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from sitl import Fleet, FleetConfig, PortLayout  # noqa: E402

M = mavutil.mavlink


def free_port(kind=socket.SOCK_DGRAM, span: int = 0) -> int:
    """A loopback port (and, with span, also port + span) that is free right now."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if span == 0 or port + span > 65535:
            if span == 0:
                return port
            continue
        try:
            with socket.socket(socket.AF_INET, kind) as s2:
                s2.bind(("127.0.0.1", port + span))
            return port
        except OSError:
            continue
    raise RuntimeError("no free port pair")


class Gcs:
    """A pymavlink ground station (sysid 246, compid 190) with blocking helpers and generous timeouts."""

    def __init__(self, url: str, target: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=246, source_component=190)
        self.target = target

    def wait(self, mtype, timeout=10.0, cond=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=mtype, blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == self.target and (cond is None or cond(m)):
                return m
        return None

    def heartbeat(self, timeout=10.0):
        # the autopilot's, not the payload component's
        return self.wait("HEARTBEAT", timeout, lambda m: m.get_srcComponent() == 1)

    def command(self, cmd, *params, timeout=5.0) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, 1, cmd, 0, *p)
        ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def command_int(self, cmd, frame, p1, p2, p3, p4, x, y, z, timeout=5.0) -> int | None:
        self.conn.mav.command_int_send(self.target, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)
        ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def px4_fleet_factory():
    fleets = []

    def make(**kw):
        api = free_port()
        ports = PortLayout.free(api_base=api, gcs_port=kw.pop("gcs_port", None))
        fleet = Fleet(FleetConfig(ports=ports, **kw)).start()
        fleets.append(fleet)
        return fleet, api

    yield make
    for f in fleets:
        f.stop()


@pytest.fixture
def gcs_factory():
    conns = []

    def make(url, target=1):
        g = Gcs(url, target)
        conns.append(g)
        return g

    yield make
    for g in conns:
        g.close()
