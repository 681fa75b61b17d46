"""Agent configuration: the five named variants as presets over composable switches, and the
paper's hyperparameters as defaults (Yildirim et al., Sec. V / Table I; see docs/agents.md for
where the paper is ambiguous and what was chosen)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

import torch as th

from pdrl.agents.dqn import PDRLDQN
from pdrl.agents.policies import PDRLPolicy


@dataclass(frozen=True)
class Variant:
    """Which DQN pieces are switched on."""

    double: bool = False
    """Double DQN target: online argmax, target evaluation."""
    dueling: bool = False
    """Duelling network: Q = V + A - mean A."""
    noisy: bool = False
    """Factorised Gaussian NoisyNet layers instead of epsilon-greedy exploration."""
    averaged_k: int = 1
    """Averaged DQN: number of target snapshots averaged (1 = plain target network)."""


@dataclass(frozen=True)
class Preset:
    """A named variant: its switches, its label in tables and figures, and other names for it."""

    switches: Variant
    label: str
    aliases: tuple[str, ...] = ()


PRESETS: dict[str, Preset] = {
    "dqn": Preset(Variant(), "DQN", ("vanilla",)),
    "double": Preset(Variant(double=True), "Double DQN", ("ddqn",)),
    "averaged": Preset(Variant(averaged_k=5), "Averaged DQN", ("average", "avg")),
    "duelling": Preset(Variant(dueling=True), "Duelling DQN", ("dueling", "duel")),
    "noisy": Preset(Variant(noisy=True), "Noisy DQN", ("noisynet",)),
}
"""The variant registry, in the paper's Table II order: every other module reads names, labels and
aliases from here, so a new variant is one entry (plus its switch, if it needs a new one)."""
VARIANTS: dict[str, Variant] = {name: p.switches for name, p in PRESETS.items()}
ALIASES: dict[str, str] = {alias: name for name, p in PRESETS.items() for alias in p.aliases}


def variant_names() -> list[str]:
    return list(PRESETS)


def canonical_variant(name: str) -> str:
    """'Double_DQN', 'double-dqn', 'ddqn' -> 'double'; unknown names come back normalised
    (lower case, ``_`` for ``-`` and spaces, without a ``dqn`` suffix)."""
    v = name.strip().lower().replace("-", "_").replace(" ", "_")
    for suffix in ("_dqn", "dqn"):
        if v.endswith(suffix) and v != "dqn":
            v = v[: -len(suffix)].rstrip("_")
    return ALIASES.get(v, v)


def variant_label(name: str) -> str:
    """The table label of a variant name or alias; an unknown name comes back as it is."""
    preset_ = PRESETS.get(canonical_variant(name))
    return preset_.label if preset_ else name


def preset(name: str) -> Variant:
    """The named variant; a ValueError listing the known names otherwise."""
    key = ALIASES.get(name.lower(), name.lower())
    if key not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; choose one of {', '.join(VARIANTS)} (or an alias: {', '.join(ALIASES)})")
    return VARIANTS[key]


@dataclass(frozen=True)
class AgentConfig:
    """The agent: a named variant, optional switch overrides, and the hyperparameters."""

    variant: str = "dqn"
    """Preset: dqn, double, averaged, duelling or noisy. The switches below override it."""
    double: bool | None = None
    """Double DQN target (default: from the preset)."""
    dueling: bool | None = None
    """Duelling network head (default: from the preset)."""
    noisy: bool | None = None
    """NoisyNet exploration instead of epsilon-greedy (default: from the preset)."""
    averaged_k: int | None = None
    """Averaged DQN: target snapshots averaged, 1 = off (default: from the preset; 5 for averaged)."""
    sigma0: float = 0.5
    """NoisyNet initial noise scale sigma0 (factorised Gaussian)."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the Q-network MLP (ReLU)."""
    learning_rate: float = 1e-4
    """Adam learning rate."""
    gamma: float = 0.95
    """Discount factor per decision step."""
    buffer_size: int = 10_000
    """Replay memory size (transitions)."""
    batch_size: int = 32
    """Minibatch size (transitions per gradient step)."""
    loss: Literal["mse", "huber"] = "mse"
    """TD loss: squared error (the paper) or Huber (SB3's default)."""
    exploration_initial_eps: float = 1.0
    """Epsilon at the start of training (ignored for noisy: 0)."""
    exploration_final_eps: float = 0.01
    """Epsilon after the decay (ignored for noisy: 0)."""
    exploration_fraction: float = 0.2
    """Fraction of the budget (episodes or steps) over which epsilon decays linearly."""
    learning_starts: int = 1_000
    """Decision steps of uniformly random actions collected before learning starts."""
    target_update_interval: int = 1_000
    """Decision steps between target network copies (and Averaged-DQN snapshots)."""
    train_freq: int = 1
    """Decision steps (per env) between gradient phases."""
    gradient_steps: int = 1
    """Gradient steps per gradient phase."""
    max_grad_norm: float = 10.0
    """Gradient norm clip."""

    def resolved(self) -> AgentConfig:
        """The same config with the preset's switches filled in (validated)."""
        base = preset(self.variant)
        out = dataclasses.replace(
            self,
            variant=ALIASES.get(self.variant.lower(), self.variant.lower()),
            double=base.double if self.double is None else self.double,
            dueling=base.dueling if self.dueling is None else self.dueling,
            noisy=base.noisy if self.noisy is None else self.noisy,
            averaged_k=base.averaged_k if self.averaged_k is None else self.averaged_k,
        )
        out.validate()
        return out

    def validate(self) -> None:
        def bad(field: str, expected: str) -> ValueError:
            return ValueError(f"agent config: {field}={getattr(self, field)!r}, expected {expected}")

        if self.averaged_k is not None and self.averaged_k < 1:
            raise bad("averaged_k", "an integer >= 1")
        if not self.net_arch or any(w < 1 for w in self.net_arch):
            raise bad("net_arch", "one or more positive widths")
        for name in ("learning_rate", "sigma0"):
            if getattr(self, name) <= 0:
                raise bad(name, "> 0")
        if not 0 <= self.gamma <= 1:
            raise bad("gamma", "within [0, 1]")
        for name in ("buffer_size", "batch_size", "train_freq", "target_update_interval"):
            if getattr(self, name) < 1:
                raise bad(name, ">= 1")
        if self.gradient_steps < 1 and self.gradient_steps != -1:
            raise bad("gradient_steps", ">= 1 or -1 (as many as env steps)")
        for name in ("exploration_initial_eps", "exploration_final_eps", "exploration_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise bad(name, "within [0, 1]")
        if self.loss not in ("mse", "huber"):
            raise bad("loss", "'mse' or 'huber'")
        if self.learning_starts < 0:
            raise bad("learning_starts", ">= 0")

    def variant_label(self) -> str:
        """Short name for run directories: the preset name, or the switches when overridden."""
        r = self.resolved()
        # resolved() has filled every switch in from the preset
        assert r.double is not None and r.dueling is not None and r.noisy is not None and r.averaged_k is not None
        if Variant(r.double, r.dueling, r.noisy, r.averaged_k) == preset(r.variant):
            return r.variant
        parts = [p for p, on in (("double", r.double), ("duelling", r.dueling), ("noisy", r.noisy)) if on]
        if r.averaged_k and r.averaged_k > 1:
            parts.append(f"averaged{r.averaged_k}")
        return "+".join(parts) or "dqn"


def make_agent(
    cfg: AgentConfig,
    env: Any,
    *,
    seed: int | None = None,
    episode_budget: int | None = None,
    device: str = "cpu",
    verbose: int = 0,
) -> PDRLDQN:
    """A ``PDRLDQN`` for ``env`` (a gymnasium env or SB3 VecEnv) configured by ``cfg``."""
    r = cfg.resolved()
    eps0, eps1 = (0.0, 0.0) if r.noisy else (r.exploration_initial_eps, r.exploration_final_eps)
    return PDRLDQN(
        PDRLPolicy,
        env,
        double=bool(r.double),
        loss=r.loss,
        episode_budget=episode_budget,
        learning_rate=r.learning_rate,
        buffer_size=r.buffer_size,
        learning_starts=r.learning_starts,
        batch_size=r.batch_size,
        gamma=r.gamma,
        train_freq=r.train_freq,
        gradient_steps=r.gradient_steps,
        target_update_interval=r.target_update_interval,
        exploration_fraction=r.exploration_fraction,
        exploration_initial_eps=eps0,
        exploration_final_eps=eps1,
        max_grad_norm=r.max_grad_norm,
        policy_kwargs=policy_kwargs(r),
        seed=seed,
        device=device,
        verbose=verbose,
    )


def policy_kwargs(cfg: AgentConfig) -> dict[str, Any]:
    """``PDRLPolicy``'s keyword arguments for ``cfg`` (what ``make_agent`` builds and
    ``pdrl.agents.weights.build_policy`` rebuilds from a run's config)."""
    r = cfg.resolved()
    return dict(
        net_arch=list(r.net_arch),
        activation_fn=th.nn.ReLU,
        optimizer_class=th.optim.Adam,
        # one fused kernel for the whole Adam step instead of ~8 tensor ops per parameter: about a sixth
        # of an update on this CPU; the same Adam, rounded differently in the last bit (~3e-8 after 300 steps)
        optimizer_kwargs=dict(fused=True),
        dueling=bool(r.dueling),
        noisy=bool(r.noisy),
        sigma0=r.sigma0,
        averaged_k=int(r.averaged_k or 1),
    )
