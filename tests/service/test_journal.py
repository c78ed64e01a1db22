"""The search journal (service/journal.py) against in-memory vehicles on a virtual clock: every step
is journaled with the hash of the belief the search held, a journal cut anywhere in a step resumes
at the step before with the belief rebuilt bit for bit (reliable and lossy links), and every journal
that cannot be resumed is refused with a message naming the file (exit 2 from the command line)."""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sarplanner.cli import app
from sarplanner.events import StepRecorded
from sarplanner.mission import load_mission
from sarplanner.network import parse_network_spec
from sarplanner.service.flights import ServiceOptions
from sarplanner.service.journal import JournalError, SearchJournal, belief_sha256, header_record, read_resume
from sarplanner.service.journal_format import encode, parse
from sarplanner.service.observations import VirtualSensor
from sarplanner.service.runtime import run_search
from tests.service.fakes import VirtualClock, fakes_for

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "missions" / "paper-fig7-two-uav.toml"
ONE_UAV = ROOT / "missions" / "paper-fig7-one-uav.toml"
SETTINGS = {"planner": "greedy", "seed": 0, "mode": "expected", "network": "reliable"}
NOT_GIVEN = dict.fromkeys(SETTINGS)


def mission(steps: int = 12):
    return dataclasses.replace(load_mission(FIG7), duration_s=float(steps))


def fly(m, journal, network: str = "reliable", seed: int = 0):
    """The search on fake vehicles; returns the result and the hash of the belief at every step, taken
    from what the search itself emitted."""
    clock = VirtualClock()
    hashes: dict[int, str] = {}

    def on_event(event) -> None:
        if isinstance(event, StepRecorded):
            hashes[event.step] = belief_sha256(event.belief)

    r = asyncio.run(run_search(m, fakes_for(m, clock, speedup=40.0), observations=VirtualSensor(m, expected=True),
                               options=ServiceOptions(clock=clock, transit=False, journal=journal),
                               on_event=on_event, faults=parse_network_spec(network), seed=seed))
    journal.close()
    return r, hashes


def records(path: Path) -> list[dict]:
    return parse(path.read_bytes()).records


def first_run(tmp_path, steps=12, network="reliable", seed=0):
    m = mission(steps)
    path = tmp_path / "search.journal"
    r, hashes = fly(m, SearchJournal(path, header=header_record(m, FIG7, {**SETTINGS, "network": network,
                                                                          "seed": seed})), network, seed)
    return m, path, r, hashes


def cut_inside_step(path: Path, step: int, keep_bytes: int = 17) -> None:
    """Cut the journal inside the record that completes ``step`` (as a kill -9 mid-write would)."""
    data = path.read_bytes()
    p = parse(data)
    i = next(i for i, rec in enumerate(p.records) if rec["t"] == "step" and rec["step"] == step)
    path.write_bytes(data[:p.ends[i - 1] + keep_bytes])


def test_every_step_is_journaled_before_it_is_applied_with_the_hash_of_the_belief_it_made(tmp_path):
    m, path, r, hashes = first_run(tmp_path)
    recs = records(path)
    assert recs[0]["t"] == "header" and recs[0]["mission"] == m.name and recs[0]["settings"] == SETTINGS
    kinds = [(rec["t"], rec["step"]) for rec in recs[1:]]
    expected = [("start", 0), ("decide", 0)]
    for k in range(1, 13):
        expected += [("obs", k), ("step", k)] + ([("decide", k)] if k < 12 else [])
    assert kinds == expected + [("end", 12)]
    assert {rec["step"]: rec["belief_sha256"] for rec in recs if rec["t"] == "step"} == hashes
    assert [rec["P"] for rec in recs if rec["t"] == "step"] == r.P
    assert all(len(rec["obs"]) == 2 for rec in recs if rec["t"] == "obs")


@pytest.mark.parametrize("network", ["reliable", "lossy:loss=0.3,delay_s=0-3,dup=0.05"])
def test_a_journal_cut_mid_step_resumes_at_the_step_before_with_the_same_belief(tmp_path, network):
    m, path, r1, hashes = first_run(tmp_path, network=network, seed=5)
    cut_inside_step(path, 8)
    point = read_resume(path, FIG7, m, {**NOT_GIVEN, "network": network})
    assert point.step == 7 and point.torn_lines == 1 and point.dropped_records == 2  # decide 7, obs 8
    assert any("torn end" in w for w in point.warnings()) and point.settings["seed"] == 5
    journal = SearchJournal(path, resume=point)
    r2, hashes2 = fly(point.mission(m), journal, network, seed=5)
    assert journal.replayed_sha256 == hashes[7]          # bit-identical to what the first run held at step 7
    assert r2.P[:7] == r1.P[:7] and r2.steps == 12       # its P_k, then the rest of the search
    assert sorted(hashes2) == list(range(8, 13))
    recs = records(path)
    steps = [rec["step"] for rec in recs if rec["t"] == "step"]
    assert steps == list(range(1, 13))                   # one history, the unfinished step flown again
    assert [rec["step"] for rec in recs if rec["t"] == "start"] == [0, 7]
    assert journal.summary()["resumed_from_step"] == 7 and journal.last_sha256 == hashes2[12]


def test_the_resumed_vehicles_start_from_their_poses_of_the_step(tmp_path):
    m, path, _, _ = first_run(tmp_path)
    cut_inside_step(path, 6)
    point = read_resume(path, FIG7, m, NOT_GIVEN)
    step5 = next(rec for rec in records(path) if rec["t"] == "step" and rec["step"] == 5)
    resumed = point.mission(m)
    for v, v0 in zip(resumed.vehicles, m.vehicles, strict=True):
        assert [v.start.east_m, v.start.north_m, v.start.heading_rad] == step5["poses"][v.name][:3]
        assert v.start.alt_m == v0.start.alt_m


def written(tmp_path, lines: list[bytes] | bytes, name: str = "j.journal") -> Path:
    path = tmp_path / name
    path.write_bytes(lines if isinstance(lines, bytes) else b"".join(lines))
    return path


def header(m, **changes) -> dict:
    return {**header_record(m, FIG7, SETTINGS), **changes}


def test_bad_journals_are_refused_naming_the_file(tmp_path):
    m, good, _, _ = first_run(tmp_path)
    data = good.read_bytes()
    lines = data.splitlines(keepends=True)
    edited = tmp_path / "edited.toml"
    edited.write_bytes(FIG7.read_bytes() + b"\n# edited\n")
    cases = [
        (tmp_path / "missing.journal", "no such file"),
        (tmp_path, "is a directory"),
        (written(tmp_path, b"", "empty.journal"), "is empty: not a sarplanner journal"),
        (written(tmp_path, b"\x00\xffgarbage" * 50, "garbage.journal"), "has no valid journal record"),
        (written(tmp_path, [encode({"t": "hello"})], "foreign.journal"), "not a sarplanner journal"),
        (written(tmp_path, [encode(header(m))], "fresh.journal"), "no step was completed"),
        (good, "the search ended at step 12 (its time limit): nothing to resume"),
        (written(tmp_path, lines[:4] + [lines[4][:20] + b"X" + lines[4][21:]] + lines[5:9], "damaged.journal"),
         "damaged journal: line 5 is damaged"),
        (written(tmp_path, lines[:5] + [encode({"t": "obs", "step": 3, "obs": []})], "gap.journal"),
         "malformed record: record 6 (obs): observations of step 3 after step 1"),
        (written(tmp_path, lines[:5] + [encode({"t": "obs", "step": 2, "obs": [["uav1", 1, 2, "x", 0, 0, 0,
                                                                               "uav1", False]]})], "bad.journal"),
         "malformed record"),
    ]
    for path, words in cases:
        with pytest.raises(JournalError, match="--resume") as exc:
            read_resume(path, FIG7, m, NOT_GIVEN)
        assert str(path) in str(exc.value) and words in str(exc.value), (path, exc.value)
    part = written(tmp_path, lines[:9], "part.journal")
    with pytest.raises(JournalError, match="written for mission 'paper-fig7-two-uav'.*resume with the mission"):
        read_resume(part, ONE_UAV, load_mission(ONE_UAV), NOT_GIVEN)
    with pytest.raises(JournalError, match="written for mission .*sha256"):  # same name, other content
        read_resume(part, edited, m, NOT_GIVEN)
    with pytest.raises(JournalError, match=r"--planner formation: the journal .* written with --planner greedy"):
        read_resume(part, FIG7, m, {**NOT_GIVEN, "planner": "formation"})
    assert read_resume(part, FIG7, m, {**NOT_GIVEN, "planner": "greedy", "seed": 0}).step == 2


def test_a_new_journal_never_overwrites_one(tmp_path):
    m, path, _, _ = first_run(tmp_path)
    with pytest.raises(JournalError, match=f"--journal {path}: already exists; resume it with --resume"):
        SearchJournal(path, header=header_record(m, FIG7, SETTINGS))


def test_a_search_that_never_starts_leaves_no_journal(tmp_path):
    m = mission(5)
    SearchJournal(tmp_path / "never.journal", header=header_record(m, FIG7, SETTINGS)).close()
    assert not (tmp_path / "never.journal").exists()


def invoke(*args: str):
    return CliRunner().invoke(app, list(args))


def test_the_command_line_refuses_a_bad_journal_with_exit_2_and_no_traceback(tmp_path):
    m, good, _, _ = first_run(tmp_path)
    lines = good.read_bytes().splitlines(keepends=True)
    part = written(tmp_path, lines[:9], "part.journal")
    garbage = written(tmp_path, b"not a journal\n", "garbage.journal")
    for args, words in [
        (["--resume", str(tmp_path / "nope.journal")], f"--resume {tmp_path / 'nope.journal'}: no such file"),
        (["--resume", str(garbage)], f"--resume {garbage}: has no valid journal record"),
        (["--resume", str(part), "--mode", "truth"], "--mode truth: the journal"),
        (["--resume", str(part), "--journal", str(tmp_path / "x.journal")], "leave out --journal"),
        (["--journal", str(good)], f"--journal {good}: already exists"),
    ]:
        r = invoke("run", str(FIG7), "--no-rrd", *args)
        assert r.exit_code == 2, (args, r.output, r.exception)
        assert words in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.output
    r = invoke("run", str(ONE_UAV), "--no-rrd", "--resume", str(part))
    assert r.exit_code == 2 and f"--resume {part}: written for mission 'paper-fig7-two-uav'" in r.stderr
