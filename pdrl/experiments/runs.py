"""Training run directories, as ``pdrl train`` writes them: their config, saved models and
training log, and finding the runs of a grid cell.

A run directory holds ``config.json`` (:class:`pdrl.experiments.train.TrainConfig` as a dict),
``best_model.zip`` / ``final_model.zip`` (:meth:`pdrl.agents.PDRLDQN.load`) and ``episodes.csv``
(one row per training episode).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pdrl.agents import PDRLDQN
from pdrl.experiments.train import config_from_json

ENV_ID = "pdrl/Highway-v0"
"""The env the runs of ``pdrl train`` drive in."""
RUN_CONFIG = "config.json"
"""A run directory's resolved config."""
MODEL_FILES = {"best": "best_model.zip", "final": "final_model.zip"}
"""Where a run directory keeps its saved models, per kind."""

Policy = Callable[[np.ndarray], int]


@dataclass(frozen=True)
class RunInfo:
    """What evaluation needs from one training run directory."""

    run_dir: Path
    name: str
    variant: str
    state: str
    traffic: str
    seed: int
    model_path: Path
    env_id: str = ENV_ID
    env_kwargs: tuple[tuple[str, Any], ...] = field(default=())
    """Extra keyword arguments of ``gymnasium.make`` from the run's config (sorted)."""


def read_run(run_dir: str | Path, model: str = "best") -> RunInfo:
    """Read a run directory written by ``pdrl train``.

    ``model``: "best" (the best validation model, falling back to the final one) or
    "final". Clear errors name the file and the field that is missing."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    cfg_path = run_dir / RUN_CONFIG
    if not cfg_path.exists():
        raise FileNotFoundError(f"{run_dir}: no run config (looked for {RUN_CONFIG})")
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{cfg_path}: not valid JSON ({exc})") from None
    flat = flatten_config(cfg)
    missing = [k for k in ("variant", "state", "seed") if k not in flat]
    if missing:
        raise ValueError(f"{cfg_path}: missing field(s) {missing}; expected variant, state, seed")
    if model not in MODEL_FILES:
        raise ValueError(f"model must be one of {sorted(MODEL_FILES)}, got {model!r}")
    order = ("best", "final") if model == "best" else ("final",)
    found = [run_dir / MODEL_FILES[kind] for kind in order if (run_dir / MODEL_FILES[kind]).exists()]
    if not found:
        looked = [MODEL_FILES[kind] for kind in order]
        raise FileNotFoundError(f"{run_dir}: no saved model (looked for {', '.join(looked)})")
    model_path = found[0]
    env_kwargs = flat.get("env_kwargs") or {}
    if isinstance(env_kwargs, str):  # TrainConfig keeps the extra env kwargs as a JSON string
        try:
            env_kwargs = json.loads(env_kwargs)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{cfg_path}: env_kwargs is not valid JSON ({exc})") from None
    if not isinstance(env_kwargs, Mapping):
        raise ValueError(f"{cfg_path}: env_kwargs must be an object, got {type(env_kwargs).__name__}")
    env_id = str(flat.get("env_id", ENV_ID))
    kwargs = {}
    if env_id.startswith("pdrl/"):
        kwargs = _pdrl_env_kwargs(cfg_path)
    kwargs.update(env_kwargs)
    kwargs = {k: _freeze(v) for k, v in kwargs.items()}
    return RunInfo(
        run_dir=run_dir,
        name=run_dir.name,
        variant=_variant_label(cfg, flat, run_dir),
        state=str(flat["state"]),
        traffic=str(flat.get("traffic", "replay")),
        seed=int(flat["seed"]),
        model_path=model_path,
        env_id=env_id,
        env_kwargs=tuple(sorted(kwargs.items())),
    )


def _freeze(value: Any) -> Any:
    """JSON lists as tuples, so env options compare and hash as values."""
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


def _variant_label(cfg: Mapping[str, Any], flat: Mapping[str, Any], run_dir: Path) -> str:
    """The preset name, or for switches composed by hand (double + duelling ...) the label
    ``pdrl train`` put in the run directory's name (``env__label__state__sN__time``)."""
    raw_agent = cfg.get("agent")
    agent = raw_agent if isinstance(raw_agent, Mapping) else {}
    composed = any(agent.get(k) is not None for k in ("double", "dueling", "noisy", "averaged_k"))
    parts = run_dir.name.split("__")
    if composed and len(parts) >= 3:
        return parts[1]
    return str(flat["variant"])


def flatten_config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """A run config's top-level keys, with the keys of nested ``env``/``agent``/``train`` tables lifted up."""
    flat = dict(cfg)
    for sub in ("env", "agent", "train", "config"):
        if isinstance(cfg.get(sub), Mapping):
            for k, v in cfg[sub].items():
                flat.setdefault(k, v)
    return flat


def _pdrl_env_kwargs(cfg_path: Path) -> dict[str, Any]:
    """The env keywords a ``pdrl train`` run trained with (predictor checkpoint and decision
    period included), from its TrainConfig; split and seed are the evaluation's own."""
    tc = config_from_json(cfg_path)
    kw = tc.env_kwargs_for("test", 0)
    kw.pop("split")
    kw.pop("seed")
    return kw


def load_agent(run: RunInfo) -> Policy:
    """The run's saved model as a greedy policy (``predict(deterministic=True)``; for Noisy DQN
    that is the mean weights)."""
    model = PDRLDQN.load(run.model_path, device="cpu")

    def act(obs: np.ndarray) -> int:
        action, _ = model.predict(obs, deterministic=True)
        return int(action)

    return act


# --- training runs ----------------------------------------------------------------------------


TRAINING_LOG = "episodes.csv"
"""One row per training episode: episode, timesteps, score (return), loss (mean TD loss of the
episode's updates), ..."""


def read_training_log(run_dir: str | Path) -> pd.DataFrame:
    """A run's per-episode training log: columns episode, timesteps, score, loss (NaN where
    there was no update yet); empty when the run has no log."""
    path = Path(run_dir) / TRAINING_LOG
    cols = ["episode", "timesteps", "score", "loss"]
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame(columns=cols)
    df = pd.read_csv(path)
    missing = [c for c in ("episode", "score", "loss") if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}; expected {cols}")
    if "timesteps" not in df.columns:
        df["timesteps"] = np.nan
    return df[cols].apply(pd.to_numeric, errors="coerce")
