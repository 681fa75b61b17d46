"""Every vehicle's recent states: :class:`Snapshot` (all vehicles at one instant), :class:`History`
(the last few, taken every ``period`` seconds; the ego under id ``EGO_ID``) and the env's
:class:`LazyHistory`, which stores raw arrays and builds the Snapshot objects only when a
provider reads them (most steps nobody does)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sumo_net import LANE_WIDTH

EGO_ID = -1
"""Id of the ego in snapshots."""
NO_VEHICLE = -2
"""Id of an empty neighbour slot."""

@dataclass(frozen=True)
class Snapshot:
    """All vehicles at one instant, road frame (docs/formats.md)."""

    time: float
    """Simulation time (s)."""
    ids: NDArray[np.int64]
    """int64 (n,): HighD ids; the ego is EGO_ID."""
    x: NDArray[np.float64]
    """float64 (n,): front bumper (m)."""
    y: NDArray[np.float64]
    """float64 (n,): lateral centre (m, + left)."""
    speed: NDArray[np.float64]
    """float64 (n,): longitudinal speed (m/s)."""
    vy: NDArray[np.float64]
    """float64 (n,): lateral speed (m/s, + left)."""
    length: NDArray[np.float64]
    """float64 (n,) (m)."""
    width: NDArray[np.float64]
    """float64 (n,) (m)."""
    lane: NDArray[np.int8]
    """int8 (n,): lane index of the centre, 0 = rightmost."""


def stack_snapshots(ids: list[NDArray[np.int64]], states: list[NDArray[np.float64]]
                    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Per-snapshot ids and (6, n) state matrices end to end: ids, start and state of
    :meth:`History.stacked`."""
    start = np.zeros(len(ids) + 1, dtype=np.int64)
    np.cumsum([i.size for i in ids], out=start[1:])
    if not ids:
        return np.zeros(0, np.int64), start, np.zeros((6, 0))
    state = np.concatenate(states, axis=1).astype(np.float64, copy=False)
    return np.concatenate(ids).astype(np.int64, copy=False), start, state


class History:
    """The last ``maxlen`` snapshots, oldest first, taken every ``period`` seconds."""

    def __init__(self, maxlen: int = 10, period: float = 0.2) -> None:
        self.maxlen = maxlen
        self.period = period
        self._items: deque[Snapshot] = deque(maxlen=maxlen)

    def clear(self) -> None:
        self._items.clear()

    def append(self, snap: Snapshot) -> None:
        self._items.append(snap)

    def snapshots(self) -> list[Snapshot]:
        return list(self._items)

    def stacked(self, last: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
        """The newest ``last`` snapshots end to end: ids (int64 (N,)), start (int64 (S + 1,):
        snapshot s at rows ``start[s]:start[s + 1]``, oldest first), state (float64 (6, N): x, y,
        speed, vy, length, width) and lane (int64 (N,))."""
        snaps = self.snapshots()[-last:] if last > 0 else []
        ids, start, state = stack_snapshots(
            [s.ids for s in snaps], [np.stack([s.x, s.y, s.speed, s.vy, s.length, s.width]) for s in snaps]
        )
        lane = np.concatenate([s.lane for s in snaps]).astype(np.int64) if snaps else np.zeros(0, np.int64)
        return ids, start, state, lane

    def __len__(self) -> int:
        return len(self._items)

    @property
    def latest(self) -> Snapshot | None:
        return self._items[-1] if self._items else None




def lane_index(y: NDArray[np.float64], lanes: int) -> NDArray[np.int8]:
    """int8 lane index of lateral centres (m), clipped to the road: the snapshots' ``lane``."""
    return np.clip(y // LANE_WIDTH, 0, lanes - 1).astype(np.int8)


Assembler = Callable[[], tuple[NDArray[np.int64], NDArray[np.float64]]]
"""A zero-argument function giving (ids, state) of a lazily pushed snapshot."""
_Raw = list[Any]
"""One stored snapshot, filled in as it is read: [time (float), ids (int64 (n,)) or None while lazy,
state ((6, n) float64) or its Assembler while lazy or None for an appended Snapshot, Snapshot or None]."""


class LazyHistory(History):
    def __init__(self, maxlen: int = 10, period: float = 0.2, lanes: int = 3) -> None:
        super().__init__(maxlen, period)
        self.lanes = lanes
        self._raw: deque[_Raw] = deque(maxlen=maxlen)

    def clear(self) -> None:
        self._raw.clear()

    def push(self, time: float, ids: np.ndarray, state: np.ndarray) -> None:
        """``state``: (6, n) rows x, y, speed, vy, length, width (owned by the history from now on)."""
        self._raw.append([time, ids, state, None])

    def push_lazy(self, time: float, arrays: Assembler) -> None:
        """Like :meth:`push` with ``arrays()`` -> (ids, state) called only when the snapshot is read."""
        self._raw.append([time, None, arrays, None])

    def append(self, snap: Snapshot) -> None:
        self._raw.append([snap.time, snap.ids, None, snap])

    @staticmethod
    def _assembled(item: _Raw) -> _Raw:
        if item[1] is None:  # pushed lazily
            item[1], item[2] = item[2]()
        return item

    @staticmethod
    def _build(item: _Raw, lanes: int) -> Snapshot:
        if item[3] is None:
            time, ids, m, _ = LazyHistory._assembled(item)
            x, y, speed, vy, length, width = m
            item[3] = Snapshot(time=time, ids=ids, x=x, y=y, speed=speed, vy=vy, length=length, width=width,
                               lane=lane_index(y, lanes))
        snap: Snapshot = item[3]
        return snap

    def snapshots(self) -> list[Snapshot]:
        return [self._build(it, self.lanes) for it in self._raw]

    def stacked(self, last: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
        items = list(self._raw)[-last:] if last > 0 else []
        if any(it[1] is not None and it[2] is None for it in items):  # appended Snapshots
            return super().stacked(last)
        items = [self._assembled(it) for it in items]
        ids, start, state = stack_snapshots([it[1] for it in items], [it[2] for it in items])
        return ids, start, state, lane_index(state[1], self.lanes).astype(np.int64)

    def __len__(self) -> int:
        return len(self._raw)

    @property
    def latest(self) -> Snapshot | None:
        return self._build(self._raw[-1], self.lanes) if self._raw else None
