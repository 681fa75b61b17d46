"""One episode's co-simulation: SUMO traffic, the Python-controlled ego, contacts, history.

Per simulation step (0.04 s): the ego's IDM acceleration from the current leader, the
ego integrated (Euler, as SUMO does: v += a dt, x += v dt) and its lateral position taken
from the lane-change path; the traffic commanded; the ego placed with setSpeed + moveToXY
(keepRoute=2, so it can sit between lanes); ``simulationStep``; the new positions read;
the bounding-box contact check and the next step's leader, both from one comparison of the
traffic's CMP block with the ego's thresholds; then the step's safety measures (pdrl.sim.safety: time to
collision, headways and DRAC, from the leader already found and, only during a lane change of the ego,
the target lane's nearest vehicles). The ego is SUMO vehicle ``"ego"``, so reactive
traffic sees it; Python is the authority on its state. The full state of the others (``o_x``,
``o_speed``, ... ) is built only when read (observations, history samples, contacts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import NoReturn

import numpy as np
from numpy.typing import NDArray

import sumo_net
from pdrl.sim import geometry
from pdrl.sim.history import EGO_ID, LazyHistory, Snapshot
from pdrl.sim.idm import IDMParams, idm_accel
from pdrl.sim.placement import EgoStart
from pdrl.sim.safety import INF, SafetyMonitor, drac, lane_neighbours, nuplan_collision, thw, ttc
from pdrl.sim.scenario import Scenario
from pdrl.sim.session import STEP_LENGTH, Session, SimulationError, SumoAPI, raw_calls
from pdrl.sim.traffic import ROUTE, TYPES, ReactiveTraffic, ReplayTraffic, define_types, heading
from sumo_net import LANE_WIDTH

DT = STEP_LENGTH
HISTORY_STEPS = 5
"""Simulation steps between history snapshots (0.2 s, 5 Hz)."""
_GROUPS = np.array([0, 4])
"""CMP columns 0-3 (all true: the boxes touch) and 4-6 (all true: a leader candidate)."""


@dataclass
class LaneChange:
    """A lateral move from y0 to the centre of ``target`` over ``duration`` s, cosine profile
    (zero lateral speed at both ends, peak pi/2 * dy / duration)."""

    start: float
    duration: float
    y0: float
    y1: float
    direction: int
    """+1 left (lane index up), -1 right."""
    target: int

    def y(self, t: float) -> tuple[float, float]:
        s = (t - self.start) / self.duration
        if s >= 1.0:
            return self.y1, 0.0
        dy = self.y1 - self.y0
        return (self.y0 + dy * 0.5 * (1.0 - math.cos(math.pi * s)),
                dy * 0.5 * math.pi / self.duration * math.sin(math.pi * s))

    def remaining(self, t: float) -> float:
        return max(0.0, 1.0 - (t - self.start) / self.duration)


@dataclass
class Contact:
    """The first bounding-box contact of the ego."""

    other_id: int
    cause: str
    """ego_rear_end | ego_lane_change (the ego at fault) | rear_end_by_other | cut_in (another at fault)."""
    at_fault: bool
    time: float
    nuplan_type: str = ""
    """nuPlan's collision type (pdrl.sim.safety.nuplan_collision): stopped_ego, stopped_track, active_rear,
    active_front, active_lateral."""
    at_fault_nuplan: bool = False
    """The ego at fault by nuPlan's rule."""


EgoState = tuple[float, float, float, float, float, float]
"""The ego's x, y, speed, vy, length, width."""


def _assemble(all_ids: NDArray[np.int64], vidx: NDArray[np.int32], block: NDArray[np.float64], ego: EgoState
              ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(ids (n + 1,), state (6, n + 1)): the others' rows x, y, speed, vy, length, width, then the ego."""
    n = len(vidx)
    ids = np.empty(n + 1, dtype=np.int64)
    ids[:n] = all_ids[vidx]
    ids[n] = EGO_ID
    m = np.empty((6, n + 1))
    m[:, :n] = block[:6]
    m[:, n] = ego
    return ids, m


class World:
    def __init__(self, session: Session, idm: IDMParams, lane_change_duration: float, max_decel: float,
                 cut_in_window: float, reactive_lc_duration: float) -> None:
        self.session = session
        self.idm = idm
        self.lc_duration = lane_change_duration
        self.max_decel = max_decel
        self.cut_in_window = cut_in_window
        self.reactive_lc_duration = reactive_lc_duration
        self.history = LazyHistory(maxlen=10, period=HISTORY_STEPS * DT)
        self.api: SumoAPI | None = None
        self._thr = np.zeros(7)
        self._block: np.ndarray | None = None
        self._lead, self._lead_rear, self._lead_speed = -1, 0.0, 0.0
        self._p = np.zeros((0, 7))
        """The CMP block of the last scan."""
        self.safety = SafetyMonitor(DT)
        """The episode's safety measures (pdrl.sim.safety), updated after every step."""
        self.steps_total = 0
        """Simulation steps run since construction (for benchmarks)."""

    # ---- episode -------------------------------------------------------------------------
    def reset(self, scn: Scenario, start: EgoStart, traffic: str, frame_end: int, seed: int) -> None:
        """A new episode: the ego at ``start`` (pdrl.sim.placement), the traffic of the recording without
        the car it replaces (if any) from ``start.frame`` to ``frame_end``."""
        self.scn, self.start = scn, start
        self.ego = start.slot
        """Vehicle index of the episode's slot car (replaced by the ego, or, insert, the one that placed it)."""
        self.lanes = scn.lanes
        self.frame0 = start.frame
        self.frame_end = int(frame_end)
        self.frame = self.frame0
        self.time = (self.frame0 - scn.first_frame) * DT
        self.start_time = self.time
        self.ego_len, self.ego_w = start.length, start.width
        self.x = self.x_start = start.x
        self.v = start.speed
        self.y = start.y
        self.vy = 0.0
        self.a = 0.0
        self.lc: LaneChange | None = None
        self.lane_changes = 0
        self.safety.reset()
        self.contact: Contact | None = None
        self._trace: list[tuple[np.ndarray, np.ndarray, float]] = []
        """Per step since frame0: (vehicle indices, CMP block, ego y), to date a contact's lateral overlap."""
        self._span_y: float | None = None
        cls = ReplayTraffic if traffic == "replay" else ReactiveTraffic
        self.traffic = cls(scn, start.excluded, self.frame0, self.frame_end, self.session.added)
        extra = ("--lanechange.duration", repr(self.reactive_lc_duration)) if traffic == "reactive" else ()
        # SUMO's clock is its own (it runs on across soft resets): the insertion step below reaches frame0
        self.api, t0, loaded = self.session.fresh(self.lanes, seed, extra, owner=self)
        api = self.api
        try:
            if loaded:
                define_types(api)
            self.traffic.start(api, t0)
            lane = geometry.lane_of(self.y, self.lanes)
            self.session.added.add("ego")
            api.vehicle.add("ego", ROUTE, TYPES["ego"], depart="now", departLane=str(lane),
                            departPos=repr(sumo_net.lane_pos(self.x)), departSpeed=repr(self.v))
            api.vehicle.setLength("ego", self.ego_len)
            api.vehicle.setWidth("ego", self.ego_w)
            api.vehicle.setSpeedMode("ego", 0)
            api.vehicle.setLaneChangeMode("ego", 0)
            api.vehicle.moveToXY("ego", "", -1, self.x, self.y, 90.0, 2)
            api.simulationStep()
            self._move, self._set_speed, self._sim_step = raw_calls(api)
            self._scan()
        except Exception as exc:  # noqa: BLE001
            self._fail("reset", exc)
        self.history.clear()
        self.history.lanes = self.lanes
        self._record()

    def _fail(self, where: str, exc: Exception) -> NoReturn:
        self.session.close()
        raise SimulationError(
            f"SUMO failed during {where} of {self.scn.path} (ego {int(self.scn.ids[self.ego])}, frame {self.frame}): "
            f"{type(exc).__name__}: {exc}; the session was closed, the next reset starts a fresh one") from exc

    @property
    def _sumo(self) -> SumoAPI:
        """The API of the running session (set by reset)."""
        if self.api is None:
            raise SimulationError("no SUMO session: call reset()")
        return self.api

    # ---- state of the others ---------------------------------------------------------------
    @property
    def o_block(self) -> np.ndarray:
        """(10, n) state of the other vehicles now, rows as pdrl.sim.traffic.COLUMNS (built when first read)."""
        if self._block is None:
            self._block = self.traffic.full(self._sumo, self.frame)
        return self._block

    o_x = property(lambda self: self.o_block[0], doc="front bumper (m)")
    o_y = property(lambda self: self.o_block[1], doc="lateral centre (m)")
    o_speed = property(lambda self: self.o_block[2], doc="speed (m/s)")
    o_vy = property(lambda self: self.o_block[3], doc="lateral speed (m/s)")
    o_len = property(lambda self: self.o_block[4], doc="length (m)")
    o_w = property(lambda self: self.o_block[5], doc="width (m)")
    o_rear = property(lambda self: self.o_block[6], doc="rear bumper (m)")
    o_centre = property(lambda self: self.o_block[7], doc="box centre along the road (m)")
    o_ylo = property(lambda self: self.o_block[8], doc="right box edge (m)")
    o_yhi = property(lambda self: self.o_block[9], doc="left box edge (m)")

    # ---- control -------------------------------------------------------------------------
    @property
    def lane(self) -> int:
        return geometry.lane_of(self.y, self.lanes)

    def can_change(self, direction: int) -> bool:
        return self.lc is None and 0 <= self.lane + direction < self.lanes

    def start_lane_change(self, direction: int) -> bool:
        """Start a change one lane left (+1) or right (-1); False (nothing happens) when one is
        under way or the lane does not exist."""
        if not self.can_change(direction):
            return False
        target = self.lane + direction
        self.lc = LaneChange(self.time, self.lc_duration, self.y, sumo_net.lane_center(target), direction, target)
        self.lane_changes += 1
        return True

    def leader(self) -> int:
        """Row of the nearest vehicle ahead (smallest rear bumper, box centre ahead of the ego's) in any
        lane the ego's box overlaps (-1: none); found by :meth:`_scan`."""
        return self._lead

    def step(self) -> None:
        """One simulation step."""
        if self.session.owner is not self or not self.session.running:
            raise SimulationError("the SUMO session was closed or taken over by another env: call reset()")
        j, v0, idm = self._lead, self.v, self.idm
        if j >= 0:
            a = idm_accel(v0, self._lead_rear - self.x, self._lead_speed, idm)
        else:
            a = idm_accel(v0, None, 0.0, idm)
        a = min(max(a, -self.max_decel), idm.a_max)
        v = v0 + a * DT
        if v < 0.0:
            v, a = 0.0, -v0 / DT
        self.a, self.v = a, v
        self.x += v * DT
        self.frame = frame = self.frame + 1
        self.steps_total += 1
        self.time = (frame - self.scn.first_frame) * DT
        lc = self.lc
        if lc is not None:
            self.y, self.vy = lc.y(self.time)
            if self.time - lc.start >= lc.duration - 1e-9:
                self.lc = None
        try:
            self.traffic.command(self._sumo, frame)
            self._set_speed("ego", v)
            self._move("ego", "", -1, self.x, self.y, heading(v, self.vy), 2, 100.0)
            self._sim_step()
            self._scan()
            self._measure(lc)
        except Exception as exc:  # noqa: BLE001
            self._fail("step", exc)
        if (frame - self.frame0) % HISTORY_STEPS == 0:
            self._record()

    def _measure(self, lc: LaneChange | None) -> None:
        """The step's safety measures (pdrl.sim.safety) from the state after it: the TTC to the IDM's
        leader and, while lane change ``lc`` (the one under way during the step) runs, to the target
        lane's leader and of its follower to the ego, with that follower's DRAC and both headways."""
        x, v = self.x, self.v
        t = ttc(self._lead_rear - x, v, self._lead_speed) if self._lead >= 0 else INF
        if lc is not None:
            p, speed_of = self._p, self.traffic.speed_of
            lead, behind = lane_neighbours(p, lc.target, x - 0.5 * self.ego_len)
            drac_f, thw_f, thw_e = 0.0, INF, INF
            if lead >= 0:
                gap = -float(p[lead, 3]) - x
                vl = (self._lead_speed if lead == self._lead else speed_of(lead)) if gap > 0.0 else 0.0
                t = min(t, ttc(gap, v, vl))
                thw_e = thw(gap, v)
            if behind >= 0:
                gap = x - self.ego_len - float(p[behind, 2])
                vf = speed_of(behind) if gap > 0.0 else 0.0  # (no gap left: TTC 0, DRAC inf, THW 0)
                t = min(t, ttc(gap, vf, v))
                drac_f, thw_f = drac(gap, vf, v), thw(gap, vf)
            self.safety.lane_change_step(lc.start, drac_f, thw_f, thw_e)
        self.safety.step(t, self.a)

    # ---- contacts and leader -------------------------------------------------------------
    def _scan(self) -> None:
        """After a step: read the others, check contacts, find the leader for the next step.

        One comparison of the traffic's (n, 7) CMP block (yhi, -ylo, x, -rear, centre, yhi, -ylo) with
        the ego's thresholds gives the lateral overlap (columns 0-1: yhi > y - w/2, ylo < y + w/2), the
        overlap along the road (2-3: x > ego rear, rear < ego front) and the leader candidates (4-6:
        centre ahead of the ego's, box in the lanes the ego's box spans)."""
        self._block = None
        self.o_vidx, p = self.traffic.state(self._sumo, self.frame)
        x, y = self.x, self.y
        thr = self._thr
        if y != self._span_y:  # the lateral thresholds change only during a lane change
            half = 0.5 * self.ego_w
            lo, hi = geometry.lanes_spanned(y, self.ego_w, self.lanes)
            thr[0], thr[1] = y - half, -(y + half)
            thr[5], thr[6] = lo * LANE_WIDTH + 1e-6, -((hi + 1) * LANE_WIDTH - 1e-6)
            self._span_y = y
        thr[2] = x - self.ego_len
        thr[3] = -x
        thr[4] = x - 0.5 * self.ego_len
        self._trace.append((self.o_vidx, p, y))
        self._p = p
        if not len(p):
            self._lead = -1
            return
        r = np.logical_and.reduceat(p > thr, _GROUPS, axis=1)
        hit, m = r[:, 0], r[:, 1]
        if self.contact is None and np.count_nonzero(hit):
            self._contact(np.flatnonzero(hit))
        neg_rear = p[:, 3]
        j = int(np.where(m, neg_rear, -np.inf).argmax())
        if m[j]:
            self._lead, self._lead_rear, self._lead_speed = j, -float(neg_rear[j]), self.traffic.speed_of(j)
        else:
            self._lead = -1

    def _contact(self, rows: np.ndarray) -> None:
        """The first contact: with the vehicle overlapping the ego most along the road."""
        over = np.minimum(self.o_x[rows], self.x) - np.maximum(self.o_rear[rows], self.x - self.ego_len)
        j = int(rows[np.argmax(over)])
        self.contact = self._attribute(j, self._onset(int(self.o_vidx[j])))

    def _onset(self, v: int) -> float:
        """When the current lateral overlap of vehicle ``v`` with the ego began (s), -inf when it has
        overlapped since it appeared; from the trace, with the same comparisons as :meth:`_scan`."""
        half = 0.5 * self.ego_w
        appeared = int(self.traffic.appeared[v])
        start = len(self._trace) - 1  # the current step, where it overlaps
        for k in range(len(self._trace) - 2, -1, -1):
            vidx, p, y = self._trace[k]
            found = np.flatnonzero(vidx == v)
            if not len(found):
                if self.frame0 + k < appeared:
                    return -np.inf
                continue
            i = int(found[0])
            if p[i, 0] > y - half and p[i, 1] > -(y + half):
                start = k
            else:
                return (self.frame0 + start - self.scn.first_frame) * DT
        return -np.inf

    def _attribute(self, j: int, onset: float) -> Contact:
        # onset: the time the lateral overlap began, -inf when it overlapped since it appeared
        age = self.time - onset
        old = age > self.cut_in_window
        ahead = self.o_centre[j] > (self.x - 0.5 * self.ego_len)
        lc = self.lc
        if ahead and old:
            cause, fault = "ego_rear_end", True
        elif not ahead and old and (lc is None or onset < lc.start):
            cause, fault = "rear_end_by_other", False
        elif lc is not None:
            cause, fault = "ego_lane_change", True
        else:
            cause, fault = "cut_in", False
        kind, fault_nuplan = nuplan_collision(
            self.x, self.y, self.ego_len, self.ego_w, self.v, self.vy, self.lanes, float(self.o_x[j]),
            float(self.o_rear[j]), float(self.o_y[j]), float(self.o_w[j]), float(self.o_speed[j]))
        return Contact(int(self.scn.ids[self.o_vidx[j]]), cause, fault, self.time, kind, fault_nuplan)

    # ---- observation helpers -------------------------------------------------------------
    def neighbours(self, radar: float) -> tuple[np.ndarray, np.ndarray]:
        return geometry.neighbours_boxes(self.x, self.ego_len, self.y, self.lanes, self.o_x, self.o_rear,
                                         self.o_centre, self.o_ylo, self.o_yhi, radar)

    def _state(self) -> tuple[NDArray[np.int64], NDArray[np.int32], NDArray[np.float64], EgoState]:
        """What a snapshot is assembled from (none of it is written later)."""
        return (self.scn.ids, self.o_vidx, self.o_block, (self.x, self.y, self.v, self.vy, self.ego_len, self.ego_w))

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return _assemble(*self._state())

    def _record(self) -> None:
        # assembled only when a provider reads the history (most samples nobody does)
        self.history.push_lazy(self.time, partial(_assemble, *self._state()))

    def snapshot(self) -> Snapshot:
        """The current state of every vehicle, the ego included (EGO_ID)."""
        return LazyHistory._build([self.time, *self._arrays(), None], self.lanes)
