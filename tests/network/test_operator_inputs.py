"""Operator inputs in the node network: every node applies each exactly once, after the step's
observations, in the canonical order; late ones are re-filtered; lossy links still converge."""

from __future__ import annotations

import numpy as np

from sarplanner.core import Predictor
from sarplanner.core.belief import update
from sarplanner.core.reports import ClearedArea, Datum, Sighting
from sarplanner.network import LikelihoodCache, LinkFaults, SearchNode
from sarplanner.network.observation import OPERATOR, Observation, OperatorInput
from sarplanner.network.team import SearchTeam
from sarplanner.planning import GreedyPlanner
from tests.scenarios import small_scenario

SIGHTING = Sighting(east_m=300.0, north_m=-200.0, sigma_m=120.0, reliability=0.6)
AREA = ClearedArea.rounded([(-800.0, -800.0), (0.0, -800.0), (0.0, 800.0), (-800.0, 800.0)], 0.8)
DATUM = Datum(east_m=100.0, north_m=100.0, sigma_m=400.0, weight=0.5)


def team_of(sc, faults=None, shared=None):
    return SearchTeam(grid=sc.grid, prior=sc.prior, motion=sc.motion, dt_s=sc.dt_s, platforms=sc.platforms,
                      make_planner=lambda: GreedyPlanner(), faults=faults, seed=3, shared=shared)


def fly(team, sc, steps, inject):
    """Each vehicle reports a miss from its start pose every step; ``inject[k]``: reports for step k."""
    for k in range(1, steps + 1):
        team.decide(k - 1, list(sc.start_poses))
        for r in inject.get(k, []):
            team.operator_input(r, now_s=k * sc.dt_s)
        obs = [team.report(p.name, k, pose, False) for p, pose in zip(sc.platforms, sc.start_poses, strict=True)]
        team.observe(obs, now_s=k * sc.dt_s)
    return team.finish(steps * sc.dt_s)


def test_the_console_applies_a_report_after_the_steps_observations():
    sc = small_scenario(vehicles=2, steps=5)
    team = team_of(sc)
    fly(team, sc, 2, {2: [SIGHTING]})
    node = SearchNode("by-hand", sc.prior, Predictor(sc.grid, None), LikelihoodCache({p.name: p.sensor
                                                                                      for p in sc.platforms}))
    b = sc.prior
    for k in (1, 2):
        lks = [node._likelihoods.likelihood(o, sc.grid) for o in team.made
               if isinstance(o, Observation) and o.step == k]
        b = update(b, lks)[0]
        if k == 2:
            b = SIGHTING.apply(b)
    assert np.array_equal(team.console.belief.pdf, b.pdf)
    assert [e for e in team.made if isinstance(e, OperatorInput)] == [
        OperatorInput(sender=OPERATOR, seq=1, step=2, report=SIGHTING)]
    no_report = team_of(sc)
    fly(no_report, sc, 2, {})
    assert no_report.console.q_history == team.console.q_history
    assert not np.array_equal(no_report.console.belief.pdf, team.console.belief.pdf)


def test_every_node_ends_bit_identical_over_lossy_links():
    sc = small_scenario(vehicles=3, steps=20, drifting=True)
    team = team_of(sc, faults=LinkFaults(loss=0.3, delay_s=(0.0, 3.0), dup=0.1))
    consensus = fly(team, sc, 20, {3: [SIGHTING, AREA], 9: [DATUM], 12: [AREA]})
    assert consensus.nodes_identical and consensus.observations_lost == 0
    assert team.bus.dropped > 0 and sum(n.refilters for n in team.everyone) > 0  # the faults happened
    beliefs = [n.belief.pdf for n in team.everyone]
    assert all(np.array_equal(beliefs[0], b) for b in beliefs[1:])
    reliable = team_of(sc, shared=False)
    fly(reliable, sc, 20, {3: [SIGHTING, AREA], 9: [DATUM], 12: [AREA]})
    assert np.array_equal(reliable.console.belief.pdf, team.console.belief.pdf)


def test_a_late_report_is_refiltered_and_a_duplicate_ignored():
    sc = small_scenario(vehicles=1, steps=10, drifting=True)
    predictor = Predictor(sc.grid, sc.motion.kernel(sc.grid.cell_m, sc.dt_s))
    cache = LikelihoodCache({p.name: p.sensor for p in sc.platforms})
    on_time, late = (SearchNode(n, sc.prior, predictor, cache) for n in ("a", "b"))
    entry = OperatorInput(sender=OPERATOR, seq=1, step=4, report=AREA)
    on_time.receive(entry)
    for _ in range(8):
        on_time.apply_observations()
        late.apply_observations()
    assert late.receive(entry) and not late.receive(entry)
    late.catch_up()
    assert late.refilters == 1
    assert np.array_equal(on_time.belief.pdf, late.belief.pdf)
    assert on_time.belief.outside_mass == late.belief.outside_mass


def test_no_vehicle_may_take_the_operators_name(tmp_path):
    from pathlib import Path

    import pytest

    from sarplanner.errors import MissionError
    from sarplanner.mission import load_mission

    fig7 = Path(__file__).resolve().parents[2] / "missions" / "paper-fig7-two-uav.toml"
    bad = tmp_path / "m.toml"
    bad.write_text(fig7.read_text().replace('name = "uav1"', 'name = "operator"'))
    with pytest.raises(MissionError, match="operator") as exc:
        load_mission(bad)
    assert exc.value.key is not None and exc.value.key.endswith(".name")
