"""The env with state='predicted' (skipped until the env is in this checkout): check_env, deterministic,
replay and reactive traffic."""

import numpy as np
import pytest
import torch

envs = pytest.importorskip("pdrl.envs")
scenes = pytest.importorskip("pdrl.sim.scenes")

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from pdrl.predictor.checkpoint import save_checkpoint  # noqa: E402
from pdrl.predictor.model import AttentionCNN  # noqa: E402
from pdrl.predictor.train import PredictorTrainConfig  # noqa: E402


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("envp")
    scenes.write_scene(d, scenes.traffic(seed=1, minutes=1.0), recording=1, stretch=(0.0, 420.0))
    tc = PredictorTrainConfig()
    torch.manual_seed(0)
    ckpt = d / "best.pt"
    save_checkpoint(ckpt, AttentionCNN(tc.model_config()), tc, {"epoch": 1})
    return d, ckpt


def _make(setup, **kw):
    d, ckpt = setup
    return gym.make("pdrl/Highway-v0", scenario_dir=str(d), recordings=[1], state="predicted",
                    predictor_checkpoint=str(ckpt), **kw)  # fmt: skip


def _episode(env, seed, steps=40):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs.tobytes()]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(int(rng.integers(3)))
        out.append(obs.tobytes())
        if term or trunc:
            break
    return out


def test_check_env(setup):
    env = _make(setup)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("traffic", ["replay", "reactive"])
def test_deterministic(setup, traffic):
    runs = []
    for _ in range(2):
        env = _make(setup, traffic=traffic)
        runs.append(_episode(env, seed=3))
        env.close()
    assert runs[0] == runs[1]


def test_missing_checkpoint(setup, tmp_path):
    d, _ = setup
    with pytest.raises(FileNotFoundError, match="not found"):
        gym.make("pdrl/Highway-v0", scenario_dir=str(d), recordings=[1], state="predicted",
                 predictor_checkpoint=str(tmp_path / "none.pt"))  # fmt: skip
