"""The update prepared while the env subprocess steps (``PDRLDQN.prepare_update``) is the same update:
a run through a SubprocVecEnv (updates ahead) ends with bit-identical weights and losses to the same
seeded run in-process (DummyVecEnv, SB3's order), including steps whose minibatch holds the
transition of the step itself, target copies and Averaged-DQN snapshots, and the noisy layers' draws."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import tests.agents.tiny_env  # noqa: F401 - registers TinyHighway-v0
from pdrl.agents import AgentConfig, make_agent
from pdrl.agents.dqn import UpdateAheadVecEnv


def make_tiny() -> gym.Env:
    return gym.make("TinyHighway-v0")


def run(cfg: AgentConfig, vec_env: type) -> tuple[dict[str, th.Tensor], list[float], dict[str, int]]:
    env = vec_env([make_tiny])
    model = make_agent(cfg, env, seed=11)
    losses: list[float] = []
    kinds = {"ahead": 0, "rows_only": 0, "serial": 0}
    train = model.train

    def counted(*args, **kwargs):
        a = model._ahead
        kinds["serial" if a is None else "ahead" if a.loss is not None else "rows_only"] += 1
        train(*args, **kwargs)
        losses.append(model.last_loss)

    model.train = counted
    try:
        model.learn(500)
        assert isinstance(model.env, UpdateAheadVecEnv) == (vec_env is SubprocVecEnv)
    finally:
        env.close()
    return {k: v.clone() for k, v in model.policy.state_dict().items()}, losses, kinds


@pytest.mark.parametrize("cfg", [
    AgentConfig(variant="dqn"),
    AgentConfig(variant="averaged", averaged_k=3, double=True, dueling=True, noisy=True),
], ids=["dqn", "double+duelling+noisy+averaged3"])
def test_updates_ahead_are_the_same_updates(cfg):
    cfg = AgentConfig(**{**cfg.__dict__, "net_arch": (16, 16), "learning_starts": 40, "buffer_size": 150,
                         "batch_size": 16, "target_update_interval": 60})
    serial_w, serial_l, serial_k = run(cfg, DummyVecEnv)
    ahead_w, ahead_l, ahead_k = run(cfg, SubprocVecEnv)
    assert serial_k["ahead"] == serial_k["rows_only"] == 0
    # every path is taken: prepared, rows drawn but the step's own row in the batch, target-copy steps
    assert ahead_k["ahead"] > 300 and ahead_k["rows_only"] > 5 and ahead_k["serial"] >= 7
    assert ahead_l == serial_l
    assert serial_w.keys() == ahead_w.keys()
    for k in serial_w:
        assert th.equal(serial_w[k], ahead_w[k]), k
