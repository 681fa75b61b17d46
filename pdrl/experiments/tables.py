"""Tables and figures computed from the per-episode file (``pdrl evaluate``) and training logs.

- :func:`run_metrics`: one row per run (or rule-based policy): collisions per 100
  episodes split by fault, success rate (Wilson intervals), mean speed, lane
  changes per km, mean return.
- :func:`method_metrics`: one row per method (variant x state x traffic, or policy):
  means over training seeds with 95 % Student t intervals (Wilson from the pooled
  episodes when a method has a single seed).
- :func:`table2`: the paper's Table II (collision number per variant for the base,
  ground-truth TTLC and predicted TTLC states, improvement over base in %).
- :func:`write_results`: all of it, as CSV and Markdown, and the figures as PNG.

Everything is a function of the per-episode table only (and the training logs for
the loss/score figures), so the same episodes give byte-identical files.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from highd2sumo.atomic import atomic_file, atomic_path
from pdrl.experiments.stats import t_interval, wilson_interval

VARIANTS = {"dqn": "DQN", "double": "Double DQN", "averaged": "Averaged DQN",
            "duelling": "Duelling DQN", "noisy": "Noisy DQN"}
"""The paper's five variants in Table II order, with their labels."""
_ALIASES = {"vanilla": "dqn", "ddqn": "double", "average": "averaged", "avg": "averaged",
            "dueling": "duelling", "duel": "duelling", "noisynet": "noisy"}
STATES = {"base": "Base", "ground_truth": "Ground-truth TTLC", "predicted": "Predicted TTLC"}
RULE_LABELS = {"idm": "Keep lane (IDM)", "mobil": "MOBIL", "random": "Random"}
RUN_KEYS = ["kind", "method", "variant", "state", "traffic", "seed", "run"]
METHOD_KEYS = ["kind", "method", "variant", "state", "traffic"]
PROPORTIONS = ("collisions_per_100", "ego_fault_per_100", "other_fault_per_100", "success_pct")
"""Per-run metrics that are proportions (in %): Wilson intervals per run."""
METRICS = PROPORTIONS + ("mean_speed_mps", "lane_changes_per_km", "return_mean")


def canonical_variant(name: str) -> str:
    """'Double_DQN', 'double-dqn', 'ddqn' -> 'double'; unknown names come back lower-cased."""
    v = name.strip().lower().replace("-", "_").replace(" ", "_")
    for suffix in ("_dqn", "dqn"):
        if v.endswith(suffix) and v != "dqn":
            v = v[: -len(suffix)].rstrip("_")
    return _ALIASES.get(v, v)


def _order_key(variant: str, state: str, kind: str) -> tuple:
    v = canonical_variant(variant)
    names = list(VARIANTS)
    rules = list(RULE_LABELS)
    if kind == "rule":
        return (1, rules.index(v) if v in rules else len(rules), v, "")
    return (0, names.index(v) if v in names else len(names), v,
            list(STATES).index(state) if state in STATES else len(STATES), state)


# --- metrics ----------------------------------------------------------------------------------


def run_metrics(episodes: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """One row per run: proportions (in %) with Wilson intervals, and the other metrics."""
    rows = []
    for keys, g in episodes.groupby(RUN_KEYS, sort=False):
        n = len(g)
        row = dict(zip(RUN_KEYS, keys, strict=True))
        row["episodes"] = n
        counts = {
            "collisions_per_100": int(g["collision"].sum()),
            "ego_fault_per_100": int((g["fault"] == "ego").sum()),
            "other_fault_per_100": int((g["fault"] == "other").sum()),
            "success_pct": int((g["result"] == "success").sum()),
        }
        row["collisions"] = counts["collisions_per_100"]
        for name, k in counts.items():
            iv = wilson_interval(k, n, confidence)
            row[name], row[f"{name}_low"], row[f"{name}_high"] = 100 * iv.estimate, 100 * iv.low, 100 * iv.high
        dist_km = float(g["distance_m"].sum()) / 1000.0
        row["distance_km"] = dist_km
        row["mean_speed_mps"] = float(g["mean_speed_mps"].mean())
        row["lane_changes_per_km"] = float(g["lane_changes"].sum()) / dist_km if dist_km > 0 else math.nan
        row["return_mean"] = float(g["return"].mean())
        rows.append(row)
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    order = sorted(range(len(df)), key=lambda i: (_order_key(df.variant[i], df.state[i], df.kind[i]),
                                                   df.traffic[i], int(df.seed[i]), df.run[i]))
    return df.iloc[order].reset_index(drop=True)


def method_metrics(runs: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """One row per method: each metric's mean over seeds with a t interval; with a single
    seed the proportions keep that run's Wilson interval (column ``ci``)."""
    rows = []
    for keys, g in runs.groupby(METHOD_KEYS, sort=False):
        row = dict(zip(METHOD_KEYS, keys, strict=True))
        n_seeds = len(g)
        row["seeds"] = n_seeds
        row["episodes"] = int(g["episodes"].sum())
        row["ci"] = "t over seeds" if n_seeds > 1 else "wilson over episodes"
        for m in METRICS:
            iv = t_interval(g[m].tolist(), confidence)
            lo, hi = iv.low, iv.high
            if n_seeds == 1 and m in PROPORTIONS:
                lo, hi = float(g[f"{m}_low"].iloc[0]), float(g[f"{m}_high"].iloc[0])
            row[m], row[f"{m}_low"], row[f"{m}_high"] = iv.estimate, lo, hi
        rows.append(row)
    return pd.DataFrame(rows)


def table2(episodes: pd.DataFrame, traffic: str = "replay", confidence: float = 0.95) -> pd.DataFrame:
    """The paper's Table II from the per-episode table.

    Rows: the five variants (in the paper's order; other variants after them).
    Collision number = collisions per 100 test episodes, mean over training seeds, with
    its 95 % interval; improvement % = (base - x) / base * 100. Missing cells are NaN."""
    agents = episodes[(episodes["kind"] == "agent") & (episodes["traffic"] == traffic)]
    meth = method_metrics(run_metrics(agents, confidence), confidence) if len(agents) else pd.DataFrame(
        columns=METHOD_KEYS + ["seeds", "collisions_per_100", "collisions_per_100_low",
                               "collisions_per_100_high"])
    meth = meth.assign(cv=[canonical_variant(v) for v in meth["variant"]])
    extra = sorted(set(meth["cv"]) - set(VARIANTS))
    rows = []
    for v in list(VARIANTS) + extra:
        row = {"variant": v, "label": VARIANTS.get(v, v)}
        for state in STATES:
            hit = meth[(meth["cv"] == v) & (meth["state"] == state)]
            if len(hit) > 1:
                raise ValueError(f"variant {v!r}, state {state!r}: {len(hit)} methods map to one cell "
                                 f"({sorted(hit['variant'])})")
            if len(hit):
                r = hit.iloc[0]
                vals = (float(r["collisions_per_100"]), float(r["collisions_per_100_low"]),
                        float(r["collisions_per_100_high"]), int(r["seeds"]))
            else:
                vals = (math.nan, math.nan, math.nan, 0)
            row[state], row[f"{state}_low"], row[f"{state}_high"], row[f"{state}_seeds"] = vals
        for state in ("ground_truth", "predicted"):
            base = row["base"]
            ok = not math.isnan(base) and base > 0 and not math.isnan(row[state])
            row[f"{state}_improvement_pct"] = 100.0 * (base - row[state]) / base if ok else math.nan
        rows.append(row)
    cols = ["variant", "label"]
    for state in STATES:
        cols += [state, f"{state}_low", f"{state}_high", f"{state}_seeds"]
        if state != "base":
            cols.append(f"{state}_improvement_pct")
    return pd.DataFrame(rows, columns=cols)


def _fmt(x: float, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _fmt_ci(est: float, lo: float, hi: float) -> str:
    if math.isnan(est):
        return "–"
    if math.isnan(lo) or math.isnan(hi):
        return _fmt(est)
    return f"{_fmt(est)} [{_fmt(lo)}, {_fmt(hi)}]"


def table2_markdown(t2: pd.DataFrame, *, episodes: int | None = None, traffic: str = "replay") -> str:
    """Table II as Markdown, with the mean improvement over the variants in a last row."""
    lines = [
        f"# Table II: collision number ({traffic} traffic)",
        "",
        "Collision number: collisions per 100 test episodes, mean over training seeds, "
        "[95 % interval] (t over seeds; Wilson over episodes for a single seed). "
        "Improvement: (base - x) / base in %." + (f" {episodes} test episodes per run." if episodes else ""),
        "",
        "| Variant | Base | Ground-truth TTLC | Improvement % | Predicted TTLC | Improvement % |",
        "|---|---|---|---|---|---|",
    ]
    for _, r in t2.iterrows():
        lines.append("| " + " | ".join([
            str(r["label"]),
            _fmt_ci(r["base"], r["base_low"], r["base_high"]),
            _fmt_ci(r["ground_truth"], r["ground_truth_low"], r["ground_truth_high"]),
            _fmt(r["ground_truth_improvement_pct"]),
            _fmt_ci(r["predicted"], r["predicted_low"], r["predicted_high"]),
            _fmt(r["predicted_improvement_pct"]),
        ]) + " |")
    gt = t2["ground_truth_improvement_pct"].dropna()
    pr = t2["predicted_improvement_pct"].dropna()
    lines.append(f"| Mean improvement | | | {_fmt(gt.mean() if len(gt) else math.nan)} | | "
                 f"{_fmt(pr.mean() if len(pr) else math.nan)} |")
    seeds = {s: sorted(set(t2[f"{s}_seeds"][t2[f"{s}_seeds"] > 0])) for s in STATES}
    lines += ["", "Seeds per cell: " + "; ".join(
        f"{STATES[s]} {', '.join(map(str, v)) if v else '–'}" for s, v in seeds.items()), ""]
    return "\n".join(lines)


def method_label(row) -> str:
    if row["kind"] == "rule":
        return RULE_LABELS.get(row["variant"], row["variant"])
    return f"{VARIANTS.get(canonical_variant(row['variant']), row['variant'])} / {STATES.get(row['state'], row['state'])}"


def methods_markdown(meth: pd.DataFrame) -> str:
    """Every method's metrics as Markdown (collisions, by fault, success, speed, lane changes)."""
    lines = [
        "# Evaluation summary",
        "",
        "Per 100 test episodes / %; mean over training seeds [95 % interval].",
        "",
        "| Method | Traffic | Seeds | Episodes | Collisions /100 | Ego at fault /100 | Others at fault /100 "
        "| Success % | Mean speed (m/s) | Lane changes /km | Return |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in meth.iterrows():
        cells = [method_label(r), r["traffic"], str(r["seeds"]), str(r["episodes"])]
        cells += [_fmt_ci(r[m], r[f"{m}_low"], r[f"{m}_high"]) for m in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


# --- figures ----------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, metadata={"Software": None})
    _pyplot().close(fig)
    return path


def plot_collisions(meth: pd.DataFrame, path: str | Path) -> Path:
    """Horizontal bars: collisions per 100 episodes per method, split into ego at fault and
    others at fault, with the 95 % interval of the total."""
    plt = _pyplot()
    labels = [method_label(r) + (f" ({r['traffic']})" if meth["traffic"].nunique() > 1 else "")
              for _, r in meth.iterrows()]
    y = np.arange(len(meth))[::-1]
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(meth) + 1.5))
    ego = meth["ego_fault_per_100"].to_numpy(float)
    other = meth["other_fault_per_100"].to_numpy(float)
    total = meth["collisions_per_100"].to_numpy(float)
    rest = np.clip(total - ego - other, 0, None)
    ax.barh(y, ego, color="#c0392b", label="ego at fault")
    ax.barh(y, other, left=ego, color="#e59866", label="others at fault")
    if rest.any():
        ax.barh(y, rest, left=ego + other, color="#bbbbbb", label="unattributed")
    lo = meth["collisions_per_100_low"].to_numpy(float)
    hi = meth["collisions_per_100_high"].to_numpy(float)
    err = np.vstack([np.nan_to_num(total - lo), np.nan_to_num(hi - total)])
    ax.errorbar(total, y, xerr=err, fmt="none", ecolor="black", capsize=3, label="95 % interval")
    ax.set_yticks(y, labels)
    ax.set_xlabel("collisions per 100 test episodes")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _save(fig, Path(path))


def _smooth(y: np.ndarray) -> np.ndarray:
    w = max(1, len(y) // 20)
    if w == 1:
        return y
    return pd.Series(y).rolling(w, min_periods=1).mean().to_numpy()


def plot_training(run_dirs: Sequence[str | Path], out_dir: str | Path) -> dict[str, Path]:
    """The paper's loss and score figures: per state mode, one curve per variant (mean over
    seeds, band = min..max over seeds), from the runs' training logs.
    Writes ``loss_<state>.png`` and ``score_<state>.png``; states without logs are skipped."""
    from pdrl.experiments import runs as ad

    series: dict[tuple[str, str, str], list[tuple[np.ndarray, np.ndarray]]] = {}
    for d in run_dirs:
        run = ad.read_run(d, model="final") if _has_model(d) else None
        if run is None:
            continue
        log = ad.read_training_log(d)
        for what in ("loss", "score"):
            df = log[["episode", what]].dropna()
            if len(df) >= 2:
                series.setdefault((what, run.state, canonical_variant(run.variant)), []).append(
                    (df["episode"].to_numpy(float), _smooth(df[what].to_numpy(float))))
    plt = _pyplot()
    paths = {}
    for what in ("loss", "score"):
        for state in sorted({k[1] for k in series if k[0] == what},
                            key=lambda s: list(STATES).index(s) if s in STATES else 99):
            fig, ax = plt.subplots(figsize=(7, 4))
            variants = sorted({k[2] for k in series if k[:2] == (what, state)},
                              key=lambda v: list(VARIANTS).index(v) if v in VARIANTS else 99)
            for v in variants:
                runs = series[(what, state, v)]
                end = min(x[-1] for x, _ in runs)
                start = max(x[0] for x, _ in runs)
                grid = np.linspace(start, end, 200) if end > start else np.array([start])
                ys = np.vstack([np.interp(grid, x, y) for x, y in runs])
                line, = ax.plot(grid, ys.mean(axis=0), label=f"{VARIANTS.get(v, v)} ({len(runs)} seeds)")
                if len(runs) > 1:
                    ax.fill_between(grid, ys.min(axis=0), ys.max(axis=0), color=line.get_color(), alpha=0.2)
            ax.set_xlabel("training episode")
            ax.set_ylabel("TD loss (mean over the episode's updates)" if what == "loss"
                          else "episode score (return)")
            if what == "loss" and all((y > 0).all() for k, runs in series.items() if k[:2] == (what, state)
                                      for _, y in runs):
                ax.set_yscale("log")
            ax.set_title(f"{'Loss' if what == 'loss' else 'Score'} comparison of methods: "
                         f"{STATES.get(state, state)}")
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
            fig.tight_layout()
            paths[f"{what}_{state}"] = _save(fig, Path(out_dir) / f"{what}_{state}.png")
    return paths


def _has_model(run_dir) -> bool:
    from pdrl.experiments import runs as ad

    try:
        ad.read_run(run_dir, model="final")
    except (FileNotFoundError, ValueError):
        return False
    return True


# --- everything -------------------------------------------------------------------------------


def _write_text(path: Path, text: str) -> Path:
    with atomic_file(path) as fh:
        fh.write(text)
    return path


def _write_csv(path: Path, df: pd.DataFrame) -> Path:
    with atomic_file(path) as fh:
        df.to_csv(fh, index=False, lineterminator="\n", float_format="%.6f")
    return path


def write_results(episodes: pd.DataFrame | str | Path, out_dir: str | Path, *,
                  run_dirs: Sequence[str | Path] | None = None, figures: bool = True,
                  confidence: float = 0.95) -> dict[str, Path]:
    """Write the tables (CSV + Markdown) and figures (PNG) to ``out_dir``.

    ``episodes``: the per-episode table or the path of ``episodes.parquet``/``.csv``.
    ``run_dirs``: the training runs whose logs give the loss and score figures.
    Returns name -> path of every file written."""
    from pdrl.experiments.evaluate import read_episodes

    df = episodes if isinstance(episodes, pd.DataFrame) else read_episodes(episodes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = run_metrics(df, confidence)
    meth = method_metrics(runs, confidence)
    paths = {"runs_csv": _write_csv(out / "runs.csv", runs),
             "methods_csv": _write_csv(out / "methods.csv", meth),
             "methods_md": _write_text(out / "methods.md", methods_markdown(meth))}
    agent_traffic = sorted(set(df.loc[df["kind"] == "agent", "traffic"]))
    for traffic in agent_traffic:
        suffix = "" if traffic == "replay" or len(agent_traffic) == 1 else f"_{traffic}"
        t2 = table2(df, traffic, confidence)
        n_eps = int(df.loc[(df["kind"] == "agent") & (df["traffic"] == traffic), "episode"].nunique())
        paths[f"table2{suffix}_csv"] = _write_csv(out / f"table2{suffix}.csv", t2)
        paths[f"table2{suffix}_md"] = _write_text(out / f"table2{suffix}.md",
                                                  table2_markdown(t2, episodes=n_eps, traffic=traffic))
    if figures and len(meth):
        paths["collisions_png"] = plot_collisions(meth, out / "collisions.png")
        if run_dirs:
            paths.update(plot_training(run_dirs, out))
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pdrl.experiments.tables EPISODES [--out DIR] [--runs RUN_DIR...]``: rebuild the tables and
    figures from a per-episode file alone."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m pdrl.experiments.tables",
                                description="Rebuild Table II, the summary tables and the figures from a "
                                            "per-episode file written by `pdrl evaluate`.")
    p.add_argument("episodes", help="episodes.parquet / episodes.csv, or the folder holding it")
    p.add_argument("--out", default=None, help="output folder (default: the per-episode file's folder)")
    p.add_argument("--runs", nargs="*", default=None, metavar="RUN_DIR",
                   help="training runs for the loss and score figures")
    p.add_argument("--no-figures", action="store_true", help="tables only")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    src = Path(args.episodes)
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent)
    try:
        paths = write_results(src, out, run_dirs=args.runs, figures=not args.no_figures)
    except (FileNotFoundError, ValueError) as exc:
        print(f"pdrl.experiments.tables: {exc}", file=sys.stderr)
        return 2
    for name, path in paths.items():
        print(f"  {name:<18} {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
