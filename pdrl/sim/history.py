"""The env's vehicle history: a pdrl.sim.intention.History that stores raw arrays and builds the
:class:`Snapshot` objects only when a provider reads them (most steps nobody does)."""

from __future__ import annotations

from collections import deque

import numpy as np

from pdrl.sim.intention import History, Snapshot, stack_snapshots
from sumo_net import LANE_WIDTH


def lane_index(y: np.ndarray, lanes: int) -> np.ndarray:
    """int8 lane index of lateral centres (m), clipped to the road: the snapshots' ``lane``."""
    return np.clip(y // LANE_WIDTH, 0, lanes - 1).astype(np.int8)


class LazyHistory(History):
    def __init__(self, maxlen: int = 10, period: float = 0.2, lanes: int = 3) -> None:
        super().__init__(maxlen, period)
        self.lanes = lanes
        self._raw: deque[list] = deque(maxlen=maxlen)

    def clear(self) -> None:
        self._raw.clear()

    def push(self, time: float, ids: np.ndarray, state: np.ndarray) -> None:
        """``state``: (6, n) rows x, y, speed, vy, length, width (owned by the history from now on)."""
        self._raw.append([time, ids, state, None])

    def push_lazy(self, time: float, arrays) -> None:
        """Like :meth:`push` with ``arrays()`` -> (ids, state) called only when the snapshot is read."""
        self._raw.append([time, None, arrays, None])

    def append(self, snap: Snapshot) -> None:
        self._raw.append([snap.time, snap.ids, None, snap])

    @staticmethod
    def _assembled(item: list) -> list:
        if item[1] is None:  # pushed lazily
            item[1], item[2] = item[2]()
        return item

    @staticmethod
    def _build(item: list, lanes: int) -> Snapshot:
        if item[3] is None:
            time, ids, m, _ = LazyHistory._assembled(item)
            x, y, speed, vy, length, width = m
            item[3] = Snapshot(time=time, ids=ids, x=x, y=y, speed=speed, vy=vy, length=length, width=width,
                               lane=lane_index(y, lanes))
        return item[3]

    def snapshots(self) -> list[Snapshot]:
        return [self._build(it, self.lanes) for it in self._raw]

    def stacked(self, last: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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
