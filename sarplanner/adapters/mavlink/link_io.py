"""Two threads that serve every MAVLink link of the process: one reads, one streams.

With a thread per link and direction, a hundred vehicles meant two hundred threads, each waking
about ten times a second to handle a few microseconds of frames. Every wake took the interpreter
lock from the planner between two of its numpy calls and handed it back through the scheduler:
measured on this 2-core machine, 100 links made ``sarplanner run``'s planning 2.3x slower per step
than the same planning in ``simulate`` (bench/perf_run.py; a cProfile of the run's main thread).

Here one reader waits on every datagram link's socket at once and drains whichever are ready, no
more than once per ``READ_BATCH_S`` (the frames of all links that came meanwhile are handled in one
wake), and one streamer runs each link's ``stream_tick`` when it is due, all the ticks due within
``STREAM_SLACK_S`` in one wake. A link's own code (``PymavlinkVehicle.read_ready`` and
``stream_tick``) is unchanged by this: it never raises, and a slow or flooded link gets at most one
drain (256 datagrams) per pass, so the others are served in turn. Stream transports (TCP, serial)
keep a reader thread of their own: their reconnection waits would hold up everyone else.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import select
import socket
import threading
import time
from typing import Protocol

log = logging.getLogger("sarplanner.mavlink")

READ_BATCH_S = 0.01     # at most one reader wake per 10 ms: telemetry waits at most this much longer
STREAM_SLACK_S = 0.003  # ticks due this close together run in one wake
IDLE_WAIT_S = 0.1       # how often the threads look again when there is nothing to do


class LinkIo(Protocol):
    """What a link gives the shared threads (PymavlinkVehicle)."""

    name: str

    def read_socket(self): ...   # the datagram socket to wait on, or None (not a datagram link)

    def read_ready(self) -> None: ...   # drain what arrived; never raises

    def stream_tick(self, now: float) -> float: ...   # send what is due; seconds to the next tick


class SharedLinkIo:
    """The process's reader and streamer threads (started on first use, daemons)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._readers: dict[int, LinkIo] = {}
        self._streams: dict[int, LinkIo] = {}
        self._calls: dict[int, threading.Lock] = {}     # held while a link's code runs (remove waits)
        self._heap: list[tuple[float, int, int]] = []   # (due, order, link id)
        self._order = itertools.count()
        self._wake = threading.Event()
        # the reader waits in select on the links' sockets: remove() wakes it through this pair and
        # waits until it has let go of the removed socket (a closed socket's port stays bound while
        # a select still holds it)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._reader_lists = threading.Condition(self._lock)
        self._lists_made = 0       # socket lists the reader has taken
        self._threads: list[threading.Thread] = []
        self.ticks = 0             # stream ticks run (for tests)

    def add(self, link: LinkIo, *, read: bool) -> None:
        """Serve ``link``: its stream ticks from now on, and its socket too if ``read``."""
        with self._lock:
            key = id(link)
            self._calls[key] = threading.Lock()
            if read:
                self._readers[key] = link
            self._streams[key] = link
            heapq.heappush(self._heap, (time.monotonic(), next(self._order), key))
            if not self._threads:
                for target, name in ((self._read_loop, "mavlink-reader"), (self._stream_loop, "mavlink-streamer")):
                    t = threading.Thread(target=target, name=name, daemon=True)
                    t.start()
                    self._threads.append(t)
        self._wake.set()

    def remove(self, link: LinkIo) -> None:
        """Stop serving ``link``; once this returns its code is not called again (its socket may close)."""
        with self._lock:
            key = id(link)
            self._streams.pop(key, None)
            calls = self._calls.pop(key, None)
            was_read = self._readers.pop(key, None) is not None
            wanted = self._lists_made + 1
        if calls is None or threading.current_thread() in self._threads:
            return
        with calls:   # a call in flight ends first
            pass
        if was_read:
            try:
                self._wake_w.send(b"x")
            except OSError:   # full: the reader is being woken already
                pass
            with self._reader_lists:
                self._reader_lists.wait_for(lambda: self._lists_made >= wanted, timeout=2.0)

    def serves(self, link: LinkIo) -> bool:
        with self._lock:
            return id(link) in self._streams

    @property
    def threads(self) -> list[threading.Thread]:
        return list(self._threads)

    # -- internals --------------------------------------------------------------------------------
    def _call(self, key: int, fn_name: str, *args):
        """``fn_name`` of the link ``key`` if it is still served (else None), under its call lock."""
        with self._lock:
            calls = self._calls.get(key)
        if calls is None:
            return None
        with calls:
            with self._lock:
                link = self._streams.get(key)   # every served link streams; remove() took it off
            if link is None:
                return None
            try:
                return getattr(link, fn_name)(*args)
            except Exception:  # noqa: BLE001 - the link's own code counts its errors; this one is a bug
                log.exception("%s: %s", link.name, fn_name)
                return None

    def _read_loop(self) -> None:
        while True:
            with self._lock:
                socks = {}
                for key, link in self._readers.items():
                    s = link.read_socket()
                    if s is not None and s.fileno() >= 0:
                        socks[s] = key
                self._lists_made += 1
                self._reader_lists.notify_all()
            try:
                ready = select.select([self._wake_r, *socks], [], [], IDLE_WAIT_S)[0]
            except (OSError, ValueError):   # a socket closed as we took the list: look again
                continue
            if self._wake_r in ready:
                try:
                    while self._wake_r.recv(4096):
                        pass
                except OSError:
                    pass
                continue   # a link was removed: take the list again first
            if not ready:
                continue
            started = time.monotonic()
            for s in ready:
                self._call(socks[s], "read_ready")
            # the frames of every link that arrive meanwhile wait for the next pass: one wake for all
            time.sleep(max(0.0, READ_BATCH_S - (time.monotonic() - started)))

    def _stream_loop(self) -> None:
        while True:
            with self._lock:
                due = self._heap[0][0] if self._heap else None
            now = time.monotonic()
            if due is None or due > now + STREAM_SLACK_S:
                self._wake.wait(IDLE_WAIT_S if due is None else min(IDLE_WAIT_S, due - now))
                self._wake.clear()
                continue
            batch = []
            with self._lock:
                while self._heap and self._heap[0][0] <= now + STREAM_SLACK_S:
                    batch.append(heapq.heappop(self._heap)[2])
            for key in batch:
                wait = self._call(key, "stream_tick", now)
                self.ticks += 1
                with self._lock:
                    if key in self._streams:
                        heapq.heappush(self._heap, (now + (wait if wait is not None else IDLE_WAIT_S),
                                                    next(self._order), key))


_shared: SharedLinkIo | None = None
_shared_lock = threading.Lock()


def shared_link_io() -> SharedLinkIo:
    """The process's one SharedLinkIo."""
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = SharedLinkIo()
        return _shared
