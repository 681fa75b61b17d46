"""What a neighbour's lane-change intention is, and the interface of whatever supplies it.

At each decision the env asks its :class:`IntentionProvider` for the six neighbour slots'
features

    (P_LK, P_RLC, P_LLC, TTLC)

as a ``(6, 4)`` float32 array: probabilities in [0, 1] summing to 1, TTLC in
seconds in [0, HORIZON] (HORIZON where no lane change is expected). Empty slots
(id ``NO_VEHICLE``) get ``EMPTY_FEATURES``. Providers read the env's
:class:`pdrl.sim.history.History` of every vehicle's state.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from pdrl.sim.history import History

HORIZON = 5.0
"""Prediction horizon (s): the largest TTLC."""
N_FEATURES = 4
FEATURE_NAMES = ("P_LK", "P_RLC", "P_LLC", "TTLC")
EMPTY_FEATURES = np.array([1.0, 0.0, 0.0, HORIZON], dtype=np.float32)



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
