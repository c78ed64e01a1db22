"""The operator in the loop, end to end (issue 15's "must show"): ``run`` flies the bundled fleet
over MAVLink with per-node beliefs (links that duplicate every message), a cleared area is sent
with ``sarplanner report`` while the vehicles take off and a sighting posted to its HTTP API while
they search; every node ends
bit-identical to the central belief, and each step's console belief is exactly the math: the
step's observations (from the journal), then the operator's reports of that step."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from sarplanner.adapters.http_api import ApiServer, post_report
from sarplanner.core.belief import Predictor, update
from sarplanner.core.reports import ClearedArea, Sighting
from sarplanner.core.vehicle import Pose
from sarplanner.events import OperatorReported, StepRecorded
from sarplanner.mission import load_mission
from sarplanner.network import LikelihoodCache, LinkFaults
from sarplanner.network.observation import Observation, canonical_order
from sarplanner.service.journal import SearchJournal, header_record
from sarplanner.service.journal_format import read_file
from sarplanner.service.launch import RunRequest, fly
from sarplanner.service.operator import OperatorInbox

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
STEPS = 40


def status_step(url: str, steps: int = STEPS) -> int:
    import urllib.request

    with urllib.request.urlopen(url + "/status", timeout=5) as r:
        status = json.loads(r.read())
    assert status["steps"] == steps
    return int(status["step"])


def operator(url: str, failures: list) -> None:
    """What the operator does while it flies: a cleared area by the CLI at once (the vehicles are taking
    off or in transit: it is applied at step 1), then a sighting by HTTP once the search is past step 3."""
    try:
        out = subprocess.run([sys.executable, "-m", "sarplanner.cli", "report", "cleared", "--polygon",
                              "-2000,-2000 0,-2000 0,2000 -2000,2000", "--pod", "0.8", "--api", url],
                             capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        deadline = time.monotonic() + 240
        while status_step(url) < 3:
            assert time.monotonic() < deadline, "the search never reached step 3"
            time.sleep(0.02)
        post_report(url, "/sighting", {"east_m": 400.0, "north_m": 300.0, "sigma_m": 150.0, "reliability": 0.7})
    except BaseException as exc:  # noqa: BLE001 - reported by the test's thread
        failures.append(exc)


def test_reports_injected_into_a_running_search_change_every_node_identically(tmp_path):
    m = dataclasses.replace(load_mission(FIG7), duration_s=float(STEPS))
    inbox = OperatorInbox(m.grid, lambda lat, lon: m.datum.to_local(lat, lon, 0.0)[:2], steps=m.steps)
    server = ApiServer(inbox)
    url = server.start()
    journal = SearchJournal(tmp_path / "run.journal", header=header_record(
        m, FIG7, {"planner": m.planner, "seed": 0, "mode": "expected", "network": "lossy:dup=1"}))
    events: list = []
    failures: list = []

    def on_event(event) -> None:
        events.append(event)
        inbox.on_event(event)

    worker = threading.Thread(target=operator, args=(url, failures), daemon=True)
    worker.start()
    try:
        from sarplanner.service.flights import ServiceOptions

        r = fly(RunRequest(mission=m, mode="expected", speedup=20.0, faults=LinkFaults(dup=1.0),
                           options=ServiceOptions(journal=journal, operator=inbox)), on_event=on_event)
    finally:
        worker.join(timeout=120)
        inbox.close()
        server.stop()
        journal.close()
    assert not failures, failures
    assert r.steps == STEPS and not r.interrupted
    assert r.nodes_identical and r.observations_lost == 0  # every node = the central belief, reports included

    reported = [e for e in events if isinstance(e, OperatorReported)]
    assert [type(e.report) for e in reported] == [ClearedArea, Sighting]
    assert reported[0].report == ClearedArea.rounded([(-2000, -2000), (0, -2000), (0, 2000), (-2000, 2000)], 0.8)
    assert reported[1].report == Sighting(east_m=400.0, north_m=300.0, sigma_m=150.0, reliability=0.7)
    assert 1 <= reported[0].step and 4 <= reported[1].step < STEPS  # the sighting applied while it searched
    applied = inbox.summary()["applied"]
    assert [(a["kind"], a["step"]) for a in applied] == [("cleared", reported[0].step),
                                                         ("sighting", reported[1].step)]

    # each step's console belief is the math: predict, the step's observations, then the step's reports
    observed: dict[int, list[Observation]] = {}
    for rec in read_file(journal.path).records:
        if rec["t"] == "obs":
            for sender, seq, step, e, n, h, a, sensor_id, detected in rec["obs"]:
                observed.setdefault(step, []).append(Observation(
                    sender=sender, seq=seq, step=step, sensor_id=sensor_id, detected=detected,
                    pose=Pose(east_m=e, north_m=n, heading_rad=h, alt_m=a)))
    recorded = {e.step: e.belief for e in events if isinstance(e, StepRecorded)}
    predictor = Predictor(m.grid, m.motion.kernel(m.grid.cell_m, m.dt_s))
    cache = LikelihoodCache({v.name: v.platform.sensor for v in m.vehicles})
    belief = m.prior
    for k in range(1, STEPS + 1):
        lks = [cache.likelihood(o, m.grid) for o in canonical_order(observed[k])]
        belief = update(predictor.predict(belief), lks)[0]
        without = belief
        for e in reported:
            if e.step == k:
                belief = e.report.apply(belief)
        if any(e.step == k for e in reported):
            assert not np.allclose(without.pdf, belief.pdf, rtol=1e-3)  # the report changed it
        assert np.array_equal(recorded[k].pdf, belief.pdf), f"step {k}"
        assert recorded[k].outside_mass == belief.outside_mass


def test_the_run_command_serves_the_api_and_reports_what_was_applied(tmp_path):
    mission = tmp_path / "short.toml"
    mission.write_text(FIG7.read_text().replace("duration_s = 60", "duration_s = 30"))
    proc = subprocess.Popen([sys.executable, "-m", "sarplanner.cli", "run", str(mission), "--speedup", "20",
                             "--mode", "expected", "--api-port", "0", "--no-rrd", "--no-journal", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        assert proc.stderr is not None
        url = None
        for line in proc.stderr:  # the first line: where the API listens (a free port)
            if line.startswith("operator API: "):
                url = line.split()[2]
                break
        assert url is not None and url.startswith("http://127.0.0.1:")
        threading.Thread(target=proc.stderr.read, daemon=True).start()  # keep draining it
        deadline = time.monotonic() + 240
        while status_step(url, steps=30) < 2:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        post_report(url, "/datum", {"east_m": 300.0, "north_m": 300.0, "sigma_m": 400.0, "weight": 0.5})
        out, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    s = json.loads(out)
    assert s["operator"]["api"] == url and s["operator"]["refused"] == {}
    [applied] = s["operator"]["applied"]
    assert applied["kind"] == "datum" and 3 <= applied["step"] <= 30 and applied["weight"] == 0.5
    assert applied["vehicle_time_s"] == applied["step"] * 1.0 and applied["received_wall"].endswith("+00:00")
