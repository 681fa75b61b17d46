"""Ego slots (asked from the env) and the deterministic episode list."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import pytest

import pdrl  # noqa: F401 - registers the ids
from pdrl.experiments.evaluate import EvalConfig, ego_slots, episode_list, episodes_for, methods_for


def _slots(scenario, recordings):
    return ego_slots("pdrl/Highway-v0", {"scenario": str(scenario), "recordings": recordings})


def test_ego_slots_come_from_the_env(scenario):
    slots = _slots(scenario, (3,))
    env = gym.make("pdrl/Highway-v0", scenario=str(scenario), recordings=[3]).unwrapped
    expected = {(name, int(v)) for name in ("03-d1", "03-d2") for v in env.ego_slots(name)}
    env.close()
    assert set(zip(slots["scenario"], slots["ego_id"], strict=True)) == expected
    assert len(slots) == len(expected) > 20
    assert list(slots.columns) == ["scenario", "recording", "ego_id"]
    assert list(slots.index) == list(range(len(slots)))


def test_episode_list_deterministic_and_balanced(scenario):
    slots = _slots(scenario, (3, 4))
    a = episode_list(slots, 10, seed=3)
    assert a == episode_list(slots.sample(frac=1.0, random_state=0), 10, seed=3)  # row order does not matter
    assert a != episode_list(slots, 10, seed=4)
    # one slot of each scenario in turn, sorted by scenario name
    assert [e.scenario for e in a[:4]] == ["03-d1", "03-d2", "04-d1", "04-d2"]
    assert len({(e.scenario, e.ego_id) for e in a}) == 10  # no slot twice
    assert [e.episode for e in a] == list(range(10))
    assert episode_list(slots, 4, seed=3) == a[:4]  # a shorter list is a prefix of a longer one
    assert all(e.recording in (3, 4) for e in a)


def test_episode_list_all_and_errors(scenario):
    slots = _slots(scenario, (3,))
    n = len(slots)
    assert len(episode_list(slots, None, seed=0)) == n
    with pytest.raises(ValueError, match=f"only {n} ego slots"):
        episode_list(slots, n + 1, seed=0)
    with pytest.raises(ValueError, match="no ego slot"):
        episode_list(slots.iloc[:0], 5, seed=0)


def test_methods_must_share_the_test_split(trained_runs):
    cfg = EvalConfig(episodes=4, rule_based=())
    methods = methods_for(trained_runs[:2], cfg)
    assert len(episodes_for(methods, cfg)) == 4
    other = dataclasses.replace(methods[1], env_kwargs=methods[1].env_kwargs + (("recordings", (4,)),))
    with pytest.raises(ValueError, match="do not share one test split"):
        episodes_for([methods[0], other], cfg)
