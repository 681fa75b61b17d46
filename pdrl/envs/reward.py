"""The paper's reward: + for reaching the end of the track, small - per lane change, large - on
collision (whoever caused it). Values are EnvConfig fields (defaults 1.0, -0.05, -10.0).

One optional term the paper does not have: ``reward_speed_shortfall`` times the ego's shortfall from its
desired speed over the decision, ``max(0, 1 - v_mean / v_desired)`` in [0, 1]. Its default 0 keeps the
paper's reward, under which a lane change never pays (the goal reward is the same in every lane and
arrival time is free); a negative weight makes time lost behind a slow leader cost, so overtaking is
worth a lane change. Zero when driving at the desired speed, so it cannot be farmed by dawdling.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pdrl.envs.config import EnvConfig


def speed_shortfall(v_mean: float, v_desired: float) -> float:
    """``max(0, 1 - v_mean / v_desired)``: the share of the desired speed not driven (0 at or above it)."""
    return max(0.0, 1.0 - v_mean / v_desired)


def reward(cfg: EnvConfig, lane_change_started: bool, reached_goal: bool, collided: bool, shortfall: float = 0.0) -> float:
    r = 0.0
    if lane_change_started:
        r += cfg.reward_lane_change
    if reached_goal:
        r += cfg.reward_goal
    if collided:
        r += cfg.reward_collision
    if cfg.reward_speed_shortfall:
        r += cfg.reward_speed_shortfall * shortfall
    return r
