"""``sarplanner node --resume``: one node's journal (service/journal.py via node_runtime.py), on an
in-memory vehicle and a scripted peer whose observations arrive a step late (so the node re-filters
from checkpoints). A journal cut mid step resumes with the belief the killed node held, bit for bit;
the node's own observation of the unfinished step, which its peers may already hold, is kept and
not made again under a new number."""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path

import pytest

from sarplanner.core.vehicle import Pose
from sarplanner.mission import load_mission
from sarplanner.network.observation import Observation
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.journal import JournalError, SearchJournal, header_record, read_resume
from sarplanner.service.journal_format import parse
from sarplanner.service.node_runtime import COUNTED, NodeOptions, run_node
from sarplanner.service.observations import VirtualSensor
from tests.service.fakes import VirtualClock, fakes_for

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
SETTINGS = {"vehicle": "uav1", "planner": "greedy", "seed": 0, "mode": "expected", "network": "reliable"}
NOT_GIVEN = {**dict.fromkeys(SETTINGS), "vehicle": "uav1"}


class LatePeer:
    """uav2 as heard by uav1: at every poll its observation of the step before (late by one step)."""

    def __init__(self, mission):
        self.start = mission.vehicles[1].start
        self.polls = 0
        self.sent: list = []

    def send(self, message, to=None) -> None:
        self.sent.append(message)

    def poll(self):
        self.polls += 1
        k = max(1, self.polls - 1)
        pose = Pose(east_m=self.start.east_m, north_m=self.start.north_m + 50.0 * k, heading_rad=1.5708,
                    alt_m=self.start.alt_m)
        return [(Observation(sender="uav2", seq=k, step=k, pose=pose, sensor_id="radar", detected=False), None)]

    def counters(self, vehicle_s=None):
        return {**dict.fromkeys(COUNTED, 0), "rejected_frames": {}}


def fly_node(m, journal):
    clock = VirtualClock()
    link = fakes_for(m, clock, speedup=40.0)[0]
    opts = NodeOptions(service=ServiceOptions(clock=clock, transit=False, journal=journal), quiet_s=0.0,
                       max_quiet_s=0.0)
    r = asyncio.run(run_node(m, "uav1", link, LatePeer(m), source=VirtualSensor(m, expected=True), options=opts))
    journal.close()
    return r


def step_records(path: Path) -> dict[int, dict]:
    return {rec["step"]: rec for rec in parse(path.read_bytes()).records if rec["t"] == "step"}


def first_node(tmp_path, steps=12):
    m = dataclasses.replace(load_mission(FIG7), duration_s=float(steps))
    path = tmp_path / "uav1.journal"
    r = fly_node(m, SearchJournal(path, header=header_record(m, FIG7, SETTINGS, command="node")))
    return m, path, r


def cut_after(path: Path, predicate, keep_bytes: int = 11) -> None:
    """Keep every record up to the first one ``predicate`` picks, and a torn piece of the next."""
    data = path.read_bytes()
    p = parse(data)
    i = next(i for i, rec in enumerate(p.records) if predicate(rec))
    path.write_bytes(data[:p.ends[i] + keep_bytes])


def test_a_node_journal_cut_mid_step_resumes_with_the_belief_the_node_held(tmp_path):
    m, path, r1 = first_node(tmp_path)
    assert r1.node.refilters > 0  # the late peer made it re-filter: the replay has to do the same
    recorded = step_records(path)
    assert sorted(recorded) == list(range(1, 13))
    # cut inside step 8 after its own observation was journaled (and sent), before the peer's
    cut_after(path, lambda rec: rec["t"] == "obs" and rec["step"] == 8)
    point = read_resume(path, FIG7, m, NOT_GIVEN, command="node")
    assert point.step == 7 and point.torn_lines == 1
    assert [(o.sender, o.step) for o in point.unfinished] == [("uav1", 8)]
    assert any("kept the 1 observation(s) received for step 8" in w for w in point.warnings())
    journal = SearchJournal(path, resume=point)
    r2 = fly_node(point.mission(m), journal)
    assert journal.replayed_sha256 == recorded[7]["belief_sha256"]
    own = sorted(o.seq for o in (r2.node.log.get(i) for i in r2.node.log.ids()) if o.sender == "uav1")
    assert own == list(range(1, 13))           # step 8's own observation kept, not made again as seq 9
    assert r2.made == 4 and r2.steps == 12     # steps 9..12 made after the restart
    after = step_records(path)
    assert sorted(after) == list(range(1, 13)) and after[7] == recorded[7]


def test_a_node_journal_is_not_resumed_by_run_nor_for_another_vehicle(tmp_path):
    m, path, _ = first_node(tmp_path)
    cut_after(path, lambda rec: rec["t"] == "step" and rec["step"] == 5)
    with pytest.raises(JournalError, match="written by 'sarplanner node', not 'sarplanner run'"):
        read_resume(path, FIG7, m, dict.fromkeys(("planner", "seed", "mode", "network")))
    with pytest.raises(JournalError, match="--vehicle uav2: the journal .* written with --vehicle uav1"):
        read_resume(path, FIG7, m, {**NOT_GIVEN, "vehicle": "uav2"}, command="node")


def test_node_resume_of_a_bad_journal_is_exit_2_naming_the_file(tmp_path):
    from typer.testing import CliRunner

    from sarplanner.cli import app

    m, path, _ = first_node(tmp_path)
    cut_after(path, lambda rec: rec["t"] == "step" and rec["step"] == 5)
    base = ["node", "--mission", str(FIG7), "--connect", "udpin:127.0.0.1:9"]
    for args, words in [
        (["--vehicle", "uav1", "--resume", str(tmp_path / "nope.journal")], f"{tmp_path / 'nope.journal'}: no such"),
        (["--vehicle", "uav2", "--resume", str(path)], "--vehicle uav2: the journal"),
        (["--vehicle", "uav1", "--resume", str(path), "--journal", str(tmp_path / "x")], "leave out --journal"),
    ]:
        r = CliRunner().invoke(app, base + args)
        assert r.exit_code == 2 and words in r.stderr, (args, r.output)
        assert "Traceback" not in r.output
