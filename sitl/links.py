"""Transports of one vehicle: UDP like PX4 SITL, TCP server like ArduPilot SITL.

``UdpLink`` binds a local port and sends to a fixed remote (PX4: 14540+i for the API, 14550 for
ground stations); it also answers whoever writes to it (peers heard in the last 10 s), as PX4
does. ``TcpServerLink`` listens (ArduPilot: 5760+10i) and serves any number of clients, so a
reconnect works. Both parse with the planner's garbage-tolerant MAVLink parser
(sarplanner/wire/mavlink_frames.py): bad CRCs, truncated frames and random bytes are dropped,
never raised. Sockets are non-blocking and polled by the fleet's selector loop.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from sarplanner.wire.mavlink_frames import FrameParser

PEER_TIMEOUT_S = 10.0


@dataclass(slots=True)
class UdpLink:
    remote: tuple[str, int]
    local: tuple[str, int] = ("127.0.0.1", 0)
    sock: socket.socket = field(init=False)
    _peers: dict = field(default_factory=dict)
    _parsers: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(self.local)
        except OSError as e:
            self.sock.close()
            raise OSError(f"cannot bind UDP {self.local[0]}:{self.local[1]}: {e}") from e
        self.sock.setblocking(False)

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def sockets(self) -> list[socket.socket]:
        return [self.sock]

    def on_readable(self, sock: socket.socket) -> Iterator[tuple[object, object]]:
        """(message, reply_address) for every valid message waiting on the socket."""
        for _ in range(64):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send, etc.
                continue
            self._peers[addr] = time.monotonic()
            parser = self._parsers.setdefault(addr, FrameParser())
            for msg in parser.feed(data, datagram=True):
                yield msg, addr

    def send(self, data: bytes) -> None:
        now = time.monotonic()
        targets = {self.remote}
        for addr, t in list(self._peers.items()):
            if now - t > PEER_TIMEOUT_S:
                del self._peers[addr]
                self._parsers.pop(addr, None)
            else:
                targets.add(addr)
        for addr in targets:
            self.send_to(addr, data)

    def send_to(self, addr, data: bytes) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError:
            pass  # nobody listening yet, or buffer full: telemetry is best effort, as on a radio

    @property
    def bad_frames(self) -> int:
        return sum(p.bad_frames for p in self._parsers.values())

    def close(self) -> None:
        self.sock.close()


@dataclass(slots=True)
class TcpServerLink:
    host: str = "127.0.0.1"
    port: int = 5760
    server: socket.socket = field(init=False)
    clients: dict = field(default_factory=dict)   # socket -> FrameParser
    closed_bad_frames: int = 0

    def __post_init__(self) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((self.host, self.port))
        except OSError as e:
            self.server.close()
            raise OSError(e.errno, f"cannot listen on TCP {self.host}:{self.port}: {e.strerror}") from e
        self.server.listen(4)
        self.server.setblocking(False)

    @property
    def local_port(self) -> int:
        return self.server.getsockname()[1]

    def sockets(self) -> list[socket.socket]:
        return [self.server, *self.clients]

    def on_readable(self, sock: socket.socket) -> Iterator[tuple[object, object]]:
        if sock is self.server:
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients[conn] = FrameParser()
            return
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(sock)
            return
        parser = self.clients.get(sock)
        if parser is None:
            return
        for msg in parser.feed(data):
            yield msg, sock

    def send(self, data: bytes) -> None:
        for sock in list(self.clients):
            self.send_to(sock, data)

    def send_to(self, sock, data: bytes) -> None:
        if sock not in self.clients:
            return
        try:
            sock.send(data)
        except (BlockingIOError, InterruptedError):
            pass  # client too slow: drop this message, like a saturated radio
        except OSError:
            self._drop(sock)

    def _drop(self, sock: socket.socket) -> None:
        parser = self.clients.pop(sock, None)
        if parser is not None:
            self.closed_bad_frames += parser.bad_frames
        try:
            sock.close()
        except OSError:
            pass

    @property
    def bad_frames(self) -> int:
        return self.closed_bad_frames + sum(p.bad_frames for p in self.clients.values())

    def close(self) -> None:
        for sock in list(self.clients):
            self._drop(sock)
        self.server.close()


Link = UdpLink | TcpServerLink
