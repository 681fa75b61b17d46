"""Training run directories, as ``pdrl train`` writes them: their config, saved models and
training log, and finding the runs of a grid cell.

A run directory holds ``config.json`` (:class:`pdrl.experiments.train.TrainConfig` as a dict),
``best_model.zip`` / ``final_model.zip`` (stable-baselines3 zips of ``PDRLDQN.save``) and
``episodes.csv`` (one row per training episode). A published agent's folder (``pdrl publish``:
``manifest.json``, ``config.json``, ``model.safetensors``, ``training.csv.gz``) reads like a run directory.

Loading a model never unpickles anything (:mod:`pdrl.agents.weights`): the policy is rebuilt from
the run's JSON config and the env's spaces, and only its tensors are read from the file.
"""

from __future__ import annotations

import gzip
import io
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import torch as th
from gymnasium import spaces

from pdrl.agents import AgentConfig, PDRLPolicy
from pdrl.agents.weights import (
    MANIFEST,
    TRAINING_LOG_FILE,
    WEIGHTS,
    ModelFileError,
    build_policy,
    checked_bytes,
    describe,
    load_state,
    read_manifest,
    read_safetensors,
    read_zip_state,
    sha256_hex,
    spaces_from_state,
)
from pdrl.experiments.train import TrainError, config_from_json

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
    "final". Clear errors name the file and the field that is missing.

    A published agent's folder (it has a ``manifest.json``) holds one model, so ``model`` does not
    apply; its config must have the sha256 the manifest recorded (else a ModelFileError), and the
    run's name is the manifest's (a renamed folder evaluates as the run it was published from)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    cfg_path = run_dir / RUN_CONFIG
    if not cfg_path.exists():
        raise FileNotFoundError(f"{run_dir}: no run config (looked for {RUN_CONFIG})")
    manifest = read_manifest(run_dir) if (run_dir / MANIFEST).exists() else None
    raw = checked_bytes(cfg_path, manifest["config_sha256"]) if manifest is not None else cfg_path.read_bytes()
    try:
        cfg = json.loads(raw)
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
        raise ValueError(f"{cfg_path}: not valid JSON ({exc})") from None
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{cfg_path}: not a JSON object")
    flat = flatten_config(cfg)
    missing = [k for k in ("variant", "state", "seed") if k not in flat]
    if missing:
        raise ValueError(f"{cfg_path}: missing field(s) {missing}; expected variant, state, seed")
    if model not in MODEL_FILES:
        raise ValueError(f"model must be one of {sorted(MODEL_FILES)}, got {model!r}")
    if manifest is not None:
        model_path = run_dir / WEIGHTS
        if not model_path.exists():
            raise FileNotFoundError(f"{model_path}: missing (the published agent's weights, see {MANIFEST})")
    else:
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
    name = str(manifest["run"]) if manifest is not None else run_dir.name
    run = RunInfo(
        run_dir=run_dir,
        name=name,
        variant=_variant_label(cfg, flat, name),
        state=str(flat["state"]),
        traffic=str(flat.get("traffic", "replay")),
        seed=int(flat["seed"]),
        model_path=model_path,
        env_id=env_id,
        env_kwargs=tuple(sorted(kwargs.items())),
    )
    if manifest is not None:
        _check_published(run, manifest)
    return run


def _check_published(run: RunInfo, manifest: Mapping[str, Any]) -> None:
    """The manifest describes the run its config is (variant, state, seed), and the predictor
    checkpoint the config names is the one the agent was published with, where it recorded one."""
    where = run.run_dir / MANIFEST
    for key in ("variant", "state", "seed"):
        if manifest[key] != getattr(run, key):
            raise ModelFileError(where, f"says {key} {manifest[key]!r}, its {RUN_CONFIG} {getattr(run, key)!r}")
    want = manifest.get("predictor_checkpoint_sha256")
    ckpt = dict(run.env_kwargs).get("predictor_checkpoint")
    if isinstance(want, str) and ckpt is not None and Path(str(ckpt)).is_file():
        got = sha256_hex(Path(str(ckpt)).read_bytes())
        if got != want:
            raise ModelFileError(ckpt, f"sha256 {got[:16]}... is not that of the predictor checkpoint the agent was "
                                       f"published with ({want[:16]}..., {where}); refused")


def _freeze(value: Any) -> Any:
    """JSON lists as tuples, so env options compare and hash as values."""
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


def _variant_label(cfg: Mapping[str, Any], flat: Mapping[str, Any], run_name: str) -> str:
    """The preset name, or for switches composed by hand (double + duelling ...) the label
    ``pdrl train`` put in the run directory's name (``env__label__state__sN__time``)."""
    raw_agent = cfg.get("agent")
    agent = raw_agent if isinstance(raw_agent, Mapping) else {}
    composed = any(agent.get(k) is not None for k in ("double", "dueling", "noisy", "averaged_k"))
    parts = run_name.split("__")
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
    try:
        tc = config_from_json(cfg_path)
    except TrainError as exc:  # its message names the file
        raise ValueError(str(exc)) from None
    kw = tc.env_kwargs_for("test", 0)
    kw.pop("split")
    kw.pop("seed")
    return kw


def agent_config(run: RunInfo) -> AgentConfig:
    """The agent section of the run's config, resolved (a ModelFileError naming the config if it is not one)."""
    cfg_path = run.run_dir / RUN_CONFIG
    try:
        return config_from_json(cfg_path).agent.resolved()
    except TrainError as exc:  # its message names the file
        raise ModelFileError(cfg_path, str(exc).removeprefix(f"{cfg_path}: ")) from None
    except ValueError as exc:
        raise ModelFileError(cfg_path, str(exc)) from None


def env_spaces(run: RunInfo) -> tuple[spaces.Space[Any], spaces.Space[Any]] | None:
    """The observation and action spaces of the run's env, without making it (pdrl envs); None for other envs."""
    if not run.env_id.startswith("pdrl/"):
        return None
    from pdrl.envs import observation
    from pdrl.envs.config import StateMode
    from pdrl.envs.highway import ACTIONS

    state = StateMode(dict(run.env_kwargs).get("state", run.state))
    low, high = observation.bounds(state != StateMode.BASE)
    return spaces.Box(low, high, dtype=np.float32), spaces.Discrete(len(ACTIONS))


def load_policy(run: RunInfo, observation_space: spaces.Space[Any] | None = None,
                action_space: spaces.Space[Any] | None = None) -> PDRLPolicy:
    """The run's saved model as a ``PDRLPolicy`` in eval mode, without unpickling anything.

    The policy is built from the run's config (variant switches, network sizes) for the given spaces
    (default: the run's env's, :func:`env_spaces`, or for other envs the sizes of the network's first
    and last layers) and gets the file's tensors: an SB3 zip's ``policy.pth`` (``torch.load(weights_only=True)``,
    every tensor of the policy), or a published agent's ``model.safetensors`` (the online Q-network;
    its sha256 and size checked against the manifest first). A file that is malformed or does not fit
    the config is a ModelFileError naming it."""
    agent = agent_config(run)
    path = run.model_path
    if path.suffix == ".safetensors":
        manifest = read_manifest(run.run_dir)
        state = read_safetensors(path, checked_bytes(path, manifest["weights_sha256"], manifest["weights_bytes"]))
        part: Literal["policy", "q_net"] = "q_net"
    else:
        state = read_zip_state(path)
        part = "policy"
    if observation_space is None or action_space is None:
        known = env_spaces(run) or spaces_from_state(path, state)
        observation_space = known[0] if observation_space is None else observation_space
        action_space = known[1] if action_space is None else action_space
    try:
        policy = build_policy(agent, observation_space, action_space)
    except ValueError as exc:
        raise ModelFileError(path, f"cannot build its policy ({exc})") from None
    load_state(policy, state, path, part, describe(agent, observation_space, action_space))
    return policy


def load_agent(run: RunInfo, observation_space: spaces.Space[Any] | None = None,
               action_space: spaces.Space[Any] | None = None) -> Policy:
    """The run's saved model as a greedy policy (:func:`load_policy`, then
    ``predict(deterministic=True)``, as ``PDRLDQN.predict`` does for one observation; for Noisy DQN
    that is the mean weights)."""
    policy = load_policy(run, observation_space, action_space)
    policy.set_training_mode(False)  # once: SB3's predict sets it on every call (7 % of an evaluation)
    shape = (-1, *(policy.observation_space.shape or ()))

    def act(obs: np.ndarray) -> int:
        with th.no_grad():  # predict's own steps: obs_as_tensor, reshape, _predict
            return int(policy._predict(th.as_tensor(obs).reshape(shape), deterministic=True)[0])

    return act


# --- training runs ----------------------------------------------------------------------------


TRAINING_LOG = "episodes.csv"
LOG_COLUMNS = ("episode", "timesteps", "score", "loss")
"""The training log's columns that figures read (and a published agent keeps)."""
"""One row per training episode: episode, timesteps, score (return), loss (mean TD loss of the
episode's updates), ..."""


def read_training_log(run_dir: str | Path) -> pd.DataFrame:
    """A run's per-episode training log: columns episode, timesteps, score, loss (NaN where
    there was no update yet); empty when the run has no log."""
    path = Path(run_dir) / TRAINING_LOG
    cols = list(LOG_COLUMNS)
    if not path.exists() and (Path(run_dir) / MANIFEST).exists():
        return read_published_log(Path(run_dir))
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame(columns=cols)
    df = pd.read_csv(path)
    missing = [c for c in ("episode", "score", "loss") if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}; expected {cols}")
    if "timesteps" not in df.columns:
        df["timesteps"] = np.nan
    return df[cols].apply(pd.to_numeric, errors="coerce")


def published_log_bytes(folder: Path) -> bytes | None:
    """A published agent's ``training.csv.gz`` bytes, checked against its manifest; None when it was
    published without one."""
    want = read_manifest(folder).get("training_log_sha256")
    return checked_bytes(folder / TRAINING_LOG_FILE, want) if isinstance(want, str) else None


def read_published_log(folder: Path) -> pd.DataFrame:
    """A published agent's training log (``training.csv.gz``), checked against its manifest; empty
    when the agent was published without one."""
    data = published_log_bytes(folder)
    if data is None:
        return pd.DataFrame(columns=list(LOG_COLUMNS))
    df = pd.read_csv(io.BytesIO(gzip.decompress(data)))
    return df[list(LOG_COLUMNS)].apply(pd.to_numeric, errors="coerce")
