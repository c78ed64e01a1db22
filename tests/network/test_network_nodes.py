"""Decentralised nodes: exactly the centralised result, whatever order observations arrive in."""

from __future__ import annotations

import numpy as np
import pytest

from sarplanner.core import Predictor, update
from sarplanner.network import Endpoint, InMemoryBus, LikelihoodCache, Observation, SearchNode, canonical_order
from sarplanner.planning import GreedyPlanner
from sarplanner.sim import simulate
from tests.scenarios import small_scenario


@pytest.mark.parametrize("drifting", [False, True])
def test_decentralised_nodes_give_exactly_the_centralised_P_k(drifting):
    sc = small_scenario(vehicles=3, steps=25, drifting=drifting)
    result = simulate(sc, lambda: GreedyPlanner())
    assert result.nodes_identical

    # One centralised belief fed the same observations (the flown trajectories, no detections).
    predictor = Predictor(sc.grid, sc.motion.kernel(sc.grid.cell_m, sc.dt_s))
    belief, q = sc.prior, []
    names = sorted(p.name for p in sc.platforms)
    sensors = {p.name: p.sensor for p in sc.platforms}
    for k in range(1, sc.steps + 1):
        belief = predictor.predict(belief)
        lks = []
        for name in names:
            pose = result.trajectories[name][k]
            lks.append(sensors[name].likelihood(sc.grid, pose.east_m, pose.north_m, pose.alt_m, False))
        belief, qk = update(belief, lks)
        q.append(qk)
    P_central = 1.0 - np.cumprod(q)
    assert np.array_equal(result.stats.P, P_central)  # bit for bit, not just close
    assert np.array_equal(result.final_belief.pdf, belief.pdf)


def _observations(sc, steps):
    obs = []
    for k in range(1, steps + 1):
        for i, p in enumerate(sc.platforms):
            pose = sc.start_poses[i]
            obs.append(Observation(sender=p.name, seq=k, step=k, sensor_id=p.name, detected=False,
                                   pose=type(pose)(east_m=pose.east_m + 30.0 * k, north_m=pose.north_m + 45.0 * k,
                                                   heading_rad=pose.heading_rad, alt_m=pose.alt_m)))
    return obs


def test_arrival_order_and_duplicates_do_not_change_the_belief():
    sc = small_scenario(vehicles=3, drifting=True)
    predictor = Predictor(sc.grid, sc.motion.kernel(sc.grid.cell_m, sc.dt_s))
    cache = LikelihoodCache(sc.sensors)
    a = SearchNode("a", sc.prior, predictor, cache)
    b = SearchNode("b", sc.prior, predictor, LikelihoodCache(sc.sensors))  # its own cache: no shared memo
    obs = _observations(sc, 5)
    rng = np.random.default_rng(3)
    for k in range(1, 6):
        step_obs = [o for o in obs if o.step == k]
        for o in step_obs:
            a.receive(o)
        shuffled = [step_obs[i] for i in rng.permutation(len(step_obs))]
        for o in shuffled + shuffled[:2]:  # b gets them reordered and partly twice
            b.receive(o)
        a.predict(), b.predict()
        qa, qb = a.apply_observations(), b.apply_observations()
        assert qa == qb
        assert np.array_equal(a.belief.pdf, b.belief.pdf)
    # an observation that arrives again after it was applied is ignored
    b.receive(obs[0])
    b.predict()
    a.predict()
    assert b.apply_observations() == a.apply_observations() == 1.0


def test_canonical_order_sorts_by_sender_then_sequence():
    sc = small_scenario(vehicles=2)
    obs = _observations(sc, 2)
    assert [o.id for o in canonical_order(reversed(obs))] == sorted(o.id for o in obs)


def test_bus_delivers_every_observation_to_every_node_once():
    sc = small_scenario(vehicles=2)
    predictor = Predictor(sc.grid, None)
    cache = LikelihoodCache(sc.sensors)
    nodes = [SearchNode(n, sc.prior, predictor, cache) for n in ("a", "b", "c")]
    bus = InMemoryBus()
    for n in nodes:
        bus.attach(Endpoint(n))
    for o in _observations(sc, 1):
        bus.send("a", o)
        nodes[0].receive(o)
    bus.deliver(0.0)
    qs = [n.apply_observations() for n in nodes]
    assert bus.sent == 4 and bus.delivered == 4  # two observations to two peers each
    assert qs[0] == qs[1] == qs[2] < 1.0


def test_unknown_sensor_model_is_a_clear_error():
    sc = small_scenario(vehicles=1)
    cache = LikelihoodCache(sc.sensors)
    o = _observations(sc, 1)[0]
    bad = Observation(sender=o.sender, seq=1, step=1, pose=o.pose, sensor_id="lidar", detected=False)
    with pytest.raises(KeyError, match="unknown sensor model 'lidar'"):
        cache.likelihood(bad, sc.grid)
