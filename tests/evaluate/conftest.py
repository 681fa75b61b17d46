"""Shared fixtures: a small real scenario set, real runs trained by `pdrl train` (libsumo env, SB3
DQN) for a few hundred decisions, one evaluation of them on real worker processes."""

from __future__ import annotations

import pytest

from pdrl.experiments.evaluate import EvalConfig, evaluate_runs
from pdrl.experiments.executors import WorkerPool
from pdrl.experiments.results import write_results
from pdrl.experiments.sweep import TrainSpec, train_spec
from pdrl.predictor.checkpoint import save_checkpoint
from pdrl.predictor.model import AttentionCNN
from pdrl.predictor.train import PredictorTrainConfig
from pdrl.sim import scenes

EPISODES = 12
TIMESTEPS = 200
RUN_CELLS = [("dqn", "base", 1), ("dqn", "base", 2), ("dqn", "ground_truth", 1), ("noisy", "predicted", 1)]
RULES = ("idm", "mobil", "random")
TRAIN_EXTRA = (("checkpoint_every", 0), ("eval_every", 0), ("learning_starts", 100))


def write_scenarios(root):
    """The crafted scenario set (recordings 1-4; test split [3, 4]) and its config."""
    return scenes.write_scenario_set(root, "evaluate")


def spec_for(variant, state, seed, runs_dir, scenario, checkpoint=None) -> TrainSpec:
    extra = TRAIN_EXTRA + ((("predictor_checkpoint", str(checkpoint)),) if state == "predicted" else ())
    return TrainSpec(variant=variant, state=state, seed=seed, timesteps=TIMESTEPS, runs_dir=str(runs_dir),
                     scenario=str(scenario), extra=tuple(sorted(extra)))


def eval_config(scenario, **kw) -> EvalConfig:
    """Test split = recording 3 of the scenarios (two directions)."""
    base = dict(episodes=EPISODES, seed=0, scenario=str(scenario), recordings=(3,), workers=2,
                rule_based=RULES, rule_env_kwargs=(("scenario", str(scenario)), ("traffic", "replay")),
                progress=False)
    base.update(kw)
    return EvalConfig(**base)


@pytest.fixture(scope="session")
def scenario(tmp_path_factory):
    """The scenario config (TOML path) of the evaluation tests."""
    return write_scenarios(tmp_path_factory.mktemp("scenarios"))


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory):
    """An untrained predictor checkpoint: the predicted state runs on real (if uninformed) output."""
    tc = PredictorTrainConfig()
    path = tmp_path_factory.mktemp("predictor") / "untrained.pt"
    save_checkpoint(path, AttentionCNN(tc.model_config()), tc, {"epoch": 0})
    return path


@pytest.fixture(scope="session")
def trained_runs(tmp_path_factory, scenario, checkpoint):
    runs = tmp_path_factory.mktemp("runs")
    return [train_spec(spec_for(v, s, k, runs, scenario, checkpoint)) for v, s, k in RUN_CELLS]


@pytest.fixture(scope="session")
def process_pool():
    """Two spawn workers shared by the tests that need warm ones (starting workers is the slow part)."""
    with WorkerPool("process", workers=2, progress=False) as pool:
        yield pool


@pytest.fixture(scope="session")
def evaluated(tmp_path_factory, trained_runs, scenario, process_pool):
    """(out_dir, per-episode table, written paths) of one evaluation of the runs, on 2 workers."""
    out = tmp_path_factory.mktemp("results")
    df = evaluate_runs(trained_runs, out, eval_config(scenario), pool=process_pool)
    paths = write_results(df, out, run_dirs=trained_runs)
    return out, df, paths
