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
- ``intention-mobil``: MOBIL (the same parameters and criteria) on a view of the traffic in which a
  neighbour about to change lanes is already in the lane it is entering. A neighbour *enters* a lane
  when its probability of that change (P_LLC for a left change, P_RLC for a right one) is at least
  ``p_min`` = 0.5 and its TTLC at most ``ttlc_max`` = 4 s (the ego's 3 s lane change plus 1 s), as
  the env's intention provider gives them (``env.intentions()``: ground truth or predicted; state
  ``base`` is an error). It then counts in its new lane as well as its current one (never removed
  from a lane: the view only adds vehicles): each of the six slots holds the nearest of its own
  vehicle and the vehicles entering its lane on its side (ahead / behind) of the ego. Entering the
  ego's target lane: the ego's own front or rear neighbour changing the same way, and the nearest
  vehicle ahead and behind in the lane beyond the target heading into it. Entering the ego's lane
  (a cut-in): the front or rear neighbour of either side lane heading into it. So the ego does not
  change into a lane someone is about to enter beside it (MOBIL's alongside, time-to-collision and
  ``b_safe`` criteria, or a lost incentive, now see that vehicle), and a neighbour about to cut in
  ahead becomes its own-lane leader, whose small gap makes moving away pay when MOBIL's safety
  criterion allows it. ``plain_action`` says what MOBIL would have done.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np

from pdrl.sim import geometry
from pdrl.sim.idm import idm_accel
from pdrl.sim.intention import EMPTY_FEATURES
from sumo_net import LANE_WIDTH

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

    def intentions(self, rows: NDArray[np.int64] | None = None) -> NDArray[np.float32]: ...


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
        w = hw.live_world()
        if w.x - w.ego_len - hw.scn.stretch[0] < self.blind_zone:
            return 0
        idx, _, gaps = hw.neighbour_ids()
        return self.decide(hw, mask, idx, gaps)

    def decide(self, hw: RuleEnv, mask: NDArray[np.bool_], idx: NDArray[np.int64], gaps: NDArray[np.float64]) -> int:
        """The action once a change is possible and the ego is past the blind zone: :meth:`choose` on the
        env's neighbour slots (a subclass may decide on another view of them)."""
        return self.choose(hw, mask, idx, gaps)

    def choose(self, hw: RuleEnv, mask: NDArray[np.bool_], idx: NDArray[np.int64], gaps: NDArray[np.float64]) -> int:
        """MOBIL's action for the six slots ``idx`` (rows of the world's arrays, -1 empty) and ``gaps``
        (bumper to bumper, <= 0 alongside), slots in the order of ``pdrl.sim.geometry.SLOTS``."""
        w, p = hw.live_world(), hw.cfg.idm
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


_P_RIGHT, _P_LEFT, _TTLC = 1, 2, 3
"""Columns of the intention features (P_LK, P_RLC, P_LLC, TTLC)."""


@dataclass
class IntentionMOBIL(MOBIL):
    """MOBIL on a view of the traffic in which a neighbour about to change lanes is already in the lane
    it is entering (see the module docstring). Needs an env with state ``ground_truth`` or
    ``predicted``. After each ``act``, ``plain_action`` is what MOBIL would have done without the
    intentions (for counting vetoes and initiated changes)."""

    p_min: float = 0.5
    """A neighbour counts in the lane it is heading to when its probability of that change is at least this."""
    ttlc_max: float = 4.0
    """... and its TTLC (s) is at most this: the ego's 3 s lane change plus 1 s."""
    name: str = "intention-mobil"
    plain_action: int = field(default=0, init=False)
    """What plain MOBIL would have done at the last ``act``."""

    def act(self, env: Env[Any, Any]) -> int:
        hw = _highway(env)
        if hw.cfg.state == "base":
            raise ValueError("intention-mobil reads the neighbours' intentions, and this env has state 'base' "
                             "(none): use state 'ground_truth' (replay traffic) or 'predicted' "
                             "(with predictor_checkpoint=PATH)")
        self.plain_action = 0
        return super().act(env)

    def decide(self, hw: RuleEnv, mask: NDArray[np.bool_], idx: NDArray[np.int64], gaps: NDArray[np.float64]) -> int:
        self.plain_action = self.choose(hw, mask, idx, gaps)
        return self.choose(hw, mask, *self.view(hw, idx, gaps))

    def view(self, hw: RuleEnv, idx: NDArray[np.int64], gaps: NDArray[np.float64]
             ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The six slots with every neighbour about to enter a slot's lane counted in it too: a slot
        holds the nearer of its own vehicle and those entering its lane on its side of the ego."""
        feats = hw.intentions()
        w = hw.live_world()
        # the nearest vehicles ahead and behind two lanes left and two lanes right (the slots'
        # lanes seen from the ego's left / right lane): they can enter the ego's target lane
        rows = np.full(4, -1, dtype=np.int64)
        far_gaps = np.zeros(4)
        for k, side in ((0, 1), (2, -1)):
            r, g = geometry.neighbours_boxes(w.x, w.ego_len, w.y + side * LANE_WIDTH, w.lanes, w.o_x, w.o_rear,
                                             w.o_centre, w.o_ylo, w.o_yhi, hw.cfg.radar_range)
            beyond = (LF, LR) if side == 1 else (RF, RR)
            if w.lane + 2 * side in range(w.lanes):
                rows[k:k + 2], far_gaps[k:k + 2] = r[list(beyond)], g[list(beyond)]
        far = hw.intentions(rows) if (rows >= 0).any() else np.tile(EMPTY_FEATURES, (4, 1))

        new_idx, new_gaps = idx.copy(), gaps.copy()
        cand_rows = np.concatenate([idx, rows])
        cand_gaps = np.concatenate([gaps, far_gaps])
        cand_feats = np.concatenate([feats, far])
        ahead = np.array([True, False] * 5)  # front / rear slots, here and beyond
        own = w.lane
        for k in np.flatnonzero(cand_rows >= 0).tolist():
            row, f = int(cand_rows[k]), cand_feats[k]
            lane = geometry.lane_of(float(w.o_y[row]), w.lanes)  # the lane of its centre: it leaves that one
            for direction, p in ((1, f[_P_LEFT]), (-1, f[_P_RIGHT])):
                rel = lane + direction - own  # the lane it enters, relative to the ego's
                if p < self.p_min or f[_TTLC] > self.ttlc_max or abs(rel) > 1:
                    continue
                slot = (OF if rel == 0 else LF if rel == 1 else RF) + (0 if ahead[k] else 1)
                if new_idx[slot] < 0 or cand_gaps[k] < new_gaps[slot]:  # the nearer of the two
                    new_idx[slot], new_gaps[slot] = row, cand_gaps[k]
        return new_idx, new_gaps


@dataclass(frozen=True)
class Rule:
    """A rule-based policy in the registry: how to build it, its table label, other names."""

    make: Callable[[int], Policy]
    """seed -> a policy with ``act(env) -> action``."""
    label: str
    aliases: tuple[str, ...] = ()
    reads_intentions: bool = False
    """It reads the neighbours' intentions: it needs an env with state ``ground_truth`` or ``predicted``
    (evaluation runs it with ``--state``, and its table label names the state)."""


RULES: dict[str, Rule] = {
    "idm": Rule(lambda seed: KeepLane(), "Keep lane (IDM)", ("keep",)),
    "mobil": Rule(lambda seed: MOBIL(), "MOBIL"),
    "random": Rule(RandomPolicy, "Random"),
    "intention-mobil": Rule(lambda seed: IntentionMOBIL(), "MOBIL + intentions", reads_intentions=True),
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
