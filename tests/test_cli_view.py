"""``sarplanner view RECORDING``: serves an existing recording to the browser viewer on 127.0.0.1
only, and stops (with its rerun server) on Ctrl-C or SIGTERM; a file that is not a recording is
refused."""

from __future__ import annotations

import contextlib
import os
import selectors
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listeners(port: int) -> set[str]:
    """The local addresses listening on TCP port (from /proc/net/tcp: state 0A is LISTEN)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state == "0A":
            found.add(socket.inet_ntoa(bytes.fromhex(addr)[::-1]))
    return found


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    rrd = tmp_path_factory.mktemp("view") / "fig7.rrd"
    r = subprocess.run([sys.executable, "-m", "sarplanner.cli", "simulate", str(FIG7), "--rrd", str(rrd), "--json"],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return rrd


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_view_serves_a_recording_on_loopback_and_stops(recording, stop):
    grpc, web = free_tcp_port(), free_tcp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sarplanner.cli", "view", str(recording), "--grpc-port", str(grpc),
                             "--web-port", str(web)], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)  # its rerun server joins its group
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        assert sel.select(timeout=300), "view printed nothing"
        first = proc.stdout.readline()
        assert first.startswith(f"Serving {recording} on 127.0.0.1; open http://127.0.0.1:{web}/?url="), first
        assert f"127.0.0.1%3A{grpc}" in first
        assert listeners(grpc) == {"127.0.0.1"} and listeners(web) == {"127.0.0.1"}
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read(4096).lower()
        proc.send_signal(stop)
        proc.communicate(timeout=60)
        assert proc.returncode == 0, proc.returncode  # stopping is how a view ends
        deadline = time.monotonic() + 30
        while listeners(grpc) or listeners(web):  # the rerun server went with it
            assert time.monotonic() < deadline, "the rerun server is still listening"
            time.sleep(0.2)
    finally:  # whatever failed, leave no viewer behind: the whole group, rerun server included
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.communicate()


def test_a_sigterm_right_after_serving_is_announced_stops_the_view_cleanly(recording, tmp_path):
    """Seen once on a busy machine: SIGTERM sent as soon as "Serving" was read came before the
    handlers and killed the view (exit -15). A browser that takes its time to start (BROWSER: a
    script that sleeps) holds the view right after the announcement, where that SIGTERM lands."""
    browser = tmp_path / "slow-browser"
    pid_file = tmp_path / "browser.pid"
    browser.write_text(f"#!/bin/sh\necho $$ > {pid_file}\nexec sleep 20 >/dev/null 2>&1\n")  # off the view's pipes
    browser.chmod(0o755)
    grpc, web = free_tcp_port(), free_tcp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sarplanner.cli", "view", str(recording), "--grpc-port", str(grpc),
                             "--web-port", str(web), "--open-browser"], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, env={**os.environ, "BROWSER": str(browser)})
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        assert sel.select(timeout=300), "view printed nothing"
        assert proc.stdout.readline().startswith(f"Serving {recording}")
        time.sleep(1.0)  # the second line is out and the browser is starting
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
        assert proc.returncode == 0, proc.returncode
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.communicate()
        if pid_file.exists():  # the browser may run in a session of its own
            with contextlib.suppress(ProcessLookupError, ValueError):
                os.kill(int(pid_file.read_text()), signal.SIGKILL)


def test_view_refuses_what_is_not_a_recording(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sarplanner.cli", "view", str(FIG7)], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 2 and "not a Rerun recording" in r.stderr
    r = subprocess.run([sys.executable, "-m", "sarplanner.cli", "view", str(tmp_path / "none.rrd")],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and "cannot read the recording" in r.stderr


def _children(pid: int) -> list[int]:
    """The processes whose parent is pid (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError, ValueError, IndexError):
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting for its reaper)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def test_a_view_killed_outright_takes_its_rerun_server_with_it(recording):
    """SIGKILL leaves the view no time to stop its server (in a session of its own): the kernel ends it."""
    grpc, web = free_tcp_port(), free_tcp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sarplanner.cli", "view", str(recording), "--grpc-port", str(grpc),
                             "--web-port", str(web)], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    servers: list[int] = []
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        assert sel.select(timeout=300), "view printed nothing"
        assert proc.stdout.readline().startswith(f"Serving {recording}")
        servers = _children(proc.pid)
        assert len(servers) == 1 and listeners(grpc) == {"127.0.0.1"}
        assert os.getsid(servers[0]) != os.getsid(proc.pid)  # its own session: killpg of the view misses it
        proc.kill()
        proc.communicate(timeout=60)
        deadline = time.monotonic() + 30
        while listeners(grpc) or listeners(web) or _alive(servers[0]):
            assert time.monotonic() < deadline, "the rerun server outlived its view"
            time.sleep(0.2)
    finally:
        for pid in servers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.communicate()
