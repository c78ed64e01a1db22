"""Engines that run a campaign's tasks: a local process pool, or Ray tasks (local runtime or a cluster).

Both run the same function, ``execute``, on the same (task, mission text, jitter): the rows are
identical trial for trial, whatever engine ran them. Each finished task goes to ``on_result`` in
the driver, which appends it to the store at once. Missions travel as their TOML text, so a worker
on another machine needs sarplanner installed but not the mission files.

A worker that dies costs only the tasks it held: Ray retries them (``max_retries``); the local
engine starts a new pool and resubmits the unfinished tasks, at most ``max_retries`` times.
"""

from __future__ import annotations

import functools
import logging
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context

from sarplanner.errors import SarplannerError
from sarplanner.sim.campaign import Jitter, Task, run_task

ENGINES = ("local", "ray")
OnResult = Callable[[Task, dict], None]


class EngineError(SarplannerError):
    """An engine that could not run the campaign (Ray missing, workers dying past the retries)."""


@functools.lru_cache(maxsize=8)
def _mission(text: str, source: str):
    from sarplanner.mission import parse_mission

    return parse_mission(tomllib.loads(text), source=source)


def execute(task: Task, mission_text: str, source: str, jitter: Jitter) -> dict:
    """Run one task in a worker; the same on every engine."""
    m = _mission(mission_text, source)
    return run_task(task, m.scenario(), lambda: m.make_planner(task.planner), jitter, time.perf_counter)


def _execute_packed(args) -> dict:
    return execute(*args)


def run_local(tasks: Sequence[Task], missions: Mapping[str, tuple[str, str]], jitter: Jitter, *, workers: int,
              on_result: OnResult, max_retries: int = 3) -> None:
    """``missions`` maps a mission name to (TOML text, source name). Spawned workers (no fork of a
    driver that has threads)."""
    remaining = list(tasks)
    attempts = 0
    ctx = get_context("spawn")
    while remaining:
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {pool.submit(_execute_packed, (t, *missions[t.mission], jitter)): t for t in remaining}
            try:
                pending = set(futures)
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in finished:
                        task = futures[f]
                        row = f.result()
                        remaining.remove(task)
                        on_result(task, row)
            except BrokenProcessPool:
                attempts += 1
                if attempts > max_retries:
                    raise EngineError(f"a worker process died {attempts} times; {len(remaining)} task(s) "
                                      "not run") from None
            except BaseException:  # interrupted: the tasks under way are not waited for, their workers end now
                for process in list(getattr(pool, "_processes", {}).values()):  # public only from Python 3.14
                    process.terminate()
                pool.shutdown(wait=False, cancel_futures=True)
                raise


def run_ray(tasks: Sequence[Task], missions: Mapping[str, tuple[str, str]], jitter: Jitter, *, workers: int,
            on_result: OnResult, address: str | None = None, max_retries: int = 3) -> None:
    """On the cluster at ``address``, or a local Ray runtime of ``workers`` CPUs bound to 127.0.0.1 with no
    dashboard. At most a few tasks per CPU are in flight, so a 10,000-trial campaign does not queue
    10,000 objects at once."""
    try:
        import ray
    except ImportError:
        raise EngineError("--engine ray needs Ray: pip install 'sarplanner[ray]'") from None
    started = not ray.is_initialized()
    if started:
        try:
            if address:
                ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
                         logging_level=logging.WARNING)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EngineError(f"cannot start or reach Ray{f' at {address}' if address else ''}: {exc}") from None
    try:
        remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(execute)
        texts = {name: (ray.put(text), source) for name, (text, source) in missions.items()}
        window = max(2, 2 * int(ray.cluster_resources().get("CPU", workers)))
        queue = list(reversed(tasks))
        pending: dict = {}
        while queue or pending:
            while queue and len(pending) < window:
                t = queue.pop()
                text_ref, source = texts[t.mission]
                pending[remote.remote(t, text_ref, source, jitter)] = t
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                task = pending.pop(ref)
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise EngineError(f"task {task.key} failed after {max_retries} retries: {exc}") from None
                on_result(task, row)
    finally:
        if started:
            ray.shutdown()
