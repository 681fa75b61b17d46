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


def test_predicted_env_keeps_torch_single_threaded(setup):
    """A predicted env made after libsumo is loaded (as in a sweep worker's second cell) leaves
    torch's thread count alone: libsumo's OpenMP BLAS shares the OpenMP runtime with torch."""
    import subprocess
    import sys
    import textwrap

    d, ckpt = setup
    code = textwrap.dedent(f"""
        import gymnasium as gym, torch
        import libsumo  # loads libsumo's OpenBLAS (OpenMP build)
        import pdrl
        torch.set_num_threads(1)
        env = gym.make("pdrl/Highway-v0", scenario_dir={str(d)!r}, recordings=[1], state="predicted",
                       predictor_checkpoint={str(ckpt)!r})
        env.reset(seed=0)
        for _ in range(5):
            env.step(0)
        print("threads", torch.get_num_threads())
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "threads 1" in out.stdout, out.stdout
