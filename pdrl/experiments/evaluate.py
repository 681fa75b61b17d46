"""Batch evaluation on the test split: trained runs and rule-based policies on the same episodes.

``pdrl evaluate RUN_DIR... [--episodes N]``. One *episode* (the paper's "test") is
one ego slot of one test recording: a recorded car that crosses the observed
stretch, replaced by the ego. The episode list is drawn once from the test split
with a seed and is the same for every method, so methods are compared on the
same tests. Every episode's outcome goes to ``episodes.csv`` and
``episodes.parquet``; the tables and figures (``pdrl.experiments.results``) are computed from
that file alone.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.agents.weights import ModelFileError
from pdrl.envs.config import EGO_PLACEMENTS, STATE_MODES, TRAFFIC_MODES, StateMode, check_modes
from pdrl.envs.rules import RULES, make_policy
from pdrl.experiments import partial
from pdrl.experiments.episodes import EpisodeSpec, episodes_frame, outcome, write_episodes
from pdrl.experiments.executors import BACKENDS, MAX_RETRIES, WorkerLost, WorkerPool
from pdrl.experiments.runs import ENV_ID, Policy, RunInfo, load_agent, load_policy, read_run

MAX_DECISIONS = 100_000
"""Safety net: an episode that has not ended after this many decisions is an error."""
RULE_POLICIES = ("idm", "mobil")
"""The rule-based reference policies evaluated by default: keep-lane IDM, MOBIL lane changes."""
KNOWN_RULES = tuple(RULES)
"""Every rule-based policy evaluation can run (``pdrl.envs.rules.RULES``)."""

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Method:
    """A policy to evaluate: a trained run or a rule-based policy, with its env."""

    method: str
    """Table label: ``variant/state`` for runs, the rule's name for rule-based policies (``name/state``
    for those reading intentions, e.g. ``intention-mobil/ground_truth``)."""
    kind: str
    """"agent" or "rule"."""
    variant: str
    state: str
    traffic: str
    seed: int
    """Training seed (0 for rule-based policies)."""
    run: str
    """Run directory name ("" for rule-based policies)."""
    env_id: str
    env_kwargs: tuple[tuple[str, Any], ...]
    model_path: str = ""


@dataclass(frozen=True)
class EvalConfig:
    """What to evaluate on, and how."""

    episodes: int | None = 100
    """Number of test episodes (ego slots) per method; None: every slot of the split."""
    seed: int = 0
    """Seed of the episode list and of the episodes' resets."""
    scenario: str | None = None
    """Scenario config name or TOML path (``scenarios/``) naming the converted scenarios and the
    splits; None: the runs' own (``synthetic`` when there is no run)."""
    scenario_dir: str | None = None
    """Converted scenarios folder; None: the scenario config's."""
    split: str = "test"
    """Split of ``[splits.drl]`` to draw the episodes from."""
    recordings: tuple[int, ...] | None = None
    """Use these recordings instead of the split's."""
    rule_based: tuple[str, ...] = RULE_POLICIES
    """Rule-based policies evaluated beside the runs (per traffic mode of the runs)."""
    model: str = "best"
    """Which saved model of each run: "best" (validation) or "final"."""
    backend: str = "process"
    workers: int | None = None
    """Worker processes (None: one per CPU)."""
    address: str | None = None
    """Ray cluster address (backend "ray"); None starts a local Ray."""
    rule_env_id: str = ENV_ID
    """Env of the rule-based policies when there is no run to take it from."""
    rule_env_kwargs: tuple[tuple[str, Any], ...] = field(default=())
    state: str = StateMode.BASE.value
    """State (the neighbours' intentions: ``ground_truth`` or ``predicted``) of the rule-based policies
    that read intentions (``intention-mobil``); the others always run with state ``base``."""
    predictor_checkpoint: str | None = None
    """The TTLC predictor of state ``predicted``; with state ``ground_truth``, the intentions those
    rules read in traffic where recorded ones do not exist (reactive; without it they are not run
    there)."""
    traffics: tuple[str, ...] | None = None
    """Traffic modes to test every run in (None: each run's own). Trained on replay and tested on
    ``("replay", "reactive")``: does the agent rely on traffic that never reacts to it? A run whose
    state needs recorded labels (``ground_truth``) is tested in replay only; the rule-based
    policies run once per traffic mode."""
    progress: bool = True
    retries: int = MAX_RETRIES
    """How often a chunk of episodes whose worker process died runs again on a new worker."""
    traffic_episodes: tuple[tuple[str, int], ...] = ()
    """Fewer test episodes in some traffic modes: (traffic, N) plays the first N of the episode list
    there (the list for N is a prefix of the list for more, so they are the same episodes as the
    other modes' first N); e.g. every slot in replay and (("reactive", 1000),)."""
    keep: str | None = None
    """Folder of finished episodes (``pdrl.experiments.partial``) shared with other evaluations; None:
    ``OUT/episodes.partial``, removed once this evaluation has written its table. A shared folder is
    left in place, so a later evaluation of more runs on the same episode list plays only the
    episodes not in it (``pdrl demo --seeds 1,2`` keeps its episodes for the whole grid's)."""

    def __post_init__(self) -> None:
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"episodes must be >= 1 (or None for all), got {self.episodes}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.model not in ("best", "final"):
            raise ValueError(f"model must be 'best' or 'final', got {self.model!r}")
        unknown = set(self.rule_based) - set(KNOWN_RULES)
        if unknown:
            raise ValueError(f"unknown rule-based policies {sorted(unknown)}; known: {KNOWN_RULES}")
        check_modes(self.state, str(dict(self.rule_env_kwargs).get("traffic", "replay")), owner="EvalConfig.state")
        readers = [r for r in self.rule_based if RULES[r].reads_intentions]
        if readers and self.state == StateMode.BASE:
            raise ValueError(f"EvalConfig.state: rule-based policies {readers} read the neighbours' intentions, which "
                             "state 'base' does not have: pass state 'ground_truth' or 'predicted' (--state)")
        if self.traffics is not None:
            bad = [t for t in self.traffics if t not in TRAFFIC_MODES]
            if not self.traffics or bad or len(set(self.traffics)) != len(self.traffics):
                raise ValueError(f"EvalConfig.traffics: expected distinct traffic modes of {list(TRAFFIC_MODES)}, "
                                 f"got {list(self.traffics)}")
        caps = [t for t, _ in self.traffic_episodes]
        if (any(t not in TRAFFIC_MODES for t in caps) or len(set(caps)) != len(caps)
                or any(int(n) < 1 for _, n in self.traffic_episodes)):
            raise ValueError(f"EvalConfig.traffic_episodes: expected (traffic, episodes >= 1) pairs of distinct "
                             f"modes of {list(TRAFFIC_MODES)}, got {list(self.traffic_episodes)}")
        if StateMode(self.state).needs_checkpoint and not self.predictor_checkpoint:
            raise ValueError("EvalConfig.predictor_checkpoint: state 'predicted' needs the TTLC predictor's "
                             "checkpoint (--predictor-checkpoint PATH)")
        if self.predictor_checkpoint is not None and self.state == StateMode.BASE:
            raise ValueError(f"EvalConfig.predictor_checkpoint = {self.predictor_checkpoint!r} is read with state "
                             f"'predicted' (or 'ground_truth' in reactive traffic) only, and state is 'base'")


# --- the episode list -------------------------------------------------------------------------


def episode_list(slots: pd.DataFrame, episodes: int | None, seed: int) -> list[EpisodeSpec]:
    """The deterministic list of test episodes from the split's ego slots (columns scenario,
    recording, ego_id, as :func:`ego_slots` gives them).

    Each scenario's slots are shuffled with ``seed``; the list then takes one slot from each
    scenario in turn (sorted by name), so every recording is represented and the list for N
    episodes is a prefix of the list for more. Reset seeds come from the same seed."""
    if slots.empty:
        raise ValueError("no ego slot (a car crossing the whole observed stretch) in the split's scenarios")
    slots = slots.sort_values(["scenario", "ego_id"], kind="stable")
    rng = np.random.default_rng(seed)
    queues = []
    for _, grp in slots.groupby("scenario", sort=True):
        order = rng.permutation(len(grp))
        queues.append(grp.iloc[order].itertuples(index=False))
    total = len(slots)
    n = total if episodes is None else episodes
    if n > total:
        recs = sorted(set(slots["recording"]))
        raise ValueError(f"asked for {n} episodes but recordings {recs} have only {total} ego slots")
    picked: list[Any] = []  # itertuples rows (fields named after the columns)
    while len(picked) < n:
        for q in queues:
            row = next(q, None)
            if row is not None and len(picked) < n:
                picked.append(row)
    reset_seeds = np.random.default_rng([seed, 1]).integers(0, 2**31 - 1, size=n)
    return [EpisodeSpec(i, str(r.scenario), int(r.recording), int(r.ego_id), int(s))
            for i, (r, s) in enumerate(zip(picked, reset_seeds, strict=True))]


SPLIT_KEYS = ("scenario", "scenario_dir", "recordings", "split", "track_margin", "ego_placement")
"""Env options that decide which ego slots exist: equal for every method evaluated together."""


def episodes_for(methods: Sequence[Method], cfg: EvalConfig) -> list[EpisodeSpec]:
    """The episode list of the methods' common test split (an error when they differ)."""
    if not methods:
        raise ValueError("nothing to evaluate: no run and no rule-based policy")
    splits = {tuple((k, v) for k, v in m.env_kwargs if k in SPLIT_KEYS) for m in methods}
    if len(splits) > 1:
        raise ValueError(f"the methods do not share one test split ({sorted(map(dict, splits), key=str)}); "
                         "pass --scenario (and --scenario-dir / --recordings) to evaluate them on the same one")
    m = next((m for m in methods if m.kind == "rule"), methods[0])
    kwargs = dict(m.env_kwargs)
    kwargs["state"] = StateMode.BASE.value  # the slots do not depend on the state; base needs no predictor
    return episode_list(ego_slots(m.env_id, kwargs), cfg.episodes, cfg.seed)


# --- the methods ------------------------------------------------------------------------------


def methods_for(run_dirs: Sequence[str | Path], cfg: EvalConfig) -> list[Method]:
    """One Method per run, then the rule-based policies once per traffic mode of the runs."""
    methods = []
    split_kwargs: dict[str, Any] = {"split": cfg.split}
    for key in ("scenario", "scenario_dir", "recordings"):
        if getattr(cfg, key) is not None:
            split_kwargs[key] = getattr(cfg, key)
    for d in run_dirs:
        run = read_run(d, model=cfg.model)
        load_policy(run)  # a model file that is malformed or does not fit its config stops everything here
        for traffic in cfg.traffics or (run.traffic,):
            if not StateMode(run.state).works_with(traffic):
                continue  # ground-truth labels exist in replay only
            kwargs = dict(run.env_kwargs)
            kwargs.update(split_kwargs)
            kwargs["traffic"] = traffic
            methods.append(Method(
                method=f"{run.variant}/{run.state}", kind="agent", variant=run.variant, state=run.state,
                traffic=traffic, seed=run.seed, run=run.name, env_id=run.env_id,
                env_kwargs=tuple(sorted(kwargs.items())), model_path=str(run.model_path),
            ))
    traffics: dict[str, Method | None] = {}
    for m in methods:
        traffics.setdefault(m.traffic, m)
    for traffic in cfg.traffics or ():
        traffics.setdefault(traffic, None)
    if not traffics:
        traffics = {str(dict(cfg.rule_env_kwargs).get("traffic", "replay")): None}
    for traffic, template in traffics.items():
        if template is not None:
            env_id = template.env_id
            kwargs = dict(template.env_kwargs)
        else:
            env_id, kwargs = cfg.rule_env_id, dict(cfg.rule_env_kwargs)
            kwargs.update(split_kwargs)
        kwargs.update(state=StateMode.BASE.value, traffic=traffic)
        for name in cfg.rule_based:
            if RULES[name].reads_intentions:
                state = _rule_state(cfg, traffic)
                if state is not None:
                    methods.append(_intention_rule(name, traffic, env_id, kwargs, replace(cfg, state=state)))
                continue
            methods.append(Method(
                method=name, kind="rule", variant=name, state="base", traffic=traffic, seed=0, run="",
                env_id=env_id, env_kwargs=tuple(sorted(kwargs.items())),
            ))
    return methods


def _rule_state(cfg: EvalConfig, traffic: str) -> str | None:
    """The intentions the intention-reading rules get in ``traffic``: ``cfg.state``, or the
    predicted ones where it does not exist (None: not run there). A single traffic mode keeps
    check_modes' error."""
    if StateMode(cfg.state).works_with(traffic) or cfg.traffics is None:
        return cfg.state
    return StateMode.PREDICTED.value if cfg.predictor_checkpoint else None


def _intention_rule(name: str, traffic: str, env_id: str, kwargs: Mapping[str, Any], cfg: EvalConfig) -> Method:
    """A rule-based policy that reads intentions, in the env of the other rules with ``cfg.state``;
    labelled ``name/state``."""
    check_modes(cfg.state, traffic, owner=f"pdrl evaluate --state for {name} ({traffic} traffic)")
    kw = dict(kwargs, state=cfg.state)
    kw.pop("predictor_checkpoint", None)  # a predicted run's, when the env is taken from one
    if cfg.predictor_checkpoint is not None:
        if not Path(cfg.predictor_checkpoint).exists():
            raise FileNotFoundError(f"predictor checkpoint {cfg.predictor_checkpoint} not found "
                                    "(--predictor-checkpoint): train one with `pdrl predictor train`")
        kw["predictor_checkpoint"] = str(cfg.predictor_checkpoint)
    return Method(method=f"{name}/{cfg.state}", kind="rule", variant=name, state=cfg.state, traffic=traffic,
                  seed=0, run="", env_id=env_id, env_kwargs=tuple(sorted(kw.items())))


# --- the worker -------------------------------------------------------------------------------


def make_env(env_id: str, kwargs: Mapping[str, Any]) -> Any:
    """Create the env inside the calling (worker) process; libsumo starts lazily in it."""
    import gymnasium

    import pdrl  # noqa: F401  (registers pdrl/Highway-v0)

    try:
        return gymnasium.make(env_id, **dict(kwargs))
    except gymnasium.error.Error as exc:  # unregistered id, missing module: say which env
        raise RuntimeError(f"cannot make env {env_id!r}: {exc}") from None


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


def make_rule_policy(name: str, env: Any) -> Policy:
    """Rule-based policy ``name`` of ``pdrl.envs.rules.RULES`` acting in ``env``. The returned
    policy has ``reseed(seed)``, called at every episode start (only ``random`` draws)."""
    holder = [make_policy(name, 0)]

    def act(obs: np.ndarray) -> int:
        return int(holder[0].act(env))

    def reseed(seed: int) -> None:
        holder[0] = make_policy(name, seed)

    act.reseed = reseed  # type: ignore[attr-defined]
    return act


_ENV: tuple[Any, Any] | None = None
_POLICY: tuple[Any, Any] | None = None


def _env_for(m: Method):
    """This process's env for ``m``; one at a time (libsumo: one simulation per process)."""
    global _ENV, _POLICY
    key = (m.env_id, m.env_kwargs)
    if _ENV is None or _ENV[0] != key:
        if _ENV is not None:
            _ENV[1].close()
            _POLICY = None
        _ENV = (key, make_env(m.env_id, dict(m.env_kwargs)))
    return _ENV[1]


def release_env() -> None:
    """Close this process's cached evaluation env (before something else starts libsumo here)."""
    global _ENV, _POLICY
    if _ENV is not None:
        _ENV[1].close()
    _ENV = _POLICY = None


def _policy_for(m: Method, env):
    global _POLICY
    key = (m.kind, m.method, m.model_path, id(env))
    if _POLICY is None or _POLICY[0] != key:
        if m.kind == "rule":
            pol = make_rule_policy(m.variant, env)
        else:
            pol = load_agent(RunInfo(
                run_dir=Path(m.model_path).parent, name=m.run, variant=m.variant, state=m.state,
                traffic=m.traffic, seed=m.seed, model_path=Path(m.model_path), env_id=m.env_id,
                env_kwargs=m.env_kwargs), env.observation_space, env.action_space)
        _POLICY = (key, pol)
    return _POLICY[1]


def run_episode(env, policy, spec: EpisodeSpec) -> dict[str, Any]:
    """Play one episode to its end; returns its outcome (without the method columns)."""
    obs, _ = env.reset(seed=spec.seed, options={"scenario": spec.scenario, "ego_id": spec.ego_id})
    if hasattr(policy, "reseed"):
        policy.reseed(spec.seed)
    total, decisions = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        decisions += 1
        if terminated or truncated:
            break
        if decisions >= MAX_DECISIONS:
            raise RuntimeError(f"episode {spec} did not end after {MAX_DECISIONS} decisions")
    row = outcome(info, bool(terminated), bool(truncated))
    row.update({"return": total, "decisions": decisions, "cpu_capability": _cpu_capability()})
    return row


@functools.cache
def _cpu_capability() -> str:
    from pdrl.experiments.train import cpu_capability

    return cpu_capability() or ""


def evaluate_chunk(task: tuple[Method, tuple[EpisodeSpec, ...]] | tuple[Method, tuple[EpisodeSpec, ...], str]
                   ) -> list[dict[str, Any]]:
    """Worker entry point: one method on a chunk of episodes. With a third item (a folder of
    ``pdrl.experiments.partial``) every finished episode is kept there as soon as it ends."""
    m, specs = task[0], task[1]
    keep = Path(task[2]) if len(task) > 2 else None
    env = _env_for(m)
    policy = _policy_for(m, env)
    rows = []
    for spec in specs:
        row = {"method": m.method, "kind": m.kind, "variant": m.variant, "state": m.state,
               "traffic": m.traffic, "seed": m.seed, "run": m.run, "episode": spec.episode,
               "scenario": spec.scenario, "recording": spec.recording, "ego_id": spec.ego_id,
               "episode_seed": spec.seed}
        row.update(run_episode(env, policy, spec))
        row = partial.normalise(row)
        if keep is not None:
            partial.save(keep, row)
        rows.append(row)
    return rows


# --- the driver -------------------------------------------------------------------------------


def _chunks(specs: list[EpisodeSpec], total: int, workers: int) -> list[tuple[EpisodeSpec, ...]]:
    """Episode chunks small enough to balance the workers and move the progress bar (``total``:
    episodes to play over all methods)."""
    target_tasks = 4 * workers
    per = max(1, min(25, math.ceil(total / target_tasks)))
    return [tuple(specs[i:i + per]) for i in range(0, len(specs), per)]


def run_evaluation(methods: Sequence[Method], specs: Sequence[EpisodeSpec], cfg: EvalConfig,
                   pool: WorkerPool | None = None, keep_dir: str | Path | None = None) -> pd.DataFrame:
    """Every method on every episode, on ``pool`` (or a pool made from ``cfg``); the
    per-episode table in canonical order.

    ``keep_dir`` (a ``pdrl.experiments.partial`` folder): every finished episode is kept there,
    and episodes already kept there are not played again. A chunk whose worker dies runs again
    on a new worker (``cfg.retries`` times); then a RuntimeError names the method, its run and
    the episode being played, and the finished episodes stay in ``keep_dir``."""
    caps = dict(cfg.traffic_episodes)
    own = [list(specs)[: caps.get(m.traffic, len(specs))] for m in methods]  # each method's episodes
    folders = {i: partial.method_dir(keep_dir, m) for i, m in enumerate(methods)} if keep_dir else {}
    kept = {i: partial.load(f, own[i]) for i, f in folders.items()}
    missing = [[s for s in own[i] if s.episode not in kept.get(i, {})] for i in range(len(methods))]
    n_kept = sum(map(len, kept.values()))
    if n_kept:
        log.warning("kept %d finished episodes from %s; playing the %d missing", n_kept, keep_dir,
                    sum(map(len, missing)))
    own_pool = pool is None
    pool = pool or WorkerPool(cfg.backend, cfg.workers, cfg.address, cfg.progress, max_retries=cfg.retries)
    try:
        tasks: list[Any] = []
        owner: list[int] = []  # the method index of each task
        for i, m in enumerate(methods):
            for c in _chunks(missing[i], sum(map(len, missing)), pool.workers):
                tasks.append((m, c, str(folders[i])) if folders else (m, c))
                owner.append(i)
        try:
            parts = pool.map(evaluate_chunk, tasks, desc="evaluate", weights=[len(t[1]) for t in tasks])
        except WorkerLost as exc:
            raise RuntimeError(_lost_message(tasks[exc.index], exc, keep_dir)) from exc
    finally:
        if own_pool:
            pool.close()
    fresh = {(i, r["episode"]): r for i, part in zip(owner, parts, strict=True) for r in part}
    rows = [kept[i][s.episode] if s.episode in kept.get(i, {}) else fresh[(i, s.episode)]
            for i in range(len(methods)) for s in own[i]]
    return episodes_frame(rows)


def _lost_message(task: tuple, exc: WorkerLost, keep_dir: str | Path | None) -> str:
    m, chunk = task[0], task[1]
    done = partial.load(Path(task[2]), chunk) if len(task) > 2 else {}
    spec = next((s for s in chunk if s.episode not in done), chunk[0])
    who = f"{m.method} seed {m.seed} (run {m.run})" if m.kind == "agent" else f"{m.method} ({m.traffic} traffic)"
    where = (f"; the finished episodes are kept in {keep_dir}: run the same evaluation again to play only "
             "the missing ones" if keep_dir else "")
    return (f"a worker died {exc.deaths} times while playing {who}, episode {spec.episode} (scenario "
            f"{spec.scenario}, ego {spec.ego_id}, reset seed {spec.seed}) [{exc}]; gave up{where}")


def evaluate_runs(run_dirs: Sequence[str | Path], out_dir: str | Path, cfg: EvalConfig | None = None,
                  *, pool: WorkerPool | None = None, **overrides: Any) -> pd.DataFrame:
    """Evaluate ``run_dirs`` and the rule-based policies on the same test episodes.

    Writes ``episodes.csv``, ``episodes.parquet``, ``episode_list.csv`` and
    ``evaluation.json`` (the config) to ``out_dir`` and returns the per-episode table.
    ``overrides`` set EvalConfig fields (``episodes=20, workers=2, ...``); ``pool``: reuse these
    workers (its backend then wins over ``cfg.backend``)."""
    cfg = EvalConfig(**{**(asdict(cfg) if cfg else {}), **overrides})
    methods = methods_for(run_dirs, cfg)
    specs = episodes_for(methods, cfg)
    out = Path(out_dir)
    keep = Path(cfg.keep) if cfg.keep else partial.partial_dir(out)
    df = run_evaluation(methods, specs, cfg, pool, keep_dir=keep)
    write_episodes(df, out)
    with atomic_file(out / "episode_list.csv") as fh:
        pd.DataFrame([asdict(s) for s in specs]).to_csv(fh, index=False, lineterminator="\n")
    skip = {"progress", "workers", "backend", "address", "retries", "keep"}
    if not any(RULES[r].reads_intentions for r in cfg.rule_based):
        skip |= {"state", "predictor_checkpoint"}  # they change nothing (and the file stays as it was)
    meta = {k: v for k, v in asdict(cfg).items() if k not in skip}
    meta.update(runs=[str(d) for d in run_dirs], scenarios=sorted({s.scenario for s in specs}),
                methods=[m.method + (f" seed {m.seed}" if m.kind == "agent" else "") for m in methods])
    with atomic_file(out / "evaluation.json") as fh:
        json.dump(meta, fh, indent=2, sort_keys=True, default=str)
        fh.write("\n")
    if not cfg.keep:
        partial.remove(keep)  # everything is in episodes.csv now
    return df


# --- CLI --------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdrl evaluate",
        description="Evaluate trained runs and the rule-based policies (keep-lane IDM, MOBIL) on the "
                    "same test episodes, in parallel processes; write the per-episode file, the "
                    "paper's Table II, the summary tables and the figures.",
    )
    p.add_argument("run_dirs", nargs="*", metavar="RUN_DIR", help="run directories written by `pdrl train`")
    p.add_argument("--episodes", type=int, default=100,
                   help="test episodes (ego slots) per method, the same for every method (default 100; "
                        "0 = every slot of the split)")
    p.add_argument("--traffic-episodes", default=None, metavar="MODE=N,...",
                   help="fewer episodes in some traffic modes: the first N of the list, e.g. reactive=1000 "
                        "with --episodes 0 (every slot in replay, 1,000 of them in reactive)")
    p.add_argument("--seed", type=int, default=0, help="seed of the episode list and resets (default 0)")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--scenario", default=None,
                   help="scenario config name or TOML path (default: the runs' own, else synthetic)")
    p.add_argument("--scenario-dir", default=None, help="converted scenarios folder (default: the config's)")
    p.add_argument("--split", default="test", help="split of [splits.drl] to draw episodes from (default test)")
    p.add_argument("--recordings", default=None, help="comma-separated recordings to restrict to")
    p.add_argument("--rule-based", default=",".join(RULE_POLICIES),
                   help="rule-based policies to add, comma-separated, '' for none: idm (keep lane), mobil, "
                        "random, intention-mobil (MOBIL reading the neighbours' intentions: needs --state) "
                        "(default idm,mobil)")
    p.add_argument("--state", choices=STATE_MODES, default=StateMode.BASE.value,
                   help="the intentions intention-mobil reads: ground_truth (replay traffic) or predicted "
                        "(with --predictor-checkpoint); the other rules always run with state base (default base)")
    p.add_argument("--predictor-checkpoint", default=None, help="TTLC predictor checkpoint of --state predicted")
    p.add_argument("--model", choices=("best", "final"), default="best", help="which saved model of each run")
    p.add_argument("--traffic", choices=TRAFFIC_MODES, default="replay",
                   help="traffic for the rule-based policies when no run is given (default replay)")
    p.add_argument("--traffics", default=None, metavar="LIST",
                   help="test every run in each of these traffic modes, comma-separated, e.g. replay,reactive "
                        "(default: each run's own); ground-truth runs are tested in replay only")
    p.add_argument("--ego-placement", choices=EGO_PLACEMENTS, default=None,
                   help="where the ego of the rule-based policies starts when no run is given: replace (a recorded "
                        "car) or insert (an extra vehicle in a free gap) (default: the env's)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per CPU)")
    p.add_argument("--backend", choices=BACKENDS, default="process", help="process pool or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--keep", default=None, metavar="DIR",
                   help="keep every finished test episode in DIR and leave it there, so that a later "
                        "evaluation with the same DIR plays only the episodes not in it (default: "
                        "OUT/episodes.partial, removed when the evaluation is written)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="write the tables only")
    return p


def parse_traffic_episodes(text: str | None, prog: str = "pdrl evaluate") -> tuple[tuple[str, int], ...]:
    """``"reactive=1000,replay=500"`` -> (("reactive", 1000), ("replay", 500)); "" or None -> ()."""
    out = []
    for item in (text or "").split(","):
        if not item.strip():
            continue
        mode, sep, n = item.partition("=")
        try:
            out.append((mode.strip(), int(n)))
        except ValueError:
            raise SystemExit(f"{prog}: --traffic-episodes expects MODE=N pairs, got {item!r}") from None
        if not sep:
            raise SystemExit(f"{prog}: --traffic-episodes expects MODE=N pairs, got {item!r}")
    return tuple(out)


def _parse_ints(text: str | None) -> tuple[int, ...] | None:
    if text is None or text == "":
        return None
    try:
        return tuple(int(t) for t in text.split(","))
    except ValueError:
        raise SystemExit(f"pdrl evaluate: --recordings expects comma-separated integers, got {text!r}") from None


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    rules = tuple(r for r in args.rule_based.split(",") if r)
    try:
        cfg = EvalConfig(
            episodes=None if args.episodes == 0 else args.episodes, seed=args.seed, scenario=args.scenario,
            scenario_dir=args.scenario_dir, split=args.split, recordings=_parse_ints(args.recordings),
            rule_based=rules, model=args.model, backend=args.backend, workers=args.workers,
            address=args.address, rule_env_kwargs=tuple(sorted(
                [("scenario", args.scenario or "synthetic"), ("traffic", args.traffic)]
                + ([("ego_placement", args.ego_placement)] if args.ego_placement else []))),
            state=args.state, predictor_checkpoint=args.predictor_checkpoint, progress=not args.no_progress,
            traffics=tuple(t for t in args.traffics.split(",") if t) if args.traffics is not None else None,
            traffic_episodes=parse_traffic_episodes(args.traffic_episodes), keep=args.keep,
        )
        if not args.run_dirs and not rules:
            raise ValueError("nothing to evaluate: give RUN_DIRs or rule-based policies")
        df = evaluate_runs(args.run_dirs, args.out, cfg)
        from pdrl.experiments.results import write_results

        paths = write_results(df, args.out, run_dirs=args.run_dirs if not args.no_figures else None,
                              figures=not args.no_figures)
    except ModelFileError as exc:  # a refused model or published-agent file: nothing was evaluated
        print(f"pdrl evaluate: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError, RuntimeError, KeyError) as exc:
        print(f"pdrl evaluate: {exc}", file=sys.stderr)
        return 2
    print(f"evaluated {df['method'].nunique()} methods x {df['episode'].nunique()} episodes "
          f"({len(df)} episodes in all) -> {args.out}/")
    for name, path in paths.items():
        print(f"  {name:<18} {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
