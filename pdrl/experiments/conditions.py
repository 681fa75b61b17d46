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
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import pandas as pd

from highd2sumo.atomic import atomic_file

CONDITION_SCENARIOS: dict[str, str] = {
    "default": "synthetic",
    "dense": "synthetic-dense",
    "congested": "synthetic-congested",
}
"""Traffic condition -> its scenario config (``scenarios/``)."""
RULES = ("idm", "mobil", "intention-mobil")
"""The rule drivers evaluated beside the runs (intention-MOBIL reads the recorded intentions)."""
MEASURES: tuple[tuple[str, str], ...] = (
    ("collisions_per_100", "Collisions per 100 episodes"),
    ("ego_fault_per_100", "Ego-at-fault collisions per 100"),
    ("unsafe_lane_changes_per_100", "Unsafe lane changes per 100"),
    ("tet_3_per_km", "TET 3 s (s/km)"),
)
"""The measures the condition table reports: the paper's number and the ego-caused ones."""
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


def _num(x: object, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{float(x):.{digits}f}"  # type: ignore[arg-type]


def _diff(row: pd.Series, s: str) -> str:
    est = row.get(f"{s}_minus_base", math.nan)
    if est is None or math.isnan(float(est)):
        return "–"
    return (f"{float(est):+.2f} [{float(row[f'{s}_minus_base_low']):+.2f}, {float(row[f'{s}_minus_base_high']):+.2f}]"
            f" (MDD {float(row[f'{s}_minus_base_mdd']):.2f})")


def row_label(r: pd.Series) -> str:
    """A row's condition, and what its agents were trained on where that is not the default."""
    trained = r.get("trained_on", "default")
    return str(r["condition"]) if trained in ("default", None) or pd.isna(trained) else f"{r['condition']} (trained on {trained})"


def table_markdown(table: pd.DataFrame, heading: str = "###", first: str = "Condition") -> str:
    """The condition table: one block per measure, one row per condition (and training)."""
    lines: list[str] = []
    for metric, title in MEASURES:
        sub = table[table["measure"] == metric]
        if not len(sub):
            continue
        lines += [f"{heading} {title}", "",
                  f"| {first} | Episodes | Base | Ground truth | Predicted | GT − base [95 %] (MDD) | "
                  "Predicted − base [95 %] (MDD) | Keep lane | MOBIL | Intention-MOBIL |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for _, r in sub.iterrows():
            lines.append(f"| {row_label(r)} | {int(r['episodes']):,} | {_num(r.get('base'))} | "
                         f"{_num(r.get('ground_truth'))} | {_num(r.get('predicted'))} | {_diff(r, 'ground_truth')} | "
                         f"{_diff(r, 'predicted')} | {_num(r['idm'])} | {_num(r['mobil'])} | {_num(r['intention-mobil'])} |")
        lines.append("")
    return "\n".join(lines)


def figure(table: pd.DataFrame, path: Path) -> Path:
    """One panel per measure: per condition the intentions' differences to base (mean over the
    variants, 95 % interval) and, on a second axis row, the values of base and the rule drivers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measures = [(m, t) for m, t in MEASURES if (table["measure"] == m).any()]
    fig, axes = plt.subplots(2, len(measures), figsize=(4.2 * len(measures), 6.4), squeeze=False)
    for j, (metric, title) in enumerate(measures):
        sub = table[table["measure"] == metric].reset_index(drop=True)
        x = range(len(sub))
        ax = axes[0][j]
        for k, (s, label, colour) in enumerate((("ground_truth", "ground truth − base", "tab:blue"),
                                                ("predicted", "predicted − base", "tab:orange"))):
            if f"{s}_minus_base" not in sub:
                continue
            est = sub[f"{s}_minus_base"].astype(float)
            err = [est - sub[f"{s}_minus_base_low"].astype(float), sub[f"{s}_minus_base_high"].astype(float) - est]
            ax.errorbar([i + (k - 0.5) * 0.2 for i in x], est, yerr=err, fmt="o", capsize=4, color=colour, label=label)
        ax.axhline(0.0, color="grey", lw=0.8)
        ax.set_xticks(list(x), [row_label(r).replace(" (", "\n(") for _, r in sub.iterrows()])
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("difference to base (mean over variants)")
        ax = axes[1][j]
        for name, label, marker in (("base", "agents, base", "s"), ("idm", "keep lane", "v"),
                                    ("mobil", "MOBIL", "^"), ("intention-mobil", "intention-MOBIL", "D")):
            if name in sub and sub[name].notna().any():
                ax.plot(list(x), sub[name].astype(float), marker=marker, label=label)
        ax.set_xticks(list(x), [row_label(r).replace(" (", "\n(") for _, r in sub.iterrows()])
        ax.set_ylabel(title)
    axes[0][0].legend(fontsize=8)
    axes[1][0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_file(path, mode="wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path


TRAINED_FOR_TEXT = ("The grid's agents were trained on the default. Agents of the same variants trained on the "
                    "condition itself, tested there on the same episodes: their base row says what training for the "
                    "traffic buys, their differences to base what the intentions are worth to an agent that knows it.")


def trained_for_markdown(table: pd.DataFrame, heading: str = "###") -> str:
    """The trained-for-the-condition table (:func:`trained_for_table`), one block per measure."""
    if not len(table):
        return ""
    return TRAINED_FOR_TEXT + "\n\n" + table_markdown(table, heading, first="Tested in (variants)")


def markdown(table: pd.DataFrame, trained: pd.DataFrame | None = None) -> str:
    """``conditions.md``: the condition table, then the trained-for-the-condition one."""
    text = "# The agents and the rule drivers by traffic condition (replay)\n\n" + table_markdown(table)
    if trained is not None and len(trained):
        text += "\n## Trained for the condition\n\n" + trained_for_markdown(trained)
    return text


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
