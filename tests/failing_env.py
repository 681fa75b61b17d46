"""An env that fails where it is told to (``gymnasium.make("tests.failing_env:Failing-v0", fail_at=...)``),
for the training command's error path: construction (init), reset, the ``after``-th step (step),
or a worker that dies without a message at that step (crash)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

MESSAGE = "the failing env failed on purpose at {where}; pick another where"


class Failing(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, fail_at: str = "init", after: int = 3, split: str = "train", seed: int | None = None):
        if fail_at == "init":
            raise ValueError(MESSAGE.format(where="init"))
        self.fail_at, self.after, self.split = fail_at, after, split
        self.observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.fail_at == "reset":
            raise FileNotFoundError(MESSAGE.format(where="reset"))
        return np.zeros(2, np.float32), {}

    def step(self, action: int):
        self.t += 1
        if self.fail_at == "step" and self.t >= self.after:
            raise RuntimeError(MESSAGE.format(where="step"))
        if self.fail_at == "crash" and self.t >= self.after:
            import os

            os._exit(7)  # a worker that dies without a message (as on a segfault)
        return np.zeros(2, np.float32), 0.0, self.t % 5 == 0, False, {}


gym.register("Failing-v0", entry_point=Failing)
