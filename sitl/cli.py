"""``sarplanner sitl``: run N fake vehicles until Ctrl-C (or SIGTERM), or measure their CPU cost."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import typer

from sitl.fleet import Fleet, FleetConfig, PortLayout
from sitl.payload import PayloadConfig
from sitl.scenario import ScenarioError, load_scenario


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise typer.BadParameter(f"{what} must be {n} comma-separated numbers, got {text!r}")
    return vals


def sitl_command(
    vehicles: int = typer.Option(None, "--vehicles", "-n", min=1, max=254,
                                 help="Number of vehicles (default: the mission's, else 1)."),
    autopilot: str = typer.Option("px4", "--autopilot", help="px4 (UDP 14540+i, GCS 14550) or "
                                  "ardupilot (TCP 5760+10i)."),
    airframe: str = typer.Option(None, "--airframe",
                                 help="plane or copter (default: the mission's, else copter)."),
    speedup: float = typer.Option(None, "--speedup", min=0.01,
                                  help="Vehicle clock / wall clock (default 1)."),
    home: str = typer.Option(None, "--home", help="LAT,LON,ALT of vehicle 0 (ALT metres AMSL)."),
    mission: Path = typer.Option(None, "--mission",  # noqa: B008 - typer's way of declaring options
                                 help="Mission TOML: datum, vehicles, truth, motion, sensor."),
    payload: bool = typer.Option(None, "--payload/--no-payload", help="Payload simulator component "
                                 "(default: on when the mission has a [truth])."),
    wind: str = typer.Option(None, "--wind", help="Constant wind E,N in m/s (fixed-wing drift)."),
    battery_s: float = typer.Option(None, "--battery-s", min=1.0,
                                    help="Battery full-to-empty time (vehicle s)."),
    api_base: int = typer.Option(14540, "--api-base", help="PX4: vehicle i sends to this port + i."),
    gcs_port: int = typer.Option(14550, "--gcs-port", help="PX4: GCS port shared by all vehicles (0: none)."),
    tcp_base: int = typer.Option(5760, "--tcp-base",
                                 help="ArduPilot: vehicle i listens on this port + 10 i."),
    local_ports: bool = typer.Option(True, "--px4-local-ports/--any-local-ports",
                                     help="Bind PX4's local ports 14580+i / 18570+i, or any free port."),
    measure_cpu: float = typer.Option(None, "--measure-cpu", min=1.0, help="Run this many wall seconds, "
                                      "print CPU use as JSON and exit."),
) -> None:
    """Run the bundled fake autopilots (kinematic UAVs speaking MAVLink) until Ctrl-C."""
    if autopilot not in ("px4", "ardupilot"):
        raise typer.BadParameter(f"--autopilot must be px4 or ardupilot, got {autopilot!r}")
    if airframe not in (None, "plane", "copter"):
        raise typer.BadParameter(f"--airframe must be plane or copter, got {airframe!r}")
    try:
        sc = load_scenario(mission) if mission is not None else None
    except ScenarioError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    kw: dict = {}
    if sc is not None:
        if sc.home_lat_deg is not None and sc.home_lon_deg is not None:
            kw.update(home_lat_deg=sc.home_lat_deg, home_lon_deg=sc.home_lon_deg)
        if sc.home_alt_m is not None:
            kw["home_alt_m"] = sc.home_alt_m
        kw.update(wind_e_m_s=sc.wind_e_m_s, wind_n_m_s=sc.wind_n_m_s, airspeed_m_s=sc.airspeed_m_s,
                  battery_full_s=sc.battery_full_s, payload=sc.payload, home_offsets_m=sc.home_offsets_m,
                  battery_full_s_per_vehicle=sc.battery_full_s_per_vehicle)
    if home is not None:
        lat, lon, alt = _floats(home, 3, "--home")
        kw.update(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt)
    if wind is not None:
        kw["wind_e_m_s"], kw["wind_n_m_s"] = _floats(wind, 2, "--wind")
    if battery_s is not None:
        kw["battery_full_s"] = battery_s
    if payload is True and kw.get("payload") is None:
        kw["payload"] = PayloadConfig()
    elif payload is False:
        kw["payload"] = None
    ports = PortLayout(api_base=api_base, gcs_port=gcs_port or None, tcp_base=tcp_base,
                       api_local_base=14580 if local_ports else 0, gcs_local_base=18570 if local_ports else 0)
    try:
        cfg = FleetConfig(vehicles=vehicles or (sc.vehicles if sc and sc.vehicles else 1),
                          autopilot=autopilot,
                          airframe=airframe or (sc.airframe if sc and sc.airframe else "copter"),
                          speedup=speedup or (sc.speedup if sc and sc.speedup else 1.0), ports=ports, **kw)
        fleet = Fleet(cfg).start()
    except (ValueError, OSError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    if measure_cpu is not None:
        _measure(fleet, measure_cpu)
        return
    for ep in fleet.endpoints():
        typer.echo(f"vehicle sysid {ep.sysid}: {cfg.autopilot} {cfg.airframe}  connect with {ep.mavsdk_url}")
    if cfg.autopilot == "px4" and ports.gcs_port:
        typer.echo(f"ground stations: udpin://0.0.0.0:{ports.gcs_port} (all vehicles)")
    typer.echo(f"speedup {cfg.speedup:g}; Ctrl-C to stop")
    sys.stdout.flush()
    signal.signal(signal.SIGTERM, lambda *_: fleet.stop())
    try:
        fleet.wait()
    except KeyboardInterrupt:
        pass
    finally:
        fleet.stop()


def _measure(fleet: Fleet, seconds: float) -> None:
    """Run for ``seconds`` of wall time and print process CPU time per vehicle as JSON."""
    cpu0, wall0, sim0 = time.process_time(), time.monotonic(), fleet.sim_s
    out0 = sum(v.messages_out for v in fleet.vehicles)
    try:
        time.sleep(seconds)
    finally:
        cpu, wall, sim = time.process_time() - cpu0, time.monotonic() - wall0, fleet.sim_s - sim0
        out = sum(v.messages_out for v in fleet.vehicles) - out0
        n, cfg = len(fleet.vehicles), fleet.config
        fleet.stop()
    print(json.dumps({
        "vehicles": n, "autopilot": cfg.autopilot, "airframe": cfg.airframe, "speedup": cfg.speedup,
        "physics_hz": cfg.physics_hz, "wall_s": round(wall, 2), "vehicle_clock_s": round(sim, 2),
        "cpu_s": round(cpu, 3), "cpu_percent_of_one_core": round(100 * cpu / wall, 2),
        "cpu_percent_per_vehicle": round(100 * cpu / wall / n, 2),
        "messages_sent_per_vehicle_per_wall_s": round(out / wall / n, 1), "errors": fleet.errors}))
