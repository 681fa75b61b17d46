"""The five DQN variants of the paper on stable-baselines3, as composable pieces.

- ``PRESETS``: the variant registry (names, switches, labels, aliases); ``AgentConfig``: the
  paper's hyperparameters;
- ``make_agent(cfg, env, seed=...)``: a configured ``PDRLDQN``;
- ``PDRLDQN.load(path)``: a saved agent, with its target snapshots and noise state (it unpickles the
  zip's ``data``: only for files you wrote yourself);
- ``pdrl.agents.weights``: a saved policy rebuilt from its config and tensors only, nothing unpickled
  (what ``pdrl evaluate`` and ``pdrl publish`` load), and the published-agent folder's format.
"""

from pdrl.agents.config import (
    ALIASES,
    PRESETS,
    VARIANTS,
    AgentConfig,
    Preset,
    Variant,
    canonical_variant,
    make_agent,
    preset,
    variant_label,
    variant_names,
)
from pdrl.agents.dqn import PDRLDQN
from pdrl.agents.noisy import NoisyLinear, mean_weights
from pdrl.agents.policies import PDRLPolicy, PDRLQNetwork

__all__ = [
    "ALIASES",
    "PRESETS",
    "VARIANTS",
    "AgentConfig",
    "NoisyLinear",
    "PDRLDQN",
    "PDRLPolicy",
    "PDRLQNetwork",
    "Preset",
    "Variant",
    "canonical_variant",
    "make_agent",
    "mean_weights",
    "preset",
    "variant_label",
    "variant_names",
]
