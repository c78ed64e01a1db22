"""The shared reader and streamer (link_io.py): every link is served by the same two threads, a link's
failure stays its own, and remove() returns only once the link's code is no longer running."""

from __future__ import annotations

import socket
import threading
import time

from sarplanner.adapters.mavlink.link_io import SharedLinkIo


class FakeLink:
    def __init__(self, name: str, *, period_s: float = 0.02, fail: bool = False, hold_s: float = 0.0):
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.period_s, self.fail, self.hold_s = period_s, fail, hold_s
        self.datagrams = 0
        self.ticks = 0
        self.running = threading.Event()
        self.threads: set[str] = set()

    def read_socket(self):
        return self.sock

    def read_ready(self) -> None:
        self.threads.add(threading.current_thread().name)
        if self.fail:
            raise RuntimeError("a bug in one link")
        while True:
            try:
                self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.datagrams += 1

    def stream_tick(self, now: float) -> float:
        self.threads.add(threading.current_thread().name)
        self.running.set()
        time.sleep(self.hold_s)
        self.ticks += 1
        return self.period_s


def _until(cond, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_forty_links_are_read_and_streamed_by_two_threads_and_a_failing_one_stays_alone():
    io = SharedLinkIo()
    links = [FakeLink(f"l{i}") for i in range(40)]
    bad = FakeLink("bad", fail=True)
    before = threading.active_count()
    for link in [*links, bad]:
        io.add(link, read=True)
    assert threading.active_count() - before == 2
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for _ in range(3):
            for link in [*links, bad]:
                tx.sendto(b"x" * 20, link.sock.getsockname())
        assert _until(lambda: all(link.datagrams == 3 for link in links))
    assert _until(lambda: all(link.ticks >= 5 for link in links))   # 20 ms ticks, every link
    assert {n for link in links for n in link.threads} == {"mavlink-reader", "mavlink-streamer"}
    assert bad.ticks > 0 and all(t.is_alive() for t in io.threads)
    for link in [*links, bad]:
        io.remove(link)
        link.sock.close()


def test_remove_waits_for_a_call_in_flight_and_then_the_link_is_left_alone():
    io = SharedLinkIo()
    slow = FakeLink("slow", hold_s=0.3, period_s=0.01)
    io.add(slow, read=False)
    assert slow.running.wait(5.0)
    t0 = time.monotonic()
    io.remove(slow)
    ticks = slow.ticks
    assert ticks >= 1                       # the tick that was running had finished when remove returned
    time.sleep(0.2)
    assert slow.ticks == ticks and not io.serves(slow)
    assert time.monotonic() - t0 < 5.0
    slow.sock.close()
