"""Shared fixtures: toy scenarios, toy runs trained for real (SB3 DQN), one evaluation of them."""

from __future__ import annotations

import pytest

from pdrl.experiments.evaluate import EvalConfig, evaluate_runs
from pdrl.experiments.executors import WorkerPool
from pdrl.experiments.runs import TrainSpec
from pdrl.experiments.tables import write_results
from tests.evaluate import toy

EPISODES = 12
TIMESTEPS = 200
RUN_CELLS = [("dqn", "base", 1), ("dqn", "base", 2), ("dqn", "ground_truth", 1), ("noisy", "predicted", 1)]


def toy_spec(variant, state, seed, runs_dir, scenario_dir) -> TrainSpec:
    return TrainSpec(variant=variant, state=state, seed=seed, timesteps=TIMESTEPS, runs_dir=str(runs_dir),
                     extra=(("scenario_dir", str(scenario_dir)),))


def toy_eval_config(scenario_dir, **kw) -> EvalConfig:
    """Test split = recording 1 of the toy scenarios (two directions, 16 ego slots)."""
    base = dict(episodes=EPISODES, seed=0, recordings=(1,), workers=2, rule_env_id=toy.ENV_ID,
                rule_env_kwargs=(("scenario_dir", str(scenario_dir)),), progress=False)
    base.update(kw)
    return EvalConfig(**base)


@pytest.fixture(scope="session")
def scenario_dir(tmp_path_factory):
    return toy.make_scenarios(tmp_path_factory.mktemp("scenarios"), recordings=(1, 2))


@pytest.fixture(scope="session")
def toy_runs(tmp_path_factory, scenario_dir):
    runs = tmp_path_factory.mktemp("runs")
    return [toy.train(toy_spec(v, s, k, runs, scenario_dir)) for v, s, k in RUN_CELLS]


@pytest.fixture(scope="session")
def process_pool():
    """Two spawn workers shared by the tests that need warm ones (starting workers is the slow part)."""
    with WorkerPool("process", workers=2, progress=False) as pool:
        yield pool


@pytest.fixture(scope="session")
def evaluated(tmp_path_factory, toy_runs, scenario_dir, process_pool):
    """(out_dir, per-episode table, written paths) of one evaluation of the toy runs, on 2 workers."""
    out = tmp_path_factory.mktemp("results")
    df = evaluate_runs(toy_runs, out, toy_eval_config(scenario_dir), pool=process_pool)
    paths = write_results(df, out, run_dirs=toy_runs)
    return out, df, paths
