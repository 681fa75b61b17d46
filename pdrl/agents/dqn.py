"""``PDRLDQN``: stable-baselines3's DQN with a target hook, so the variants compose.

One ``train()`` override; the TD target comes from ``td_target`` and ``next_state_values``:

- plain: ``max_a' Q_target(s', a')``;
- ``double``: the online network picks ``argmax_a' Q(s', a')``, the target network evaluates it;
- Averaged DQN (policy ``averaged_k`` > 1): ``Q_target`` is the mean of the K most recent target
  snapshots (only the filled ones early in training), then max (or the double evaluation);
- duelling and noisy live in the policy's network (``PDRLPolicy``).

Noisy networks: noise is resampled before every non-deterministic ``predict`` (so once per env step
while collecting rollouts, although SB3 collects in eval mode) and once per gradient batch (online,
target and snapshots); deterministic prediction uses the mean weights.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from torch.nn import functional as F

from pdrl.agents.buffers import PDRLReplayBuffer
from pdrl.agents.noisy import mean_weights
from pdrl.agents.policies import PDRLPolicy

LOSSES = ("mse", "huber")


class PDRLDQN(DQN):
    """DQN with double / averaged targets, duelling / noisy networks and an optional episode budget.

    :param double: Double DQN target (online argmax, target evaluation).
    :param loss: "mse" (squared TD error, the paper) or "huber" (SB3's default).
    :param episode_budget: when set, the exploration schedule runs over episodes instead of steps
        (progress = finished episodes / budget); stopping at the budget is the caller's job.
    Other arguments are SB3 DQN's; policy switches go in ``policy_kwargs`` (see ``PDRLPolicy``).
    """

    policy: PDRLPolicy

    def __init__(
        self,
        policy: str | type[PDRLPolicy] = PDRLPolicy,
        env: Any = None,
        *,
        double: bool = False,
        loss: Literal["mse", "huber"] = "mse",
        episode_budget: int | None = None,
        **kwargs: Any,
    ) -> None:
        if loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")
        self.double = double
        self.loss = loss
        self.episode_budget = episode_budget
        self.last_loss = float("nan")
        kwargs.setdefault("replay_buffer_class", PDRLReplayBuffer)
        super().__init__(policy, env, **kwargs)

    # --- the target hook -------------------------------------------------------------------------
    def next_state_values(self, next_obs: th.Tensor) -> th.Tensor:
        """Bootstrap value of ``next_obs``, shape (batch, 1)."""
        q_target = self.policy.target_q_values(next_obs)
        if self.double:
            greedy = self.q_net(next_obs).argmax(dim=1, keepdim=True)
            return q_target.gather(1, greedy)
        return q_target.max(dim=1, keepdim=True).values

    def td_target(
        self, rewards: th.Tensor, next_obs: th.Tensor, dones: th.Tensor, discounts: float | th.Tensor
    ) -> th.Tensor:
        """``r + (1 - done) * gamma * V(s')``, shape (batch, 1)."""
        with th.no_grad():
            return rewards + (1 - dones) * discounts * self.next_state_values(next_obs)

    # --- SB3 overrides -----------------------------------------------------------------------------
    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            losses.append(self._gradient(data))
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.last_loss = losses[0] if len(losses) == 1 else float(np.mean(losses))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", self.last_loss)

    def _gradient(self, data: ReplayBufferSamples) -> float:
        """The TD loss of one minibatch and its clipped gradient in ``.grad``; the parameters are untouched."""
        discounts = data.discounts if data.discounts is not None else self.gamma
        self.policy.reset_noise()
        target = self.td_target(data.rewards, data.next_observations, data.dones, discounts)
        current = th.gather(self.q_net(data.observations), dim=1, index=data.actions.long())
        loss = (F.mse_loss if self.loss == "mse" else F.smooth_l1_loss)(current, target)
        # the optimiser's parameters; only they get gradients (SB3 clips every policy parameter: the others have none)
        params = [p for group in self.policy.optimizer.param_groups for p in group["params"]]
        for p in params:  # optimizer.zero_grad() (set_to_none) without its profiling wrapper
            p.grad = None
        loss.backward()  # type: ignore[no-untyped-call]  # torch leaves Tensor.backward unannotated
        # foreach: one call for all the norms and one for the scaling, the same numbers as the loop
        th.nn.utils.clip_grad_norm_(params, self.max_grad_norm, foreach=True)
        return float(loss.item())

    def _on_step(self) -> None:
        super()._on_step()  # counts the call, maybe copies the online net into the target, epsilon
        if self._n_calls % max(self.target_update_interval // self.n_envs, 1) == 0:
            self.policy.push_snapshot()

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        if not deterministic:
            self.policy.reset_noise()
        if not self._plain_batch(observation, state):
            return super().predict(observation, state, episode_start, deterministic)
        # SB3's DQN.predict and BasePolicy.predict for a batch of Box observations, without their generic
        # checks and conversions: the same random draws in the same order, the same actions
        assert isinstance(observation, np.ndarray)  # checked by _plain_batch
        if not deterministic and np.random.rand() < self.exploration_rate:  # noqa: NPY002 - SB3's global draw
            return np.array([self.action_space.sample() for _ in range(len(observation))]), None
        if self.policy.training:
            self.policy.set_training_mode(False)
        with th.no_grad():
            actions = self.policy._predict(th.from_numpy(observation), deterministic=deterministic)
        return actions.numpy(), None

    def _plain_batch(self, observation: Any, state: Any) -> bool:
        """A float32 batch of flat Box observations on the CPU: the case ``predict`` takes a short cut for."""
        space = self.observation_space
        return (
            state is None
            and isinstance(observation, np.ndarray)
            and observation.dtype == np.float32
            and isinstance(space, spaces.Box)
            and observation.shape[1:] == space.shape
            and len(space.shape) == 1
            and self.device.type == "cpu"
        )

    def _update_current_progress_remaining(self, num_timesteps: int, total_timesteps: int) -> None:
        if self.episode_budget:
            self._current_progress_remaining = max(0.0, 1.0 - self._episode_num / self.episode_budget)
        else:
            super()._update_current_progress_remaining(num_timesteps, total_timesteps)

    def q_values(self, obs: np.ndarray, *, deterministic: bool = True) -> np.ndarray:
        """Online Q-values for a batch of observations (mean weights when ``deterministic``)."""
        obs_t, _ = self.policy.obs_to_tensor(obs)
        with th.no_grad():
            if deterministic:
                with mean_weights(self.q_net):
                    q: th.Tensor = self.q_net(obs_t)
                    return q.cpu().numpy()
            q = self.q_net(obs_t)
            return q.cpu().numpy()
