"""The commands that need no vehicle: validate, simulate, view, bench and evaluate."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from sarplanner.cli.common import (
    PLAN_THREADS_HELP,
    PLANNER_HELP,
    SEED_MAX,
    Mode,
    StopSignals,
    _check_sinks,
    _fail,
    _fence_text,
    _load,
    _mode_text,
    _progress,
    _serve_until_interrupted,
    _summary_figure,
    _time_to_detection_text,
    _write_picture,
    app,
    censored_time_to_detection_s,
    err,
)
from sarplanner.errors import MissionError, SarplannerError


@app.command()
def validate(mission: Annotated[Path, typer.Argument(help="Mission file (TOML).")]) -> None:
    """Check a mission file and print what it describes."""
    m = _load(mission)
    typer.echo(f"{m.source}: ok — {m.name}: {len(m.vehicles)} vehicle(s), grid {m.grid.nx} x {m.grid.ny} "
               f"cells of {m.grid.cell_m:g} m, {m.steps} steps of {m.dt_s:g} s, planner {m.planner}, "
               f"motion {type(m.motion).__name__}")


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
