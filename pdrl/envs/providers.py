"""Intention providers by name: ``none``, ``ground_truth`` and (lazily) ``predicted``.

``make_provider(name, checkpoint=None)`` returns an object implementing
:class:`pdrl.sim.intention.IntentionProvider`. ``predicted`` is
``pdrl.predictor.provider.PredictedProvider(checkpoint)``, imported only when asked for.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from pdrl.sim.history import NO_VEHICLE, History
from pdrl.sim.intention import EMPTY_FEATURES, HORIZON, N_FEATURES, IntentionProvider
from pdrl.sim.scenario import Scenario, load_scenario


class NoneProvider:
    """No intentions: every slot gets EMPTY_FEATURES (lane keep, TTLC = HORIZON)."""

    name = "none"

    def reset(self, scenario_dir: str, seed: int | None = None) -> None:
        pass

    def features(self, history: History, frame: int, target_ids: NDArray[np.int64]) -> NDArray[np.float32]:
        return np.tile(EMPTY_FEATURES, (len(target_ids), 1))


class GroundTruthProvider:
    """The converted labels (``manoeuvre``, ``ttlc``) of the recording at ``frame``: a one-hot
    (P_LK, P_RLC, P_LLC) and the true TTLC (HORIZON for lane keep). Replay traffic only."""

    name = "ground_truth"

    def __init__(self) -> None:
        self.scn: Scenario | None = None

    def reset(self, scenario_dir: str, seed: int | None = None) -> None:
        self.scn = load_scenario(scenario_dir)

    def features(self, history: History, frame: int, target_ids: NDArray[np.int64]) -> NDArray[np.float32]:
        if self.scn is None:
            raise RuntimeError("GroundTruthProvider.features before reset()")
        if frame < 0:
            raise ValueError("ground_truth intentions need recorded frames (replay traffic); got frame -1")
        out = np.tile(EMPTY_FEATURES, (len(target_ids), 1))
        scn = self.scn
        rows = scn.rows(frame)
        ids = scn.ids[scn.vidx[rows]]
        want = np.asarray(target_ids, dtype=np.int64)
        pos = np.searchsorted(ids, want)
        pos_c = np.minimum(pos, max(len(ids) - 1, 0))
        found = (want != NO_VEHICLE) & (pos < len(ids)) & (ids[pos_c] == want) if len(ids) else want < NO_VEHICLE
        r = rows.start + pos_c[found]
        code = scn.manoeuvre[r]
        out[found, :3] = 0.0
        out[found, code] = 1.0
        out[found, 3] = np.where(code == 0, HORIZON, np.nan_to_num(scn.ttlc[r], nan=HORIZON))
        return out.astype(np.float32)


class ProviderFactory(Protocol):
    def __call__(self, checkpoint: str | None = None) -> IntentionProvider: ...


def _predicted(checkpoint: str | None = None) -> IntentionProvider:
    if checkpoint is None:
        raise ValueError("state 'predicted' needs predictor_checkpoint=PATH (a trained TTLC predictor)")
    if not Path(checkpoint).exists():
        raise FileNotFoundError(f"predictor checkpoint {checkpoint} not found: train one with `pdrl predictor train`")
    try:
        mod = importlib.import_module("pdrl.predictor.provider")
    except ImportError as exc:
        raise RuntimeError(
            f"the 'predicted' intention provider needs pdrl.predictor.provider (the TTLC predictor), "
            f"which is not available here: {exc}") from exc
    # One torch thread: the env has its own process beside the learner's, and more threads
    # oversubscribe the cores (the OpenMP workers spin in the kernel between the tiny batches).
    provider: IntentionProvider = mod.PredictedProvider(checkpoint, threads=1)
    return provider


PROVIDERS: dict[str, ProviderFactory] = {"none": lambda checkpoint=None: NoneProvider(),
             "ground_truth": lambda checkpoint=None: GroundTruthProvider(),
             "predicted": _predicted}
"""Name -> factory(checkpoint)."""
STATE_PROVIDER = {"base": "none", "ground_truth": "ground_truth", "predicted": "predicted"}


def make_provider(name: str, checkpoint: str | None = None) -> IntentionProvider:
    if name not in PROVIDERS:
        raise ValueError(f"unknown intention provider {name!r}; known: {sorted(PROVIDERS)}")
    prov = PROVIDERS[name](checkpoint)
    out = prov.features  # fail early on objects that do not implement the interface
    del out
    return prov


__all__ = ["NoneProvider", "GroundTruthProvider", "PROVIDERS", "make_provider", "N_FEATURES"]
