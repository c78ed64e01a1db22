"""MAVProxy (headless, commands on stdin) connects to a fake ArduCopter, shows its mode, arms, GUIDED."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from sitl import Fleet, FleetConfig, PortLayout
from tests.sitl.conftest import free_port

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


class Console:
    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen([sys.executable, str(MAVPROXY), *args], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        self.buf = bytearray()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            data = self.proc.stdout.read1(4096)
            if not data:
                return
            self.buf.extend(data)

    @property
    def text(self) -> str:
        return self.buf.decode(errors="replace")

    def expect(self, needle: str, timeout: float = 30.0, after: int = 0) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            i = self.text.find(needle, after)
            if i >= 0:
                return i
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy never printed {needle!r}; output:\n{self.text}")

    def send(self, line: str) -> int:
        mark = len(self.text)
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()
        return mark

    def close(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=3.0)
                break
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(timeout=2.0)
        for stream in (self.proc.stdin, self.proc.stdout):
            try:
                stream.close()
            except OSError:
                pass


def test_mavproxy_connects_shows_mode_arms_and_switches_to_guided():
    port = free_port(kind=socket.SOCK_STREAM)
    cfg = FleetConfig(autopilot="ardupilot", airframe="copter", ports=PortLayout(tcp_base=port), ready_scale=0.0)
    fleet = Fleet(cfg).start()
    console = Console([f"--master=tcp:127.0.0.1:{port}", "--no-state"])
    try:
        console.expect("online system 1")
        console.expect("STABILIZE>")                     # the prompt is the mode name (ArduCopter boots in it)
        n = len(fleet.vehicles[0].ap.params)
        console.expect(f"Received {n} parameters")       # FTP NAK -> PARAM_REQUEST_LIST fallback
        mark = console.send("arm throttle")
        console.expect("COMPONENT_ARM_DISARM: ACCEPTED", after=mark)
        console.expect("ARMED", after=mark)
        mark = console.send("mode GUIDED")
        console.expect("DO_SET_MODE: ACCEPTED", after=mark)
        console.expect("GUIDED>", after=mark)
        v = fleet.vehicles[0]
        assert v.ap.armed and v.ap.mode.name == "GUIDED"
        mark = console.send("long 31000 1 2 3")          # unknown command, via the escape hatch
        console.expect("UNSUPPORTED", after=mark)
        assert fleet.errors == 0
    finally:
        console.close()
        fleet.stop()
    assert console.proc.returncode is not None
