"""The operator API (adapters/http_api.py) and its inbox (service/operator.py): validated field by
field, bounded, counted; and the `sarplanner report` client against a real server on 127.0.0.1."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from sarplanner.adapters.http_api import MAX_BODY_BYTES, ApiServer, make_app
from sarplanner.cli import app as cli_app
from sarplanner.core.grid import Grid
from sarplanner.core.reports import ClearedArea, Datum, Sighting
from sarplanner.events import OperatorReported
from sarplanner.network.team import SearchTeam
from sarplanner.planning import GreedyPlanner
from sarplanner.service.operator import OperatorInbox, apply_operator_inputs
from tests.scenarios import small_scenario

GRID = Grid(west_m=-1000.0, south_m=-1000.0, cell_m=50.0, nx=40, ny=40)


def to_local(lat: float, lon: float) -> tuple[float, float]:  # a toy frame: 1 degree = 1000 m
    return lon * 1000.0, lat * 1000.0


@pytest.fixture
def inbox():
    return OperatorInbox(GRID, to_local, max_pending=3)


@pytest.fixture
def client(inbox):
    return TestClient(make_app(inbox))


def test_each_kind_is_accepted_and_queued_as_its_report(client, inbox):
    r = client.post("/sighting", json={"east_m": 100.0, "north_m": -200.0, "sigma_m": 50.0, "reliability": 0.8})
    assert r.status_code == 202 and r.json()["number"] == 1
    r = client.post("/cleared", json={"vertices_lat_lon_deg": [[0, 0], [0, 0.5], [0.5, 0.5]], "pod": 0.7})
    assert r.status_code == 202 and r.json()["number"] == 2
    r = client.post("/datum", json={"lat_deg": 0.1, "lon_deg": -0.2, "sigma_m": 300.0})
    assert r.status_code == 202
    queued = [p.report for p in inbox.drain()]
    assert queued == [Sighting(east_m=100.0, north_m=-200.0, sigma_m=50.0, reliability=0.8),
                      ClearedArea.rounded([(0.0, 0.0), (500.0, 0.0), (500.0, 500.0)], 0.7),
                      Datum(east_m=-200.0, north_m=100.0, sigma_m=300.0, weight=1.0)]
    assert client.get("/docs").status_code == 200
    assert set(client.get("/openapi.json").json()["paths"]) == {"/sighting", "/cleared", "/datum", "/status"}


@pytest.mark.parametrize(("path", "body", "field"), [
    ("/sighting", {"east_m": 0, "north_m": 0, "sigma_m": -1, "reliability": 0.5}, "sigma_m"),
    ("/sighting", {"east_m": 0, "north_m": 0, "sigma_m": 10, "reliability": 1.0}, "reliability"),
    ("/sighting", {"east_m": 0, "north_m": 0, "sigma_m": 10, "reliability": 0.5, "extra": 1}, "extra"),
    ("/sighting", {"east_m": 0, "sigma_m": 10, "reliability": 0.5}, "position"),
    ("/sighting", {"east_m": 0, "north_m": 0, "lat_deg": 1, "lon_deg": 1, "sigma_m": 10, "reliability": 0.5},
     "position"),
    ("/sighting", {"east_m": 1e7, "north_m": 0, "sigma_m": 10, "reliability": 0.5}, "position"),
    ("/sighting", {"lat_deg": 91, "lon_deg": 0, "sigma_m": 10, "reliability": 0.5}, "lat_deg"),
    ("/cleared", {"vertices_east_north_m": [[0, 0], [1, 1]], "pod": 0.5}, "vertices_east_north_m"),
    ("/cleared", {"vertices_east_north_m": [[0, 0]] * 14, "pod": 0.5}, "vertices_east_north_m"),
    ("/cleared", {"vertices_east_north_m": [[0, 0], [1, 0], [9e6, 1]], "pod": 0.5}, "vertices_east_north_m[2]"),
    ("/cleared", {"pod": 0.5}, "vertices"),
    ("/datum", {"east_m": 1500, "north_m": 0, "sigma_m": 10}, "position"),  # a datum must be on the grid
    ("/datum", {"east_m": 0, "north_m": 0, "sigma_m": 10, "weight": 0}, "weight"),
])
def test_bad_values_are_422_naming_the_field(client, inbox, path, body, field):
    r = client.post(path, json=body)
    assert r.status_code == 422, r.text
    assert any(d["loc"][1] == field for d in r.json()["detail"]), r.json()
    assert inbox.drain() == []


def test_non_finite_numbers_and_huge_bodies_are_refused(client):
    r = client.post("/sighting", content=b'{"east_m": NaN, "north_m": 0, "sigma_m": 10, "reliability": 0.5}',
                    headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][1] == "east_m"
    big = json.dumps({"vertices_east_north_m": [[0, 0]] * 3, "pod": 0.5, "pad": "x" * MAX_BODY_BYTES})
    r = client.post("/cleared", content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413


def test_a_full_queue_and_an_ended_search_refuse_and_count(client, inbox):
    body = {"east_m": 0, "north_m": 0, "sigma_m": 10, "reliability": 0.5}
    assert [client.post("/sighting", json=body).status_code for _ in range(4)] == [202, 202, 202, 503]
    assert inbox.status()["reports"] == {"accepted": 3, "applied": 0, "pending": 3, "refused": {"queue_full": 1}}
    inbox.close()
    r = client.post("/sighting", json=body)
    assert r.status_code == 409 and r.json()["reason"] == "search_over"
    assert inbox.summary()["refused"] == {"queue_full": 1, "search_over": 4}  # 3 left in the queue, 1 late


def test_the_search_applies_what_is_queued_at_its_next_step_and_logs_it(inbox):
    sc = small_scenario(vehicles=2, steps=5)
    team = SearchTeam(grid=sc.grid, prior=sc.prior, motion=sc.motion, dt_s=sc.dt_s, platforms=sc.platforms,
                      make_planner=lambda: GreedyPlanner())
    inbox.submit(Sighting(east_m=10.0, north_m=0.0, sigma_m=100.0, reliability=0.5), received_wall="2026-01-01T00:00Z")
    team.decide(0, list(sc.start_poses))
    events, lines = [], []
    made = apply_operator_inputs(inbox, team, 1, events.append, lambda level, text, t=0.0: lines.append(text))
    team.observe([], now_s=1.0)
    assert [e.step for e in made] == [1] and team.console.step == 1
    expected = Sighting(east_m=10.0, north_m=0.0, sigma_m=100.0, reliability=0.5).apply(sc.prior)
    assert np.array_equal(team.console.belief.pdf, expected.pdf)
    [ev] = events
    assert isinstance(ev, OperatorReported) and ev.step == 1 and ev.time_s == 1.0 and ev.seq == 1
    assert ev.received_wall == "2026-01-01T00:00Z" and "applied at step 1" in lines[0]
    [record] = inbox.summary()["applied"]
    assert record["kind"] == "sighting" and record["step"] == 1 and record["vehicle_time_s"] == 1.0
    assert record["received_wall"] == "2026-01-01T00:00Z" and record["reliability"] == 0.5


def test_the_report_cli_against_a_real_server(inbox):
    server = ApiServer(inbox, "127.0.0.1", 0)
    url = server.start()
    runner = CliRunner()
    try:
        ok = runner.invoke(cli_app, ["report", "cleared", "--polygon", "0,0 500,0 500,500", "--pod", "0.6",
                                     "--api", url, "--json"])
        assert ok.exit_code == 0, ok.output
        assert json.loads(ok.stdout)["number"] == 1
        ok = runner.invoke(cli_app, ["report", "datum", "--lat", "0.1", "--lon", "0.2", "--sigma-m", "200",
                                     "--weight", "0.5", "--api", url])
        assert ok.exit_code == 0 and "accepted" in ok.stdout
        far = runner.invoke(cli_app, ["report", "sighting", "--east", "9e6", "--north", "0", "--sigma-m", "10",
                                      "--reliability", "0.5", "--api", url])
        assert far.exit_code == 2 and "position" in far.stderr
        bad = runner.invoke(cli_app, ["report", "sighting", "--east", "0", "--north", "0", "--sigma-m", "10",
                                      "--reliability", "2", "--api", url])
        assert bad.exit_code == 2 and "--reliability" in bad.stderr
    finally:
        server.stop()
    gone = runner.invoke(cli_app, ["report", "sighting", "--east", "0", "--north", "0", "--sigma-m", "10",
                                   "--reliability", "0.5", "--api", url])
    assert gone.exit_code == 1 and url in gone.stderr
    assert [type(p.report) for p in inbox.drain()] == [ClearedArea, Datum]


def test_run_refuses_an_api_port_in_use_naming_the_option(tmp_path):
    import socket

    from tests.service.test_operator_journal import FIG7

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = CliRunner().invoke(cli_app, ["run", str(FIG7), "--api-port", str(port), "--no-rrd", "--no-journal"])
    assert r.exit_code == 2, r.output
    assert "--api-port" in r.stderr and str(port) in r.stderr and "Traceback" not in r.output
