"""Real runs (libsumo env, a few hundred training decisions): loading them without unpickling plays
the episodes the SB3-loaded model played, and their published folders evaluate like the runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch as th

from pdrl.agents import PDRLDQN, mean_weights
from pdrl.experiments import evaluate, publish
from pdrl.experiments.evaluate import episodes_for, evaluate_runs, methods_for
from pdrl.experiments.results import write_results
from pdrl.experiments.runs import RunInfo, env_spaces, load_agent, load_policy, read_run
from tests.evaluate.conftest import eval_config


def test_policy_outputs_equal_the_sb3_loaded_ones(trained_runs):
    for d in trained_runs:
        run = read_run(d)
        space, _ = env_spaces(run)
        space.seed(0)
        obs = np.stack([space.sample() for _ in range(64)])
        sb3 = PDRLDQN.load(run.model_path, device="cpu")
        policy = load_policy(run)
        with th.no_grad(), mean_weights(policy.q_net):
            np.testing.assert_array_equal(policy.q_net(th.as_tensor(obs)).numpy(), sb3.q_values(obs))
        act = load_agent(run)
        assert [act(o) for o in obs] == [int(sb3.predict(o, deterministic=True)[0]) for o in obs]


def _play_both(task):
    """In a worker: the method's episodes with the model loaded by PDRLDQN.load (as evaluation did
    before), then with load_agent, in the same env."""
    m, specs = task
    env = evaluate._env_for(m)
    sb3 = PDRLDQN.load(m.model_path, device="cpu")

    def old(obs):
        return int(sb3.predict(obs, deterministic=True)[0])

    before = [evaluate.run_episode(env, old, s) for s in specs]
    run = RunInfo(run_dir=Path(m.model_path).parent, name=m.run, variant=m.variant, state=m.state, traffic=m.traffic,
                  seed=m.seed, model_path=Path(m.model_path), env_id=m.env_id, env_kwargs=m.env_kwargs)
    new = load_agent(run, env.observation_space, env.action_space)
    return before, [evaluate.run_episode(env, new, s) for s in specs]


def test_episodes_are_those_the_sb3_loaded_model_played(trained_runs, scenario, process_pool):
    cfg = eval_config(scenario, episodes=3, rule_based=())
    methods = methods_for([trained_runs[0], trained_runs[3]], cfg)  # dqn/base and noisy/predicted
    specs = tuple(episodes_for(methods, cfg))
    for before, after in process_pool.map(_play_both, [(m, specs) for m in methods]):
        assert before == after


def test_published_agents_evaluate_like_their_runs(trained_runs, scenario, process_pool, tmp_path, capsys):
    agents = publish.publish(trained_runs, tmp_path / "agents")
    assert all(a.name == Path(d).name for a, d in zip(agents, trained_runs, strict=True))
    assert all(sum(f.stat().st_size for f in a.iterdir()) < 400_000 for a in agents)
    cfg = eval_config(scenario, episodes=4, rule_based=())
    df = evaluate_runs(trained_runs, tmp_path / "runs", cfg, pool=process_pool)
    write_results(df, tmp_path / "runs", run_dirs=None, figures=False)
    # the command, on the published folders alone (no training, no SB3 zip)
    out = tmp_path / "published"
    argv = [*map(str, agents), "--episodes", "4", "--seed", "0", "--scenario", str(scenario), "--recordings", "3",
            "--rule-based", "", "--workers", "2", "--no-progress", "--no-figures", "--out", str(out)]
    assert evaluate.main(argv) == 0, capsys.readouterr().err
    assert not list((tmp_path / "agents").rglob("*.zip"))
    for name in ("episodes.csv", "runs.csv"):
        assert (out / name).read_bytes() == (tmp_path / "runs" / name).read_bytes(), name
    assert len(df) == 4 * len(trained_runs) and set(df["run"]) == {a.name for a in agents}
