"""Planner options are declared where the planner is: type, description and (for integers that
cost time) the range a mission may give; mission.py checks a mission's options against them."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import pytest

from sarplanner.errors import MissionError
from sarplanner.mission import parse_mission_bytes
from sarplanner.planning.registry import PLANNERS

FIG7 = (Path(__file__).parents[2] / "missions" / "paper-fig7-two-uav.toml").read_text()
GREEDY = "[planner_options.greedy]\nn_candidates = 21"


def declared(planner: str) -> dict:
    return {f.name: f.metadata for f in fields(PLANNERS[planner]) if f.init and f.name not in ("name", "centralised")}


def test_the_costly_integers_declare_their_ranges_and_every_option_its_meaning():
    ranges = {p: {k: m["range"] for k, m in declared(p).items() if m.get("range")}
              for p in ("greedy", "cooperative", "quasi_optimal", "horizon")}
    assert ranges == {"greedy": {"n_candidates": (1, 1_000)},
                      "cooperative": {"n_candidates": (1, 1_000), "max_sweeps": (1, 100)},
                      "quasi_optimal": {"n_pieces": (1, 100), "maxiter": (1, 10_000), "n_candidates": (1, 1_000)},
                      "horizon": {"n_pieces": (1, 20), "n_candidates": (1, 1_000), "maxiter": (1, 10_000)}}
    for p in ranges:
        assert all(m.get("help") for k, m in declared(p).items() if k != "clock"), p


@pytest.mark.parametrize("planner", ["greedy", "cooperative", "quasi_optimal", "horizon"])
def test_the_planner_accepts_both_ends_of_every_declared_range(planner):
    # a mission the checks let through must not then fail in the constructor (horizon declared
    # n_pieces 1..100 while its constructor refused more than 20)
    for name, meta in declared(planner).items():
        for value in meta.get("range") or ():
            PLANNERS[planner](**{name: value})


@pytest.mark.parametrize(("value", "message"), [("0", "must be >= 1, got 0"), ("1001", "must be <= 1000")])
def test_a_mission_option_outside_the_declared_range_is_named(value, message):
    assert GREEDY in FIG7
    with pytest.raises(MissionError, match=message) as info:
        parse_mission_bytes(FIG7.replace(GREEDY, f"[planner_options.greedy]\nn_candidates = {value}").encode())
    assert info.value.key == "planner_options.greedy.n_candidates"


def test_an_unknown_option_lists_the_options_with_their_meaning():
    with pytest.raises(MissionError, match=r"did you mean 'n_candidates'\?\); options: n_candidates \(heading "
                                           r"rates tried per vehicle and step"):
        parse_mission_bytes(FIG7.replace(GREEDY, "[planner_options.greedy]\nn_candidate = 21").encode())
