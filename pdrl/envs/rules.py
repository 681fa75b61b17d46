"""Rule-based reference policies that drive through the same env (``policy.act(env) -> action``).

- ``keep``: always keep the lane (the ego's IDM does the rest).
- ``mobil``: MOBIL lane changes (Kesting, Treiber & Helbing 2007) on top of the same IDM, with the
  other vehicles assumed to follow that IDM too. A change to lane L is made when it is safe
  (no overlap with the target lane's front and rear neighbours and the new follower would not have
  to brake harder than ``b_safe``) and its incentive

      (a_ego_new - a_ego_now) + p * (delta a_new_follower + delta a_old_follower) - bias_left

  exceeds ``threshold``; ``bias_left`` (the keep-right rule of European highways) is subtracted for a
  left change and added for a right one. Because replayed vehicles cannot react, a change also needs a
  time to collision of at least ``min_ttc`` with both target-lane neighbours at constant speeds.
  Defaults: p = 0.3, threshold = 0.2 m/s², bias 0.2 m/s², b_safe = 4 m/s² (the paper's safe
  deceleration), min_ttc = 4 s; no change in the first ``blind_zone`` = 80 m of the stretch (nothing
  upstream of it is recorded).
- ``random``: uniform over the actions with an effect (``action_masks``), seeded.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np

from pdrl.sim.idm import idm_accel

if TYPE_CHECKING:
    from gymnasium import Env
    from numpy.typing import NDArray

    from pdrl.envs.config import EnvConfig
    from pdrl.sim.scenario import Scenario
    from pdrl.sim.world import World

LF, LR, OF, OR, RF, RR = range(6)


class Policy(Protocol):
    name: str

    def act(self, env: Env[Any, Any]) -> int:
        """The action for the env's current state; ``env`` is a HighwayEnv, possibly wrapped."""
        ...


class RuleEnv(Protocol):
    """What the rule policies read of the env (pdrl.envs.highway.HighwayEnv; not imported: the env's
    render CLI imports this module)."""

    cfg: EnvConfig
    scn: Scenario

    def action_masks(self) -> NDArray[np.bool_]: ...

    def live_world(self) -> World: ...

    def neighbour_ids(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]: ...


def _highway(env: Env[Any, Any]) -> RuleEnv:
    # the rule policies drive pdrl's HighwayEnv (through any wrappers); unwrapped is typed as a plain Env
    return cast("RuleEnv", env.unwrapped)


class KeepLane:
    name = "keep"

    def act(self, env: Env[Any, Any]) -> int:
        return 0


class RandomPolicy:
    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, env: Env[Any, Any]) -> int:
        valid = np.flatnonzero(_highway(env).action_masks())
        return int(self.rng.choice(valid))


@dataclass
class MOBIL:
    politeness: float = 0.3
    """p: weight of the followers' acceleration changes."""
    threshold: float = 0.2
    """Minimum incentive (m/s²)."""
    bias_left: float = 0.2
    """Keep-right bias (m/s²): a left change must gain this much more."""
    b_safe: float = 4.0
    """Largest deceleration a change may impose on the new follower (m/s²)."""
    min_ttc: float = 4.0
    """Replayed vehicles do not brake for the ego: a change also needs this time to collision (s) at
    constant speeds with the target lane's front and rear vehicles."""
    blind_zone: float = 80.0
    """No change while the ego's rear is less than this far (m) into the observed stretch: the recording
    shows nothing upstream, so a fast follower can appear right behind."""
    name: str = "mobil"

    def act(self, env: Env[Any, Any]) -> int:
        hw = _highway(env)
        mask = hw.action_masks()
        if not (mask[1] or mask[2]):
            return 0
        w, p = hw.live_world(), hw.cfg.idm
        if w.x - w.ego_len - hw.scn.stretch[0] < self.blind_zone:
            return 0
        idx, _, gaps = hw.neighbour_ids()
        x, ln, sp = w.o_x, w.o_len, w.o_speed

        def acc(v: float, gap: float | None, v_lead: float) -> float:
            return idm_accel(v, gap, v_lead, p) if gap is not None else idm_accel(v, None, 0.0, p)

        def lead_of(slot: int) -> tuple[float | None, float]:  # (gap to the ego, speed) of a front slot, or (None, 0)
            return (None, 0.0) if idx[slot] < 0 else (float(gaps[slot]), float(sp[idx[slot]]))

        def between(front: int, rear: int) -> tuple[float | None, float]:  # gap from the rear slot's vehicle to the front slot's, or None
            if idx[front] < 0:
                return None, 0.0
            return float(x[idx[front]] - ln[idx[front]] - x[idx[rear]]), float(sp[idx[front]])

        g, vl = lead_of(OF)
        a_now = acc(w.v, g, vl)
        # the old follower: behind the ego now, behind the ego's leader after the change
        d_old = 0.0
        if idx[OR] >= 0:
            vf = float(sp[idx[OR]])
            g2, vl2 = between(OF, OR)
            d_old = acc(vf, g2, vl2) - acc(vf, float(gaps[OR]), w.v)
        best, best_gain = 0, self.threshold
        for action, front, rear, bias in ((1, LF, LR, -self.bias_left), (2, RF, RR, self.bias_left)):
            if not mask[action]:
                continue
            if (idx[front] >= 0 and gaps[front] <= 0) or (idx[rear] >= 0 and gaps[rear] <= 0):
                continue  # a vehicle alongside
            if idx[front] >= 0 and w.v - sp[idx[front]] > 0 and gaps[front] < self.min_ttc * (w.v - sp[idx[front]]):
                continue
            if idx[rear] >= 0 and sp[idx[rear]] - w.v > 0 and gaps[rear] < self.min_ttc * (sp[idx[rear]] - w.v):
                continue
            g, vl = lead_of(front)
            a_new = acc(w.v, g, vl)
            d_new = 0.0
            if idx[rear] >= 0:
                vf = float(sp[idx[rear]])
                behind_ego = acc(vf, float(gaps[rear]), w.v)
                if behind_ego < -self.b_safe:
                    continue  # unsafe for the new follower
                g2, vl2 = between(front, rear)
                d_new = behind_ego - acc(vf, g2, vl2)
            gain = a_new - a_now + self.politeness * (d_new + d_old) + bias
            if gain > best_gain:
                best, best_gain = action, gain
        return best


@dataclass(frozen=True)
class Rule:
    """A rule-based policy in the registry: how to build it, its table label, other names."""

    make: Callable[[int], Policy]
    """seed -> a policy with ``act(env) -> action``."""
    label: str
    aliases: tuple[str, ...] = ()


RULES: dict[str, Rule] = {
    "idm": Rule(lambda seed: KeepLane(), "Keep lane (IDM)", ("keep",)),
    "mobil": Rule(lambda seed: MOBIL(), "MOBIL"),
    "random": Rule(RandomPolicy, "Random"),
}
"""The rule-based policies, by the name evaluation uses; render and evaluation read them here."""
_RULE_ALIASES = {alias: name for name, rule in RULES.items() for alias in rule.aliases}


def rule_name(name: str) -> str:
    """The registry name of a rule or alias ("keep" -> "idm"); a ValueError listing them otherwise."""
    key = _RULE_ALIASES.get(name, name)
    if key not in RULES:
        raise ValueError(f"unknown rule-based policy {name!r}; known: {', '.join([*RULES, *_RULE_ALIASES])}")
    return key


def make_policy(name: str, seed: int = 0) -> Policy:
    """The rule-based policy ``name`` (or an alias), seeded (only ``random`` draws)."""
    return RULES[rule_name(name)].make(seed)
