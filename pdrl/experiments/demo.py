"""The whole pipeline in one command (``make demo``, ``make reproduce``).

data -> TTLC predictor -> DQN variants x state modes x seeds -> evaluation ->
Table II, tables and figures. Each step keeps what an earlier run of the same
preset already finished (the data, the predictor, finished training runs), so a
killed demo picks up where it stopped.

    pdrl demo                  # the demo preset (about 10 min on 2 cores)
    pdrl demo --preset reproduce
    pdrl demo --preset ci      # a tiny dataset and budget, for the tests
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path


@dataclass(frozen=True)
class DemoConfig:
    """One preset of the pipeline."""

    scenario: str = "synthetic"
    """Scenario config (name in scenarios/ or a TOML path); synthetic ones are generated if missing."""
    predictor_minutes: float = 60.0
    """Wall-clock cap on the predictor's training (min), a safety net only: early stopping (or the
    trainer's 20 epochs) ends it first, about 3 min on 2 idle cores and 20 min when another job
    holds one of them, so the result does not depend on the machine's load."""
    predictor_epochs: int | None = None
    """Cap on the predictor's epochs (None: the trainer's default, early stopping decides)."""
    variants: tuple[str, ...] = ("dqn", "double", "averaged", "duelling", "noisy")
    """DQN variants to train."""
    states: tuple[str, ...] = ("base", "ground_truth", "predicted")
    """State modes to train each variant with."""
    seeds: tuple[int, ...] = (1,)
    """Training seeds."""
    episodes: int | None = 300
    """Training episodes per run (exclusive with timesteps)."""
    timesteps: int | None = None
    """Training decision steps per run (exclusive with episodes)."""
    learning_starts: int | None = None
    """Random decisions before learning starts (None: the agents' default, 1000)."""
    eval_episodes: int = 60
    """Test episodes per method, the same episodes for every method; 0: every ego slot of the split."""
    eval_traffic_episodes: tuple[tuple[str, int], ...] = ()
    """Fewer test episodes in some traffic modes, (traffic, N): the first N of the list there."""
    rule_based: tuple[str, ...] = ("idm", "mobil", "intention-mobil")
    """Rule-based drivers evaluated beside the agents: keep-lane IDM, MOBIL, and MOBIL reading the
    neighbours' ground-truth intentions (what the information buys a simple driver)."""
    eval_traffics: tuple[str, ...] = ("replay", "reactive")
    """Traffic modes every trained run is tested in: the replay it was trained on, and reactive
    traffic (does it rely on recorded vehicles that never react to it? ground-truth runs are
    tested in replay only)."""
    report: str | None = None
    """Where ``pdrl report`` writes the results page (README.md, CSVs, figures); None: OUT/report."""
    runs_dir: str = "runs/demo"
    """Where the predictor and the training runs go."""
    out: str = "results/demo"
    """Where the evaluation writes its tables and figures."""
    workers: int = 2
    """Parallel worker processes for training and evaluation."""
    published: str | None = None
    """Folder of published agents (``pdrl publish``): a cell published there counts as trained, and
    every cell trained is published there as soon as it finishes, so a grid too long for one machine
    session grows across sessions by committing the folder. None: run folders only."""
    predictor_published: str | None = None
    """Folder the preset's predictor is published to (its best.pt, test report and a manifest with the
    sha256) and reused from; the cells read it by this relative path, so published agents of the
    ``predicted`` state find it in a fresh clone. None: the predictor stays in RUNS_DIR/predictor."""
    eval_keep: str | None = None
    """Where the evaluation keeps its finished test episodes for later evaluations (``pdrl evaluate``'s
    ``keep``); None: its own output folder, cleared when it is done. ``--seeds`` sets it to the whole
    grid's, so the full evaluation later plays only the seeds not evaluated yet."""

    def __post_init__(self) -> None:
        if (self.episodes is None) == (self.timesteps is None):
            raise ValueError("DemoConfig: give exactly one of episodes and timesteps")
        if not self.variants or not self.states or not self.seeds:
            raise ValueError("DemoConfig: variants, states and seeds must not be empty")
        if self.eval_episodes < 0 or self.workers < 1 or self.predictor_minutes <= 0:
            raise ValueError("DemoConfig: workers and predictor_minutes must be positive, eval_episodes >= 0")


PRESETS: dict[str, DemoConfig] = {
    "demo": DemoConfig(),
    "reproduce": DemoConfig(
        seeds=(1, 2, 3),
        episodes=7000,
        eval_episodes=0,  # every ego slot of the test split (3,945 on the default) in replay
        eval_traffic_episodes=(("reactive", 1000),),
        runs_dir="runs/reproduce",
        out="results/reproduce",
        report="docs/results",
        published="docs/results/agents",
        predictor_published="docs/results/predictor",
    ),
    "ci": DemoConfig(
        scenario="tiny",
        predictor_minutes=0.5,
        predictor_epochs=2,
        variants=("averaged",),
        episodes=None,
        timesteps=120,
        learning_starts=60,
        eval_episodes=4,
        runs_dir="runs/ci",
        out="results/ci",
    ),
}


def _step(title: str) -> float:
    print(f"\n=== {title}", flush=True)
    return time.perf_counter()


def prepare_data(cfg: DemoConfig) -> Path:
    """Generate and convert a synthetic dataset if needed; check a real one is converted."""
    from highd2sumo.make_default import ensure_converted, ensure_synthetic
    from highd2sumo.splits import load_config

    scen = load_config(cfg.scenario)
    if scen.synth is not None:
        ensure_converted(scen, regenerated=ensure_synthetic(scen))
    elif not (Path(scen.scenario_dir) / "index.json").exists():
        raise FileNotFoundError(
            f"{scen.scenario_dir} has no converted scenarios: run `make convert-highd HIGHD_DIR=...` first"
        )
    return Path(scen.scenario_dir)


PREDICTOR_MANIFEST = "manifest.json"
PREDICTOR_FORMAT = "pdrl-predictor"


def published_predictor(folder: Path) -> Path | None:
    """The published predictor's best.pt when its sha256 is the manifest's; None when there is none;
    a ValueError naming the file when it does not match (it is not replaced)."""
    ckpt, manifest = folder / "best.pt", folder / PREDICTOR_MANIFEST
    if not manifest.exists():
        if ckpt.exists():
            raise ValueError(f"{ckpt}: a predictor checkpoint without {manifest.name}; move it away to train and "
                             "publish the preset's predictor")
        return None
    from pdrl.agents.weights import sha256_hex

    try:
        meta = json.loads(manifest.read_text())
        want = meta["checkpoint_sha256"] if meta.get("format") == PREDICTOR_FORMAT else None
    except (OSError, ValueError, KeyError, TypeError):
        want = None
    if not isinstance(want, str):
        raise ValueError(f"{manifest}: not a published predictor manifest (format {PREDICTOR_FORMAT!r}, "
                         "checkpoint_sha256)")
    if not ckpt.exists() or sha256_hex(ckpt.read_bytes()) != want:
        raise ValueError(f"{ckpt}: missing or its sha256 is not {want[:16]}... ({manifest}); refused")
    return ckpt


def publish_predictor(run_dir: Path, folder: Path, scenario: str) -> Path:
    """Copy a finished predictor training's best.pt and test report into ``folder`` with a manifest
    (sha256, size, scenario, commit, CPU); the folder appears whole or not at all."""
    from highd2sumo.atomic import atomic_dir
    from pdrl.agents.weights import sha256_hex
    from pdrl.experiments.train import cpu_model, git_commit

    data = (run_dir / "best.pt").read_bytes()
    meta = {"format": PREDICTOR_FORMAT, "checkpoint": "best.pt", "checkpoint_sha256": sha256_hex(data),
            "checkpoint_bytes": len(data), "scenario": scenario, "seed": 0, "training_commit": git_commit(),
            "cpu_model": cpu_model(), "test_report": "report.md"}
    with atomic_dir(folder) as tmp:
        (tmp / "best.pt").write_bytes(data)
        for f in [run_dir / "eval_test" / "report.md", *sorted((run_dir / "eval_test").glob("*.png"))]:
            (tmp / f.name).write_bytes(f.read_bytes())  # the report and its figures
        (tmp / PREDICTOR_MANIFEST).write_text(json.dumps(meta, indent=2) + "\n")
    return folder / "best.pt"


def train_predictor(cfg: DemoConfig) -> Path:
    """Train the predictor once per preset; reuse its checkpoint afterwards (the published one, with
    ``cfg.predictor_published``)."""
    from pdrl.predictor import cli as predictor_cli

    if cfg.predictor_published is not None:
        published = published_predictor(Path(cfg.predictor_published))
        if published is not None:
            print(f"predictor: reusing the published {published}")
            return published
    run_dir = Path(cfg.runs_dir) / "predictor"
    ckpt = run_dir / "best.pt"
    done = run_dir / "eval_test" / "report.md"  # written after the last epoch (--evaluate)
    if ckpt.exists() and done.exists():
        print(f"predictor: reusing {ckpt}")
        return _published(cfg, run_dir, ckpt)
    if run_dir.exists():  # an interrupted training: its best.pt is not the preset's predictor
        aside = run_dir.with_name(f"predictor.interrupted-{time.strftime('%Y%m%d-%H%M%S')}")
        run_dir.rename(aside)
        print(f"predictor: {run_dir} has no finished training (no {done.name}); moved it to {aside}, training again")
    argv = ["train", "--config", cfg.scenario, "--seed", "0", "--max-minutes", str(cfg.predictor_minutes),
            "--run-dir", str(run_dir), "--evaluate"]
    if cfg.predictor_epochs is not None:
        argv += ["--epochs", str(cfg.predictor_epochs)]
    rc = predictor_cli.main(argv)
    if rc or not ckpt.exists():
        raise RuntimeError(f"predictor training failed (exit {rc}); see {run_dir}")
    return _published(cfg, run_dir, ckpt)


def _published(cfg: DemoConfig, run_dir: Path, ckpt: Path) -> Path:
    if cfg.predictor_published is None:
        return ckpt
    path = publish_predictor(run_dir, Path(cfg.predictor_published), cfg.scenario)
    print(f"predictor: published to {path.parent}/")
    return path


def train_and_evaluate(cfg: DemoConfig, checkpoint: Path | None, train_only: bool = False) -> int:
    from pdrl.experiments import sweep

    argv = [
        "--variants", ",".join(cfg.variants),
        "--states", ",".join(cfg.states),
        "--seeds", ",".join(str(s) for s in cfg.seeds),
        "--scenario", cfg.scenario,
        "--runs-dir", cfg.runs_dir,
        "--out", cfg.out,
        "--eval-episodes", str(cfg.eval_episodes),
        "--workers", str(cfg.workers),
        "--set", "eval_every=0",
        "--rule-based", ",".join(cfg.rule_based),
        "--eval-traffics", ",".join(cfg.eval_traffics),
    ]
    if cfg.eval_keep is not None:
        argv += ["--eval-keep", cfg.eval_keep]
    if cfg.eval_traffic_episodes:
        argv += ["--eval-traffic-episodes", ",".join(f"{t}={n}" for t, n in cfg.eval_traffic_episodes)]
    argv += ["--episodes", str(cfg.episodes)] if cfg.episodes is not None else ["--timesteps", str(cfg.timesteps)]
    if cfg.learning_starts is not None:
        argv += ["--set", f"agent.learning_starts={cfg.learning_starts}"]
    if checkpoint is not None:  # a published predictor by its relative path: the cells' configs name it
        where = checkpoint if cfg.predictor_published is not None else checkpoint.resolve()
        argv += ["--predictor-checkpoint", str(where)]
    if cfg.published is not None:
        argv += ["--published", cfg.published]
    if train_only:
        argv += ["--train-only"]
    return sweep.main(argv)


def run(cfg: DemoConfig, train_only: bool = False) -> int:
    t_all = time.perf_counter()
    t = _step(f"data ({cfg.scenario})")
    scenario_dir = prepare_data(cfg)
    print(f"data: {scenario_dir} ({time.perf_counter() - t:.0f} s)")
    checkpoint = None
    if "predicted" in cfg.states:
        t = _step("TTLC predictor")
        checkpoint = train_predictor(cfg)
        print(f"predictor: {checkpoint} ({time.perf_counter() - t:.0f} s)")
    then = "" if train_only else ", then evaluation"
    t = _step(f"agents: {len(cfg.variants)} variants x {len(cfg.states)} states x {len(cfg.seeds)} seeds{then}")
    rc = train_and_evaluate(cfg, checkpoint, train_only)
    if rc or train_only:
        return rc
    print(f"agents and evaluation: {time.perf_counter() - t:.0f} s")
    out = Path(cfg.out)
    from pdrl.experiments.report import write_report

    page = write_report(out, cfg.report or out / "report")["README.md"]
    table = out / "table2.md"
    print(f"\n=== done in {(time.perf_counter() - t_all) / 60:.1f} min")
    if table.exists():
        print(table.read_text())
    print(f"results:     {out}/ (table2.md/csv, methods.md/csv, episodes.csv/parquet, *.png)")
    print(f"report:      {page} (the paper's Table II beside ours, with intervals)")
    print(f"runs:        {cfg.runs_dir}/")
    if checkpoint is not None:
        print(f"predictor:   {checkpoint.parent}/ (report in its evaluation folder)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pdrl demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default="demo", help="budget preset (default demo)")
    parser.add_argument("--workers", type=int, default=None, help="override the preset's worker processes")
    parser.add_argument("--seeds", default=None, metavar="LIST",
                        help="override the preset's training seeds, comma-separated: e.g. `--preset reproduce "
                             "--seeds 1` evaluates the first seed of a grid still training (its finished runs are "
                             "kept; it writes to OUT-s1 and, for reproduce, to REPORT-s1; its test episodes are kept in "
                             "OUT/episodes.partial, so the whole grid's evaluation plays only the other seeds)")
    parser.add_argument("--train-only", action="store_true",
                        help="data, predictor and the missing cells (published where the preset publishes), no "
                             "evaluation: a grid trained in parts, evaluated later")
    parser.add_argument("--show", action="store_true", help="print the resolved preset and exit")
    args = parser.parse_args(argv)
    cfg = PRESETS[args.preset]
    if args.workers is not None:
        cfg = replace(cfg, workers=args.workers)
    if args.seeds is not None:
        try:
            seeds = tuple(int(t) for t in args.seeds.split(",") if t.strip())
        except ValueError:
            parser.error(f"--seeds expects comma-separated integers, got {args.seeds!r}")
        if seeds != cfg.seeds:
            from pdrl.experiments import partial

            tag = "-s" + "-".join(map(str, seeds))
            cfg = replace(cfg, seeds=seeds, out=cfg.out + tag, eval_keep=str(partial.partial_dir(cfg.out)),
                          report=None if cfg.report is None else cfg.report + tag)
    if args.show:
        print(json.dumps(asdict(cfg), indent=2))
        return 0
    try:
        return run(cfg, train_only=args.train_only)
    except (FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
