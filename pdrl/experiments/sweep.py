"""``pdrl sweep``: train and evaluate the grid variants x state modes x seeds.

Every cell is trained by ``pdrl.experiments.train`` in a worker process of its own (a local
spawn pool by default, or one Ray task per cell with ``--backend ray``), then all
runs and the rule-based policies are evaluated on the same test episodes
(``pdrl.experiments.evaluate``, same backend) and the tables and figures are written
(``pdrl.experiments.results``). A cell's result depends only on its seed and config, never on
the backend or on which worker ran it.

With a Ray cluster (``--address``) the run directories and the scenarios must be
on a filesystem every node sees, and the project importable on every node.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.agents import AgentConfig, canonical_variant, variant_names
from pdrl.agents.callbacks import find_checkpoint
from pdrl.agents.weights import MANIFEST
from pdrl.envs.config import STATE_MODES, TRAFFIC_MODES, StateMode, TrafficMode, check_modes
from pdrl.envs.rules import RULES, rule_name
from pdrl.experiments.evaluate import (
    RULE_POLICIES,
    EvalConfig,
    evaluate_runs,
    parse_traffic_episodes,
    release_env,
)
from pdrl.experiments.executors import BACKENDS, WorkerLost, WorkerPool
from pdrl.experiments.grid_progress import GridProgress, run_progress
from pdrl.experiments.results import write_results
from pdrl.experiments.runs import flatten_config
from pdrl.experiments.train import TrainConfig, TrainError, config_from_json, train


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
    published: str | None = None
    """Folder of published agents: one of this cell counts as trained, and the cell is published
    there once trained (``pdrl publish``); None: run folders only."""

    @property
    def budget(self) -> int | None:
        """The training budget: episodes if given, else decisions (timesteps); None: the trainer's default."""
        return self.episodes if self.episodes is not None else self.timesteps


def train_spec(spec: TrainSpec, reuse: bool = True) -> str:
    """Train one cell in this process and return its run directory.

    ``reuse``: a finished run of the same cell in ``spec.runs_dir`` is returned as it is, and an
    unfinished one with a checkpoint is resumed, so a killed sweep continues where it stopped."""
    import torch

    torch.set_num_threads(1)
    run_dir: Path | None = None
    if reuse:
        done, unfinished = existing_runs(spec)
        if done:
            run_dir = done[-1]
        elif unfinished:
            run_dir = _resume(unfinished[-1])
    if run_dir is None:
        run_dir = train_new(spec)
    return str(publish_cell(run_dir, spec))


def publish_cell(run_dir: Path, spec: TrainSpec) -> Path:
    """The cell's published folder (written now if it is not there yet), or ``run_dir`` without
    ``spec.published``."""
    if spec.published is None or is_published(run_dir):
        return run_dir
    from pdrl.experiments.publish import publish

    target = Path(spec.published) / run_dir.name
    if target.exists():  # published by an earlier sweep of another config: not this cell's
        raise RuntimeError(f"sweep: {target} exists but is not the published agent of {run_dir}; move it away")
    return publish([run_dir], spec.published)[0]


def is_published(run_dir: Path) -> bool:
    return (run_dir / MANIFEST).exists()


def train_new(spec: TrainSpec) -> Path:
    """``pdrl.experiments.train.train`` on the TrainConfig of ``spec``; ``spec.extra`` sets TrainConfig
    fields, or AgentConfig fields (by name, or as ``agent.NAME``)."""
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
    cfg = TrainConfig(state=StateMode(spec.state), traffic=TrafficMode(spec.traffic), seed=spec.seed, episodes=spec.episodes,
                      timesteps=spec.timesteps, runs_dir=spec.runs_dir, progress=False,
                      agent=AgentConfig(**agent), **top)
    if spec.scenario is not None:
        cfg = dataclasses.replace(cfg, scenario=spec.scenario)
    cfg = cfg.with_budget()
    try:
        return train(cfg)
    except TrainError as exc:
        raise RuntimeError(f"pdrl train ({spec.variant}, {spec.state}, seed {spec.seed}): {exc}") from None


def existing_runs(spec: TrainSpec) -> tuple[list[Path], list[Path]]:
    """(finished, unfinished) run directories of ``spec``'s cell under ``spec.runs_dir``, oldest
    first: same variant, state, seed, traffic, budget and extra fields in config.json. Finished
    means ``final_model.zip`` exists. Published agents of the cell in ``spec.published`` are
    finished and come last (the one a sweep uses)."""
    done: list[Path] = []
    unfinished: list[Path] = []
    pattern = f"*__*__{spec.state}__s{spec.seed}__*"
    root = Path(spec.runs_dir)
    for d in sorted(root.glob(pattern)) if root.is_dir() else []:
        if d.is_dir() and (d / "config.json").exists() and _same_cell(d, spec):
            (done if (d / "final_model.zip").exists() else unfinished).append(d)
    shelf = Path(spec.published) if spec.published is not None else None
    if shelf is not None and shelf.is_dir():
        done += [d for d in sorted(shelf.glob(pattern))
                 if d.is_dir() and is_published(d) and (d / "config.json").exists() and _same_cell(d, spec)]
    return done, unfinished


def _same_cell(run_dir: Path, spec: TrainSpec) -> bool:
    try:
        cfg = json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    flat = flatten_config(cfg)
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


def _resume(run_dir: Path) -> Path | None:
    """``pdrl train --resume run_dir`` when the run has a complete checkpoint; None otherwise."""
    if find_checkpoint(run_dir) is None:
        return None
    cfg = config_from_json(run_dir / "config.json")
    return train(cfg, resume_dir=run_dir)






@dataclass(frozen=True)
class SweepConfig:
    """The grid and its budget."""

    variants: tuple[str, ...] = tuple(variant_names())
    """DQN variants (``pdrl train --variant``)."""
    states: tuple[str, ...] = STATE_MODES
    """State modes: base, ground_truth, predicted."""
    seeds: tuple[int, ...] = (1, 2, 3)
    """Training seeds per (variant, state)."""
    traffic: str = "replay"
    """Traffic mode for training and evaluation."""
    timesteps: int | None = None
    """Training budget per run in env steps (or set ``episodes``)."""
    episodes: int | None = None
    """Training budget per run in episodes."""
    runs_dir: str = "runs/sweep"
    """Where the run directories go."""
    scenario: str | None = None
    """Scenario config (name or TOML path) to train on; None: the trainer's default (synthetic)."""
    train_extra: tuple[tuple[str, Any], ...] = field(default=())
    """Further trainer config fields, (name, value) pairs."""
    predictor_checkpoint: str | None = None
    """Trained TTLC predictor for the ``predicted`` cells (given to those cells only)."""
    reuse: bool = True
    """Keep finished runs of a cell found in ``runs_dir`` (same config) and resume unfinished
    ones from their checkpoint; False trains every cell anew."""
    published: str | None = None
    """Folder of published agents (``pdrl publish``): a cell published there is not trained again, and
    each cell is published there once trained, so the grid can grow across machines or sessions by
    keeping (committing) that folder; the evaluation plays the published agents."""

    def __post_init__(self) -> None:
        for name in ("variants", "states", "seeds"):
            if not getattr(self, name):
                raise ValueError(f"sweep: {name} must not be empty")
        for state in self.states:
            check_modes(state, self.traffic, owner="sweep")
        if self.timesteps is not None and self.episodes is not None:
            raise ValueError("sweep: give timesteps or episodes, not both")
        for name in ("timesteps", "episodes"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise ValueError(f"sweep: {name} must be >= 1, got {v}")

    def cells(self) -> list[TrainSpec]:
        """The grid, in a fixed order (variant, state, seed)."""
        return [TrainSpec(variant=v, state=s, seed=k, traffic=self.traffic, timesteps=self.timesteps,
                             episodes=self.episodes, runs_dir=self.runs_dir, scenario=self.scenario,
                             extra=self._extra(s), published=self.published)
                for v, s, k in itertools.product(self.variants, self.states, self.seeds)]

    def check_runnable(self) -> None:
        """Raise a clear ValueError for a grid that cannot train (checked before any work starts)."""
        if "predicted" in self.states and self.predictor_checkpoint is None and not any(
            k == "predictor_checkpoint" for k, _ in self.train_extra
        ):
            raise ValueError("sweep: the predicted state needs --predictor-checkpoint PATH (pdrl predictor train)")

    def _extra(self, state: str) -> tuple[tuple[str, Any], ...]:
        extra = dict(self.train_extra)
        if state == "predicted" and self.predictor_checkpoint is not None:
            extra["predictor_checkpoint"] = self.predictor_checkpoint
        return tuple(sorted(extra.items()))


def training_order(cells: Sequence[TrainSpec]) -> list[int]:
    """The order cells are trained in: seed by seed (grid order within a seed), so a sweep stopped
    part-way has whole seeds of the grid, each a complete table, rather than some variants with
    every seed and others with none."""
    return sorted(range(len(cells)), key=lambda i: (cells[i].seed, i))


def cell_progress(spec: TrainSpec) -> int:
    """Units of ``spec``'s budget (episodes, or decisions with a timesteps budget) trained so far
    in ``spec.runs_dir``: the whole budget for a finished run, what the newest unfinished run has
    logged otherwise."""
    budget = spec.budget
    if budget is None:
        return 0
    done, unfinished = existing_runs(spec)
    if done:
        return budget
    if unfinished:
        return min(budget, run_progress(unfinished[-1], "episodes" if spec.episodes is not None else "timesteps"))
    return 0


def train_grid(cells: Sequence[TrainSpec], pool: WorkerPool, *, reuse: bool = True, progress: bool = True) -> list[str]:
    """Train ``cells`` (seed by seed, :func:`training_order`) on ``pool``; their run directories
    in grid order. The bar counts episodes (or decisions) across the grid, what an earlier sweep
    trained included, and says the time left."""
    order = training_order(cells)
    budgets = [c.budget for c in cells]
    known = reuse and all(b is not None for b in budgets)
    total = sum(b for b in budgets if b is not None)
    unit = "ep" if cells and cells[0].episodes is not None else "step"
    monitor = GridProgress(lambda: sum(cell_progress(c) for c in cells), total, unit=unit,
                           desc=f"train {len(cells)} runs", enabled=progress and known)
    try:
        with monitor:
            done = pool.map(train_cell, [(cells[i], reuse) for i in order], desc="train", bar=not known)
    except WorkerLost as exc:
        c = cells[order[exc.index]]
        raise RuntimeError(f"a worker died {exc.deaths} times while training {c.variant}/{c.state} seed "
                           f"{c.seed} [{exc}]; gave up. The finished cells are kept in {c.runs_dir}: "
                           "run the same sweep again to train only the others") from exc
    run_dirs = [""] * len(cells)
    for i, d in zip(order, done, strict=True):
        run_dirs[i] = d
    return run_dirs


def train_cell(task: tuple[TrainSpec, bool]) -> str:
    """Worker entry point: train one cell (or reuse / resume its run), return its run directory."""
    spec, reuse = task
    release_env()  # libsumo: one simulation per process
    return train_spec(spec, reuse=reuse)


def run_sweep(cfg: SweepConfig, out_dir: str | Path, eval_cfg: EvalConfig | None = None, *,
              backend: str = "process", workers: int | None = None, address: str | None = None,
              progress: bool = True, pool: WorkerPool | None = None,
              ) -> tuple[list[str], pd.DataFrame, dict[str, Path]]:
    """Train the grid, evaluate every run and the rule-based policies, write the results.

    ``pool``: run on these workers (they stay open) instead of a pool made from backend,
    workers and address. Returns (run directories in grid order, the per-episode table,
    name -> written file)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    cfg.check_runnable()
    cells = cfg.cells()
    eval_cfg = replace(eval_cfg or EvalConfig(), backend=backend, workers=workers, address=address,
                       progress=progress)
    own = pool is None
    pool = pool or WorkerPool(backend, workers, address, progress)
    try:
        run_dirs = train_grid(cells, pool, reuse=cfg.reuse, progress=progress)
        df = evaluate_runs(run_dirs, out_dir, eval_cfg, pool=pool)
    finally:
        if own:
            pool.close()
    paths = write_results(df, out_dir, run_dirs=run_dirs)
    sweep_meta = {"sweep": asdict(cfg), "runs": run_dirs}
    with atomic_file(Path(out_dir) / "sweep.json") as fh:
        json.dump(sweep_meta, fh, indent=2, sort_keys=True, default=str)
        fh.write("\n")
    paths["sweep_json"] = Path(out_dir) / "sweep.json"
    return run_dirs, df, paths


# --- CLI --------------------------------------------------------------------------------------


def _train_only(cfg: SweepConfig, args: argparse.Namespace) -> int:
    cfg.check_runnable()
    with WorkerPool(args.backend, args.workers, args.address, not args.no_progress) as pool:
        run_dirs = train_grid(cfg.cells(), pool, reuse=cfg.reuse, progress=not args.no_progress)
    where = args.published or args.runs_dir
    print(f"trained {len(run_dirs)} runs (not evaluated: --train-only) -> {where}/")
    for d in run_dirs:
        print(f"  {d}")
    return 0


def _csv(text: str, cast=str) -> tuple:
    try:
        return tuple(cast(t.strip()) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}") from None


def _set(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set expects NAME=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdrl sweep",
        description="Train every (variant, state mode, seed) of a grid with `pdrl train`, evaluate all runs "
                    "and the rule-based policies on the same test episodes, and write Table II, the "
                    "summary tables and the figures. Runs on a local process pool, or on Ray.",
    )
    p.add_argument("--variants", type=_csv, default=tuple(variant_names()),
                   help=f"comma-separated DQN variants (default {','.join(variant_names())})")
    p.add_argument("--states", type=_csv, default=STATE_MODES,
                   help=f"comma-separated state modes (default {','.join(STATE_MODES)})")
    p.add_argument("--seeds", type=lambda t: _csv(t, int), default=(1, 2, 3),
                   help="comma-separated training seeds (default 1,2,3)")
    p.add_argument("--traffic", choices=TRAFFIC_MODES, default="replay", help="traffic mode")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--timesteps", type=int, default=None, help="training env steps per run")
    budget.add_argument("--episodes", type=int, default=None, help="training episodes per run")
    p.add_argument("--set", type=_set, action="append", default=[], metavar="NAME=VALUE",
                   help="a further training config field (JSON value), repeatable")
    p.add_argument("--predictor-checkpoint", default=None, metavar="PATH",
                   help="trained TTLC predictor (best.pt) for the predicted cells")
    p.add_argument("--runs-dir", default="runs/sweep", help="where run directories go (default runs/sweep)")
    p.add_argument("--retrain", action="store_true",
                   help="train every cell anew (default: keep finished runs of the same config found in "
                        "--runs-dir and resume unfinished ones from their checkpoint)")
    p.add_argument("--published", default=None, metavar="DIR",
                   help="folder of published agents: a cell published there is not trained again, and each cell "
                        "is published there (pdrl publish) once trained; the evaluation plays the published agents")
    p.add_argument("--train-only", action="store_true",
                   help="train (and publish) the grid's missing cells, then stop: no evaluation, no results "
                        "(for a grid trained in parts on machines that do not keep runs/)")
    p.add_argument("--out", default="results", help="results folder (default results/)")
    p.add_argument("--eval-episodes", type=int, default=100,
                   help="test episodes per run (default 100; 0 = every ego slot of the test split)")
    p.add_argument("--eval-traffic-episodes", default=None, metavar="MODE=N,...",
                   help="fewer test episodes in some traffic modes (the first N of the list), e.g. reactive=1000")
    p.add_argument("--eval-seed", type=int, default=0, help="seed of the test episode list (default 0)")
    p.add_argument("--rule-based", default=",".join(RULE_POLICIES),
                   help="rule-based policies evaluated beside the runs, comma-separated, '' for none "
                        "(intention-mobil reads the intentions of --rule-state)")
    p.add_argument("--rule-state", choices=STATE_MODES, default=None,
                   help="the intentions intention-mobil reads (default: ground_truth with replay traffic, "
                        "predicted with reactive traffic and --predictor-checkpoint)")
    p.add_argument("--scenario", default=None,
                   help="scenario config name or TOML path, for training and evaluation (default synthetic)")
    p.add_argument("--eval-keep", default=None, metavar="DIR",
                   help="keep every finished test episode in DIR, shared with later evaluations, and leave it "
                        "there (default: OUT/episodes.partial, removed when the evaluation is written)")
    p.add_argument("--eval-traffics", type=_csv, default=None, metavar="LIST",
                   help="test every run in each of these traffic modes, e.g. replay,reactive (default: --traffic); "
                        "ground-truth runs are tested in replay only, intention-mobil reads predicted intentions "
                        "where recorded ones do not exist (with --predictor-checkpoint)")
    p.add_argument("--backend", choices=BACKENDS, default="process", help="process pool (default) or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (default: a local Ray)")
    p.add_argument("--workers", type=int, default=None, help="parallel workers (default: one per CPU)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        cfg = SweepConfig(variants=args.variants, states=args.states, seeds=args.seeds, traffic=args.traffic,
                          timesteps=args.timesteps, episodes=args.episodes, runs_dir=args.runs_dir,
                          scenario=args.scenario, train_extra=tuple(sorted(args.set)), reuse=not args.retrain,
                          predictor_checkpoint=args.predictor_checkpoint, published=args.published)
        rules = tuple(r for r in args.rule_based.split(",") if r)
        state = args.rule_state
        if state is None and any(RULES[rule_name(r)].reads_intentions for r in rules):
            state = StateMode.GROUND_TRUTH if args.traffic == TrafficMode.REPLAY else StateMode.PREDICTED
        traffics = args.eval_traffics
        other_traffic = traffics is not None and any(not StateMode(state or "base").works_with(t) for t in traffics)
        reads = state == StateMode.PREDICTED or (state == StateMode.GROUND_TRUTH and other_traffic)
        eval_cfg = EvalConfig(episodes=args.eval_episodes or None, seed=args.eval_seed, scenario=args.scenario,
                              traffic_episodes=parse_traffic_episodes(args.eval_traffic_episodes, "pdrl sweep"),
                              rule_based=rules, state=state or StateMode.BASE, traffics=traffics,
                              predictor_checkpoint=args.predictor_checkpoint if reads else None,
                              keep=args.eval_keep)
        if args.address is not None and args.backend != "ray":
            raise ValueError("--address needs --backend ray")
        if args.train_only:
            return _train_only(cfg, args)
        run_dirs, df, paths = run_sweep(cfg, args.out, eval_cfg, backend=args.backend, workers=args.workers,
                                        address=args.address, progress=not args.no_progress)
    except (FileNotFoundError, ValueError, RuntimeError, KeyError) as exc:
        print(f"pdrl sweep: {exc}", file=sys.stderr)
        return 2
    print(f"trained {len(run_dirs)} runs under {args.runs_dir}/, evaluated on {df['episode'].nunique()} "
          f"test episodes -> {args.out}/")
    for name, path in paths.items():
        print(f"  {name:<18} {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
