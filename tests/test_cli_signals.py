"""Stopping a search from outside: Ctrl-C, SIGTERM and SIGHUP all send the vehicles home, print
the summary and leave a recording that verifies, with exit 130 / 143 / 129; after kill -9 the
recording still opens (it is flushed every step)."""

from __future__ import annotations

import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rerun_cli

ROOT = Path(__file__).resolve().parent.parent
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
FIG9 = ROOT / "missions" / "paper-fig9-ten-uav.toml"
RERUN = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")


def free_udp_base(n: int = 2) -> int:
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        socks = []
        try:
            for i in range(n):
                socks.append(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                socks[-1].bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free UDP ports")


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sarplanner.cli", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def read_until(proc: subprocess.Popen, needle: str, count: int = 1, timeout_s: float = 600.0) -> str:
    """stderr of proc up to the count-th line containing needle (generous: a busy machine)."""
    seen, out = 0, []
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    while seen < count:
        assert time.monotonic() < deadline, "".join(out)[-3000:]
        if not sel.select(timeout=1.0):
            continue
        line = proc.stderr.readline()
        assert line, f"exited {proc.poll()} before {needle!r}:\n" + "".join(out)[-3000:]
        out.append(line)
        seen += needle in line
    return "".join(out)


def verify(rrd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)


@pytest.mark.timeout(900)  # the bundled fleet takes off and transits first: a minute or more on a busy machine
@pytest.mark.parametrize(("sig", "code", "terminal"), [
    (signal.SIGINT, 130, False), (signal.SIGTERM, 143, False), (signal.SIGHUP, 129, False),
    # from a terminal, Ctrl-C and a hang-up reach the whole process group: the bundled fleet's process
    # and (ten vehicles) the planning process too, which must leave them to the service
    (signal.SIGINT, 130, True), (signal.SIGHUP, 129, True),
], ids=["ctrl-c", "sigterm", "sighup", "ctrl-c-in-a-terminal", "terminal-closed"])
def test_a_signal_stops_the_run_like_ctrl_c(tmp_path, sig, code, terminal):
    rrd = tmp_path / "run.rrd"
    source, vehicles = (FIG9, 10) if terminal else (FIG7, 2)
    mission = tmp_path / "long.toml"  # 600 s: still searching (a minute at 10x, more if paced) at the signal
    text = source.read_text()
    duration = next(line for line in text.splitlines() if line.startswith("duration_s = "))
    mission.write_text(text.replace(duration, "duration_s = 600", 1))
    proc = subprocess.Popen([sys.executable, "-m", "sarplanner.cli", "run", str(mission), "--speedup", "10", "--mode",
                             "expected", "--rrd", str(rrd), "--sitl-api-base", str(free_udp_base(vehicles))],
                            cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=terminal)   # its own process group, as a terminal's job
    try:
        before = read_until(proc, "/600  t=")  # the first status line of the search: it is under way
        time.sleep(1.0)
        if terminal:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        out, rest = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    stderr = before + rest
    assert proc.returncode == code, stderr[-3000:]
    assert "interrupted: sending every vehicle home" in stderr
    assert stderr.count("returning to launch") >= vehicles, stderr[-3000:]
    assert "Traceback" not in stderr and "not accepted" not in stderr, stderr[-3000:]
    assert "(interrupted)" in out.splitlines()[0] and "P_" in out, out
    assert int(out.split(" steps of ")[0].split()[-1]) >= 1, out
    v = verify(rrd)
    assert v.returncode == 0, v.stdout + v.stderr
    assert rrd.with_suffix(".png").stat().st_size > 10_000  # the summary picture, of the interrupted search


def test_sigterm_stops_simulate_with_a_complete_recording(tmp_path):
    rrd = tmp_path / "sim.rrd"
    proc = start("simulate", str(FIG9), "--rrd", str(rrd))
    try:
        deadline = time.monotonic() + 300
        while not (rrd.exists() and rrd.stat().st_size > 200_000):  # a few steps are on disk
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()[-2000:]
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143, stderr[-2000:]
    assert "interrupted (SIGTERM)" in stderr and "Traceback" not in stderr
    v = verify(rrd)
    assert v.returncode == 0, v.stdout + v.stderr


def test_after_kill_9_the_recording_still_opens(tmp_path):
    rrd = tmp_path / "killed.rrd"
    proc = start("simulate", str(FIG9), "--rrd", str(rrd))
    try:
        deadline = time.monotonic() + 300
        while not (rrd.exists() and rrd.stat().st_size > 200_000):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()[-2000:]
            time.sleep(0.2)
        proc.kill()
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    printed = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=120)
    # everything flushed before the kill is readable: the start, and steps of the search
    assert "metrics/detection/P_k" in printed.stdout, printed.stdout[-2000:] + printed.stderr[-2000:]
    assert "map/enu/vehicles" in printed.stdout
