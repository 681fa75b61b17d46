"""The background traffic of an episode: replayed from the recording or driven by SUMO.

Both expose the same calls per simulation step: ``command(frame)`` before ``simulationStep``,
``state(frame)`` after it (the vehicles present and their boxes as the (n, 7) comparison block
CMP_ROWS, all the per-step contact check and leader search need), ``speed_of(j)`` of one of them (the
ego's leader), and ``full(frame)`` with every state row (COLUMNS), asked for only on the steps where
someone reads it (history samples, observations); reactive traffic reads speeds from SUMO only then.
"""

from __future__ import annotations

import math
from bisect import insort
from collections import deque
from itertools import chain, repeat, starmap

import numpy as np
from numpy.typing import NDArray

import sumo_net
from pdrl.sim.scenario import Scenario
from pdrl.sim.session import GetFloat, GetPosition, MoveToXY, SumoAPI, raw_calls, raw_getters

ROUTE = "pdrl_route"
TYPES = {"car": "pdrl_car", "truck": "pdrl_truck", "ego": "pdrl_ego"}
_COLOURS = {"car": (160, 160, 160, 255), "truck": (110, 110, 140, 255), "ego": (220, 30, 30, 255)}


def define_types(api: SumoAPI, sigma0: bool = True) -> None:
    """Route and vTypes after every load (a load forgets them)."""
    api.route.add(ROUTE, [sumo_net.EDGE_ID])
    for kind, tid in TYPES.items():
        api.vehicletype.copy("DEFAULT_VEHTYPE", tid)
        api.vehicletype.setColor(tid, _COLOURS[kind])
        api.vehicletype.setSpeedFactor(tid, 1.0)
        api.vehicletype.setSpeedDeviation(tid, 0.0)
        if sigma0:
            api.vehicletype.setImperfection(tid, 0.0)
        if kind == "truck":
            api.vehicletype.setVehicleClass(tid, "truck")


COLUMNS = ("x", "y", "speed", "vy", "length", "width", "rear", "centre", "ylo", "yhi")
"""Rows of the (10, n) state block: front bumper, lateral centre, speed, lateral speed, length, width
(m, m/s), then the derived rear bumper, box centre along x, right and left box edges (m)."""


CMP_ROWS = ("yhi", "-ylo", "x", "-rear", "centre", "yhi", "-ylo")
"""Columns of the (n, 7) comparison block (one row per vehicle): each column compared (>) with one ego
threshold gives the lateral overlap (columns 0-1), the overlap along the road (2-3) and the leader
candidates (4-6) in one numpy op. Negated columns are exact negations, so the comparisons equal the
unnegated ones with < ."""
_CMP_XY = np.zeros((2, 7))
"""(x, y) @ _CMP_XY: each CMP column from x or y with sign +-1 (exact: the other term is an exact 0)."""
_CMP_XY[[1, 1, 0, 0, 0, 1, 1], np.arange(7)] = (1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0)


_EDGE_COLS = np.array([3, 4, 1, 0])
_EDGE_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])[:, None]
"""COLUMNS rows rear, centre, ylo, yhi from CMP columns -rear, centre, -ylo, yhi (negation is exact)."""


def block(x: NDArray[np.float64], y: NDArray[np.float64], speed: NDArray[np.float64], vy: NDArray[np.float64],
          length: NDArray[np.float64], width: NDArray[np.float64]) -> NDArray[np.float64]:
    half = 0.5 * width
    return np.stack((x, y, speed, vy, length, width, x - length, x - 0.5 * length, y - half, y + half))


def cmp_block(b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The (n, 7) CMP block of a state block (rows as in COLUMNS)."""
    yhi, ylo = b[9], -b[8]
    return np.stack((yhi, ylo, b[0], -b[6], b[7], yhi, ylo), axis=1)


def cmp_offsets(length: NDArray[np.float64], width: NDArray[np.float64]) -> NDArray[np.float64]:
    """Offsets O with CMP = (x, y) @ _CMP_XY + O, each column the same float operation as in :func:`block`
    (y + w/2; w/2 - y = -(y - w/2); x + 0; length - x = -(x - length); x + (-length/2))."""
    half = 0.5 * width
    return np.stack((half, half, np.zeros_like(length), length, -0.5 * length, half, half), axis=1)


class Traffic:
    """Common part: the episode's frame window of the recording without the car the ego replaces
    (``ego``: its vehicle index; -1 when the ego replaces none, insert placement)."""

    def __init__(self, scn: Scenario, ego: int, frame0: int, frame_end: int, added: set[str]) -> None:
        self.added = added
        """The session's set of added vehicle ids (removed at the next reset)."""
        self.scn = scn
        self.ego = ego
        self.sid = scn.sids
        self.frame0 = frame0
        self.frame_end = frame_end
        a, b = int(scn.offsets[frame0 - scn.first_frame]), int(scn.offsets[frame_end - scn.first_frame + 1])
        keep = scn.vidx[a:b] != ego
        self.vidx = scn.vidx[a:b][keep]
        self.x = scn.x[a:b][keep]
        self.y = scn.y[a:b][keep]
        self.speed = scn.speed[a:b][keep]
        self.vy = scn.vy[a:b][keep]
        self.angle = scn.angle[a:b][keep]
        self.length = scn.length[self.vidx]
        self.width = scn.width[self.vidx]
        frames = scn.frame[a:b][keep]
        self.offsets = np.searchsorted(frames, np.arange(frame0, frame_end + 2)).astype(np.int64)
        self._offs = self.offsets.tolist()  # Python ints for the per-step slicing
        # vehicles entering after frame0 and leaving before frame_end, by frame
        fv, lv = scn.v_first_frame, scn.v_last_frame
        others = np.arange(len(scn.ids)) != ego
        ent = np.flatnonzero(others & (fv > frame0) & (fv <= frame_end))
        self.enter_v = ent[np.argsort(fv[ent], kind="stable")]
        self.enter_f = fv[self.enter_v]
        ext = np.flatnonzero(others & (lv >= frame0) & (lv < frame_end))
        self.exit_v = ext[np.argsort(lv[ext], kind="stable")]
        self.exit_f = lv[self.exit_v] + 1
        self._ie = 0
        self._ix = 0
        self._enter_f = self.enter_f.tolist() + [frame_end + 1]  # (sentinels: never reached)
        self._exit_f = self.exit_f.tolist() + [frame_end + 1]
        self.appeared = np.full(len(scn.ids), -1, dtype=np.int64)
        """Per vehicle: the frame it appeared on the road in this episode (-1: not yet)."""
        self.appeared[self.vidx[self.rows(frame0)]] = frame0

    def rows(self, frame: int) -> slice:
        k = frame - self.frame0
        return slice(self._offs[k], self._offs[k + 1])

    def _add(self, api: SumoAPI, v: int, depart: str = "now", lane: int | None = None, pos: float | None = None,
             speed: float | None = None) -> None:
        sid = self.sid[v]
        self.added.add(sid)
        tid = TYPES["car"] if self.scn.is_car[v] else TYPES["truck"]
        api.vehicle.add(sid, ROUTE, tid, depart=depart,
                        departLane="first" if lane is None else str(int(lane)),
                        departPos="base" if pos is None else repr(float(pos)),
                        departSpeed="0" if speed is None else repr(float(speed)))
        api.vehicle.setLength(sid, float(self.scn.length[v]))
        api.vehicle.setWidth(sid, float(self.scn.width[v]))


class ReplayTraffic(Traffic):
    """Every vehicle on its recorded position every step (moveToXY keepRoute=2)."""

    mode = "replay"
    CHUNK = 25
    """Frames whose moveToXY argument tuples are built at once (when the episode reaches them)."""

    def __init__(self, scn: Scenario, ego: int, frame0: int, frame_end: int, added: set[str]) -> None:
        super().__init__(scn, ego, frame0, frame_end, added)
        self.block = block(self.x, self.y, self.speed, self.vy, self.length, self.width)
        self.cmp = cmp_block(self.block)
        self._sid_obj = np.array(scn.sids, dtype=object)
        self._c0 = self._c1 = frame0  # frames [c0, c1) have their move tuples in self._moves
        self._moves: list[tuple[str, str, int, float, float, float, int, float]] = []
        self._a = 0

    def start(self, api: SumoAPI, t0: float) -> None:
        """Add the vehicles present at frame0 and put them on their positions (the next step reaches frame0)."""
        self.move: MoveToXY = raw_calls(api)[0]
        for v in self.vidx[self.rows(self.frame0)].tolist():
            self._add(api, v)
        self._move(self.frame0)

    def _move(self, frame: int) -> None:
        if frame >= self._c1:
            self._c0, self._c1 = frame, min(frame + self.CHUNK, self.frame_end + 1)
            a, b = self.rows(self._c0).start, self.rows(self._c1 - 1).stop
            self._moves = list(zip(self._sid_obj[self.vidx[a:b]].tolist(), repeat(""), repeat(-1),
                                   self.x[a:b].tolist(), self.y[a:b].tolist(), self.angle[a:b].tolist(),
                                   repeat(2), repeat(100.0)))
            self._base = a
        k, base = frame - self.frame0, self._base
        deque(starmap(self.move, self._moves[self._offs[k] - base:self._offs[k + 1] - base]), 0)

    def command(self, api: SumoAPI, frame: int) -> None:
        """Before the step that reaches ``frame``: enter, leave, move."""
        while self._exit_f[self._ix] <= frame:
            api.vehicle.remove(self.sid[self.exit_v[self._ix]])
            self._ix += 1
        while self._enter_f[self._ie] <= frame:
            self._add(api, int(self.enter_v[self._ie]))
            self.appeared[self.enter_v[self._ie]] = frame
            self._ie += 1
        self._move(frame)

    def state(self, api: SumoAPI, frame: int) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
        """(vehicle indices (n,), CMP block (n, 7)) of the vehicles present after the step reaching ``frame``."""
        k = frame - self.frame0
        a, b = self._offs[k], self._offs[k + 1]
        self._a = a
        return self.vidx[a:b], self.cmp[a:b]

    def speed_of(self, j: int) -> float:
        """Speed (m/s) of row ``j`` of the last state."""
        return float(self.block[2, self._a + j])

    def full(self, api: SumoAPI, frame: int) -> NDArray[np.float64]:
        """The state block (10, n), rows as in COLUMNS."""
        return self.block[:, self.rows(frame)]


class ReactiveTraffic(Traffic):
    """The recorded vehicles inserted with their recorded state, then driven by SUMO
    (Krauss car following with sigma 0, LC2013 lane changes), desired speed = the largest
    recorded speed; they see and react to the ego.

    The vehicles on the road are tracked from SUMO's departed / arrived lists (kept in SUMO's own
    order, by id as text); every step reads their positions only (one C-level pass of getPosition),
    speeds only where asked for."""

    mode = "reactive"

    def __init__(self, scn: Scenario, ego: int, frame0: int, frame_end: int, added: set[str]) -> None:
        super().__init__(scn, ego, frame0, frame_end, added)
        self.index = {s: i for i, s in enumerate(self.sid)}
        self._off_all = cmp_offsets(scn.length, scn.width)  # per vehicle of the scenario
        self.present: list[str] = []
        """SUMO ids of the vehicles on the road (not the ego), in SUMO's order."""
        self._args: list[tuple[str]] = []
        self.vidx_now = np.zeros(0, dtype=np.int32)
        self._len = self._wid = np.zeros(0)
        self._lw = np.zeros((2, 0))
        self._off = np.zeros((0, 7))
        self.xy = np.zeros(0)
        self._p = np.zeros((0, 7))

    def start(self, api: SumoAPI, t0: float) -> None:
        """Insert the vehicles present at frame0 with their state there (the next step reaches frame0)."""
        self._pos: GetPosition
        self._spd: GetFloat
        self._lat: GetFloat
        self._pos, self._spd, self._lat = raw_getters(api)
        self._departed, self._arrived = api.simulation.getDepartedIDList, api.simulation.getArrivedIDList
        sl = self.rows(self.frame0)
        for v, x, lane, sp in zip(self.vidx[sl].tolist(), self.x[sl].tolist(), self._lanes(sl),
                                  self.speed[sl].tolist(), strict=True):
            self._insert(api, v, lane, x, sp)

    def _insert(self, api: SumoAPI, v: int, lane: int, x: float, speed: float) -> None:
        self._add(api, v, "now", lane, sumo_net.lane_pos(x), speed)
        api.vehicle.setMaxSpeed(self.sid[v], max(float(self.scn.speed_max[v]), 1.0))

    def _lanes(self, sl: slice) -> list[int]:
        y = self.y[sl]
        lanes: list[int] = np.clip((y // sumo_net.LANE_WIDTH).astype(int), 0, self.scn.lanes - 1).tolist()
        return lanes

    def command(self, api: SumoAPI, frame: int) -> None:
        """Before the step that reaches ``frame``: insert the vehicles recorded from ``frame`` on with
        their recorded first state (SUMO delays an insertion that is blocked)."""
        scn = self.scn
        while self._enter_f[self._ie] <= frame:
            v = int(self.enter_v[self._ie])
            self._insert(api, v, int(scn.lane_first[v]), float(scn.x_first[v]), float(scn.speed_first[v]))
            self._ie += 1

    def _update(self, frame: int) -> None:
        new, gone = self._departed(), self._arrived()
        if not (new or gone):
            return
        present, index = self.present, self.index
        for s in gone:
            if s in present:
                present.remove(s)
        for s in new:
            if s != "ego":
                insort(present, s)
                self.appeared[index[s]] = frame
        self._args = [(s,) for s in present]
        self.vidx_now = v = np.array([index[s] for s in present], dtype=np.int32)
        self._len, self._wid = self.scn.length[v], self.scn.width[v]
        self._lw = np.stack((self._len, self._wid))
        self._off = self._off_all[v]

    def state(self, api: SumoAPI, frame: int) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
        """(vehicle indices (n,), CMP block (n, 7)) of the vehicles SUMO has on the road."""
        self._update(frame)
        n = len(self._args)
        self.xy = xy = np.fromiter(chain.from_iterable(starmap(self._pos, self._args)), np.float64, 2 * n)
        self._p = p = np.dot(xy.reshape(n, 2), _CMP_XY)
        p += self._off
        return self.vidx_now, p

    def speed_of(self, j: int) -> float:
        return self._spd(self.present[j])

    def full(self, api: SumoAPI, frame: int) -> NDArray[np.float64]:
        """The state block (10, n), rows as in COLUMNS: positions and box edges from this step's reads
        (the same floats block() computes: -(w/2 - y) = y - w/2, -(length - x) = x - length), speeds
        read from SUMO now."""
        n = len(self._args)
        speed = np.fromiter(starmap(self._spd, self._args), np.float64, n)
        vy = np.fromiter(starmap(self._lat, self._args), np.float64, n)
        edges = self._p[:, _EDGE_COLS].T * _EDGE_SIGN  # rear, centre, ylo, yhi
        return np.concatenate((self.xy.reshape(n, 2).T, speed[None], vy[None], self._lw, edges))


def heading(speed: float, vy: float) -> float:
    return 90.0 - math.degrees(math.atan2(vy, max(speed, 0.1)))
