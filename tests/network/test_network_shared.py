"""One shared belief behind reliable links gives bit for bit what N + 1 per-node beliefs give."""

from __future__ import annotations

import numpy as np
import pytest

from sarplanner.network import LinkFaults
from sarplanner.network.team import SearchTeam
from sarplanner.planning import GreedyPlanner
from sarplanner.sim import simulate
from tests.scenarios import small_scenario


@pytest.mark.parametrize("drifting", [False, True])
@pytest.mark.parametrize("mode", ["expected", "truth"])
def test_the_shared_belief_equals_the_per_node_beliefs_bit_for_bit(drifting, mode):
    sc = small_scenario(vehicles=3, steps=20, drifting=drifting, truth=(0.0, -900.0) if mode == "truth" else None)
    shared = simulate(sc, lambda: GreedyPlanner(), mode=mode, seed=2)
    per_node = simulate(sc, lambda: GreedyPlanner(), mode=mode, seed=2, shared_belief=False)
    assert shared.network["beliefs"] == "shared" and per_node.network["beliefs"] == "per-node"
    assert per_node.network["sent"] > 0 and shared.network["sent"] == 0  # really two different paths
    assert per_node.nodes_identical
    assert np.array_equal(shared.stats.q, per_node.stats.q)
    assert np.array_equal(shared.final_belief.pdf, per_node.final_belief.pdf)
    assert shared.final_belief.outside_mass == per_node.final_belief.outside_mass
    assert shared.trajectories == per_node.trajectories and shared.turn_rates == per_node.turn_rates
    assert (shared.detected, shared.detection_step) == (per_node.detected, per_node.detection_step)


def test_lossy_links_keep_per_node_beliefs_and_refuse_a_shared_one():
    sc = small_scenario(vehicles=2, steps=5)
    lossy = LinkFaults(loss=0.3)
    r = simulate(sc, lambda: GreedyPlanner(), faults=lossy)
    assert r.network["beliefs"] == "per-node"
    with pytest.raises(ValueError, match="reliable links"):
        SearchTeam(grid=sc.grid, prior=sc.prior, motion=sc.motion, dt_s=sc.dt_s, platforms=sc.platforms,
                   make_planner=GreedyPlanner, faults=lossy, shared=True)


def test_one_joint_plan_per_step_decides_what_every_node_would():
    """A planner that plans the whole team on its node's belief (horizon) is called once per step when
    the nodes share one belief, and every vehicle flies what its own node would have decided."""
    from sarplanner.planning import HorizonPlanner

    calls = []

    class Counted(HorizonPlanner):
        def plan(self, request):
            calls.append(request.controlled)
            return HorizonPlanner.plan(self, request)

    sc = small_scenario(vehicles=3, steps=6)

    def make():
        return Counted(n_pieces=3, budget_fraction=0.02)
    once = simulate(sc, make)
    once_calls, calls[:] = list(calls), []
    every_node = simulate(sc, make, shared_belief=False)
    assert once_calls == [(0, 1, 2)] * 6 and calls == [(i,) for _ in range(6) for i in range(3)]
    assert once.trajectories == every_node.trajectories and once.turn_rates == every_node.turn_rates
    assert np.array_equal(once.stats.q, every_node.stats.q)


@pytest.mark.parametrize("shared", [True, False])
def test_nodes_planning_in_threads_decide_exactly_what_they_decide_one_after_another(shared):
    """``plan_threads``: each node plans on its own belief with its own planner, so planning several
    at once changes nothing, bit for bit (and the pool really ran them on other threads)."""
    import threading

    from sarplanner.planning.greedy import GreedyPlanner as Greedy

    threads_seen: set[str] = set()

    class Noting(Greedy):
        def plan(self, request):
            threads_seen.add(threading.current_thread().name)
            return super().plan(request)

    sc = small_scenario(vehicles=5, steps=12, drifting=True)
    one = simulate(sc, lambda: Noting(), shared_belief=shared)
    assert threads_seen == {threading.main_thread().name}
    threads_seen.clear()
    three = simulate(sc, lambda: Noting(), shared_belief=shared, plan_threads=3)
    assert threads_seen and all(name.startswith("plan") for name in threads_seen)
    assert one.turn_rates == three.turn_rates and one.trajectories == three.trajectories
    assert np.array_equal(one.stats.q, three.stats.q)
    assert np.array_equal(one.final_belief.pdf, three.final_belief.pdf)
    with pytest.raises(ValueError, match="plan_threads"):
        simulate(sc, lambda: Noting(), plan_threads=0)


def test_the_score_field_of_a_shared_belief_changes_no_decision(monkeypatch):
    """Ten vehicles on one shared belief: the greedy planner screens their candidates with the grid's
    score field (one FFT convolution per step); per node, each vehicle's with a field around its own
    candidates; both fly the same."""
    import sarplanner.planning.score_field as score_field
    from sarplanner.bench import bench_scenario

    built = []
    real = score_field.ScoreField

    class Counted(real):  # type: ignore[misc, valid-type]
        def __init__(self, belief, *args, **kwargs):
            super().__init__(belief, *args, **kwargs)
            built.append("grid" if self.box == ((-2, belief.grid.ny + 2), (-2, belief.grid.nx + 2)) else "local")

    monkeypatch.setattr(score_field, "ScoreField", Counted)
    sc = bench_scenario(400, 10, "drifting", steps=6, cell_m=10.0)
    shared = simulate(sc, lambda: GreedyPlanner())
    assert built == ["grid"] * 6  # one field per step, for all ten vehicles
    per_node = simulate(sc, lambda: GreedyPlanner(), shared_belief=False)
    assert built[6:] == ["local"] * 6 * 10  # one per vehicle and step
    assert shared.turn_rates == per_node.turn_rates
    assert np.array_equal(shared.stats.q, per_node.stats.q)


def test_likelihoods_computed_in_threads_give_the_same_search():
    """With planning threads the step's likelihoods are computed several at once (prefetched into the
    shared cache): the search is bit for bit the one computed one likelihood at a time."""
    sc = small_scenario(vehicles=4, steps=12, drifting=True)
    one = simulate(sc, lambda: GreedyPlanner(), plan_threads=1)
    two = simulate(sc, lambda: GreedyPlanner(), plan_threads=2)
    lossy_one = simulate(sc, lambda: GreedyPlanner(), plan_threads=1, faults=LinkFaults(loss=0.3))
    lossy_two = simulate(sc, lambda: GreedyPlanner(), plan_threads=2, faults=LinkFaults(loss=0.3))
    assert np.array_equal(one.stats.q, two.stats.q) and one.turn_rates == two.turn_rates
    assert np.array_equal(one.final_belief.pdf, two.final_belief.pdf)
    assert np.array_equal(lossy_one.stats.q, lossy_two.stats.q) and lossy_one.turn_rates == lossy_two.turn_rates


def test_prefetched_likelihoods_are_the_ones_computed_on_demand():
    from sarplanner.core.vehicle import Pose
    from sarplanner.network.observation import LikelihoodCache, Observation

    sc = small_scenario(vehicles=2, steps=2)
    sensors = {p.name: p.sensor for p in sc.platforms}
    obs = [Observation(sender=p.name, seq=k, step=1, sensor_id=p.name, detected=k % 2 == 0,
                       pose=Pose(east_m=30.0 * k, north_m=-11.0 * k, heading_rad=0.0, alt_m=250.0))
           for k, p in enumerate(sc.platforms * 3, start=1)]
    threads = []
    lazy, eager = LikelihoodCache(sensors), LikelihoodCache(sensors)
    eager.prefetch(obs + obs[:2], sc.grid, lambda f, xs: (threads.append(len(xs)), list(map(f, xs)))[1])
    assert threads == [len(obs)]  # each observation once
    for o in obs:
        a, b = lazy.likelihood(o, sc.grid), eager.likelihood(o, sc.grid)
        assert (a.window.rows, a.window.cols) == (b.window.rows, b.window.cols) and a.outside == b.outside
        assert np.array_equal(a.values, b.values)
