"""``sarplanner report``: an operator's report (a sighting, an area cleared, a new datum) sent to a running
search's operator API."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from sarplanner.cli.common import (
    _fail,
    app,
)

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
