"""The commands that fly vehicles over MAVLink: run (every vehicle from one process) and node (one
vehicle's search node, in its own process)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from sarplanner.cli.common import (
    NODE_PLANNER_HELP,
    PLANNER_HELP,
    RUN_PLAN_PROCESSES_HELP,
    RUN_PLAN_THREADS_HELP,
    SEED_MAX,
    Mode,
    StopSignals,
    _check_sinks,
    _fail,
    _fence_text,
    _horizon_on_the_wall_clock,
    _load,
    _mode_text,
    _read_resume,
    _serve_until_interrupted,
    _summary_figure,
    _time_to_detection_text,
    _write_picture,
    app,
    censored_time_to_detection_s,
    err,
    recording_name,
)
from sarplanner.errors import MissionError, SarplannerError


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
    plan_threads: Annotated[int | None, typer.Option(min=1, max=256, help=RUN_PLAN_THREADS_HELP)] = None,
    plan_processes: Annotated[int | None, typer.Option(min=0, max=64, help=RUN_PLAN_PROCESSES_HELP)] = None,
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
    from sarplanner.service.plan_pool import default_processes

    request = RunRequest(mission=m, planner=planner, seed=m.seed if seed is None else seed, mode=mode.value,
                         connect=tuple(connect or ()), backend=backend, speedup=speedup, observations=observations,
                         faults=faults, options=ServiceOptions(connect_timeout_s=connect_timeout_s,
                                                               strict_vehicles=strict_vehicles,
                                                               on_mode_change=on_mode_change, journal=journal,
                                                               operator=inbox,
                                                               plan_threads=plan_threads or os.cpu_count() or 1,
                                                               plan_processes=default_processes(len(m.vehicles))
                                                               if plan_processes is None else plan_processes),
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
