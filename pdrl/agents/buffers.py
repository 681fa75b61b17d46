"""``PDRLReplayBuffer``: stable-baselines3's ``ReplayBuffer`` with a cheaper minibatch.

SB3 copies each of the five sampled arrays into a new tensor (``th.tensor``, with its dtype
inference and argument parsing) after fancy-indexing them out of the buffer. The fancy index
already makes fresh arrays, so ``th.from_numpy`` wraps them without a second copy. The same
random draws in the same order (``np.random.randint`` for the rows, then for the env columns), the
same values and dtypes: a seeded run samples the same minibatches as with SB3's buffer.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


class PDRLReplayBuffer(ReplayBuffer):
    """``ReplayBuffer`` whose samples wrap the indexed arrays instead of copying them once more."""

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        if env is not None or self.optimize_memory_usage or self.device.type != "cpu":
            return super()._get_samples(batch_inds, env=env)
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002 - as SB3: the same global draws
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        return ReplayBufferSamples(
            th.from_numpy(self.observations[batch_inds, env_indices, :]),
            th.from_numpy(self.actions[batch_inds, env_indices, :]),
            th.from_numpy(self.next_observations[batch_inds, env_indices, :]),
            th.from_numpy(dones.reshape(-1, 1)),
            th.from_numpy(self.rewards[batch_inds, env_indices].reshape(-1, 1)),
        )
