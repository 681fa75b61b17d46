"""Risk, opportunity and the value of knowing the neighbours' intentions, without learning.

On the test split of a scenario config, per traffic mode (replay, reactive) and ego placement
(replace, insert), the rule-based drivers on the same episode list: keep-lane IDM, MOBIL,
random, and ``intention-mobil`` with ground-truth intentions (replay only: the labels describe
the recorded trajectories) and with predicted ones (given ``--predictor-checkpoint``).
Per cell: collisions per 100 episodes with 95 % Wilson intervals, split into the ego's fault
and the others' (the blind replay's), the causes, mean speed, time to the goal (successful
episodes), lane changes per km and the mean return under the env's default reward.

    python benchmarks/information_value.py [--episodes 1000] [--scenario synthetic]
        [--traffic replay,reactive] [--placements replace,insert]
        [--predictor-checkpoint runs/predictor__.../best.pt] [--out results/information_value]
        [--markdown docs/information_value.md]

``--episodes 0`` uses every ego slot of the split. The Markdown table goes to ``--markdown``
and, with the per-episode file of every cell, to ``--out``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.envs.config import TrafficMode
from pdrl.experiments.evaluate import EvalConfig, evaluate_runs
from pdrl.experiments.tables import run_metrics

BASE_RULES = ("idm", "mobil", "random")
LABELS = {"idm": "keep-lane IDM", "mobil": "MOBIL", "random": "random",
          "intention-mobil/ground_truth": "intention-MOBIL (ground truth)",
          "intention-mobil/predicted": "intention-MOBIL (predicted)"}


def cells(traffics: list[str], placements: list[str], checkpoint: str | None,
          groups: tuple[str, ...] = ("rules", "predicted")) -> list[tuple[str, str, str, tuple]]:
    """(traffic, placement, state, rules): one evaluation per entry. Group "rules": the base-state
    rules and intention-MOBIL with ground truth; "predicted": intention-MOBIL with the predictor."""
    out = []
    for traffic in traffics:
        for placement in placements:
            if "rules" in groups and traffic == TrafficMode.REPLAY:
                out.append((traffic, placement, "ground_truth", (*BASE_RULES, "intention-mobil")))
            elif "rules" in groups:
                out.append((traffic, placement, "base", BASE_RULES))
            if checkpoint and "predicted" in groups:
                out.append((traffic, placement, "predicted", ("intention-mobil",)))
    return out


def summarise(df: pd.DataFrame, traffic: str, placement: str) -> pd.DataFrame:
    runs = run_metrics(df)
    rows = []
    for _, r in runs.iterrows():
        eps = df[df["method"] == r["method"]]
        ok = eps[eps["result"] == "success"]
        causes = eps.loc[eps["collision"], "cause"].value_counts()
        rows.append({
            "traffic": traffic, "placement": placement, "method": r["method"], "episodes": int(r["episodes"]),
            "collisions": int(r["collisions"]),
            "collisions_per_100": r["collisions_per_100"], "low": r["collisions_per_100_low"],
            "high": r["collisions_per_100_high"],
            "ego_fault_per_100": r["ego_fault_per_100"], "ego_low": r["ego_fault_per_100_low"],
            "ego_high": r["ego_fault_per_100_high"],
            "other_fault_per_100": r["other_fault_per_100"], "other_low": r["other_fault_per_100_low"],
            "other_high": r["other_fault_per_100_high"],
            "causes": ", ".join(f"{c} {n}" for c, n in causes.items()),
            "mean_speed_kmh": 3.6 * r["mean_speed_mps"],
            "time_to_goal_s": float(ok["duration_s"].mean()) if len(ok) else math.nan,
            "lane_changes_per_km": r["lane_changes_per_km"], "return_mean": r["return_mean"],
        })
    return pd.DataFrame(rows)


def _ci(est: float, lo: float, hi: float) -> str:
    return f"{est:.2f} [{lo:.2f}, {hi:.2f}]"


def markdown(table: pd.DataFrame, header: str) -> str:
    lines = [header, "",
             "| traffic | placement | driver | episodes | collisions /100 [95 %] | ego at fault /100 | "
             "others at fault /100 | causes | mean speed (km/h) | time to goal (s) | lane changes /km | return |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append("| " + " | ".join([
            r["traffic"], r["placement"], LABELS.get(r["method"], r["method"]), str(r["episodes"]),
            _ci(r["collisions_per_100"], r["low"], r["high"]), _ci(r["ego_fault_per_100"], r["ego_low"], r["ego_high"]),
            _ci(r["other_fault_per_100"], r["other_low"], r["other_high"]), r["causes"] or "–",
            f"{r['mean_speed_kmh']:.1f}", f"{r['time_to_goal_s']:.2f}", f"{r['lane_changes_per_km']:.2f}",
            f"{r['return_mean']:.4f}"]) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=1000, help="episodes per cell (0: every ego slot)")
    p.add_argument("--scenario", default="synthetic")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--traffic", default="replay,reactive")
    p.add_argument("--placements", default="replace,insert")
    p.add_argument("--predictor-checkpoint", default=None)
    p.add_argument("--groups", default="rules,predicted",
                   help="rules (base-state rules, intention-MOBIL with ground truth), predicted (with the checkpoint)")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", default="results/information_value")
    p.add_argument("--markdown", default=None, help="also write the Markdown table here")
    args = p.parse_args()
    traffics = [t for t in args.traffic.split(",") if t]
    placements = [x for x in args.placements.split(",") if x]
    parts = []
    t0 = time.perf_counter()
    for traffic, placement, state, rules in cells(traffics, placements, args.predictor_checkpoint,
                                                       tuple(args.groups.split(","))):
        out = Path(args.out) / f"{traffic}__{placement}__{state}"
        cfg = EvalConfig(
            episodes=args.episodes or None, seed=args.seed, scenario=args.scenario, rule_based=rules,
            rule_env_kwargs=(("ego_placement", placement), ("scenario", args.scenario), ("traffic", traffic)),
            state=state, predictor_checkpoint=args.predictor_checkpoint if state == "predicted" else None,
            workers=args.workers)
        print(f"== {traffic} traffic, {placement} placement, {', '.join(rules)} (intentions: {state})", flush=True)
        parts.append(summarise(evaluate_runs([], out, cfg), traffic, placement))
    table = pd.concat(parts, ignore_index=True)
    previous = Path(args.out) / "information_value.csv"
    if previous.exists():  # cells of an earlier run with other groups stay, these replace their own
        old = pd.read_csv(previous, keep_default_na=False)
        key = ["traffic", "placement", "method"]
        old = old[~old.set_index(key).index.isin(table.set_index(key).index)]
        table = pd.concat([old, table], ignore_index=True).sort_values(["traffic", "placement"], kind="stable")
    header = (f"# Risk, opportunity and the value of the intentions ({args.scenario}, "
              f"{'every ego slot' if not args.episodes else f'{args.episodes} episodes'} per cell, seed {args.seed})")
    md = markdown(table, header)
    print(md)
    print(f"({time.perf_counter() - t0:.0f} s)")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    with atomic_file(Path(args.out) / "information_value.csv") as fh:
        table.to_csv(fh, index=False, lineterminator="\n", float_format="%.6f")
    if args.markdown:
        with atomic_file(Path(args.markdown)) as fh:
            fh.write(md)


if __name__ == "__main__":
    main()
