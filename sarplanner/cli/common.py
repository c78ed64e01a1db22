"""What the commands share: the Typer app, errors and exit codes, loading a mission, the text of the
summaries, the recorders' checks, and the signals that stop a command."""

from __future__ import annotations

import re
import signal
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from sarplanner.errors import MissionError

# rich_markup_mode=None: help texts are plain text, so "[truth]" and "[[vehicles]]" are printed as written.
app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="Coordinated decentralised search for a target lost at sea, over MAVLink.")


err = Console(stderr=True, soft_wrap=True)


class Mode(StrEnum):
    expected = "expected"
    truth = "truth"


def _read_resume(resume: Path, mission: Path, m, given: dict, command: str = "run"):
    """The journal's resume point (exit 2 naming the file when it cannot be resumed), its warnings said."""
    from sarplanner.service.journal import JournalError, read_resume

    try:
        point = read_resume(resume, mission, m, given, command=command)
    except JournalError as exc:
        _fail(str(exc))
    for text in point.warnings():
        err.print(f"warning: {escape(text)}", highlight=False)
    return point


PLANNER_HELP = ("greedy | cooperative | quasi_optimal | horizon | formation | parallel_track | creeping_line | "
                "expanding_square | sector_search (default: the mission's).")  # the registry's names (a test says so)


NODE_PLANNER_HELP = ("greedy | formation | horizon (the planners that run one copy per vehicle; default: the "
                     "mission's).")  # those that declare runs_on_node (a test says so)


def _fail(message: str, code: int = 2) -> NoReturn:
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    raise typer.Exit(code)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"sarplanner {version('sarplanner')}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                                help="Print the version and exit.")] = False) -> None:
    """Coordinated decentralised search for a target lost at sea, over MAVLink."""


SEED_MAX = 2**64 - 1


RECORDING_NAME_MAX = 80


VIEWER_SCHEMES = ("rerun", "rerun+http", "rerun+https")


def recording_name(mission_name: str, stamp: str) -> str:
    """A file name for a recording from the mission's name: only letters, digits, '-', '_' and '.'
    (no separators, no '..', no leading dot), at most RECORDING_NAME_MAX characters."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", mission_name).strip("._-")[:RECORDING_NAME_MAX] or "mission"
    return f"{safe}-{stamp}.rrd"


def _check_sinks(rrd: Path | None, viewer: str | None) -> None:
    """Refuse a recording path we cannot write, or a viewer URL rerun would reject, before any work."""
    if viewer is not None:
        from urllib.parse import urlsplit

        u = urlsplit(viewer)
        if u.scheme not in VIEWER_SCHEMES or not u.hostname:
            _fail(f"--viewer {viewer!r}: expected a Rerun gRPC URL such as rerun+http://127.0.0.1:9876/proxy "
                  f"(schemes {', '.join(s + '://' for s in VIEWER_SCHEMES)})")
    if rrd is None:
        return
    if rrd.is_dir():
        _fail(f"--rrd {rrd}: is a directory; give a file name such as {rrd / 'search.rrd'}")
    try:
        rrd.parent.mkdir(parents=True, exist_ok=True)
        with open(rrd, "ab"):
            pass
    except OSError as exc:
        _fail(f"--rrd {rrd}: cannot write the recording there: {exc.strerror or exc}")


PLAN_THREADS_HELP = ("Nodes that plan at once, in threads: the same decisions for any count, faster with "
                     "many vehicles on a machine with free cores (2 threads on 2 shared cores: 1.1-1.3x).")
RUN_PLAN_PROCESSES_HELP = ("Processes that plan a share of the vehicles beside the service's own (0: none; default: "
                           "one per CPU but one, for 10 vehicles or more): the same decisions for any count.")
RUN_PLAN_THREADS_HELP = ("Nodes that plan at once, in threads (default: one per CPU): the same decisions for any "
                         "count. 100 bundled planes at 1x on 2 cores: step latency median 602-624 ms with 2, "
                         "705-776 ms with 1.")


def _load(path: Path):
    from sarplanner.mission import load_mission

    try:
        return load_mission(path)
    except MissionError as exc:
        _fail(str(exc))


def _progress(total: int, label: str, enabled: bool):
    if not enabled:
        return None, None
    progress = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("P_k {task.fields[P]:.3f}"),
                        TimeElapsedColumn(), console=err, transient=False)
    task = progress.add_task(label, total=total, P=0.0)
    return progress, task


def _mode_text(mode: str, given: bool) -> str:
    other = "truth" if mode == "expected" else "expected"
    return mode if given else f"{mode} (the default; --mode {other} for the other)"


def censored_time_to_detection_s(P: list[float], dt_s: float) -> float:
    """E[min(T, t_K)] = sum_k t_k p_k + (1 - P_K) t_K: the expected time to detection censored at
    the horizon t_K, a lower bound on the MTTD of eq. 10 (which needs P -> 1)."""
    if not P:
        return 0.0
    prev = [0.0, *P[:-1]]
    partial = sum((k + 1) * dt_s * (P[k] - prev[k]) for k in range(len(P)))
    return partial + (1.0 - P[-1]) * len(P) * dt_s


def _time_to_detection_text(P: list[float], dt_s: float) -> str:
    if not P:
        return "no steps"
    return (f"time to detection censored at the horizon, E[min(T, {len(P) * dt_s:g} s)] = "
            f"{censored_time_to_detection_s(P, dt_s):.1f} s (a lower bound on the MTTD: the target is still "
            f"unfound with probability {1.0 - P[-1]:.3f})")


def _summary_figure(rrd: Path | None, title: str):
    """The summary picture's sink when there is a recording (the PNG goes next to it), else None."""
    if rrd is None:
        return None
    from sarplanner.adapters.summary_png import SummaryFigure

    return SummaryFigure(title=title)


def _write_picture(figure, rrd: Path | None) -> Path | None:
    if figure is None or rrd is None:
        return None
    try:
        return figure.write(rrd.with_suffix(".png"))
    except OSError as exc:  # the recording is what matters; say why the picture is missing
        err.print(f"warning: cannot write the summary picture {rrd.with_suffix('.png')}: {escape(str(exc))}",
                  highlight=False)
        return None


class StopSignals:
    """SIGTERM and SIGHUP handled like Ctrl-C for the duration of a search: each is passed on as
    SIGINT, so the search stops the one way it knows (vehicles home, a summary, a closed
    recording). ``exit_code`` is 128 + the first signal received: 130 Ctrl-C, 143 SIGTERM, 129 SIGHUP."""

    HANDLED = (signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, Any] = {}  # what signal.signal returned: a handler, SIG_DFL, ...

    def __enter__(self) -> StopSignals:
        self._previous = {s: signal.signal(s, self._handle) for s in self.HANDLED}
        # a shell starts background jobs (`cmd &`, nohup) with SIGINT ignored; the SIGINT passed on
        # would then be lost and SIGTERM could not stop the search: handle it as Python does by default
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    def _handle(self, signum: int, frame: object) -> None:
        if self.received is None:
            self.received = signum
        signal.raise_signal(signal.SIGINT)

    @property
    def exit_code(self) -> int:
        return 128 + (self.received or signal.SIGINT)

    def name(self) -> str:
        return signal.Signals(self.received or signal.SIGINT).name


def _serve_until_interrupted(recorder) -> None:
    import time

    err.print("Serving the recording to the web viewer; Ctrl-C to stop.", highlight=False)
    try:
        with StopSignals():  # SIGTERM too: the viewer's server must not outlive us
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        recorder.close()


def _fence_text(counts: dict[str, dict[str, int]]) -> str:
    """How often the geofence changed each vehicle's rate (moved to the nearest allowed one; turned away
    hardest when none was allowed), for the text summaries."""
    said = [f"moved {c['moved']} of {name}'s heading rates to the nearest allowed one"
            + (f" and turned it away hardest {c['turned_away']} time(s) (no rate allowed)" if c["turned_away"] else "")
            for name, c in counts.items() if c["moved"] or c["turned_away"]]
    return "geofence: " + ("; ".join(said) if said else "no planned heading rate needed changing")


def _horizon_on_the_wall_clock(m, planner: str | None, speedup: float, *, nodes_here: int):
    """The horizon planner's budget per step is a fraction of dt_s / speedup of wall time: give it the
    clock and the speedup the vehicles fly at, the fraction shared by the nodes in this process."""
    if (planner or m.planner) != "horizon":
        return m
    import dataclasses
    import time

    from sarplanner.planning import HorizonPlanner
    h = m.planner_options.get("horizon", {})
    share = h.get("budget_fraction", HorizonPlanner().budget_fraction) / nodes_here
    return dataclasses.replace(m, planner_options={**m.planner_options, "horizon": {
        **h, "speedup": speedup, "clock": time.perf_counter, "budget_fraction": share}})
