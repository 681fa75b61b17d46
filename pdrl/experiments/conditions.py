"""The agents and the rule drivers in each traffic condition (``pdrl conditions``, issue 23).

Evaluates trained runs (or published agents) beside keep lane, MOBIL and intention-MOBIL on the
test split of each condition's scenario config (replay traffic), then answers on one table and one
figure: per condition, the mean over the variants of base, ground truth and predicted, the
intentions' differences to base with their 95 % intervals and minimum detectable differences
(the results page's statistics, :func:`pdrl.experiments.report.comparison`), and the rule drivers.

    pdrl conditions docs/results/agents/* --episodes 1000 --out results/conditions
    pdrl conditions docs/results/agents/* --trained-for dense=docs/results/agents-dense --out results/conditions

``--trained-for CONDITION=DIR``: agents trained on that condition (a folder of published agents or runs),
tested there on the same episodes, beside the grid's agents of the same variants (issue 23, item 4): a
small value of the intentions is told apart from agents that were never trained for the traffic.

Each condition's evaluation keeps its finished episodes (``OUT/CONDITION/episodes.partial``), so a
killed run picks up where it stopped; a condition already written is read, not played again.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.experiments.condition_tables import MEASURES, figure, markdown

CONDITION_SCENARIOS: dict[str, str] = {
    "default": "synthetic",
    "dense": "synthetic-dense",
    "congested": "synthetic-congested",
}
"""Traffic condition -> its scenario config (``scenarios/``)."""
RULES = ("idm", "mobil", "intention-mobil")
"""The rule drivers evaluated beside the runs (intention-MOBIL reads the recorded intentions)."""
STATES = ("ground_truth", "predicted")


@dataclass(frozen=True)
class ConditionsConfig:
    """What ``pdrl conditions`` evaluates."""

    conditions: tuple[str, ...] = tuple(CONDITION_SCENARIOS)
    """Conditions to test in (keys of CONDITION_SCENARIOS), in the table's order."""
    episodes: int = 1000
    """Test episodes (ego slots of the condition's test split) per method and condition; 0: every slot."""
    seed: int = 0
    """Seed of each condition's episode list."""
    workers: int | None = None
    """Worker processes (None: one per CPU)."""
    progress: bool = True
    scenarios: tuple[tuple[str, str], ...] = ()
    """(condition, scenario config name or TOML path) pairs that replace CONDITION_SCENARIOS' entries."""
    trained_for: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """(condition, run directories) pairs: agents trained on that condition, tested there beside the grid's."""

    def scenario(self, condition: str) -> str:
        """The scenario config of ``condition``."""
        return dict(self.scenarios).get(condition, CONDITION_SCENARIOS[condition])

    def __post_init__(self) -> None:
        bad = [c for c in self.conditions if c not in CONDITION_SCENARIOS]
        if not self.conditions or bad or len(set(self.conditions)) != len(self.conditions):
            raise ValueError(f"ConditionsConfig.conditions: expected distinct names of {list(CONDITION_SCENARIOS)}, "
                             f"got {list(self.conditions)}")
        if self.episodes < 0:
            raise ValueError(f"ConditionsConfig.episodes must be >= 0 (0: every slot), got {self.episodes}")
        for c, dirs in self.trained_for:
            if c not in self.conditions or not dirs:
                raise ValueError(f"ConditionsConfig.trained_for: {c!r} must be one of the conditions tested "
                                 f"({list(self.conditions)}) and name at least one run")


def prepare(scenario: str) -> None:
    """Generate and convert a synthetic scenario config's data unless it is current; check another is converted."""
    from highd2sumo.make_default import ensure_converted, ensure_synthetic
    from highd2sumo.splits import load_config

    scen = load_config(scenario)
    if scen.synth is not None:
        ensure_converted(scen, regenerated=ensure_synthetic(scen))
    elif not (Path(scen.scenario_dir) / "index.json").exists():
        raise FileNotFoundError(f"{scen.scenario_dir} has no converted scenarios (scenario config {scenario})")


def evaluate_condition(run_dirs: Sequence[str | Path], condition: str, out: Path, cfg: ConditionsConfig,
                       folder: Path | None = None) -> pd.DataFrame:
    """The runs and the rule drivers on ``condition``'s test split; its episodes (read back when written).
    ``folder``: where they go (default OUT/CONDITION)."""
    from pdrl.experiments.episodes import read_episodes
    from pdrl.experiments.evaluate import EvalConfig, evaluate_runs

    folder = folder or out / condition
    scenario = cfg.scenario(condition)
    stamp = {"runs": sorted(str(d) for d in run_dirs), "episodes": cfg.episodes, "seed": cfg.seed,
             "scenario": scenario}
    done = folder / "conditions.json"
    if done.exists() and json.loads(done.read_text()) == stamp and (folder / "episodes.parquet").exists():
        return read_episodes(folder / "episodes.parquet")
    prepare(scenario)
    ecfg = EvalConfig(episodes=cfg.episodes or None, seed=cfg.seed, scenario=scenario, rule_based=RULES,
                      rule_env_kwargs=(("scenario", scenario), ("traffic", "replay")), state="ground_truth",
                      traffics=("replay",), workers=cfg.workers, progress=cfg.progress,
                      keep=str(folder / "episodes.partial"))
    df = evaluate_runs(run_dirs, folder, ecfg)
    with atomic_file(done) as fh:
        fh.write(json.dumps(stamp, indent=2) + "\n")
    return df


def condition_rows(condition: str, episodes: pd.DataFrame, trained_on: str = "default") -> list[dict[str, object]]:
    """Per measure: the mean over variants of each state with the intentions' differences to base
    (interval and minimum detectable difference), and each rule driver's value, in replay.
    ``trained_on``: the condition the agents were trained on (a column of the rows)."""
    from pdrl.experiments.report import Cells, _interval, comparison, measured
    from pdrl.experiments.tables import method_metrics, run_metrics

    runs = run_metrics(episodes)
    meth = method_metrics(runs)
    cells = Cells(meth)
    rows: list[dict[str, object]] = []
    agents = runs[runs["kind"] == "agent"]
    for metric, title in MEASURES:
        row: dict[str, object] = {"condition": condition, "trained_on": trained_on, "measure": metric, "title": title,
                                  "episodes": int(episodes.groupby(["method", "seed"]).size().max())}
        if len(agents) and measured(agents, metric).any():
            cmp = comparison(meth, "replay", metric, runs=runs)
            mean = cmp[cmp["variant"] == "mean"].iloc[0]
            row.update({"base": mean["base"], "ground_truth": mean["ground_truth"], "predicted": mean["predicted"],
                        "variants": int(cmp["base"].iloc[:-1].notna().sum())})
            for s in STATES:
                for k in ("", "_low", "_high", "_mdd"):
                    row[f"{s}_minus_base{k}"] = mean[f"{s}_minus_base{k}"]
                row[f"{s}_verdict"] = mean[f"{s}_verdict"]
        for rule in RULES:
            iv = _interval(cells.rule(rule, "replay"), metric)
            row.update({rule: iv.estimate, f"{rule}_low": iv.low, f"{rule}_high": iv.high})
        rows.append(row)
    return rows


def condition_table(episodes: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """:func:`condition_rows` of every condition, in the given order."""
    return pd.DataFrame([r for c, df in episodes.items() for r in condition_rows(c, df)])


def trained_for_table(condition: str, grid: pd.DataFrame, own: pd.DataFrame) -> pd.DataFrame:
    """The agents trained on ``condition`` (episodes ``own``) against the grid's agents of the same
    variants (``grid``: the grid's episodes there, on the same episode list), each as
    :func:`condition_rows`; the rule drivers are the grid's."""
    variants = set(own.loc[own["kind"] == "agent", "variant"])
    keep = (grid["kind"] != "agent") | grid["variant"].isin(variants)
    mine = pd.concat([own[own["kind"] == "agent"], grid[grid["kind"] != "agent"]], ignore_index=True)
    rows = condition_rows(condition, grid[keep]) + condition_rows(condition, mine, trained_on=condition)
    return pd.DataFrame(rows)


def write(table: pd.DataFrame, out: Path, trained: pd.DataFrame | None = None) -> dict[str, Path]:
    """``conditions.csv``, ``conditions.md`` and ``conditions.png`` in ``out`` (``trained_for.csv`` and
    ``trained_for.png`` with agents trained for a condition)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "conditions.csv", "md": out / "conditions.md", "png": out / "conditions.png"}
    with atomic_file(paths["csv"]) as fh:
        table.to_csv(fh, index=False, lineterminator="\n")
    with atomic_file(paths["md"]) as fh:
        fh.write(markdown(table, trained))
    figure(table, paths["png"])
    if trained is not None and len(trained):
        paths["trained_csv"] = out / "trained_for.csv"
        with atomic_file(paths["trained_csv"]) as fh:
            trained.to_csv(fh, index=False, lineterminator="\n")
        paths["trained_png"] = figure(trained, out / "trained_for.png")
    return paths


def run(run_dirs: Sequence[str | Path], out: str | Path, cfg: ConditionsConfig) -> pd.DataFrame:
    """Evaluate every condition of ``cfg``, write the table and figure, return the table."""
    out = Path(out)
    episodes = {c: evaluate_condition(run_dirs, c, out, cfg) for c in cfg.conditions}
    table = condition_table(episodes)
    trained = [trained_for_table(c, episodes[c], evaluate_condition(dirs, c, out, cfg, out / f"trained-{c}"))
               for c, dirs in cfg.trained_for]
    paths = write(table, out, pd.concat(trained, ignore_index=True) if trained else None)
    with atomic_file(out / "config.json") as fh:
        fh.write(json.dumps({**asdict(cfg), "runs": [str(d) for d in run_dirs]}, indent=2, default=str) + "\n")
    print(f"conditions: {', '.join(str(p) for p in paths.values())}")
    return table


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pdrl conditions", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="*", metavar="RUN_DIR", help="trained runs or published agents (none: the rule drivers only)")
    p.add_argument("--conditions", default=",".join(CONDITION_SCENARIOS),
                   help=f"comma-separated, of {', '.join(CONDITION_SCENARIOS)} (default all)")
    p.add_argument("--episodes", type=int, default=1000, help="test episodes per method and condition (0: every slot)")
    p.add_argument("--seed", type=int, default=0, help="seed of the episode lists (default 0)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per CPU)")
    p.add_argument("--out", default="results/conditions", help="output folder (default results/conditions)")
    p.add_argument("--trained-for", action="append", default=[], metavar="CONDITION=DIR",
                   help="agents trained on CONDITION (the runs or published agents in DIR), tested there beside the "
                        "grid's of the same variants; repeatable")
    p.add_argument("--no-progress", action="store_true")
    return p


def _trained_for(text: str) -> tuple[str, tuple[str, ...]]:
    """CONDITION=DIR: the condition and the run folders in DIR (or DIR itself, a single run)."""
    cond, sep, where = text.partition("=")
    if not sep or not where:
        raise ValueError(f"--trained-for expects CONDITION=DIR, got {text!r}")
    folder = Path(where)
    if not folder.is_dir():
        raise FileNotFoundError(f"--trained-for {text}: {folder} is not a folder")
    runs = sorted(str(d) for d in folder.iterdir() if (d / "config.json").exists())
    return cond.strip(), tuple(runs) if runs else (str(folder),)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = ConditionsConfig(conditions=tuple(c.strip() for c in args.conditions.split(",") if c.strip()),
                               episodes=args.episodes, seed=args.seed, workers=args.workers,
                               progress=not args.no_progress, trained_for=tuple(_trained_for(t) for t in args.trained_for))
        run(args.runs, args.out, cfg)
    except (ValueError, FileNotFoundError) as exc:
        print(f"pdrl conditions: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
