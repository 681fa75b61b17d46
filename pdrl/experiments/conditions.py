"""The agents and the rule drivers in each traffic condition (``pdrl conditions``, issue 23).

Evaluates trained runs (or published agents) beside keep lane, MOBIL and intention-MOBIL on the
test split of each condition's scenario config (replay traffic), then answers on one table and one
figure: per condition, the mean over the variants of base, ground truth and predicted, the
intentions' differences to base with their 95 % intervals and minimum detectable differences
(the results page's statistics, :func:`pdrl.experiments.report.comparison`), and the rule drivers.

    pdrl conditions docs/results/agents/* --episodes 1000 --out results/conditions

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


def prepare(scenario: str) -> None:
    """Generate and convert a synthetic scenario config's data unless it is current; check another is converted."""
    from highd2sumo.make_default import ensure_converted, ensure_synthetic
    from highd2sumo.splits import load_config

    scen = load_config(scenario)
    if scen.synth is not None:
        ensure_converted(scen, regenerated=ensure_synthetic(scen))
    elif not (Path(scen.scenario_dir) / "index.json").exists():
        raise FileNotFoundError(f"{scen.scenario_dir} has no converted scenarios (scenario config {scenario})")


def evaluate_condition(run_dirs: Sequence[str | Path], condition: str, out: Path, cfg: ConditionsConfig) -> pd.DataFrame:
    """The runs and the rule drivers on ``condition``'s test split; its episodes (read back when written)."""
    from pdrl.experiments.episodes import read_episodes
    from pdrl.experiments.evaluate import EvalConfig, evaluate_runs

    folder = out / condition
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


def condition_rows(condition: str, episodes: pd.DataFrame) -> list[dict[str, object]]:
    """Per measure: the mean over variants of each state with the intentions' differences to base
    (interval and minimum detectable difference), and each rule driver's value, in replay."""
    from pdrl.experiments.report import Cells, _interval, comparison, measured
    from pdrl.experiments.tables import method_metrics, run_metrics

    runs = run_metrics(episodes)
    meth = method_metrics(runs)
    cells = Cells(meth)
    rows: list[dict[str, object]] = []
    agents = runs[runs["kind"] == "agent"]
    for metric, title in MEASURES:
        row: dict[str, object] = {"condition": condition, "measure": metric, "title": title,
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


def _num(x: object, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{float(x):.{digits}f}"  # type: ignore[arg-type]


def _diff(row: pd.Series, s: str) -> str:
    est = row.get(f"{s}_minus_base", math.nan)
    if est is None or math.isnan(float(est)):
        return "–"
    return (f"{float(est):+.2f} [{float(row[f'{s}_minus_base_low']):+.2f}, {float(row[f'{s}_minus_base_high']):+.2f}]"
            f" (MDD {float(row[f'{s}_minus_base_mdd']):.2f})")


def table_markdown(table: pd.DataFrame) -> str:
    """The condition table: one block per measure, one row per condition."""
    lines: list[str] = []
    for metric, title in MEASURES:
        sub = table[table["measure"] == metric]
        if not len(sub):
            continue
        lines += [f"### {title}", "",
                  "| Condition | Episodes | Base | Ground truth | Predicted | GT − base [95 %] (MDD) | "
                  "Predicted − base [95 %] (MDD) | Keep lane | MOBIL | Intention-MOBIL |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for _, r in sub.iterrows():
            lines.append(f"| {r['condition']} | {int(r['episodes']):,} | {_num(r.get('base'))} | "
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
        ax.set_xticks(list(x), list(sub["condition"]))
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("difference to base (mean over variants)")
        ax = axes[1][j]
        for name, label, marker in (("base", "agents, base", "s"), ("idm", "keep lane", "v"),
                                    ("mobil", "MOBIL", "^"), ("intention-mobil", "intention-MOBIL", "D")):
            if name in sub and sub[name].notna().any():
                ax.plot(list(x), sub[name].astype(float), marker=marker, label=label)
        ax.set_xticks(list(x), list(sub["condition"]))
        ax.set_ylabel(title)
    axes[0][0].legend(fontsize=8)
    axes[1][0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_file(path, mode="wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path


def write(table: pd.DataFrame, out: Path) -> dict[str, Path]:
    """``conditions.csv``, ``conditions.md`` and ``conditions.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "conditions.csv", "md": out / "conditions.md", "png": out / "conditions.png"}
    with atomic_file(paths["csv"]) as fh:
        table.to_csv(fh, index=False, lineterminator="\n")
    with atomic_file(paths["md"]) as fh:
        fh.write("# The agents and the rule drivers by traffic condition (replay)\n\n" + table_markdown(table))
    figure(table, paths["png"])
    return paths


def run(run_dirs: Sequence[str | Path], out: str | Path, cfg: ConditionsConfig) -> pd.DataFrame:
    """Evaluate every condition of ``cfg``, write the table and figure, return the table."""
    out = Path(out)
    episodes = {c: evaluate_condition(run_dirs, c, out, cfg) for c in cfg.conditions}
    table = condition_table(episodes)
    paths = write(table, out)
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
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = ConditionsConfig(conditions=tuple(c.strip() for c in args.conditions.split(",") if c.strip()),
                               episodes=args.episodes, seed=args.seed, workers=args.workers,
                               progress=not args.no_progress)
        run(args.runs, args.out, cfg)
    except (ValueError, FileNotFoundError) as exc:
        print(f"pdrl conditions: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
