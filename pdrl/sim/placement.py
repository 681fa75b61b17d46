"""Where the ego starts: in the place of a recorded car (``replace``) or as an extra vehicle entering the
stretch in a free gap (``insert``); docs/env.md, "Ego placement".

Both placements key an episode by an **ego slot**: a recorded car that crosses the whole observed stretch
(:func:`pdrl.sim.scenario.ego_candidates`), named by its HighD id (``options={"ego_id": ...}``). So the
episode lists of the two placements pair up slot by slot.

``replace`` (:func:`replace_start`): the ego starts at the slot car's first frame, position and speed,
centred in its lane, with its size; the car is removed from the traffic.

``insert`` (:func:`insert_start`): the slot car stays, and so does every other recorded vehicle; the ego,
with the slot car's size, enters with its front bumper at the stretch start, centred in a lane, at the
first recorded moment from the slot car's entry on where the lane has a free gap there:

- lanes tried: the slot car's entry lane, and only when it has no free gap within ``MAX_WAIT`` s the other
  lanes, nearer first (on a tie the right one), each over the same window; the first lane with a free
  gap, at its earliest free frame. In the slot car's lane the ego thus enters in the first safe gap behind
  it (the car itself blocks the entry until it has moved on) or, in dense traffic, a later one;
- speed: the lane's local speed at that frame, the mean recorded speed of the vehicles in the lane whose
  box centre is ahead of the ego's within ``radar`` m (none: the slot car's entry speed);
- free: every vehicle whose box overlaps the lane, present at that frame or appearing in the recording
  within ``LOOKAHEAD`` s after it (checked at its first frame, against the ego moved on at its entry
  speed), is clear of the ego by the gap of the ego's IDM (:func:`pdrl.sim.idm.safe_gap`, at least s0):
  one ahead (box centre ahead of the ego's) has its rear ``safe_gap(v_ego, v_it)`` or more ahead of the
  ego's front, one behind has its front ``safe_gap(v_it, v_ego)`` or more behind the ego's rear;
- no free gap in any lane within the window: the slot has no insert placement (None).

The rule reads the recording only, so it is the same in replay and reactive traffic (at the ego's start
the reactive vehicles are at their recorded states). What happens after the start is the traffic's: a
replayed vehicle cannot see the ego and may drive into it (the paper's "other vehicles can not sense the
EV"); a reactive (SUMO-driven) one sees it and may brake for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import sumo_net
from pdrl.sim.idm import IDMParams
from pdrl.sim.scenario import Scenario
from pdrl.sim.session import STEP_LENGTH
from sumo_net import LANE_WIDTH

MAX_WAIT = 10.0
"""Insert: the latest entry (s after the slot car's first frame) searched for a free gap, per lane."""
LOOKAHEAD = 10.0
"""Insert: vehicles appearing in the recording up to this long (s) after the entry are checked too."""
_EPS = 1e-6


@dataclass(frozen=True)
class EgoStart:
    """The ego's start of one episode."""

    slot: int
    """Vehicle index (in the scenario's arrays) of the slot's recorded car."""
    replaces: bool
    """True: the slot car is removed from the traffic (replace); False: every vehicle stays (insert)."""
    frame: int
    """Frame of the start."""
    x: float
    """Front bumper (m)."""
    lane: int
    y: float
    """Lateral centre (m): the centre of ``lane``."""
    speed: float
    """m/s"""
    length: float
    width: float
    wait: float = 0.0
    """Insert: s from the slot car's first frame to the ego's entry (0 for replace)."""

    @property
    def excluded(self) -> int:
        """The vehicle index the traffic leaves out (-1: none)."""
        return self.slot if self.replaces else -1


def replace_start(scn: Scenario, slot: int) -> EgoStart:
    """The ego in the slot car's place: its first frame, position, speed and size, centred in its lane."""
    frame = int(scn.v_first_frame[slot])
    r0 = scn.rows(frame)
    k = r0.start + int(np.searchsorted(scn.vidx[r0], slot))
    lane = int(np.clip(scn.lane[k], 0, scn.lanes - 1))
    return EgoStart(slot, True, frame, float(scn.x[k]), lane, sumo_net.lane_center(lane), float(scn.speed[k]),
                    float(scn.length[slot]), float(scn.width[slot]))


def safe_gaps(v: NDArray[np.float64], v_lead: NDArray[np.float64], p: IDMParams) -> NDArray[np.float64]:
    """:func:`pdrl.sim.idm.safe_gap` on arrays."""
    s = v * p.rho + 0.5 * p.a_max * p.rho**2 + (v + p.rho * p.a_max) ** 2 / (2.0 * p.b_safe)
    s = s - v_lead**2 / (2.0 * p.b_max)
    out: NDArray[np.float64] = np.maximum(s, p.s0)
    return out


def lane_order(lane: int, lanes: int) -> list[int]:
    """``lane`` first, then the others nearer first, on a tie the right one (lower index)."""
    return sorted(range(lanes), key=lambda k: (abs(k - lane), k))


def _first_rows(scn: Scenario, vs: NDArray[np.intp]) -> NDArray[np.int64]:
    """Row of each vehicle's first frame (rows of a frame are sorted by vehicle index)."""
    out = np.empty(len(vs), dtype=np.int64)
    for i, v in enumerate(vs.tolist()):
        r = scn.rows(int(scn.v_first_frame[v]))
        out[i] = r.start + int(np.searchsorted(scn.vidx[r], v))
    return out


def insert_start(scn: Scenario, slot: int, idm: IDMParams, radar: float) -> EgoStart | None:
    """The ego as an extra vehicle entering in a free gap (module docstring); None when no lane has one
    within MAX_WAIT s of the slot car's entry."""
    f_lo = int(scn.v_first_frame[slot])
    f_hi = min(f_lo + int(round(MAX_WAIT / STEP_LENGTH)), scn.last_frame - 1)
    if f_hi < f_lo:
        return None
    n = f_hi - f_lo + 1
    length, width = float(scn.length[slot]), float(scn.width[slot])
    x_e = float(scn.stretch[0])
    c_e, rear_e = x_e - 0.5 * length, x_e - length
    v_ref = float(scn.speed_first[slot])
    dt = STEP_LENGTH

    # the vehicles present in the window's frames, one row per (frame, vehicle)
    a, b = int(scn.offsets[f_lo - scn.first_frame]), int(scn.offsets[f_hi - scn.first_frame + 1])
    fr = (scn.frame[a:b] - f_lo).astype(np.intp)
    vi = scn.vidx[a:b]
    x, y, sp = scn.x[a:b], scn.y[a:b], scn.speed[a:b]
    ln, half = scn.length[vi], 0.5 * scn.width[vi]
    rear, centre, ylo, yhi = x - ln, x - 0.5 * ln, y - half, y + half
    ahead = centre > c_e
    # the vehicles appearing after the window's first frame, at their first frame
    la = int(round(LOOKAHEAD / STEP_LENGTH))
    fv = scn.v_first_frame
    app = np.flatnonzero((fv > f_lo) & (fv <= f_hi + la))
    ar = _first_rows(scn, app)
    a_f = fv[app]
    a_x, a_y, a_sp = scn.x[ar], scn.y[ar], scn.speed[ar]
    a_len, a_half = scn.length[app], 0.5 * scn.width[app]
    a_rear, a_centre, a_ylo, a_yhi = a_x - a_len, a_x - 0.5 * a_len, a_y - a_half, a_y + a_half
    frames = np.arange(f_lo, f_hi + 1)

    start_lane = int(np.clip(scn.lane_first[slot], 0, scn.lanes - 1))
    for lane in lane_order(start_lane, scn.lanes):
        lo, hi = lane * LANE_WIDTH + _EPS, (lane + 1) * LANE_WIDTH - _EPS
        member = (yhi > lo) & (ylo < hi)
        # the lane's local speed per frame
        near = member & ahead & (centre - c_e <= radar)
        cnt = np.bincount(fr[near], minlength=n)
        tot = np.bincount(fr[near], weights=sp[near], minlength=n)
        v = np.where(cnt > 0, tot / np.maximum(cnt, 1), v_ref)
        # present vehicles
        vr = v[fr]
        bad = member & np.where(ahead, rear - x_e < safe_gaps(vr, sp, idm),
                                rear_e - x < safe_gaps(sp, vr, idm))
        blocked = np.bincount(fr[bad], minlength=n) > 0
        # vehicles appearing later, where the ego (at speed v) will be then
        am = (a_yhi > lo) & (a_ylo < hi)
        if am.any():
            steps = a_f[am][None, :] - frames[:, None]
            valid = (steps > 0) & (steps <= la)
            xe = x_e + v[:, None] * (steps * dt)
            vv = np.broadcast_to(v[:, None], xe.shape)
            sa = np.broadcast_to(a_sp[am][None, :], xe.shape)
            fail = np.where(a_centre[am][None, :] > xe - 0.5 * length,
                            a_rear[am][None, :] - xe < safe_gaps(vv, sa, idm),
                            (xe - length) - a_x[am][None, :] < safe_gaps(sa, vv, idm))
            blocked |= (valid & fail).any(axis=1)
        free = np.flatnonzero(~blocked)
        if len(free):
            k = int(free[0])
            return EgoStart(slot, False, f_lo + k, x_e, lane, sumo_net.lane_center(lane), float(v[k]), length,
                            width, k * dt)
    return None
