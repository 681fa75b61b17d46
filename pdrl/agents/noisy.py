"""Factorised Gaussian noisy linear layer (Fortunato et al. 2018, "Noisy Networks for Exploration").

``y = (mu_w + sigma_w * eps_w) x + (mu_b + sigma_b * eps_b)`` with
``eps_w = f(eps_out) f(eps_in)^T``, ``eps_b = f(eps_out)``, ``f(x) = sign(x) sqrt(|x|)``.

The noise is deliberately *not* gated on ``module.training``: stable-baselines3 collects rollouts
with the network in eval mode and keeps the target network in eval mode, so gating on it would
silently switch exploration off. Noise is on unless ``use_noise`` is False; the owner decides
when to resample (``reset_noise``) and when to act on the mean weights (``mean_weights``).
The current noise sample lives in buffers, so it is saved and loaded with the weights.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import torch as th
from torch import nn


class NoisyLinear(nn.Module):
    """Linear layer with learnt factorised Gaussian noise on weights and bias."""

    eps_in: th.Tensor
    eps_out: th.Tensor
    """The current noise sample (buffers, registered in __init__)."""

    def __init__(self, in_features: int, out_features: int, sigma0: float = 0.5) -> None:
        super().__init__()
        self.in_features = in_features
        self.out_features = out_features
        self.sigma0 = sigma0
        self.weight_mu = nn.Parameter(th.empty(out_features, in_features))
        self.weight_sigma = nn.Parameter(th.empty(out_features, in_features))
        self.bias_mu = nn.Parameter(th.empty(out_features))
        self.bias_sigma = nn.Parameter(th.empty(out_features))
        self.register_buffer("eps_in", th.zeros(in_features))
        self.register_buffer("eps_out", th.zeros(out_features))
        self.use_noise = True
        self.reset_parameters()
        self.reset_noise()

    def reset_parameters(self) -> None:
        """The paper's initialisation: mu ~ U(-1/sqrt(p), 1/sqrt(p)), sigma = sigma0 / sqrt(p)."""
        bound = 1.0 / math.sqrt(self.in_features)
        nn.init.uniform_(self.weight_mu, -bound, bound)
        nn.init.uniform_(self.bias_mu, -bound, bound)
        nn.init.constant_(self.weight_sigma, self.sigma0 / math.sqrt(self.in_features))
        nn.init.constant_(self.bias_sigma, self.sigma0 / math.sqrt(self.in_features))

    @staticmethod
    def _scaled(n: int, device: th.device) -> th.Tensor:
        x = th.randn(n, device=device)
        return x.sign() * x.abs().sqrt()

    @th.no_grad()
    def reset_noise(self) -> None:
        """Draw a fresh noise sample (torch's global RNG, so seeded runs repeat)."""
        self.eps_in.copy_(self._scaled(self.in_features, self.eps_in.device))
        self.eps_out.copy_(self._scaled(self.out_features, self.eps_out.device))

    def forward(self, x: th.Tensor) -> th.Tensor:
        if not self.use_noise:
            return nn.functional.linear(x, self.weight_mu, self.bias_mu)
        weight = self.weight_mu + self.weight_sigma * th.outer(self.eps_out, self.eps_in)
        bias = self.bias_mu + self.bias_sigma * self.eps_out
        return nn.functional.linear(x, weight, bias)

    def extra_repr(self) -> str:
        return f"in_features={self.in_features}, out_features={self.out_features}, sigma0={self.sigma0}"


def noisy_layers(module: nn.Module) -> list[NoisyLinear]:
    return [m for m in module.modules() if isinstance(m, NoisyLinear)]


def reset_noise(module: nn.Module) -> None:
    """Resample every noisy layer inside ``module``."""
    for layer in noisy_layers(module):
        layer.reset_noise()


@contextlib.contextmanager
def mean_weights(module: nn.Module) -> Iterator[None]:
    """Within the block every noisy layer of ``module`` uses its mean weights (no noise)."""
    layers = noisy_layers(module)
    previous = [layer.use_noise for layer in layers]
    for layer in layers:
        layer.use_noise = False
    try:
        yield
    finally:
        for layer, p in zip(layers, previous, strict=True):
            layer.use_noise = p
