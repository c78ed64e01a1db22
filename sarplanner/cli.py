"""The composition root: parse arguments, load the mission, wire the adapters, set exit codes.

Exit codes: 0 success, 1 the search ran but something failed at run time, 2 bad input (a
mission file, an option: refused before anything starts), 128 + N when signal N stopped the
search (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP: each handled like Ctrl-C, see ``StopSignals``).
Each command's options live with the command.
"""

from __future__ import annotations

import json
import re
import signal
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from sarplanner.errors import MissionError, SarplannerError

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


def _load(path: Path):
    from sarplanner.mission import load_mission

    try:
        return load_mission(path)
    except MissionError as exc:
        _fail(str(exc))


@app.command()
def validate(mission: Annotated[Path, typer.Argument(help="Mission file (TOML).")]) -> None:
    """Check a mission file and print what it describes."""
    m = _load(mission)
    typer.echo(f"{m.source}: ok — {m.name}: {len(m.vehicles)} vehicle(s), grid {m.grid.nx} x {m.grid.ny} "
               f"cells of {m.grid.cell_m:g} m, {m.steps} steps of {m.dt_s:g} s, planner {m.planner}, "
               f"motion {type(m.motion).__name__}")


def _progress(total: int, label: str, enabled: bool):
    if not enabled:
        return None, None
    progress = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("P_k {task.fields[P]:.3f}"),
                        TimeElapsedColumn(), console=err, transient=False)
    task = progress.add_task(label, total=total, P=0.0)
    return progress, task


@app.command()
def simulate(
    mission: Annotated[Path, typer.Argument(help="Mission file (TOML).")],
    planner: Annotated[str | None, typer.Option(help=PLANNER_HELP)] = None,
    seed: Annotated[int | None, typer.Option(min=0, max=SEED_MAX,
                                             help="Random seed (truth mode); default: the mission's.")] = None,
    mode: Annotated[Mode | None, typer.Option(help="expected (the default): P_k with no detection; truth: a "
                                                   "hidden target, ends at the first detection.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON summary object.")] = False,
    network: Annotated[str, typer.Option(help="Links between the nodes: reliable, or "
                                              "lossy:loss=0.3,delay_s=0-3,dup=0.05[,partition=T0-T1:uav1+uav2]"
                                              )] = "reliable",
    rrd: Annotated[Path | None, typer.Option(help="Write a Rerun recording to this .rrd file.")] = None,
    viewer: Annotated[str | None, typer.Option(help="Stream to a running Rerun viewer at this gRPC URL, "
                                                    "e.g. rerun+http://127.0.0.1:9876/proxy.")] = None,
    serve_web: Annotated[bool, typer.Option(help="Host the Rerun web viewer on 127.0.0.1 and stream to it "
                                                 "(kept up until Ctrl-C after the run).")] = False,
    rrd_pdf_every: Annotated[int, typer.Option(min=1, help="Record the PDF every N steps.")] = 1,
    export: Annotated[Path | None, typer.Option(help="Write the tracks and planned next segment (KML, GeoJSON), "
                                                     "the final PDF and POD map (GeoTIFF) and a QGroundControl "
                                                     ".plan per vehicle into this folder.")] = None,
    plan_threads: Annotated[int, typer.Option(min=1, max=256, help=PLAN_THREADS_HELP)] = 1,
) -> None:
    """Run the search offline (no sockets, no clocks) and report P_k and the MTTD."""
    from sarplanner.adapters.rerun import make_recorder
    from sarplanner.network import parse_network_spec
    from sarplanner.sim import simulate as run_simulation

    mode_given, mode = mode is not None, mode or Mode.expected
    m = _load(mission)
    try:
        faults = parse_network_spec(network)
    except ValueError as exc:
        _fail(f"--network: {exc}")
    try:
        def make():
            return m.make_planner(planner)

        make()  # fail early on a bad planner name or option
    except (MissionError, TypeError, ValueError) as exc:
        _fail(str(exc))
    _check_sinks(rrd, viewer)
    progress, task = _progress(m.steps, m.name, enabled=not as_json and sys.stderr.isatty())
    state = {"P": 0.0}

    recorder = make_recorder(rrd_path=str(rrd) if rrd else None, viewer=viewer, serve_web=serve_web,
                             pdf_every=rrd_pdf_every)
    if getattr(recorder, "url", None):
        err.print(f"Rerun web viewer: {recorder.url}", highlight=False)

    figure = _summary_figure(rrd, f"{m.name}: simulate, mode {mode.value}")

    def on_event(event) -> None:
        recorder(event)
        if figure is not None:
            figure(event)
        p = getattr(event, "P", None)
        if p is not None:
            state["P"] = p

    def tick(k: int, total: int) -> None:
        if progress:
            progress.update(task, completed=k, P=state["P"])

    signals = StopSignals()
    try:
        if progress:
            progress.start()
        with signals:
            result = run_simulation(m.scenario(), make, mode=mode.value, seed=m.seed if seed is None else seed,
                                    on_event=on_event if (progress or recorder.enabled) else None, progress=tick,
                                    faults=faults, plan_threads=plan_threads)
    except SarplannerError as exc:
        _fail(str(exc), 1)
    except KeyboardInterrupt:
        _fail(f"interrupted ({signals.name()})" + (f"; the recording {rrd} holds the steps done" if rrd else ""),
              signals.exit_code)
    finally:
        if progress:
            progress.stop()
        if not serve_web:
            recorder.close()
        picture = _write_picture(figure, rrd)
    summary = result.summary()
    summary["time_to_detection_censored_s"] = censored_time_to_detection_s(summary["P_k"], m.dt_s)
    if rrd is not None:
        summary["rrd"] = str(rrd)
    if picture is not None:
        summary["png"] = str(picture)
    if export is not None:  # GIS and GCS outputs (sarplanner.adapters.export)
        from sarplanner.adapters.export import export_all

        try:
            summary["export"] = export_all(m, result, export)
        except OSError as exc:
            _fail(f"--export: {exc}", 1)
    if as_json:
        typer.echo(json.dumps(summary))
        return
    P = summary["P_k"]
    typer.echo(f"{m.name}: simulate, mode {_mode_text(summary['mode'], mode_given)}, planner {summary['planner']}, "
               f"{summary['steps']} steps of {m.dt_s:g} s")
    marks = [k for k in (10, 30, 60, 90, 120, 150, 160, 180) if k <= len(P)] + [len(P)]
    typer.echo("  " + "  ".join(f"P_{k} = {P[k - 1]:.3f}" for k in dict.fromkeys(marks)))
    if summary["mode"] == "expected":  # in truth mode the search stops at the detection: its time is the answer
        typer.echo("  " + _time_to_detection_text(P, m.dt_s))
    if not faults.reliable:
        typer.echo(f"  links {network}: {result.network['dropped']} of {result.network['sent']} messages dropped; "
                   f"nodes identical after the links quieted: {result.nodes_identical}; "
                   f"observations lost: {result.observations_lost}")
    if "fence_overruled" in summary:
        typer.echo("  " + _fence_text(summary["fence_overruled"]))
    if summary["mode"] == "truth":
        if result.detected:
            typer.echo(f"  target detected by {result.detected_by} at step {result.detection_step}")
        else:
            typer.echo("  target not detected within the horizon")
    if rrd is not None:
        typer.echo(f"  recording: {rrd} (open it with: rerun {rrd}, or sarplanner view {rrd})")
    if picture is not None:
        typer.echo(f"  summary picture: {picture}")
    if export is not None:
        typer.echo(f"  exported to {export}: " + ", ".join(Path(p).name for p in summary["export"].values()))
    if serve_web:
        _serve_until_interrupted(recorder)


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


def _check_connect(urls: list[str], vehicles: int) -> None:
    from sarplanner.adapters.mavlink.transport import parse_connection

    if urls and len(urls) != vehicles:
        _fail(f"--connect given {len(urls)} times for {vehicles} vehicles: give one per vehicle, in mission order")
    for i, url in enumerate(urls):
        try:
            parse_connection(url)
        except ValueError as exc:
            _fail(f"--connect (vehicle {i + 1}): {exc}")
        if urls.index(url) != i:
            _fail(f"--connect {url!r} given twice (vehicles {urls.index(url) + 1} and {i + 1}): each vehicle needs "
                  "its own endpoint")


def _check_tcp_listening(urls: list[str], timeout_s: float) -> None:
    """A tcp: endpoint where nothing listens is refused at once, not after the heartbeat timeout."""
    import socket

    from sarplanner.adapters.mavlink.transport import parse_connection

    for i, url in enumerate(urls):
        spec = parse_connection(url)
        if spec.kind != "tcp":
            continue
        try:
            with socket.create_connection((spec.host, spec.port), timeout=min(timeout_s, 5.0)):
                pass
        except ConnectionRefusedError:
            _fail(f"--connect {url} (vehicle {i + 1}): connection refused: nothing listens on {spec.host}:"
                  f"{spec.port} (is the autopilot running, on that port?)", 1)
        except OSError:
            pass  # unreachable or slow: the heartbeat wait reports it, with its timeout


def _check_port_bases(api_base: int | None, tcp_base: int | None, vehicles: int) -> None:
    """The bundled fleet uses api_base + i (UDP) and tcp_base + 10 i (TCP) for vehicle i (None: free ports)."""
    if api_base is not None and not 1024 <= api_base <= 65535 - vehicles:
        _fail(f"--sitl-api-base {api_base}: vehicle i uses UDP port base + i, so the base must be in "
              f"1024..{65535 - vehicles} for {vehicles} vehicles")
    if tcp_base and not 1024 <= tcp_base <= 65535 - 10 * vehicles:
        _fail(f"--sitl-tcp-base {tcp_base}: vehicle i uses TCP port base + 10 i, so the base must be 0 (any free "
              f"port) or in 1024..{65535 - 10 * vehicles} for {vehicles} vehicles")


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


@app.command()
def run(
    mission: Annotated[Path, typer.Argument(help="Mission file (TOML).")],
    connect: Annotated[list[str] | None, typer.Option(help="A vehicle's MAVLink endpoint (udpin:0.0.0.0:14540, "
                                                           "tcp:127.0.0.1:5760, /dev/ttyUSB0:57600), once per "
                                                           "vehicle in mission order; default: the mission's "
                                                           "'connect' keys, else the bundled fake autopilots.")] = None,
    planner: Annotated[str | None, typer.Option(help=PLANNER_HELP)] = None,
    seed: Annotated[int | None, typer.Option(min=0, max=SEED_MAX,
                                             help="Seed of the hidden truth (default: the mission's).")] = None,
    mode: Annotated[Mode | None, typer.Option(help="truth (the default): real (or simulated payload / virtual) "
                                                   "detections, ends at the first; expected: every report a miss "
                                                   "(the P_k curve).")] = None,
    backend: Annotated[str, typer.Option(help="pymavlink (PX4 and ArduPilot) or mavsdk (PX4).")] = "pymavlink",
    speedup: Annotated[float, typer.Option(min=0.1, help="Clock speed of the bundled fake fleet; held back while "
                                                         "the planner cannot keep up.")] = 1.0,
    observations: Annotated[str, typer.Option(help="auto | payload (the vehicles' TUNNEL reports) | virtual "
                                                   "(telemetry and a hidden truth).")] = "auto",
    network: Annotated[str | None, typer.Option(help="Links between the in-process nodes: reliable (the "
                                                     "default) or lossy:...")] = None,
    rrd: Annotated[Path | None, typer.Option(help="Recording path (default runs/<mission>-<time>.rrd).")] = None,
    no_rrd: Annotated[bool, typer.Option("--no-rrd", help="Do not record.")] = False,
    journal_path: Annotated[Path | None, typer.Option("--journal", help="Write the crash-safe journal of the "
                                                      "search there (default: next to the recording, "
                                                      "runs/<mission>-<time>.journal).")] = None,
    no_journal: Annotated[bool, typer.Option("--no-journal", help="Do not write a journal.")] = False,
    resume: Annotated[Path | None, typer.Option(help="Go on with the search of this journal (after a crash or "
                                                     "Ctrl-C): its belief rebuilt and checked by hash, the "
                                                     "vehicles back at their poses of its last step, and the "
                                                     "journal continued.")] = None,
    viewer: Annotated[str | None, typer.Option(help="Also stream to a running Rerun viewer at this URL.")] = None,
    serve_web: Annotated[bool, typer.Option(help="Also host the Rerun web viewer on 127.0.0.1.")] = False,
    rrd_pdf_every: Annotated[int, typer.Option(min=1, help="Record the PDF every N steps.")] = 1,
    connect_timeout_s: Annotated[float, typer.Option(min=0.1, help="Wait this long for each heartbeat.")] = 30.0,
    sitl_api_base: Annotated[int | None, typer.Option(help="Bundled PX4 fleet: vehicle i sends to this UDP "
                                                           "port + i (default: free ports).")] = None,
    sitl_tcp_base: Annotated[int | None, typer.Option(help="Bundled ArduPilot fleet: vehicle i listens on this "
                                                           "TCP port + 10 i (default: free ports).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON summary object.")] = False,
    strict_vehicles: Annotated[bool, typer.Option(help="Refuse (exit 2) a mission that asks a vehicle for more "
                                                       "speed or turn rate than its parameters allow; default: "
                                                       "clamp to what it can fly, with a warning.")] = False,
    signing_key: Annotated[Path | None, typer.Option(help="MAVLink 2 signing on the vehicle links: a key file of "
                                                          "32 bytes (or 64 hex digits), the one set on the "
                                                          "autopilots; unsigned frames are then refused.")] = None,
    on_mode_change: Annotated[str, typer.Option(help="A mode the planner did not command during the search: "
                                                     "take-back (restart guided control, at most 3 times) or "
                                                     "lost (mark the vehicle lost).")] = "take-back",
    plan_threads: Annotated[int, typer.Option(min=1, max=256, help=PLAN_THREADS_HELP)] = 1,
    # --- the operator API (issue 15: service/operator.py, adapters/http_api.py) ---
    api: Annotated[bool, typer.Option(help="Serve the operator API while it flies (POST /sighting, /cleared, "
                                           "/datum; GET /status; the OpenAPI page at /docs); `sarplanner "
                                           "report` is its client.")] = False,
    api_port: Annotated[int | None, typer.Option(min=0, max=65535, help="Port of the operator API (implies --api; "
                                                                        "0: a free one, printed; default 8765).")
                        ] = None,
    api_host: Annotated[str, typer.Option(help="Address the operator API binds (whoever reaches it steers the "
                                               "search: keep it local).")] = "127.0.0.1",
) -> None:
    """Fly the search over MAVLink: the bundled fake autopilots, or real/SITL vehicles with --connect."""
    import time as _time

    from sarplanner.adapters.rerun import make_recorder
    from sarplanner.network import parse_network_spec
    from sarplanner.service.flights import ServiceOptions
    from sarplanner.service.launch import BACKENDS, OBSERVATIONS, RunRequest, fly

    m = _load(mission)
    resume_point = None
    if resume is not None:  # the journal's settings unless given (and then they must be the same)
        from sarplanner.service.journal import JournalError

        if journal_path is not None or no_journal:
            _fail(f"--resume {resume}: continues that journal; leave out --journal and --no-journal")
        resume_point = _read_resume(resume, mission, m, {"planner": planner, "seed": seed, "network": network,
                                                         "mode": mode.value if mode else None})
        planner, seed, network = (resume_point.settings[k] for k in ("planner", "seed", "network"))
        mode = Mode(resume_point.settings["mode"])
        fleet = "the vehicles fly back to" if connect or any(v.connect for v in m.vehicles) else \
            "the bundled fake autopilots are started anew, at"
        err.print(f"resuming {resume} after step {resume_point.step}: {fleet} their poses of that step",
                  highlight=False)
        m = resume_point.mission(m)
    network = network or "reliable"
    mode_given, mode = mode is not None, mode or Mode.truth
    # the vehicles' nodes share this process: each gets its share of the step's budget
    m = _horizon_on_the_wall_clock(m, planner, speedup, nodes_here=len(m.vehicles))
    if backend not in BACKENDS:
        _fail(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if observations not in OBSERVATIONS:
        _fail(f"--observations must be one of {', '.join(OBSERVATIONS)}, got {observations!r}")
    try:
        faults = parse_network_spec(network)
        m.make_planner(planner)
    except (MissionError, TypeError, ValueError) as exc:
        _fail(str(exc))
    _check_connect(connect or [], len(m.vehicles))
    for i, v in enumerate(m.vehicles):  # the mission's own endpoints, when --connect is not given
        if v.connect and not connect:
            from sarplanner.adapters.mavlink.transport import parse_connection

            try:
                parse_connection(v.connect)
            except ValueError as exc:
                _fail(f"{m.source}: vehicles[{i}].connect: {exc}")
    _check_port_bases(sitl_api_base, sitl_tcp_base, len(m.vehicles))
    _check_tcp_listening(list(connect or [v.connect for v in m.vehicles if v.connect]), connect_timeout_s)
    stamp = _time.strftime("%Y%m%d-%H%M%S")
    if rrd is None and not no_rrd:
        rrd = Path("runs") / recording_name(m.name, stamp)
    _check_sinks(None if no_rrd else rrd, viewer)
    journal = None
    if not no_journal:
        from sarplanner.service.journal import JournalError, SearchJournal, header_record

        try:
            if resume_point is not None:
                journal = SearchJournal(resume_point.path, resume=resume_point)
            else:
                where = journal_path or (rrd if rrd is not None and not no_rrd
                                         else Path("runs") / recording_name(m.name, stamp)).with_suffix(".journal")
                journal = SearchJournal(where, header=header_record(m, mission, {
                    "planner": planner or m.planner, "seed": m.seed if seed is None else seed,
                    "mode": mode.value, "network": network}))
        except JournalError as exc:
            _fail(str(exc))
    recorder = make_recorder(rrd_path=None if no_rrd else str(rrd), viewer=viewer, serve_web=serve_web,
                             pdf_every=rrd_pdf_every)
    if getattr(recorder, "url", None):
        err.print(f"Rerun web viewer: {recorder.url}", highlight=False)
    from sarplanner.service.vehicle_watch import ON_MODE_CHANGE
    from sarplanner.wire.signing import SigningKeyError, load_key

    if on_mode_change not in ON_MODE_CHANGE:
        _fail(f"--on-mode-change must be one of {', '.join(ON_MODE_CHANGE)}, got {on_mode_change!r}")
    try:
        key = load_key(signing_key) if signing_key is not None else None
    except SigningKeyError as exc:
        _fail(str(exc))
    inbox, api_server = _operator_api(m, api or api_port is not None, api_host, api_port)
    request = RunRequest(mission=m, planner=planner, seed=m.seed if seed is None else seed, mode=mode.value,
                         connect=tuple(connect or ()), backend=backend, speedup=speedup, observations=observations,
                         faults=faults, options=ServiceOptions(connect_timeout_s=connect_timeout_s,
                                                               strict_vehicles=strict_vehicles,
                                                               on_mode_change=on_mode_change, journal=journal,
                                                               operator=inbox,
                                                               plan_threads=plan_threads),
                         api_base=sitl_api_base, tcp_base=sitl_tcp_base, signing_key=key)

    def status(text: str) -> None:
        err.print(text, highlight=False)

    figure = _summary_figure(None if no_rrd else rrd, f"{m.name}: run over MAVLink, mode {mode.value}")
    sinks = [sink for sink in (recorder if recorder.enabled else None, figure) if sink is not None]
    if inbox is not None:
        sinks.append(inbox.on_event)  # GET /status follows the steps

    def on_event(event) -> None:
        for sink in sinks:
            sink(event)

    signals = StopSignals()
    try:
        with signals:
            result = fly(request, on_event=on_event if sinks else None, on_status=status)
    except SarplannerError as exc:
        # a mission the vehicles cannot fly (--strict-vehicles) is the user's: 2; the vehicles failing: 1
        code = 2 if isinstance(exc, MissionError) else 1
        if as_json:
            typer.echo(json.dumps({"error": str(exc), "exit_code": code}))
        _fail(str(exc), code)
    except KeyboardInterrupt:
        _fail(f"interrupted ({signals.name()}) outside the search (connecting, taking off or going home): "
              "check the vehicles", signals.exit_code)
    finally:
        if inbox is not None and api_server is not None:
            inbox.close()
            api_server.stop()
        if journal is not None:
            journal.close()
        if not serve_web:
            recorder.close()
        picture = _write_picture(figure, None if no_rrd else rrd)
    summary = result.summary()
    if inbox is not None and api_server is not None:
        summary["operator"] = {"api": api_server.url, **inbox.summary()}
    summary["time_to_detection_censored_s"] = censored_time_to_detection_s(summary["P_k"], m.dt_s)
    if rrd is not None and not no_rrd:
        summary["rrd"] = str(rrd)
    if picture is not None:
        summary["png"] = str(picture)
    if journal is not None:
        summary["journal"], summary["belief_sha256"] = journal.summary(), journal.last_sha256
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        P = summary["P_k"]
        typer.echo(f"{m.name}: run over MAVLink, mode {_mode_text(mode.value, mode_given)}, planner "
                   f"{summary['planner']}, {summary['steps']} steps of {m.dt_s:g} s"
                   + (" (interrupted)" if summary["interrupted"] else ""))
        if P:
            typer.echo(f"  P_{len(P)} = {P[-1]:.3f}" + (f"; {_time_to_detection_text(P, m.dt_s)}"
                                                       if mode == Mode.expected else ""))
        if result.detected:
            typer.echo(f"  target detected by {result.detected_by} at step {result.detection_step}")
        for v in summary["vehicles"]:
            typer.echo(f"  {v['name']}: system {v['sysid']} {v['autopilot']} {v['airframe']}, took off "
                       f"{v['took_off']}, guided {v['flew_guided']}, lost {v['lost_count']} time(s), "
                       f"{v['observations']} observations, final mode {v['final_mode']}")
        if m.geofence is not None:
            typer.echo("  " + _fence_text({v["name"]: {k: sum(c[k] for c in v["fence_overruled"].values())
                                                        for k in ("moved", "turned_away")}
                                            for v in summary["vehicles"]}))
        lat = summary["step_latency_ms"]
        if lat["median"] is not None:
            typer.echo(f"  planner step latency, telemetry in to setpoint out: median {lat['median']:.1f} ms, "
                       f"p95 {lat['p95']:.1f} ms")
        late, pace = summary["step_lateness_s"], summary["pacing"]
        if late["median"] is not None:
            typer.echo(f"  steps taken late by median {late['median']:.2f} s, max {late['max']:.2f} s of vehicle time"
                       + (f"; the bundled fleet was held back to keep the planner in step: it flew at "
                          f"{pace['speedup_flown']:.1f}x of the {pace['speedup_asked']:g}x asked"
                          if pace.get("slowed") else ""))
        if rrd is not None and not no_rrd:
            typer.echo(f"  recording: {rrd} (open it with: rerun {rrd}, or sarplanner view {rrd})")
        if picture is not None:
            typer.echo(f"  summary picture: {picture}")
        if journal is not None:
            typer.echo(f"  journal: {journal.path} (resume with --resume {journal.path}); belief sha256 at step "
                       f"{journal.last_step}: {journal.last_sha256}")
        if "operator" in summary:
            o = summary["operator"]
            typer.echo(f"  operator reports: {len(o['applied'])} applied, refused {o['refused'] or 'none'}")
    if serve_web:
        _serve_until_interrupted(recorder)
    if summary["interrupted"]:
        raise typer.Exit(signals.exit_code)
    if any(v["error"] for v in summary["vehicles"]):
        raise typer.Exit(1)


def _fence_text(counts: dict[str, dict[str, int]]) -> str:
    """How often the geofence changed each vehicle's rate (moved to the nearest allowed one; turned away
    hardest when none was allowed), for the text summaries."""
    said = [f"moved {c['moved']} of {name}'s heading rates to the nearest allowed one"
            + (f" and turned it away hardest {c['turned_away']} time(s) (no rate allowed)" if c["turned_away"] else "")
            for name, c in counts.items() if c["moved"] or c["turned_away"]]
    return "geofence: " + ("; ".join(said) if said else "no planned heading rate needed changing")


def _operator_api(m, enabled: bool, host: str, port: int | None):
    """The operator's inbox and its HTTP API, started (exit 2 naming the option if it cannot bind)."""
    if not enabled:
        return None, None
    from sarplanner.adapters.http_api import DEFAULT_PORT, ApiServer
    from sarplanner.service.operator import OperatorInbox

    inbox = OperatorInbox(m.grid, lambda lat, lon: m.datum.to_local(lat, lon, 0.0)[:2], steps=m.steps)
    try:
        server = ApiServer(inbox, host, DEFAULT_PORT if port is None else port)
    except OSError as exc:
        _fail(f"--api-port/--api-host: cannot serve the operator API on {host}:{port or DEFAULT_PORT}: "
              f"{exc.strerror or exc}")
    url = server.start()
    if host not in ("127.0.0.1", "::1", "localhost"):
        err.print(f"warning: the operator API listens on {host}: anyone who reaches it can steer the search",
                  highlight=False)
    err.print(f"operator API: {url} (OpenAPI page {url}/docs; sarplanner report ... --api {url})", highlight=False)
    return inbox, server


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


@app.command()
def node(
    mission: Annotated[Path, typer.Option(help="Mission file (TOML), the same on every node.")],
    vehicle: Annotated[str, typer.Option(help="This node's vehicle (its name in the mission; mission vehicle i "
                                              "is MAVLink system i + 1).")],
    connect: Annotated[str, typer.Option(help="This vehicle's MAVLink endpoint (udpin:0.0.0.0:14540, "
                                              "tcp:127.0.0.1:5760, ...).")],
    peers: Annotated[list[str] | None, typer.Option(help="Another node's UDP address (HOST:PORT or "
                                                         "udp:HOST:PORT), once per peer.")] = None,
    listen: Annotated[str | None, typer.Option(help="UDP address this node listens on for its peers "
                                                    "(default 127.0.0.1:14600 + sysid).")] = None,
    network: Annotated[str | None, typer.Option(help="Faults injected on what this node sends: reliable (the "
                                                     "default) or lossy:loss=0.3,delay_s=0-3,dup=0.05 (delays in "
                                                     "wall seconds).")] = None,
    mode: Annotated[Mode | None, typer.Option(help="truth (the default): detections from the observation source, "
                                                   "ends at the first; expected: every report a miss.")] = None,
    observations: Annotated[str, typer.Option(help="virtual (telemetry and the mission's hidden truth) | payload "
                                                   "(the vehicle's TUNNEL reports).")] = "virtual",
    planner: Annotated[str | None, typer.Option(help=NODE_PLANNER_HELP)] = None,
    seed: Annotated[int | None, typer.Option(min=0, max=SEED_MAX, help="Seed of the hidden truth and the injected "
                                                                      "faults (default: the mission's).")] = None,
    state_out: Annotated[Path | None, typer.Option(help="Write the node's final state (JSON) here.")] = None,
    quiet_s: Annotated[float, typer.Option(min=0.0, help="After the search, keep exchanging until every peer "
                                                         "has agreed for this many wall seconds.")] = 3.0,
    max_quiet_s: Annotated[float, typer.Option(min=0.0, help="Give up quieting down after this many wall "
                                                             "seconds.")] = 60.0,
    connect_timeout_s: Annotated[float, typer.Option(min=0.1, help="Wait this long for the heartbeat.")] = 30.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the final state as one JSON object.")] = False,
    signing_key: Annotated[Path | None, typer.Option(help="The team's MAVLink 2 signing key: a file of 32 bytes "
                                                          "(or 64 hex digits), the same on every node; default: "
                                                          "the mission file with the suffix .key. Mandatory: "
                                                          "unsigned frames are refused.")] = None,
    on_mode_change: Annotated[str, typer.Option(help="A mode the node did not command during the search: "
                                                     "take-back or lost.")] = "take-back",
    vehicle_signing_key: Annotated[Path | None, typer.Option(help="MAVLink 2 signing on the link to this node's "
                                                                  "vehicle (the key set on its autopilot).")] = None,
    journal_path: Annotated[Path | None, typer.Option("--journal", help="Write the crash-safe journal of this "
                                                      "node's search there.")] = None,
    resume: Annotated[Path | None, typer.Option(help="Go on with this node's search from its journal: the belief "
                                                     "rebuilt and checked by hash, the vehicle back at its pose "
                                                     "of the last step, the journal continued.")] = None,
    speedup: Annotated[float, typer.Option(min=0.1, max=1000.0, help="How fast the vehicle's clock runs (a SITL at "
                                                                      "speedup K): the horizon planner's budget per "
                                                                      "step is a fraction of dt_s / speedup of wall "
                                                                      "time.")] = 1.0,
) -> None:
    """Run one vehicle's search node, as on its companion computer; the nodes share observations over UDP."""
    from sarplanner.network import parse_network_spec
    from sarplanner.service.flights import ServiceOptions
    from sarplanner.service.node_runtime import NodeOptions, NodeRequest, fly_node, node_planner

    m = _load(mission)
    resume_point = None
    if resume is not None:  # the journal's settings unless given (and then they must be the same)
        from sarplanner.service.journal import JournalError

        if journal_path is not None:
            _fail(f"--resume {resume}: continues that journal; leave out --journal")
        resume_point = _read_resume(resume, mission, m, {"vehicle": vehicle, "planner": planner, "seed": seed,
                                                         "network": network, "mode": mode.value if mode else None},
                                    command="node")
        planner, seed, network = (resume_point.settings[k] for k in ("planner", "seed", "network"))
        mode = Mode(resume_point.settings["mode"])
        err.print(f"resuming {resume} after step {resume_point.step}: {vehicle} flies back to its pose of that "
                  "step", highlight=False)
        m = resume_point.mission(m)
    network, mode = network or "reliable", mode or Mode.truth
    m = _horizon_on_the_wall_clock(m, planner, speedup, nodes_here=1)
    if observations not in ("virtual", "payload"):
        _fail(f"--observations must be virtual or payload, got {observations!r}")
    names = [v.name for v in m.vehicles]
    if vehicle not in names:
        _fail(f"--vehicle {vehicle!r} is not in the mission; it has {', '.join(names)}")
    try:
        faults = parse_network_spec(network)
        node_planner(m, planner, names.index(vehicle))
        from sarplanner.adapters.mavlink.peers import parse_address

        for p in [*(peers or []), *([listen] if listen else [])]:
            parse_address(p)
    except (MissionError, TypeError, ValueError) as exc:
        _fail(str(exc))
    from sarplanner.service.vehicle_watch import ON_MODE_CHANGE
    from sarplanner.wire.signing import SigningKeyError, load_key

    if on_mode_change not in ON_MODE_CHANGE:
        _fail(f"--on-mode-change must be one of {', '.join(ON_MODE_CHANGE)}, got {on_mode_change!r}")
    key_path = signing_key or mission.with_suffix(".key")
    if signing_key is None and not key_path.exists():
        _fail(f"the node network is signed: no key file {str(key_path)!r}; give the team's key with "
              f"--signing-key FILE (32 bytes, e.g. head -c 32 /dev/urandom > {key_path.name})")
    try:
        key = load_key(key_path)
        vehicle_key = load_key(vehicle_signing_key, "--vehicle-signing-key") if vehicle_signing_key else None
    except SigningKeyError as exc:
        _fail(str(exc))
    journal = None
    if journal_path is not None or resume_point is not None:
        from sarplanner.service.journal import JournalError, SearchJournal, header_record

        try:
            if resume_point is not None:
                journal = SearchJournal(resume_point.path, resume=resume_point)
            elif journal_path is not None:
                journal = SearchJournal(journal_path, header=header_record(m, mission, {
                    "vehicle": vehicle, "planner": planner or m.planner, "seed": m.seed if seed is None else seed,
                    "mode": mode.value, "network": network}, command="node"))
        except JournalError as exc:
            _fail(str(exc))
    request = NodeRequest(mission=m, vehicle=vehicle, connect=connect, peers=tuple(peers or ()), listen=listen,
                          signing_key=key, vehicle_signing_key=vehicle_key,
                          planner=planner, mode=mode.value, observations=observations,
                          seed=m.seed if seed is None else seed, faults=faults, state_out=state_out,
                          options=NodeOptions(service=ServiceOptions(connect_timeout_s=connect_timeout_s,
                                                                     on_mode_change=on_mode_change, journal=journal),
                                              quiet_s=quiet_s, max_quiet_s=max_quiet_s))
    signals = StopSignals()
    try:
        with signals:
            result = fly_node(request, on_status=lambda text: err.print(text, highlight=False))
    except SarplannerError as exc:
        _fail(str(exc), 1)
    except OSError as exc:
        _fail(f"network: {exc}", 1)
    except KeyboardInterrupt:
        _fail(f"interrupted ({signals.name()}) outside the search (connecting, taking off or going home): "
              "check the vehicle", signals.exit_code)
    finally:
        if journal is not None:
            journal.close()
    state = result.state()
    if journal is not None:
        state["journal"] = {**journal.summary(), "belief_sha256": journal.last_sha256}
    if as_json:
        typer.echo(json.dumps(state))
    else:
        bw = state["bandwidth"]["total"]
        typer.echo(f"{vehicle}: {state['steps']} steps, {len(state['observation_ids'])} observations held "
                   f"({state['made']} own), peers agree {state['agreed']}, belief {state['belief_sha256'][:16]}")
        typer.echo(f"  sent {bw['bytes_sent']} B in {bw['frames_sent']} frames, received {bw['bytes_received']} B "
                   f"in {bw['frames_received']} frames")
    if state["interrupted"]:
        raise typer.Exit(signals.exit_code)
    if state["error"]:
        raise typer.Exit(1)


@app.command()
def view(
    recording: Annotated[Path, typer.Argument(help="A Rerun recording (.rrd), e.g. one that run or simulate wrote.")],
    grpc_port: Annotated[int, typer.Option(min=1, max=65535, help="Port of the gRPC server (127.0.0.1).")] = 9876,
    web_port: Annotated[int, typer.Option(min=1, max=65535, help="Port of the web viewer page (127.0.0.1).")
                        ] = 9090,
    open_browser: Annotated[bool, typer.Option(help="Also open the page in the default browser.")] = False,
) -> None:
    """Serve a recording to the browser viewer on 127.0.0.1 (no display needed here); Ctrl-C to stop."""
    import time

    from sarplanner.adapters.rerun import start_web_viewer, stop_web_viewer, web_viewer_url

    try:
        with open(recording, "rb") as f:
            magic = f.read(4)
    except OSError as exc:
        _fail(f"{recording}: cannot read the recording: {exc.strerror or exc}")
    if magic[:3] != b"RRF":
        _fail(f"{recording}: not a Rerun recording (.rrd files start with 'RRF', this one with {magic!r})")
    try:
        server, grpc_uri = start_web_viewer(grpc_port, web_port, recording=str(recording))
    except RuntimeError as exc:
        _fail(f"{exc} (choose others with --grpc-port and --web-port)", 1)
    url = web_viewer_url(web_port, grpc_uri)
    # the handlers before the announcement: a SIGTERM sent as soon as "Serving" is read must stop the
    # view cleanly (seen once on a busy machine: it came first and killed the process, exit -15)
    signals = StopSignals()
    try:
        with signals:
            typer.echo(f"Serving {recording} on 127.0.0.1; open {url}")
            tunnel = f"ssh -L {web_port}:127.0.0.1:{web_port} -L {grpc_port}:127.0.0.1:{grpc_port} THIS_HOST"
            typer.echo(f"From another machine, first: {tunnel}. Ctrl-C to stop.")
            if open_browser:
                import webbrowser

                webbrowser.open(url)
            while server.poll() is None:
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        stop_web_viewer(server)
    if signals.received is None and server.returncode not in (None, 0, -signal.SIGTERM):
        _fail(f"the rerun web viewer exited with code {server.returncode}", 1)


@app.command()
def bench(as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
          run_goal: Annotated[bool, typer.Option("--run-goal", help="Also measure the run goal now: 100 vehicles "
                                                 "of the bundled fleet at speedup 1 (minutes); otherwise the "
                                                 "last measurement in docs/performance-run.json is reported."
                                                 )] = False) -> None:
    """Time predict, update and plan per step against the bare FFT floor, and check the scale goals (not a test)."""
    from sarplanner.bench import run_all

    progress, task = _progress(19 if run_goal else 18, "bench", enabled=sys.stderr.isatty())
    if progress:
        progress.start()
    try:
        out = run_all(progress=(lambda k, n: progress.update(task, completed=k)) if progress else None,
                      run=True if run_goal else None)
    finally:
        if progress:
            progress.stop()
    if as_json:
        typer.echo(json.dumps(out, indent=1))
        return
    typer.echo(f"{'grid':>9} {'veh':>4} {'nodes':>5} {'motion':>10} {'beliefs':>8} {'step_ms':>8} {'cpu_ms':>8} "
               f"{'predict':>8} {'update':>8} {'plan':>8} {'fft_cpu':>7} {'cpu/node/fft':>9} {'rss_MB':>7}")
    for c in [*out["cases"], out["large"]]:
        typer.echo(f"{c['grid']:>9} {c['vehicles']:>4} {c['nodes']:>5} {c['motion']:>10} {c['beliefs']:>8} "
                   f"{c['step_ms']:>8.2f} {c['step_cpu_ms']:>8.2f} {c['predict_ms']:>8.2f} {c['update_ms']:>8.2f} "
                   f"{c['plan_ms']:>8.2f} {c['fft_floor_cpu_ms']:>7.2f} {c['cpu_step_per_node_over_fft_floor']:>9.2f} "
                   f"{c['peak_rss_mb']:>7.1f}")
    if "fig7" in out:
        typer.echo(f"figure-7 mission offline: {out['fig7']['steps_per_s']} steps/s")
    for name, g in out["goals"].items():
        if "met" in g:
            typer.echo(f"goal {name}: {'met' if g['met'] else 'NOT met'} ({g})")


# --- sarplanner evaluate (issue 14; owned by h14eval) ---------------------------------------------------------------
@app.command()
def evaluate(
    missions: Annotated[list[Path], typer.Argument(help="Mission file(s) (TOML).")],
    planners: Annotated[str, typer.Option(help="Comma-separated planners, compared on the same trials.")
                        ] = "greedy,quasi_optimal",
    trials: Annotated[int, typer.Option(min=1, help="Truth-mode trials per (mission, planner).")] = 100,
    jitter_m: Annotated[float, typer.Option(min=0.0, help="Sigma of the start positions' jitter (m).")] = 15.0,
    jitter_deg: Annotated[float, typer.Option(min=0.0, help="Sigma of the start headings' jitter (deg).")] = 2.0,
    seed: Annotated[int, typer.Option(min=0, help="Campaign seed: trial i's seed comes from (seed, i).")] = 0,
    curves: Annotated[int, typer.Option(min=0, help="Expected-mode P_k curves for the start poses of the first "
                                                    "N trials.")] = 10,
    engine: Annotated[str, typer.Option(help="local (a process pool) or ray (pip install 'sarplanner[ray]').")
                      ] = "local",
    workers: Annotated[int, typer.Option(min=1, help="Worker processes (local) or CPUs of the local Ray "
                                                     "runtime.")] = 2,
    address: Annotated[str | None, typer.Option(help="Ray cluster address (e.g. ray://head:10001 or auto); "
                                                     "default: a local Ray runtime.")] = None,
    out: Annotated[Path, typer.Option(help="Results directory (trials.csv, curves.csv, summary.json, PNGs).")
                   ] = Path("runs/evaluate"),
    resume: Annotated[bool, typer.Option("--resume", help="Finish the campaign in --out: run only the missing "
                                                          "trials.")] = False,
    max_retries: Annotated[int, typer.Option(min=0, help="Re-run the tasks of a worker that died, this many "
                                                         "times.")] = 3,
    as_json: Annotated[bool, typer.Option("--json", help="Print summary.json to stdout.")] = False,
) -> None:
    """Monte Carlo campaign: paired truth-mode trials per planner, statistics and plots in --out."""
    import hashlib
    import math
    import time as _time

    from rich.progress import TimeRemainingColumn

    from sarplanner.adapters.campaign_engines import ENGINES, EngineError, run_local, run_ray
    from sarplanner.adapters.campaign_plots import write_plots
    from sarplanner.adapters.campaign_store import CampaignStore, StoreError
    from sarplanner.planning.registry import PLANNERS
    from sarplanner.sim.campaign import Jitter, plan_tasks
    from sarplanner.sim.campaign_stats import summarize

    names = [p.strip() for p in planners.split(",") if p.strip()]
    if not names:
        _fail("--planners: give at least one planner")
    for p in names:
        if p not in PLANNERS:
            _fail(f"--planners: unknown planner {p!r}; choose from {', '.join(sorted(PLANNERS))}")
    if len(set(names)) != len(names):
        _fail(f"--planners: {planners!r} names a planner twice")
    if engine not in ENGINES:
        _fail(f"--engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if address is not None and engine != "ray":
        _fail("--address needs --engine ray")
    if not (math.isfinite(jitter_m) and math.isfinite(jitter_deg)):
        _fail("--jitter-m and --jitter-deg must be finite")
    loaded: dict[str, tuple[Any, str]] = {}  # name -> (Mission, its TOML text)
    for path in missions:
        m = _load(path)
        if m.name in loaded:
            _fail(f"{path}: mission name {m.name!r} is also {loaded[m.name][0].source}'s; names must be unique")
        try:
            for p in names:
                m.make_planner(p)
        except (MissionError, TypeError, ValueError) as exc:
            _fail(str(exc))
        loaded[m.name] = (m, path.read_text(encoding="utf-8"))
    jitter = Jitter(jitter_m, jitter_deg)
    config = {"missions": {n: hashlib.sha256(t.encode()).hexdigest() for n, (_, t) in loaded.items()},
              "planners": names, "seed": seed, "jitter_m": jitter_m, "jitter_deg": jitter_deg,
              "curves": min(curves, trials), "trials": trials}
    store = CampaignStore(out)
    try:
        store.open(config, resume=resume)
        done = store.done()
    except StoreError as exc:
        _fail(str(exc))
    tasks = plan_tasks(loaded, names, trials, seed, curves=min(curves, trials))
    todo = [t for t in tasks if t.key not in done]
    err.print(f"evaluate: {len(tasks)} tasks ({len(tasks) - len(todo)} already in {out}), {len(todo)} to run on "
              f"{engine} with {workers} worker(s)", highlight=False)
    tty = sys.stderr.isatty() and not as_json
    progress = Progress(TextColumn("evaluate"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[rate]}"),
                        TextColumn("ETA"), TimeRemainingColumn(), console=err) if tty else None
    bar = progress.add_task("evaluate", total=len(todo), rate="") if progress else None
    t0, count = _time.monotonic(), [0]

    def on_result(task, row) -> None:
        store.append(task, row)
        count[0] += 1
        rate = count[0] / max(_time.monotonic() - t0, 1e-9)
        if progress and bar is not None:
            progress.update(bar, advance=1, rate=f"{rate:.2f} tasks/s")
        elif not as_json and (count[0] % max(1, len(todo) // 50) == 0 or count[0] == len(todo)):
            eta = (len(todo) - count[0]) / rate
            err.print(f"  {count[0]}/{len(todo)} tasks, {rate:.3f} tasks/s, ETA {eta:.0f} s", highlight=False)

    missions_text = {n: (t, str(m.source)) for n, (m, t) in loaded.items()}
    stops = StopSignals()  # SIGTERM and SIGHUP stop a campaign as Ctrl-C does: its workers with it
    try:
        if progress:
            progress.start()
        with stops:
            if engine == "ray":
                run_ray(todo, missions_text, jitter, workers=workers, address=address, on_result=on_result,
                        max_retries=max_retries)
            else:
                run_local(todo, missions_text, jitter, workers=workers, on_result=on_result,
                          max_retries=max_retries)
    except EngineError as exc:
        _fail(str(exc), 1)
    except KeyboardInterrupt:
        _fail(f"{stops.name()}: stopped after {count[0]} of {len(todo)} tasks; finish with --resume --out {out}",
              stops.exit_code)
    finally:
        if progress:
            progress.stop()
    summary = summarize(store.trials(), store.curves(), planners=names, config=config)
    summary["plots"] = write_plots(summary, out)
    store.write_summary(summary)
    if as_json:
        typer.echo(json.dumps(summary))
        return
    for mission, ms in summary["missions"].items():
        typer.echo(f"{mission}: {ms['trials']} paired trials, horizon {ms['horizon_s']:g} s")
        for p, st in ms["planners"].items():
            d = st["detected"]
            rm = st["restricted_mean_s"]
            typer.echo(f"  {p:>14}: detected {d['k']}/{d['n']} = {d['p']:.3f} [{d['lo']:.3f}, {d['hi']:.3f}], "
                       f"restricted mean time {rm['value']:.1f} s [{rm['lo']:.1f}, {rm['hi']:.1f}]")
        for pair in ms["paired"]:
            typer.echo(f"  {pair['a']} - {pair['b']}: P(detected) {pair['detected_diff']['value']:+.3f} "
                       f"[{pair['detected_diff']['lo']:+.3f}, {pair['detected_diff']['hi']:+.3f}], McNemar p = "
                       f"{pair['mcnemar']['p']:.3g}; restricted time {pair['time_diff_s']['value']:+.1f} s "
                       f"[{pair['time_diff_s']['lo']:+.1f}, {pair['time_diff_s']['hi']:+.1f}], Wilcoxon p = "
                       f"{pair['wilcoxon']['p']:.3g}")
    typer.echo(f"results: {store.trials_path}, {store.summary_path}, plots {', '.join(summary['plots'])}")
# --- end of sarplanner evaluate -------------------------------------------------------------------------------------


# --- sarplanner report (issue 15): the client of `run --api` ----------------------------------------------------------
report_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None,
                         help="Send the operator's report to a running search (`sarplanner run --api`): applied at "
                              "its next step by every node.")
app.add_typer(report_app, name="report")
ApiUrl = Annotated[str, typer.Option("--api", help="The running search's operator API (printed by run --api).")]
Sigma = Annotated[float, typer.Option("--sigma-m", min=0.001, max=1e6,
                                      help="1-sigma position error, metres.")]


def _position(east: float | None, north: float | None, lat: float | None, lon: float | None) -> dict:
    if (east is None) != (north is None) or (lat is None) != (lon is None) or (east is None) == (lat is None):
        _fail("give the position as --east and --north (metres in the mission frame) or as --lat and --lon")
    return {"east_m": east, "north_m": north} if east is not None else {"lat_deg": lat, "lon_deg": lon}


def _send(url: str, path: str, body: dict, as_json: bool) -> None:
    from sarplanner.adapters.http_api import ApiRefused, ApiUnreachable, post_report

    try:
        answer = post_report(url, path, body)
    except ApiUnreachable as exc:
        _fail(f"{exc} (is `sarplanner run --api` running there?)", 1)
    except ApiRefused as exc:
        _fail(f"{url}{path} refused the report ({exc.status}): {exc}", 2 if exc.status in (413, 422) else 1)
    if as_json:
        typer.echo(json.dumps(answer))
    else:
        typer.echo(f"report #{answer.get('number')} accepted by {url}: applied at the search's next step")


Json = Annotated[bool, typer.Option("--json", help="Print the API's answer as JSON.")]
East = Annotated[float | None, typer.Option("--east", help="East of the mission datum, metres.")]
North = Annotated[float | None, typer.Option("--north", help="North of the mission datum, metres.")]
Lat = Annotated[float | None, typer.Option("--lat", min=-90.0, max=90.0, help="Latitude, degrees (WGS-84).")]
Lon = Annotated[float | None, typer.Option("--lon", min=-180.0, max=180.0, help="Longitude, degrees (WGS-84).")]


@report_app.command("sighting")
def report_sighting(sigma_m: Sigma,
                    reliability: Annotated[float, typer.Option(min=0.0, max=0.999,
                                                               help="Probability the report is true.")],
                    east: East = None, north: North = None, lat: Lat = None, lon: Lon = None,
                    api: ApiUrl = "http://127.0.0.1:8765", as_json: Json = False) -> None:
    """The target reported seen at a position (a likelihood update)."""
    _send(api, "/sighting", {**_position(east, north, lat, lon), "sigma_m": sigma_m, "reliability": reliability},
          as_json)


def _polygon(text: str, option: str) -> list[list[float]]:
    try:
        points = [[float(v) for v in p.split(",")] for p in text.split()]
    except ValueError:
        points = []
    if len(points) < 3 or any(len(p) != 2 for p in points):
        _fail(f"{option} must be at least 3 points \"a,b c,d e,f ...\", got {text[:80]!r}")
    return points


@report_app.command("cleared")
def report_cleared(pod: Annotated[float, typer.Option(min=0.0, max=0.999, help="The area's probability of "
                                                                               "detection.")],
                   polygon: Annotated[str | None, typer.Option(help="Vertices \"e1,n1 e2,n2 ...\" in metres of "
                                                                    "the mission frame (3 to 13).")] = None,
                   polygon_lat_lon: Annotated[str | None, typer.Option(help="Vertices \"lat1,lon1 lat2,lon2 ...\" "
                                                                            "in degrees.")] = None,
                   api: ApiUrl = "http://127.0.0.1:8765", as_json: Json = False) -> None:
    """An area another asset searched without finding the target (a negative update)."""
    if (polygon is None) == (polygon_lat_lon is None):
        _fail("give the area as --polygon (metres) or --polygon-lat-lon (degrees)")
    body: dict = {"pod": pod}
    if polygon is not None:
        body["vertices_east_north_m"] = _polygon(polygon, "--polygon")
    else:
        body["vertices_lat_lon_deg"] = _polygon(str(polygon_lat_lon), "--polygon-lat-lon")
    _send(api, "/cleared", body, as_json)


@report_app.command("datum")
def report_datum(sigma_m: Sigma,
                 weight: Annotated[float, typer.Option(min=0.001, max=1.0,
                                                       help="1 resets the prior; less mixes it in.")] = 1.0,
                 east: East = None, north: North = None, lat: Lat = None, lon: Lon = None,
                 api: ApiUrl = "http://127.0.0.1:8765", as_json: Json = False) -> None:
    """A new last known position: the prior reset to its Gaussian (or mixed in with a weight)."""
    _send(api, "/datum", {**_position(east, north, lat, lon), "sigma_m": sigma_m, "weight": weight}, as_json)
# --- end of sarplanner report -----------------------------------------------------------------------------------------


def _register_sitl() -> None:
    try:
        from sitl.cli import sitl_command
    except ImportError:  # the fake autopilots are an optional part of an installation
        return
    app.command("sitl", help="Run the bundled fake autopilots (kinematic UAVs speaking MAVLink).")(sitl_command)


def main() -> None:
    _register_sitl()
    app()


if __name__ == "__main__":
    main()
