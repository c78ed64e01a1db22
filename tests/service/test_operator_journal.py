"""The operator's reports in the run journal: written before they are applied, replayed on --resume
so the rebuilt belief has the hash the journal recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sarplanner.core.reports import ClearedArea, Datum, Sighting
from sarplanner.mission import load_mission
from sarplanner.network.team import SearchTeam
from sarplanner.service.journal import JournalError, SearchJournal, belief_sha256, header_record, read_resume

FIG7 = Path(__file__).resolve().parents[2] / "missions" / "paper-fig7-two-uav.toml"
REPORTS = {2: [Sighting(east_m=300.0, north_m=0.0, sigma_m=200.0, reliability=0.6),
               ClearedArea.rounded([(-2000.0, -2000.0), (0.0, -2000.0), (0.0, 2000.0)], 0.7)],
           4: [Datum(east_m=100.0, north_m=200.0, sigma_m=300.0, weight=0.4)]}


def team_for(m) -> SearchTeam:
    return SearchTeam(grid=m.grid, prior=m.prior, motion=m.motion, dt_s=m.dt_s,
                      platforms=[v.platform for v in m.vehicles], make_planner=lambda: m.make_planner(None))


def write_search(m, path: Path, steps: int, skip_ops: bool = False) -> SearchTeam:
    """The search loop's journal calls (runtime.py), the operator's reports at steps 2 and 4."""
    team = team_for(m)
    journal = SearchJournal(path, header=header_record(m, FIG7, {"planner": "greedy", "seed": 0, "mode": "expected",
                                                                  "network": "reliable"}))
    names, poses = [v.name for v in m.vehicles], [v.start for v in m.vehicles]
    journal.started(0, names, poses)
    for k in range(1, steps + 1):
        team.predict()
        obs = [team.report(n, k, p, False) for n, p in zip(names, poses, strict=True)]
        journal.observed(k, obs)
        entries = [team.operator_input(r, now_s=float(k)) for r in REPORTS.get(k, [])]
        if entries and not skip_ops:
            journal.operated(k, entries)
        team.observe(obs, now_s=float(k))
        journal.stepped(k, team.console.belief, float(team.stats.P[-1]), names, poses)
    journal.close()
    return team


def test_a_resumed_search_replays_the_operators_reports(tmp_path):
    m = load_mission(FIG7)
    team = write_search(m, tmp_path / "a.journal", 6)
    given = dict.fromkeys(("planner", "seed", "mode", "network"))
    point = read_resume(tmp_path / "a.journal", FIG7, m, given)
    assert [len(point.operator_inputs.get(k, [])) for k in range(1, 7)] == [0, 2, 0, 1, 0, 0]
    again = team_for(m)
    resumed = SearchJournal(tmp_path / "a.journal", resume=point)
    assert resumed.replay(again) == 6
    assert resumed.replayed_sha256 == belief_sha256(team.console.belief)
    assert np.array_equal(again.console.belief.pdf, team.console.belief.pdf)
    assert again.operator_input(REPORTS[2][0], now_s=7.0).seq == 4  # numbering goes on after the replayed ones


def test_a_journal_without_the_reports_is_refused_on_resume(tmp_path):
    m = load_mission(FIG7)
    write_search(m, tmp_path / "b.journal", 5, skip_ops=True)
    point = read_resume(tmp_path / "b.journal", FIG7, m, dict.fromkeys(("planner", "seed", "mode", "network")))
    with pytest.raises(JournalError, match="sha256"):
        SearchJournal(tmp_path / "b.journal", resume=point).replay(team_for(m))


def test_a_node_journals_the_operator_inputs_a_peer_relays_and_resumes_with_them(tmp_path):
    import asyncio
    import dataclasses

    from sarplanner.network.observation import OPERATOR, OperatorInput
    from sarplanner.service.flights import ServiceOptions
    from sarplanner.service.node_runtime import NodeOptions, run_node
    from sarplanner.service.observations import VirtualSensor
    from tests.service.fakes import VirtualClock, fakes_for
    from tests.service.test_journal_node import NOT_GIVEN, SETTINGS, LatePeer, cut_after, step_records

    relayed = [OperatorInput(sender=OPERATOR, seq=1, step=3, report=REPORTS[2][1]),
               OperatorInput(sender=OPERATOR, seq=2, step=5, report=REPORTS[4][0])]

    class RelayingPeer(LatePeer):  # uav2, which also relays the operator's inputs (one of them a step late)
        def poll(self):
            out = super().poll()
            return out + [(e, None) for e in relayed if self.polls == e.step + 1]

    def fly(m, journal):
        clock = VirtualClock()
        opts = NodeOptions(service=ServiceOptions(clock=clock, transit=False, journal=journal), quiet_s=0.0,
                           max_quiet_s=0.0)
        r = asyncio.run(run_node(m, "uav1", fakes_for(m, clock, speedup=40.0)[0], RelayingPeer(m),
                                 source=VirtualSensor(m, expected=True), options=opts))
        journal.close()
        return r

    m = dataclasses.replace(load_mission(FIG7), duration_s=10.0)
    path = tmp_path / "uav1.journal"
    r1 = fly(m, SearchJournal(path, header=header_record(m, FIG7, SETTINGS, command="node")))
    assert {r1.node.log.get(e.id) for e in relayed} == set(relayed)
    recorded = step_records(path)
    cut_after(path, lambda rec: rec["t"] == "obs" and rec["step"] == 8)
    point = read_resume(path, FIG7, m, NOT_GIVEN, command="node")
    assert sorted((e for ops in point.operator_inputs.values() for e in ops), key=lambda e: e.seq) == relayed
    journal = SearchJournal(path, resume=point)
    fly(point.mission(m), journal)
    assert journal.replayed_sha256 == recorded[7]["belief_sha256"]
