"""The observation vector: its layout, bounds and construction (all float32, normalised).

Index table (also docs/env.md). Slots in the order of ``pdrl.sim.geometry.SLOTS``:
left_front, left_rear, own_front, own_rear, right_front, right_rear (left = lane index + 1).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

import sumo_net
from pdrl.sim.geometry import SLOTS
from pdrl.sim.intention import FEATURE_NAMES, HORIZON

if TYPE_CHECKING:
    from pdrl.sim.world import World

LW = sumo_net.LANE_WIDTH

EGO_FIELDS = (
    # name, meaning, unit, scale, low, high
    ("ego_lane", "lane index of the ego's centre / (lanes - 1) (0 = rightmost)", "-", "lanes - 1", 0.0, 1.0),
    ("ego_speed", "ego speed / v_desired", "m/s", "36.11 (130 km/h)", 0.0, 2.0),
    ("ego_progress", "(x - x_start) / (x_goal - x_start)", "m", "track length", 0.0, 1.0),
    ("ego_lateral", "ego centre - centre of its lane, / lane width", "m", "3.75", -0.5, 0.5),
    ("ego_lane_change", "lane change under way: +/- remaining fraction (+ left, - right), 0 if none", "-", "1",
     -1.0, 1.0),
    ("left_lane_exists", "1 if there is a lane to the left", "-", "1", 0.0, 1.0),
    ("right_lane_exists", "1 if there is a lane to the right", "-", "1", 0.0, 1.0),
)
SLOT_FIELDS = (
    ("present", "1 if a vehicle is in the slot", "-", "1", 0.0, 1.0),
    ("gap", "bumper-to-bumper gap / radar range (< 0: overlapping alongside); 1 if empty", "m", "250", -1.0, 1.0),
    ("rel_speed", "(its speed - ego speed) / v_desired, clipped; 0 if empty", "m/s", "36.11", -1.0, 1.0),
    ("rel_lateral", "(its centre y - ego centre y) / (2 lane widths), clipped; 0 if empty", "m", "7.5", -1.0, 1.0),
)
INTENTION_FIELDS = (
    ("P_LK", "probability of lane keeping (next 5 s)", "-", "1", 0.0, 1.0),
    ("P_RLC", "probability of a right lane change", "-", "1", 0.0, 1.0),
    ("P_LLC", "probability of a left lane change", "-", "1", 0.0, 1.0),
    ("TTLC", "time to lane change / 5 s (1: none expected)", "s", "5", 0.0, 1.0),
)
assert tuple(f[0] for f in INTENTION_FIELDS) == FEATURE_NAMES


def layout(with_intentions: bool) -> list[tuple[str, str, str, str, float, float]]:
    """(name, meaning, unit, scale, low, high) for every index."""
    rows = list(EGO_FIELDS)
    for s in SLOTS:
        rows += [(f"{s}.{f[0]}", *f[1:]) for f in SLOT_FIELDS]
    if with_intentions:
        for s in SLOTS:
            rows += [(f"{s}.{f[0]}", *f[1:]) for f in INTENTION_FIELDS]
    return rows


def bounds(with_intentions: bool) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    rows = layout(with_intentions)
    return (np.array([r[4] for r in rows], dtype=np.float32), np.array([r[5] for r in rows], dtype=np.float32))


N_EGO, N_SLOT = len(EGO_FIELDS), len(SLOT_FIELDS)


def build(world: World, idx: NDArray[np.int64], gaps: NDArray[np.float64], x_goal: float, v_ref: float, radar: float,
          features: NDArray[np.float32] | None, low: NDArray[np.float32], high: NDArray[np.float32]
          ) -> NDArray[np.float32]:
    lanes = world.lanes
    lane = world.lane
    lc = world.lc
    obs = np.zeros(len(low), dtype=np.float64)
    obs[:N_EGO] = (lane / max(lanes - 1, 1),
                   world.v / v_ref,
                   (world.x - world.x_start) / max(x_goal - world.x_start, 1e-6),
                   (world.y - sumo_net.lane_center(lane)) / LW,
                   0.0 if lc is None else lc.direction * lc.remaining(world.time),
                   float(lane + 1 < lanes),
                   float(lane > 0))
    slot = obs[N_EGO:N_EGO + 6 * N_SLOT].reshape(6, N_SLOT)
    have = idx >= 0
    slot[:, 0] = have
    slot[:, 1] = 1.0
    if have.any():
        j = np.where(have, idx, 0)
        slot[:, 1] = np.where(have, gaps / radar, 1.0)
        slot[:, 2] = np.where(have, (world.o_speed[j] - world.v) / v_ref, 0.0)
        slot[:, 3] = np.where(have, (world.o_y[j] - world.y) / (2 * LW), 0.0)
    if features is not None:
        f = obs[N_EGO + 6 * N_SLOT:].reshape(6, 4)
        f[:] = features
        f[:, 3] /= HORIZON
    np.maximum(obs, low, out=obs)
    np.minimum(obs, high, out=obs)
    return obs.astype(np.float32)


def markdown_table(with_intentions: bool = True) -> str:
    """The index table of docs/env.md."""
    lines = ["| index | name | meaning | unit | scale | range |", "|---|---|---|---|---|---|"]
    for i, (name, meaning, unit, scale, lo, hi) in enumerate(layout(with_intentions)):
        lines.append(f"| {i} | `{name}` | {meaning} | {unit} | {scale} | [{lo:g}, {hi:g}] |")
    return "\n".join(lines)
