"""Surrogate safety measures of the ego, accumulated every simulation step (docs/evaluation.md).

Collisions are rare; these measures see the near misses. :class:`pdrl.sim.world.World` feeds
:class:`SafetyMonitor` after every 0.04 s step with the values it already has (the IDM leader's gap
and speed, the ego's speed and acceleration) and, only while a lane change of the ego is under way,
the target lane's leader and follower (:func:`lane_neighbours`). The arithmetic is here, in small
functions of plain floats, so it can be tested without SUMO.

Conventions (bumper to bumper, constant speeds): ``gap`` is the leader's rear bumper minus the
follower's front bumper (m; <= 0 when the boxes overlap along the road), speeds in m/s.

- TTC = gap / (v_follower - v_leader) while closing (v_follower > v_leader), +inf when not closing.
- DRAC = (v_follower - v_leader)^2 / (2 gap) while closing, 0 when not closing.
- THW = gap / v_follower, +inf for a follower at rest.
- No gap left (gap <= 0: the boxes overlap along the road, side by side or touching, in a lane both
  occupy): TTC 0, DRAC +inf, THW 0 whatever the speeds; the conflict is then lateral, and the
  longitudinal formulas would call a car alongside safe as soon as it is a little faster.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from pdrl.sim import geometry
from sumo_net import LANE_WIDTH

INF = math.inf

TTC_LOW = 1.5
"""TTC threshold (s) of TET_1.5; 1.5 s and 3 s are both common in the surrogate-safety literature, so
both are reported (TET and TIT after Minderhoud & Bovy 2001)."""
TTC_HIGH = 3.0
"""TTC threshold (s) of TET_3 and TIT_3; also SUMO's device.ssm default TTC threshold."""
DRAC_CRITICAL = 3.4
"""Critical deceleration rate to avoid a crash (m/s^2): SUMO's MDRAC default and the DRAC literature's
critical value (UNECE R157 uses 5)."""
THW_CRITICAL = 0.5
"""Critical time headway (s) between the ego and a new neighbour during its lane change, as issue 22
names it: a neighbour this close has no time left to react."""
HARD_BRAKE = 4.0
"""Hard brake (m/s^2): the paper's b_safe, the ego's safe (comfortable) deceleration
(pdrl.sim.idm.IDMParams.b_safe); the env lets the ego brake up to max_decel = 9 m/s^2."""
STOPPED_SPEED = 0.05
"""nuPlan's stopped-speed threshold (m/s) of its collision types."""
REAR_AXLE = 1.127 / 5.176
"""Rear axle from the rear bumper, in ego lengths: nuPlan's Chrysler Pacifica (rear length 1.127 m of
5.176 m), the point nuPlan's 'agent behind' test is taken from."""
BEHIND_DEG = 150.0
"""nuPlan's is_agent_behind: the other's centre more than 150 degrees from the ego's heading, seen
from the rear axle."""


def ttc(gap: float, v_follower: float, v_leader: float) -> float:
    """Time to collision (s) at constant speeds; +inf when not closing."""
    if gap <= 0.0:
        return 0.0
    dv = v_follower - v_leader
    return gap / dv if dv > 0.0 else INF


def drac(gap: float, v_follower: float, v_leader: float) -> float:
    """Deceleration rate (m/s^2) the follower needs to avoid a crash; 0 when not closing."""
    if gap <= 0.0:
        return INF
    dv = v_follower - v_leader
    return dv * dv / (2.0 * gap) if dv > 0.0 else 0.0


def thw(gap: float, v_follower: float) -> float:
    """Time headway (s) of the follower."""
    if gap <= 0.0:
        return 0.0
    return gap / v_follower if v_follower > 0.0 else INF


def unsafe_gap(drac_follower: float, thw_follower: float, thw_ego: float) -> bool:
    """A lane change's step is unsafe: the new follower needs more than DRAC_CRITICAL to avoid the ego,
    or the new follower's headway to the ego, or the ego's headway to its new leader, is below
    THW_CRITICAL."""
    return drac_follower > DRAC_CRITICAL or thw_follower < THW_CRITICAL or thw_ego < THW_CRITICAL


SMALL = 40
"""Up to this many vehicles :func:`lane_neighbours` loops in Python (faster than numpy's per-call cost)."""


def lane_neighbours(p: NDArray[np.float64], lane: int, ego_centre: float) -> tuple[int, int]:
    """Rows of the CMP block ``p`` (n, 7: yhi, -ylo, x, -rear, centre, yhi, -ylo; pdrl.sim.traffic) of
    the nearest vehicle ahead (smallest rear bumper) and behind (largest front bumper) in ``lane``,
    -1 where there is none. In the lane: the box overlaps the lane's strip (as pdrl.sim.geometry);
    ahead: box centre ahead of ``ego_centre`` (as the env's leader and neighbour slots). Ties go to
    the first row."""
    lo, neg_hi = lane * LANE_WIDTH + 1e-6, -((lane + 1) * LANE_WIDTH - 1e-6)
    if len(p) > SMALL:
        inlane = (p[:, 0] > lo) & (p[:, 1] > neg_hi)
        ahead = p[:, 4] > ego_centre
        lead, behind = inlane & ahead, inlane & ~ahead
        i = int(np.where(lead, p[:, 3], -INF).argmax())
        k = int(np.where(behind, p[:, 2], -INF).argmax())
        return (i if lead[i] else -1), (k if behind[k] else -1)
    i = k = -1
    best_i = best_k = -INF
    j = 0
    for yhi, neg_ylo, x, neg_rear, centre, _, _ in p.tolist():
        if yhi > lo and neg_ylo > neg_hi:
            if centre > ego_centre:
                if neg_rear > best_i:
                    best_i, i = neg_rear, j
            elif x > best_k:
                best_k, k = x, j
        j += 1
    return i, k


def nuplan_collision(ego_x: float, ego_y: float, ego_len: float, ego_w: float, ego_v: float, ego_vy: float,
                     lanes: int, o_x: float, o_rear: float, o_y: float, o_w: float, o_speed: float
                     ) -> tuple[str, bool]:
    """(collision type, ego at fault) by nuPlan's rule (nuplan-devkit no_ego_at_fault_collisions):
    ``stopped_ego`` (ego speed <= 0.05 m/s; not at fault), else ``stopped_track`` (the other at rest;
    at fault), else ``active_rear`` (the other's centre behind the ego's rear axle, > 150 degrees
    from its heading; never at fault), else ``active_front`` (the ego's front bumper edge touches the
    other's box; at fault), else ``active_lateral`` (at fault only while the ego's box spans two
    lanes). Boxes axis-aligned as in the env's contact check; the heading is the ego's (atan2(vy, v))."""
    if ego_v <= STOPPED_SPEED:
        return "stopped_ego", False
    if o_speed <= STOPPED_SPEED:
        return "stopped_track", True
    ax = ego_x - ego_len + REAR_AXLE * ego_len
    dx, dy = o_x - 0.5 * (o_x - o_rear) - ax, o_y - ego_y
    norm = math.hypot(dx, dy)
    if norm > 0.0:
        h = math.atan2(ego_vy, ego_v)
        cos = (math.cos(h) * dx + math.sin(h) * dy) / norm
        if math.acos(max(-1.0, min(1.0, cos))) > math.radians(BEHIND_DEG):
            return "active_rear", False
    half, ohalf = 0.5 * ego_w, 0.5 * o_w
    if o_rear <= ego_x <= o_x and o_y - ohalf <= ego_y + half and o_y + ohalf >= ego_y - half:
        return "active_front", True
    lo, hi = geometry.lanes_spanned(ego_y, ego_w, lanes)
    return "active_lateral", lo != hi


class SafetyMonitor:
    """One episode's accumulators, fed once per simulation step of length ``dt``."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self.ttc_min = INF
        """Smallest TTC of any step (s); +inf when nothing ever closed in."""
        self.n_low = 0
        """Steps with TTC <= TTC_LOW."""
        self.n_high = 0
        """Steps with TTC <= TTC_HIGH."""
        self.tit_sum = 0.0
        """Sum over steps with TTC <= TTC_HIGH of (TTC_HIGH - TTC) (s; times dt gives TIT)."""
        self.hard_brakes = 0
        """Episodes of deceleration beyond HARD_BRAKE (consecutive steps count once)."""
        self.decel_max = 0.0
        """Largest deceleration of the ego (m/s^2, >= 0)."""
        self.unsafe = 0
        """Lane changes with at least one unsafe step (:func:`unsafe_gap`)."""
        self.drac_max = 0.0
        """Largest DRAC of a new follower during the ego's lane changes (m/s^2)."""
        self.thw_min = INF
        """Smallest THW between the ego and a new neighbour during its lane changes (s)."""
        self._braking = False
        self._flagged = -INF

    def step(self, ttc_now: float, accel: float) -> None:
        """One step: the smallest TTC of the step's conflicts and the ego's acceleration (m/s^2)."""
        if ttc_now <= TTC_HIGH:
            self.n_high += 1
            self.tit_sum += TTC_HIGH - ttc_now
            if ttc_now <= TTC_LOW:
                self.n_low += 1
        if ttc_now < self.ttc_min:
            self.ttc_min = ttc_now
        if accel < 0.0:
            d = -accel
            if d > self.decel_max:
                self.decel_max = d
            hard = d > HARD_BRAKE
            if hard and not self._braking:
                self.hard_brakes += 1
            self._braking = hard
        else:
            self._braking = False

    def lane_change_step(self, change: float, drac_follower: float, thw_follower: float, thw_ego: float) -> None:
        """One step of the lane change that started at time ``change`` (s): the change is unsafe once any
        of its steps is (:func:`unsafe_gap`), and counted once."""
        if drac_follower > self.drac_max:
            self.drac_max = drac_follower
        t = thw_follower if thw_follower < thw_ego else thw_ego
        if t < self.thw_min:
            self.thw_min = t
        if change != self._flagged and unsafe_gap(drac_follower, thw_follower, thw_ego):
            self.unsafe += 1
            self._flagged = change

    @property
    def tet_low(self) -> float:
        """TET below TTC_LOW (s)."""
        return self.n_low * self.dt

    @property
    def tet_high(self) -> float:
        """TET below TTC_HIGH (s)."""
        return self.n_high * self.dt

    @property
    def tit(self) -> float:
        """TIT below TTC_HIGH (s^2)."""
        return self.tit_sum * self.dt
