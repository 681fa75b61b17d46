"""``pdrl sweep``: train and evaluate the grid variants x state modes x seeds.

Every cell is trained by ``pdrl.experiments.train`` in a worker process of its own (a local
spawn pool by default, or one Ray task per cell with ``--backend ray``), then all
runs and the rule-based policies are evaluated on the same test episodes
(``pdrl.experiments.evaluate``, same backend) and the tables and figures are written
(``pdrl.experiments.tables``). A cell's result depends only on its seed and config, never on
the backend or on which worker ran it.

With a Ray cluster (``--address``) the run directories and the scenarios must be
on a filesystem every node sees, and the project importable on every node.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.experiments import runs as ad
from pdrl.experiments.evaluate import EvalConfig, evaluate_runs
from pdrl.experiments.executors import BACKENDS, WorkerPool
from pdrl.experiments.tables import STATES, VARIANTS, write_results


@dataclass(frozen=True)
class SweepConfig:
    """The grid and its budget."""

    variants: tuple[str, ...] = tuple(VARIANTS)
    """DQN variants (``pdrl train --variant``)."""
    states: tuple[str, ...] = tuple(STATES)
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
    trainer: str | None = None
    """``module:function`` that trains one TrainSpec; None: ``pdrl.experiments.train.train_from_spec``."""
    train_extra: tuple[tuple[str, Any], ...] = field(default=())
    """Further trainer config fields, (name, value) pairs."""
    predictor_checkpoint: str | None = None
    """Trained TTLC predictor for the ``predicted`` cells (given to those cells only)."""
    reuse: bool = True
    """Keep finished runs of a cell found in ``runs_dir`` (same config) and resume unfinished
    ones from their checkpoint; False trains every cell anew."""

    def __post_init__(self) -> None:
        for name in ("variants", "states", "seeds"):
            if not getattr(self, name):
                raise ValueError(f"sweep: {name} must not be empty")
        bad = [s for s in self.states if s not in STATES]
        if bad:
            raise ValueError(f"sweep: unknown state mode(s) {bad}; known: {', '.join(STATES)}")
        if self.traffic not in ("replay", "reactive"):
            raise ValueError(f"sweep: traffic must be replay or reactive, got {self.traffic!r}")
        if self.traffic == "reactive" and "ground_truth" in self.states:
            raise ValueError("sweep: ground_truth state needs replay traffic (labels come from the recording)")
        if self.timesteps is not None and self.episodes is not None:
            raise ValueError("sweep: give timesteps or episodes, not both")
        for name in ("timesteps", "episodes"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise ValueError(f"sweep: {name} must be >= 1, got {v}")

    def cells(self) -> list[ad.TrainSpec]:
        """The grid, in a fixed order (variant, state, seed)."""
        return [ad.TrainSpec(variant=v, state=s, seed=k, traffic=self.traffic, timesteps=self.timesteps,
                             episodes=self.episodes, runs_dir=self.runs_dir, scenario=self.scenario,
                             extra=self._extra(s))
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


def train_cell(task: tuple[ad.TrainSpec, str | None, bool]) -> str:
    """Worker entry point: train one cell (or reuse / resume its run), return its run directory."""
    from pdrl.experiments.evaluate import release_env

    spec, trainer, reuse = task
    release_env()  # libsumo: one simulation per process
    return ad.train(spec, trainer, reuse=reuse)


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
    if cfg.trainer is None:  # pdrl train; another trainer may not need a checkpoint
        cfg.check_runnable()
    cells = cfg.cells()
    eval_cfg = replace(eval_cfg or EvalConfig(), backend=backend, workers=workers, address=address,
                       progress=progress)
    own = pool is None
    pool = pool or WorkerPool(backend, workers, address, progress)
    try:
        run_dirs = pool.map(train_cell, [(c, cfg.trainer, cfg.reuse) for c in cells], desc="train")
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
    p.add_argument("--variants", type=_csv, default=tuple(VARIANTS),
                   help=f"comma-separated DQN variants (default {','.join(VARIANTS)})")
    p.add_argument("--states", type=_csv, default=tuple(STATES),
                   help=f"comma-separated state modes (default {','.join(STATES)})")
    p.add_argument("--seeds", type=lambda t: _csv(t, int), default=(1, 2, 3),
                   help="comma-separated training seeds (default 1,2,3)")
    p.add_argument("--traffic", choices=("replay", "reactive"), default="replay", help="traffic mode")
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
    p.add_argument("--out", default="results", help="results folder (default results/)")
    p.add_argument("--eval-episodes", type=int, default=100, help="test episodes per run (default 100)")
    p.add_argument("--eval-seed", type=int, default=0, help="seed of the test episode list (default 0)")
    p.add_argument("--rule-based", default=",".join(ad.RULE_POLICIES),
                   help="rule-based policies evaluated beside the runs, comma-separated, '' for none")
    p.add_argument("--scenario", default=None,
                   help="scenario config name or TOML path, for training and evaluation (default synthetic)")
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
                          predictor_checkpoint=args.predictor_checkpoint)
        eval_cfg = EvalConfig(episodes=args.eval_episodes, seed=args.eval_seed, scenario=args.scenario,
                              rule_based=tuple(r for r in args.rule_based.split(",") if r))
        if args.address is not None and args.backend != "ray":
            raise ValueError("--address needs --backend ray")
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
