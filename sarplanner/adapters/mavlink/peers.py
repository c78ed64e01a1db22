"""``UdpPeers``: the search nodes' messages between node processes over UDP MAVLink.

One UDP socket per node, bound to its listen address. Every node message goes out as MAVLink 2
``TUNNEL`` frame(s) (node_codec.py; source system = this node's vehicle sysid, source component
191 MAV_COMP_ID_ONBOARD_COMPUTER, target 0/0), one frame per datagram, signed with the team's
key (signing.py), to every peer address (broadcast). A message addressed to one node (a
request, or the observations re-sent in answer to one) goes to that node alone once its address
is known; until then it is broadcast, and a request is ignored by the nodes it is not for (the
codec carries its target).

Frames arrive from anyone; only the team's count. A frame is refused, counted by reason in
``rejected`` and never raised, unless it is: well formed; signed with the team key and fresh
(not a replay); a node message of this mission from a node's vehicle system and the onboard
computer component, not our own echo; valid in every field (node_codec.py ``NodeLimits``); an
advert or request only in its sender's own frames (an observation may be relayed by any team
member, who signed the frame); within its sender's rate (a token bucket per node) and room in
the bounded inbox. A peer's address is learnt from (and follows) its own authenticated frames
only, so nobody can redirect a node's traffic by claiming a name.

Fault injection on send (``LinkFaults``, for ``--network lossy:...`` over real sockets): each frame
to each peer is dropped with probability ``loss``, sent twice with probability ``dup``, and each
copy is delayed uniformly within ``delay_s`` wall seconds; a partition cuts the frames to peers
of the other group while ``clock()`` (the search's seconds) is inside it, once a peer's name is
known from a frame it sent. (A duplicate carries the same signing timestamp, so the receiver
refuses it as replayed: the repair protocol does not need it.)

One daemon thread receives (select with a short timeout) and sends the delayed frames when due;
the owner drains decoded messages with ``poll()`` from its own loop. ``counters()`` gives bytes
and frames on the wire both ways, for bandwidth, and the refused frames by reason.
"""

from __future__ import annotations

import heapq
import itertools
import os
import queue
import select
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sarplanner.adapters.mavlink.node_codec import NODE_TYPES, TUNNEL_PAYLOAD_MAX, NodeCodec, NodeCodecError  # noqa: E402
from sarplanner.adapters.mavlink.transport import parse_connection  # noqa: E402
from sarplanner.network.bus import LinkFaults  # noqa: E402
from sarplanner.network.observation import Observation, OperatorInput  # noqa: E402
from sarplanner.network.sync import Message  # noqa: E402
from sarplanner.wire.mavlink_frames import FrameParser  # noqa: E402
from sarplanner.wire.signing import FrameAuthenticator, enable_signing, keep_timestamp_current  # noqa: E402

MAV_COMP_ID_ONBOARD_COMPUTER = 191
Address = tuple[str, int]


def parse_address(text: str) -> Address:
    """``udp:HOST:PORT``, ``udpout:HOST:PORT``, ``udpin:HOST:PORT`` or ``HOST:PORT`` (parse_connection)."""
    try:
        spec = parse_connection(text, bare="udpin")
    except ValueError:
        spec = None
    if spec is None or spec.kind not in ("udpin", "udpout"):
        raise ValueError(f"not a UDP address (HOST:PORT or udp:HOST:PORT): {text!r}")
    return spec.host, spec.port


def tunnel_frames(codec: NodeCodec, mav: mavlink.MAVLink, message: Message, to: str | None = None) -> list[bytes]:
    """The MAVLink 2 TUNNEL frames (bytes on the wire) that carry one node message."""
    frames = []
    for payload_type, data in codec.encode(message, to):
        padded = list(data) + [0] * (TUNNEL_PAYLOAD_MAX - len(data))
        keep_timestamp_current(mav)
        frames.append(mav.tunnel_encode(0, 0, payload_type, len(data), padded).pack(mav))
    return frames


def node_mavlink(sysid: int, key: bytes | None = None) -> mavlink.MAVLink:
    """An encoder for a node's frames: its vehicle's system id, the onboard-computer component,
    signing with the team key when given."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=MAV_COMP_ID_ONBOARD_COMPUTER)
    if key is not None:
        enable_signing(mav, key)
    return mav


REJECT_REASONS = ("malformed", "unsigned", "bad_signature", "replayed", "not_node_traffic", "unknown_source",
                  "own_echo", "invalid", "wrong_sender", "rate_limited", "queue_full")


@dataclass(frozen=True, slots=True, kw_only=True)
class InputLimits:
    """Bounds on what one node takes in: a token bucket of messages per peer (wall seconds) and
    the inbox the search loop drains. Generous for the protocol (an answer to a request is at
    most 64 observations), far below what a flood would need."""

    rate_per_s: float = 400.0
    burst: float = 800.0
    inbox: int = 4096


class TokenBucket:
    def __init__(self, rate_per_s: float, burst: float, clock: Callable[[], float]):
        self.rate, self.burst, self._clock = rate_per_s, burst, clock
        self.tokens, self._last = burst, clock()

    def take(self) -> bool:
        now = self._clock()
        self.tokens = min(self.burst, self.tokens + (now - self._last) * self.rate)
        self._last = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class UdpPeers:
    def __init__(self, name: str, codec: NodeCodec, listen: Address | str, peers: Sequence[Address | str], *,
                 key: bytes, faults: LinkFaults | None = None, seed: int = 0,
                 clock: Callable[[], float] | None = None, limits: InputLimits | None = None,
                 wall_clock: Callable[[], float] = time.monotonic):
        self.name = name
        self.codec = codec
        self.sysid = codec.sysid_of[name]
        self.faults = faults or LinkFaults()
        self.peers = [parse_address(p) if isinstance(p, str) else p for p in peers]
        self._clock = clock or (lambda: 0.0)
        self._rng = np.random.default_rng(seed)
        self._rng_lock = threading.Lock()
        self._mav = node_mavlink(self.sysid, key)
        self._auth = FrameAuthenticator(key)
        self.limits = limits or InputLimits()
        self._buckets = {n: TokenBucket(self.limits.rate_per_s, self.limits.burst, wall_clock)
                         for n in codec.sysid_of if n != name}
        self._enc_lock = threading.Lock()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(parse_address(listen) if isinstance(listen, str) else listen)
        self.address: Address = self._sock.getsockname()
        self._inbox: queue.Queue[tuple[Message, str | None]] = queue.Queue(maxsize=self.limits.inbox)
        self._delayed: list[tuple[float, int, bytes, Address]] = []
        self._delayed_lock = threading.Lock()
        self._counter = itertools.count()
        self._parser = FrameParser()  # one frame per datagram: nothing carries over between datagrams
        self._names_by_address: dict[Address, str] = {}
        self._address_of: dict[str, Address] = {}
        self._stop = threading.Event()
        self.opened_wall_s = time.monotonic()
        self.bytes_sent = self.frames_sent = self.bytes_received = self.frames_received = 0
        self.messages_sent = self.messages_received = 0      # node messages (before framing / after decoding)
        self.dropped = self.duplicated = self.not_for_us = self.send_errors = 0
        self.rejected: Counter[str] = Counter(dict.fromkeys(REJECT_REASONS, 0))  # fixed keys: read from other threads
        self._thread = threading.Thread(target=self._loop, name=f"peers-{name}", daemon=True)
        self._thread.start()

    # -- sending -------------------------------------------------------------------------------
    def send(self, message: Message, to: str | None = None) -> None:
        """Broadcast one node message (a request carries its target ``to``) to every peer."""
        with self._enc_lock:
            frames = tunnel_frames(self.codec, self._mav, message, to)
        self.messages_sent += 1
        now = time.monotonic()
        address = self._address_of.get(to) if to is not None else None
        targets = [address] if address is not None else self.peers
        for frame in frames:
            for peer in targets:
                for delay in self._fate(peer):
                    if delay <= 0.0:
                        self._sendto(frame, peer)
                    else:
                        with self._delayed_lock:
                            heapq.heappush(self._delayed, (now + delay, next(self._counter), frame, peer))

    def _fate(self, peer: Address) -> list[float]:
        """The delays of the copies of one frame to one peer (empty: dropped): LinkFaults.fate."""
        with self._rng_lock:
            delays = self.faults.fate(self._rng, self.name, self._names_by_address.get(peer), self._clock())
        if not delays:
            self.dropped += 1
        self.duplicated += max(0, len(delays) - 1)
        return delays

    def _sendto(self, frame: bytes, peer: Address) -> None:
        try:
            self._sock.sendto(frame, peer)
        except OSError:
            self.send_errors += 1  # a peer not up yet (ICMP unreachable) or gone; the protocol re-sends
            return
        self.frames_sent += 1
        self.bytes_sent += len(frame)

    # -- receiving -----------------------------------------------------------------------------
    def poll(self) -> list[tuple[Message, str | None]]:
        """The node messages received since the last call, each with its addressee (None: all)."""
        out = []
        while True:
            try:
                out.append(self._inbox.get_nowait())
            except queue.Empty:
                return out

    def _loop(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            due = []
            with self._delayed_lock:
                while self._delayed and self._delayed[0][0] <= now:
                    due.append(heapq.heappop(self._delayed))
                wait = min(0.01, max(0.0, self._delayed[0][0] - now)) if self._delayed else 0.01
            for _, _, frame, peer in due:
                self._sendto(frame, peer)
            try:
                readable, _, _ = select.select([self._sock], [], [], wait)
            except (OSError, ValueError):
                return  # closed
            if not readable:
                continue
            try:
                data, source = self._sock.recvfrom(65535)
            except OSError:
                continue  # ICMP port unreachable from an earlier send, or closed
            self.receive_datagram(data, source)

    def receive_datagram(self, data: bytes, source: Address) -> None:
        """Handle one datagram as if it came from ``source`` (the receive thread's work)."""
        self.bytes_received += len(data)
        before = self._parser.bad_frames
        msgs = self._parser.feed(data, datagram=True, keep_unknown=True)  # unknown ids: not node traffic
        self.rejected["malformed"] += self._parser.bad_frames - before
        for msg in msgs:
            self.frames_received += 1
            reason = self._accept(msg, source)
            if reason is not None:
                self.rejected[reason] += 1

    def _accept(self, msg, source: Address) -> str | None:
        """Take one parsed frame into the inbox; the reason it is refused, or None."""
        reason = self._auth.check(msg)
        if reason is not None:
            return reason
        if msg.get_type() != "TUNNEL" or msg.payload_type not in NODE_TYPES:
            return "not_node_traffic"
        src_name = self.codec.name_of.get(msg.get_srcSystem())
        if src_name is None or msg.get_srcComponent() != MAV_COMP_ID_ONBOARD_COMPUTER:
            return "unknown_source"
        if src_name == self.name:
            return "own_echo"
        if not 0 <= msg.payload_length <= TUNNEL_PAYLOAD_MAX:
            return "invalid"
        try:
            message, to = self.codec.decode(msg.payload_type, bytes(msg.payload[:msg.payload_length]))
        except NodeCodecError:
            return "invalid"
        if not isinstance(message, Observation | OperatorInput) and message.sender != src_name:
            return "wrong_sender"  # a relayed observation keeps its sender; an advert or request must not
        if not self._buckets[src_name].take():
            return "rate_limited"
        self._learn_address(src_name, source)
        if to is not None and to != self.name:
            self.not_for_us += 1
            return None
        try:
            self._inbox.put_nowait((message, to))
        except queue.Full:
            return "queue_full"
        self.messages_received += 1
        return None

    def _learn_address(self, name: str, address: Address) -> None:
        """A peer's address: where its latest authenticated frame came from."""
        old = self._address_of.get(name)
        if old == address:
            return
        if old is not None:
            self._names_by_address.pop(old, None)
        self._address_of[name] = address
        self._names_by_address[address] = name

    def address_of(self, name: str) -> Address | None:
        return self._address_of.get(name)

    # -- lifecycle and numbers -------------------------------------------------------------------
    def pending(self) -> int:
        with self._delayed_lock:
            return len(self._delayed)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> UdpPeers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def counters(self, vehicle_s: float | None = None) -> Mapping[str, Any]:
        """Wire bytes and frames, node messages, faults; per second of wall time since opening
        and, given ``vehicle_s``, per second of vehicle time."""
        wall_s = time.monotonic() - self.opened_wall_s
        base: dict[str, Any] = {"bytes_sent": self.bytes_sent, "frames_sent": self.frames_sent,
                "messages_sent": self.messages_sent,
                "bytes_received": self.bytes_received, "frames_received": self.frames_received,
                "messages_received": self.messages_received, "dropped": self.dropped,
                "duplicated": self.duplicated, "ignored": sum(self.rejected.values()), "not_for_us": self.not_for_us,
                "send_errors": self.send_errors, "wall_s": wall_s, "vehicle_s": vehicle_s,
                "rejected_frames": {r: self.rejected[r] for r in REJECT_REASONS}}
        for key in ("bytes_sent", "frames_sent", "bytes_received", "frames_received"):
            base[f"{key}_per_wall_s"] = base[key] / wall_s if wall_s > 0 else None
            base[f"{key}_per_vehicle_s"] = base[key] / vehicle_s if vehicle_s else None
        return base
