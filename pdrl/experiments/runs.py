"""The one place where evaluation, results and sweeps touch the env, the agents and training.

Everything here follows the interfaces of ``pdrl.env`` / ``pdrl.envs.rules`` (the
gymnasium env and the rule-based policies) and ``pdrl.agents`` / ``pdrl.experiments.train``
(run directories, saved models, training logs). When one of them changes, this
module changes, nothing else.

Facts relied on (branches env and agents, December 2026):

- env: ``gymnasium.make("pdrl/Highway-v0", scenario=, scenario_dir=, split=, recordings=,
  traffic=, state=, seed=)``; ``env.unwrapped.entries`` (scenarios of the split, ``.name``,
  ``.recording``) and ``env.unwrapped.ego_slots(name)``; ``reset(seed=, options={"scenario",
  "ego_id"})``; final ``info`` with collision, at_fault, cause, end, time, distance,
  mean_speed, lane_changes; action 0 keeps the lane. Building the env does not start SUMO.
- agents: a run directory holds ``config.json`` (``pdrl.experiments.train.TrainConfig`` as a dict: env_id,
  state, traffic, scenario, seed, env_kwargs as a JSON string, agent.variant),
  ``best_model.zip`` / ``final_model.zip`` (``pdrl.agents.PDRLDQN.load``) and ``episodes.csv``
  (episode, timesteps, score, loss, ...); ``pdrl.experiments.train.train(TrainConfig) -> run_dir``.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ENV_ID = "pdrl/Highway-v0"
"""The env the runs of ``pdrl train`` drive in."""
RULE_POLICIES = ("idm", "mobil")
"""The rule-based reference policies evaluated by default: keep-lane IDM, MOBIL lane changes."""
KNOWN_RULES = ("idm", "mobil", "random")
"""Every rule-based policy evaluation can run ("random": uniform over the actions with an effect,
reseeded from each episode's seed)."""
_ENV_POLICY_NAMES = {"idm": "keep", "mobil": "mobil", "random": "random"}
"""Our names -> ``pdrl.envs.rules.make_policy`` names."""
RUN_CONFIG_FILES = ("config.json",)
"""Names of a run directory's resolved config, first match wins."""
MODEL_FILES = {"best": ("best_model.zip",), "final": ("final_model.zip",)}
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
    algo: str | None = None
    """``module:Class`` of the model to load when ``pdrl.agents`` cannot tell."""


def _first_existing(base: Path, names: tuple[str, ...]) -> Path | None:
    for name in names:
        if (base / name).exists():
            return base / name
    return None


def read_run(run_dir: str | Path, model: str = "best") -> RunInfo:
    """Read a run directory written by ``pdrl train`` (or by the test trainer).

    ``model``: "best" (the best validation model, falling back to the final one) or
    "final". Clear errors name the file and the field that is missing."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    cfg_path = _first_existing(run_dir, RUN_CONFIG_FILES)
    if cfg_path is None:
        raise FileNotFoundError(f"{run_dir}: no run config (looked for {', '.join(RUN_CONFIG_FILES)})")
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{cfg_path}: not valid JSON ({exc})") from None
    flat = _flatten(cfg)
    missing = [k for k in ("variant", "state", "seed") if k not in flat]
    if missing:
        raise ValueError(f"{cfg_path}: missing field(s) {missing}; expected variant, state, seed")
    if model not in MODEL_FILES:
        raise ValueError(f"model must be one of {sorted(MODEL_FILES)}, got {model!r}")
    order = ("best", "final") if model == "best" else ("final",)
    model_path = None
    for kind in order:
        model_path = _first_existing(run_dir, MODEL_FILES[kind])
        if model_path is not None:
            break
    if model_path is None:
        looked = [n for kind in order for n in MODEL_FILES[kind]]
        raise FileNotFoundError(f"{run_dir}: no saved model (looked for {', '.join(looked)})")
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
        kwargs = _pdrl_env_kwargs(cfg_path, flat)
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
        algo=flat.get("algo"),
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


def _flatten(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Top-level keys, with the keys of nested ``env``/``agent``/``train`` tables lifted up."""
    flat = dict(cfg)
    for sub in ("env", "agent", "train", "config"):
        if isinstance(cfg.get(sub), Mapping):
            for k, v in cfg[sub].items():
                flat.setdefault(k, v)
    return flat


# --- episodes ---------------------------------------------------------------------------------


def _pdrl_env_kwargs(cfg_path: Path, flat: Mapping[str, Any]) -> dict[str, Any]:
    """The env keywords a ``pdrl train`` run trained with (predictor checkpoint and decision
    period included), from its TrainConfig; split and seed are the evaluation's own."""
    from pdrl.experiments.train import TrainError, config_from_json

    try:
        tc = config_from_json(cfg_path)
    except TrainError:  # a run written by another trainer
        return {"traffic": str(flat.get("traffic", "replay")), "state": str(flat["state"]),
                "scenario": str(flat.get("scenario", "synthetic"))}
    kw = tc.env_kwargs_for("test", 0)
    kw.pop("split")
    kw.pop("seed")
    return kw


def ego_slots(env_id: str, kwargs: Mapping[str, Any]) -> pd.DataFrame:
    """Every ego slot of the env's split, as the env defines them: columns scenario, recording,
    ego_id, sorted. Builds the env here (that does not start SUMO) and asks it."""
    env = make_env(env_id, kwargs)
    try:
        base = env.unwrapped
        rows = [(e.name, int(e.recording), int(v)) for e in base.entries for v in base.ego_slots(e.name)]
    finally:
        env.close()
    df = pd.DataFrame(rows, columns=["scenario", "recording", "ego_id"])
    return df.sort_values(["scenario", "ego_id"], kind="stable").reset_index(drop=True)


# --- the env ----------------------------------------------------------------------------------


def make_env(env_id: str, kwargs: Mapping[str, Any]):
    """Create the env inside the calling (worker) process; libsumo starts lazily in it."""
    import gymnasium

    import pdrl  # noqa: F401  (registers pdrl/Highway-v0)

    try:
        return gymnasium.make(env_id, **dict(kwargs))
    except gymnasium.error.Error as exc:  # unregistered id, missing module: say which env
        raise RuntimeError(f"cannot make env {env_id!r}: {exc}") from None


def reset_episode(env, scenario: str, recording: int, ego_id: int, seed: int):
    """Start the episode of ego slot ``ego_id`` in ``scenario``; returns (obs, info)."""
    return env.reset(seed=seed, options={"scenario": scenario, "ego_id": ego_id})


def outcome(info: Mapping[str, Any], terminated: bool, truncated: bool) -> dict[str, Any]:
    """One episode's outcome from the env's final ``info``.

    result: "collision", "success" (reached the end of the track) or "timeout"
    (truncated: time limit or end of recording). fault: "ego", "other", "unknown"
    (a collision without attribution) or "" (no collision)."""
    collision = bool(info.get("collision", False))
    if collision:
        result = "collision"
        at_fault = info.get("at_fault")
        fault = "unknown" if at_fault is None else ("ego" if bool(at_fault) else "other")
    else:
        result = "success" if terminated and not truncated else "timeout"
        fault = ""
    return {
        "result": result,
        "collision": collision,
        "fault": fault,
        "cause": str(info.get("cause") or ""),
        "distance_m": _num(info, "distance", "distance_m"),
        "duration_s": _num(info, "time", "duration", "duration_s"),
        "mean_speed_mps": _num(info, "mean_speed", "mean_speed_mps"),
        "lane_changes": int(_num(info, "lane_changes", default=0.0)),
    }


def _num(info: Mapping[str, Any], *keys: str, default: float = math.nan) -> float:
    for k in keys:
        if k in info and info[k] is not None:
            return float(info[k])
    return default


# --- policies ---------------------------------------------------------------------------------


def load_agent(run: RunInfo) -> Policy:
    """The run's saved model as a greedy policy (``predict(deterministic=True)``; for Noisy DQN
    that is the mean weights)."""
    model = _load_model(run)

    def act(obs: np.ndarray) -> int:
        action, _ = model.predict(obs, deterministic=True)
        return int(action)

    return act


def _load_model(run: RunInfo):
    try:
        agents = importlib.import_module("pdrl.agents")
    except ModuleNotFoundError:
        agents = None
    if agents is not None and hasattr(agents, "PDRLDQN") and run.algo is None:
        return agents.PDRLDQN.load(run.model_path, device="cpu")
    if run.algo:
        module, _, cls = run.algo.partition(":")
        algo = getattr(importlib.import_module(module), cls)
    else:
        from stable_baselines3 import DQN as algo
    return algo.load(run.model_path, device="cpu")


def rule_policy_missing(name: str, env_id: str = ENV_ID) -> str | None:
    """Why rule-based policy ``name`` cannot run in ``env_id`` here, or None when it can."""
    if name not in KNOWN_RULES:
        return f"{name}: unknown; known: {', '.join(KNOWN_RULES)}"
    if name == "idm" or not env_id.startswith("pdrl/"):
        return None  # keep lane is action 0 with the env's IDM; other envs carry rule_policy()
    if importlib.util.find_spec("pdrl.envs.rules") is None:
        return f"{name}: pdrl.envs.rules (the env branch's rule-based policies) is not available"
    return None


def make_rule_policy(name: str, env) -> Policy:
    """Keep-lane IDM ("idm"), MOBIL ("mobil") or random ("random") from ``pdrl.envs.rules``, acting
    in ``env``. The returned policy has ``reseed(seed)``, called at every episode start."""
    if name not in KNOWN_RULES:
        raise ValueError(f"unknown rule-based policy {name!r}; known: {', '.join(KNOWN_RULES)}")
    base = env.unwrapped
    if hasattr(base, "rule_policy"):  # envs that carry their own reference policies (the test env)
        own = base.rule_policy(name)
        own.reseed = lambda seed: None
        return own
    try:
        policies = importlib.import_module("pdrl.envs.rules")
    except ModuleNotFoundError:
        policies = None
    if policies is None:
        if name != "idm":
            raise RuntimeError(f"{name} needs pdrl.envs.rules (branch env), which is not available here")
        keep = lambda obs: 0  # noqa: E731  (action 0 keeps the lane; the env's IDM drives)
        keep.reseed = lambda seed: None  # type: ignore[attr-defined]  # Policy callables carry reseed()
        return keep
    holder = [policies.make_policy(_ENV_POLICY_NAMES[name], 0)]

    def act(obs: np.ndarray) -> int:
        return int(holder[0].act(env))

    def reseed(seed: int) -> None:
        if name == "random":
            holder[0] = policies.make_policy("random", seed)

    act.reseed = reseed  # type: ignore[attr-defined]  # Policy callables carry reseed()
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


@dataclass(frozen=True)
class TrainSpec:
    """One cell of a sweep: what ``pdrl.experiments.train`` is asked to train."""

    variant: str
    state: str
    seed: int
    traffic: str = "replay"
    timesteps: int | None = None
    episodes: int | None = None
    runs_dir: str = "runs"
    scenario: str | None = None
    """Scenario config name or TOML path; None: the trainer's default."""
    extra: tuple[tuple[str, Any], ...] = ()
    """Further config fields for the trainer (sorted (name, value) pairs)."""


def train(spec: TrainSpec, trainer: str | None = None, reuse: bool = True) -> str:
    """Train one run in this process and return its run directory.

    ``trainer``: ``module:function`` called as ``function(spec)``; None means
    :func:`train_with_pdrl` (``pdrl.experiments.train``). ``reuse``: a finished run of the same cell in
    ``spec.runs_dir`` is returned as it is, and (with ``pdrl.experiments.train``) an unfinished one with a
    checkpoint is resumed, so a killed sweep continues where it stopped."""
    import torch

    torch.set_num_threads(1)
    if reuse:
        done, unfinished = existing_runs(spec)
        if done:
            return str(done[-1])
        if unfinished and trainer is None:
            resumed = _resume_with_pdrl(unfinished[-1])
            if resumed is not None:
                return str(resumed)
    if trainer is None:
        return str(train_with_pdrl(spec))
    module, _, name = trainer.partition(":")
    return str(getattr(importlib.import_module(module), name)(spec))


def existing_runs(spec: TrainSpec) -> tuple[list[Path], list[Path]]:
    """(finished, unfinished) run directories of ``spec``'s cell under ``spec.runs_dir``, oldest
    first: same variant, state, seed, traffic, budget and extra fields in config.json. Finished
    means ``final_model.zip`` exists."""
    root = Path(spec.runs_dir)
    if not root.is_dir():
        return [], []
    done: list[Path] = []
    unfinished: list[Path] = []
    for d in sorted(root.glob(f"*__*__{spec.state}__s{spec.seed}__*")):
        if d.is_dir() and (d / "config.json").exists() and _same_cell(d, spec):
            (done if (d / "final_model.zip").exists() else unfinished).append(d)
    return done, unfinished


def _same_cell(run_dir: Path, spec: TrainSpec) -> bool:
    try:
        cfg = json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    flat = _flatten(cfg)
    from pdrl.experiments.tables import canonical_variant

    if canonical_variant(str(flat.get("variant", ""))) != canonical_variant(spec.variant):
        return False
    if (flat.get("state"), flat.get("seed"), flat.get("traffic", "replay")) != (spec.state, spec.seed, spec.traffic):
        return False
    if spec.timesteps is not None or spec.episodes is not None:
        if (flat.get("timesteps"), flat.get("episodes")) != (spec.timesteps, spec.episodes):
            return False
    if spec.scenario is not None and flat.get("scenario") != spec.scenario:
        return False
    for key, value in spec.extra:
        name = key.removeprefix("agent.")
        if name in flat and _norm(flat[name]) != _norm(value):
            return False
    return True


def _norm(value: Any) -> Any:
    if isinstance(value, str):
        try:
            return json.loads(value) if value else value
        except json.JSONDecodeError:
            return value
    return value


def _resume_with_pdrl(run_dir: Path) -> Path | None:
    """``pdrl train --resume run_dir`` when the run has a complete checkpoint; None otherwise."""
    try:
        from pdrl.agents.callbacks import find_checkpoint
        from pdrl.experiments.train import config_from_json
        from pdrl.experiments.train import train as pdrl_train
    except (ModuleNotFoundError, ImportError):
        return None
    if find_checkpoint(run_dir) is None:
        return None
    cfg = config_from_json(run_dir / "config.json")
    return pdrl_train(cfg, resume_dir=run_dir)


def train_with_pdrl(spec: TrainSpec) -> Path:
    """``pdrl.experiments.train.train`` on the TrainConfig of ``spec``; ``spec.extra`` sets TrainConfig
    fields, or AgentConfig fields (by name, or as ``agent.NAME``)."""
    import dataclasses

    try:
        from pdrl.agents.config import AgentConfig
        from pdrl.experiments.train import TrainConfig, TrainError
        from pdrl.experiments.train import train as pdrl_train
    except ModuleNotFoundError as exc:
        raise RuntimeError(f"pdrl.experiments.train is not available ({exc}); is the agents branch merged?") from None
    train_fields = {f.name for f in dataclasses.fields(TrainConfig)}
    agent_fields = {f.name for f in dataclasses.fields(AgentConfig)}
    top: dict[str, Any] = {}
    agent: dict[str, Any] = {"variant": spec.variant}
    for key, value in spec.extra:
        name = key.removeprefix("agent.")
        if key.startswith("agent.") or (name in agent_fields and name not in train_fields):
            if name not in agent_fields:
                raise ValueError(f"sweep: unknown agent field {name!r}; known: {sorted(agent_fields)}")
            agent[name] = value
        elif key in train_fields:
            top[key] = json.dumps(value) if key == "env_kwargs" and not isinstance(value, str) else value
        else:
            raise ValueError(f"sweep: unknown training field {key!r}; known: {sorted(train_fields | agent_fields)}")
    # TrainConfig validates the mode strings (typed as its Literals; TrainSpec holds plain str)
    cfg = TrainConfig(state=spec.state, traffic=spec.traffic,  # type: ignore[arg-type]
                      seed=spec.seed, episodes=spec.episodes,
                      timesteps=spec.timesteps, runs_dir=spec.runs_dir, progress=False,
                      agent=AgentConfig(**agent), **top)
    if spec.scenario is not None:
        cfg = dataclasses.replace(cfg, scenario=spec.scenario)
    cfg = cfg.with_budget()
    try:
        return pdrl_train(cfg)
    except TrainError as exc:
        raise RuntimeError(f"pdrl train ({spec.variant}, {spec.state}, seed {spec.seed}): {exc}") from None
