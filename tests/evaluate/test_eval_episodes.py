"""Ego slots (asked from the env) and the deterministic episode list."""

from __future__ import annotations

import dataclasses

import pytest

from pdrl.experiments.evaluate import EvalConfig, episode_list, episodes_for, methods_for
from pdrl.experiments.runs import ego_slots
from tests.evaluate import toy


def _slots(scenario_dir, recordings):
    return ego_slots(toy.ENV_ID, {"scenario_dir": str(scenario_dir), "recordings": recordings})


def test_ego_slots_come_from_the_env(scenario_dir):
    slots = _slots(scenario_dir, (1,))
    # per direction: 8 crossing cars are slots; the 2 trucks and the car leaving early are not
    assert len(slots) == 16
    assert set(slots["scenario"]) == {"01-d1", "01-d2"}
    assert set(slots.loc[slots.scenario == "01-d1", "ego_id"]) == set(range(101, 109))
    assert list(slots.columns) == ["scenario", "recording", "ego_id"]


def test_episode_list_deterministic_and_balanced(scenario_dir):
    slots = _slots(scenario_dir, (1, 2))
    a = episode_list(slots, 10, seed=3)
    assert a == episode_list(slots.sample(frac=1.0, random_state=0), 10, seed=3)  # row order does not matter
    assert a != episode_list(slots, 10, seed=4)
    # one slot of each scenario in turn, sorted by scenario name
    assert [e.scenario for e in a[:4]] == ["01-d1", "01-d2", "02-d1", "02-d2"]
    assert len({(e.scenario, e.ego_id) for e in a}) == 10  # no slot twice
    assert [e.episode for e in a] == list(range(10))
    assert episode_list(slots, 4, seed=3) == a[:4]  # a shorter list is a prefix of a longer one
    assert all(e.recording in (1, 2) for e in a)


def test_episode_list_all_and_errors(scenario_dir):
    slots = _slots(scenario_dir, (1,))
    assert len(episode_list(slots, None, seed=0)) == 16
    with pytest.raises(ValueError, match="only 16 ego slots"):
        episode_list(slots, 17, seed=0)
    with pytest.raises(ValueError, match="no ego slot"):
        episode_list(slots.iloc[:0], 5, seed=0)


def test_methods_must_share_the_test_split(scenario_dir, toy_runs):
    cfg = EvalConfig(episodes=4, rule_based=())
    methods = methods_for(toy_runs[:2], cfg)
    assert len(episodes_for(methods, cfg)) == 4
    other = dataclasses.replace(methods[1], env_kwargs=methods[1].env_kwargs + (("recordings", (2,)),))
    with pytest.raises(ValueError, match="do not share one test split"):
        episodes_for([methods[0], other], cfg)
