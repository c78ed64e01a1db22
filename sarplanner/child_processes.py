"""Signals and the processes this program starts (the bundled fleet, the planning processes).

A terminal's Ctrl-C and hang-up reach the whole process group. Only the parent handles them: it
sends the vehicles home through the fleet and then stops its children. So the children ignore
both (``ignore_terminal_signals``). Before the fixes, a fleet that took the KeyboardInterrupt
itself died under the vehicles, and every RTL timed out.

multiprocessing's resource tracker is a child too. It ignores SIGINT and SIGTERM, but not SIGHUP,
and a tracker relaunched after a hang-up raised KeyError tracebacks for what the first one
tracked. ``start_resource_tracker`` starts it, before the first semaphore or process, with SIGHUP
ignored, which it inherits.
"""

from __future__ import annotations

import signal
import threading


def ignore_terminal_signals() -> None:
    """In a child process: leave Ctrl-C and hang-ups to the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)


def start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker ignoring SIGHUP. It is a no-op once the tracker runs,
    and off the main thread, where the handler cannot be set."""
    from multiprocessing import resource_tracker

    if threading.current_thread() is not threading.main_thread():
        return
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        resource_tracker.ensure_running()
    finally:
        signal.signal(signal.SIGHUP, previous)
