"""The interface between the env and whatever supplies the neighbours' intentions.

The env keeps a short :class:`History` of every vehicle's state (the ego included,
under id ``EGO_ID``), sampled every ``period`` seconds. At each decision it asks
its :class:`IntentionProvider` for the six neighbour slots' features

    (P_LK, P_RLC, P_LLC, TTLC)

as a ``(6, 4)`` float32 array: probabilities in [0, 1] summing to 1, TTLC in
seconds in [0, HORIZON] (HORIZON where no lane change is expected). Empty slots
(id ``NO_VEHICLE``) get ``EMPTY_FEATURES``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

EGO_ID = -1
"""Id of the ego in snapshots."""
NO_VEHICLE = -2
"""Id of an empty neighbour slot."""
HORIZON = 5.0
"""Prediction horizon (s): the largest TTLC."""
N_FEATURES = 4
FEATURE_NAMES = ("P_LK", "P_RLC", "P_LLC", "TTLC")
EMPTY_FEATURES = np.array([1.0, 0.0, 0.0, HORIZON], dtype=np.float32)


@dataclass(frozen=True)
class Snapshot:
    """All vehicles at one instant, road frame (docs/formats.md)."""

    time: float
    """Simulation time (s)."""
    ids: np.ndarray
    """int64 (n,): HighD ids; the ego is EGO_ID."""
    x: np.ndarray
    """float64 (n,): front bumper (m)."""
    y: np.ndarray
    """float64 (n,): lateral centre (m, + left)."""
    speed: np.ndarray
    """float64 (n,): longitudinal speed (m/s)."""
    vy: np.ndarray
    """float64 (n,): lateral speed (m/s, + left)."""
    length: np.ndarray
    """float64 (n,) (m)."""
    width: np.ndarray
    """float64 (n,) (m)."""
    lane: np.ndarray
    """int8 (n,): lane index of the centre, 0 = rightmost."""


def stack_snapshots(ids: list, states: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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

    def stacked(self, last: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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


@runtime_checkable
class IntentionProvider(Protocol):
    """Supplies (P_LK, P_RLC, P_LLC, TTLC) for the six neighbour slots."""

    name: str

    def reset(self, scenario_dir: str, seed: int | None = None) -> None:
        """Called at every episode start with the episode's scenario folder."""

    def features(self, history: History, frame: int, target_ids: np.ndarray) -> np.ndarray:
        """``target_ids``: int64 (6,), NO_VEHICLE for empty slots; ``frame``: the current
        recording frame (replay) or -1. Returns float32 (6, 4)."""
        ...
