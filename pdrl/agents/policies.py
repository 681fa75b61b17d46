"""Q-networks and the DQN policy for the PDRL variants.

``PDRLPolicy`` is stable-baselines3's ``DQNPolicy`` with three switches:

- ``dueling``: a shared MLP trunk, then a value head V(s) and an advantage head A(s, a),
  combined as ``Q = V + A - mean_a A`` (Wang et al. 2016);
- ``noisy``: every linear layer is a factorised Gaussian ``NoisyLinear`` (Fortunato et al. 2018);
- ``averaged_k``: K > 1 keeps the K most recent target networks (Averaged DQN, Anschel et al.
  2017) as fixed-size, saved submodules; ``target_q_values`` is their mean.
"""

from __future__ import annotations

import functools
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from pdrl.agents.noisy import NoisyLinear, mean_weights, reset_noise


class QHead(nn.Module):
    """MLP from features to one Q-value per action, plain or duelling, with plain or noisy layers."""

    def __init__(
        self,
        features_dim: int,
        n_actions: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        dueling: bool,
        noisy: bool,
        sigma0: float,
    ) -> None:
        super().__init__()
        linear = functools.partial(NoisyLinear, sigma0=sigma0) if noisy else nn.Linear
        layers: list[nn.Module] = []
        last = features_dim
        for width in net_arch:
            layers += [linear(last, width), activation_fn()]
            last = width
        self.trunk = nn.Sequential(*layers)
        self.dueling = dueling
        if dueling:
            self.value = linear(last, 1)
            self.advantage = linear(last, n_actions)
        else:
            self.out = linear(last, n_actions)

    def forward(self, features: th.Tensor) -> th.Tensor:
        h = self.trunk(features)
        if not self.dueling:
            q: th.Tensor = self.out(h)
            return q
        adv: th.Tensor = self.advantage(h)
        value: th.Tensor = self.value(h)
        return value + adv - adv.mean(dim=1, keepdim=True)


class PDRLQNetwork(QNetwork):
    """SB3 ``QNetwork`` whose ``q_net`` is a ``QHead``; deterministic prediction uses mean weights."""

    def __init__(
        self,
        observation_space: spaces.Space[Any],
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        dueling: bool = False,
        noisy: bool = False,
        sigma0: float = 0.5,
    ) -> None:
        super().__init__(
            observation_space, action_space, features_extractor, features_dim, net_arch, activation_fn, normalize_images
        )
        self.dueling, self.noisy, self.sigma0 = dueling, noisy, sigma0
        # SB3 declares q_net as nn.Sequential, but only ever calls it: any Module mapping features to Q-values fits
        self.q_net = QHead(  # type: ignore[assignment]
            features_dim, int(action_space.n), self.net_arch, activation_fn, dueling, noisy, sigma0)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        if deterministic and self.noisy:
            with mean_weights(self):
                q: th.Tensor = self(observation)
                return q.argmax(dim=1).reshape(-1)
        q = self(observation)
        return q.argmax(dim=1).reshape(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(dueling=self.dueling, noisy=self.noisy, sigma0=self.sigma0)
        return data


class PDRLPolicy(DQNPolicy):
    """``DQNPolicy`` with duelling / noisy Q-networks and Averaged-DQN target snapshots."""

    q_net: PDRLQNetwork
    q_net_target: PDRLQNetwork
    target_snapshots: nn.ModuleList
    """Averaged DQN's ring of K target networks (averaged_k > 1 only)."""
    n_snapshots: th.Tensor
    """Snapshots pushed so far (a buffer; averaged_k > 1 only)."""

    def __init__(
        self,
        *args: Any,
        dueling: bool = False,
        noisy: bool = False,
        sigma0: float = 0.5,
        averaged_k: int = 1,
        **kwargs: Any,
    ) -> None:
        if averaged_k < 1:
            raise ValueError(f"averaged_k must be >= 1 (1 = plain target network), got {averaged_k}")
        # read by make_q_net / _build, which DQNPolicy.__init__ calls
        self.dueling, self.noisy, self.sigma0, self.averaged_k = dueling, noisy, sigma0, averaged_k
        super().__init__(*args, **kwargs)

    def make_q_net(self) -> PDRLQNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return PDRLQNetwork(**net_args, dueling=self.dueling, noisy=self.noisy, sigma0=self.sigma0).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        if self.averaged_k > 1:
            nets = [self.make_q_net() for _ in range(self.averaged_k)]
            self.target_snapshots = nn.ModuleList(nets)
            for net in nets:
                net.set_training_mode(False)
                net.requires_grad_(False)
            self.register_buffer("n_snapshots", th.zeros((), dtype=th.long))
            self.push_snapshot()

    @th.no_grad()
    def push_snapshot(self) -> None:
        """Store the current target network in the ring of K snapshots (Averaged DQN)."""
        if self.averaged_k == 1:
            return
        slot = int(self.n_snapshots) % self.averaged_k
        self.target_snapshots[slot].load_state_dict(self.q_net_target.state_dict())
        self.n_snapshots += 1

    def target_q_values(self, obs: th.Tensor) -> th.Tensor:
        """Q-values of the target: the target network, or the mean over the filled snapshots."""
        if self.averaged_k == 1:
            q: th.Tensor = self.q_net_target(obs)
            return q
        filled = min(int(self.n_snapshots), self.averaged_k)
        return th.stack([self.target_snapshots[i](obs) for i in range(filled)]).mean(dim=0)

    def reset_noise(self) -> None:
        """Resample the noise of every network (no-op without noisy layers)."""
        if self.noisy:
            reset_noise(self)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(dueling=self.dueling, noisy=self.noisy, sigma0=self.sigma0, averaged_k=self.averaged_k)
        return data
