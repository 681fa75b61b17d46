"""The figures (PNG, Agg backend): collisions per method, the forest plot of the results page (does
an intention state change a measure, against what the paper claims and what the test resolves), and
the paper's loss and score curves from the runs' training logs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from highd2sumo.atomic import atomic_path
from pdrl.agents import canonical_variant, variant_label, variant_names
from pdrl.envs.config import STATE_MODES
from pdrl.experiments.runs import read_run, read_training_log
from pdrl.experiments.tables import method_label, state_label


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


FOREST_STATES = (("ground_truth", "Ground-truth TTLC - base"), ("predicted", "Predicted TTLC - base"))


def forest_frame(cmp: pd.DataFrame) -> pd.DataFrame:
    """The numbers :func:`plot_forest` draws, from a comparison table
    (:func:`pdrl.experiments.report.comparison`): one row per variant and state (ground truth,
    predicted) whose difference to base exists, then the mean over variants; ``difference``,
    ``low``, ``high``, ``mdd`` are the table's; ``claimed`` is the paper's printed improvement
    (``paper_<state>_pct``: for the mean its mean) as a difference at our base rate,
    -pct / 100 x base (the mean's base: the mean over the variants that enter it, as on the page)."""
    rows = []
    per = cmp[cmp["variant"] != "mean"]
    for _, r in cmp.iterrows():
        mean = r["variant"] == "mean"
        for s, _ in FOREST_STATES:
            d = float(r[f"{s}_minus_base"])
            if np.isnan(d):
                continue
            if mean:
                have = per[per[f"{s}_minus_base"].notna()]
                base = float(have["base"].mean()) if len(have) else float("nan")
            else:
                base = float(r["base"])
            pct = float(r.get(f"paper_{s}_pct", float("nan")))
            rows.append({"variant": r["variant"], "label": r["label"], "state": s, "difference": d,
                         "low": float(r[f"{s}_minus_base_low"]), "high": float(r[f"{s}_minus_base_high"]),
                         "mdd": float(r[f"{s}_minus_base_mdd"]), "verdict": r[f"{s}_verdict"], "base": base,
                         "claimed_relative_pct": -pct, "claimed": -pct / 100.0 * base})
    return pd.DataFrame(rows, columns=["variant", "label", "state", "difference", "low", "high", "mdd", "verdict",
                                       "base", "claimed_relative_pct", "claimed"])


def plot_forest(frame: pd.DataFrame, path: str | Path, *, unit: str = "collisions per 100 test episodes",
                title: str = "Collisions: intention state minus base") -> Path:
    """A forest plot of :func:`forest_frame`: one panel per intention state, one row per variant and
    the mean over variants; each difference to base with its 95 % interval, the paper's claimed
    difference (x) and the band the comparison cannot resolve, +/- its MDD around 0 (grey)."""
    plt = _pyplot()
    labels = list(dict.fromkeys(frame["label"]))
    y_of = {label: float(len(labels) - 1 - i) for i, label in enumerate(labels)}
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.55 * len(labels) + 2.0), sharex=True, sharey=True, squeeze=False)
    for ax, (s, name) in zip(axes[0], FOREST_STATES, strict=True):
        f = frame[frame["state"] == s]
        y = np.array([y_of[label] for label in f["label"]])
        mean = (f["variant"] == "mean").to_numpy()
        mdd = np.nan_to_num(f["mdd"].to_numpy(float))
        ax.barh(y, 2 * mdd, left=-mdd, height=0.7, color="#d5d8dc", label="not resolved: 0 +/- MDD (80 % power)")
        d = f["difference"].to_numpy(float)
        err = np.vstack([np.nan_to_num(d - f["low"].to_numpy(float)), np.nan_to_num(f["high"].to_numpy(float) - d)])
        for sel, marker in ((~mean, "o"), (mean, "D")):
            if sel.any():
                ax.errorbar(d[sel], y[sel], xerr=err[:, sel], fmt=marker, color="black", ecolor="black", capsize=3,
                            markersize=6 if marker == "D" else 5,
                            label="difference, 95 % interval" if marker == "o" or not (~mean).any() else None)
        ax.scatter(f["claimed"].to_numpy(float), y, marker="x", color="#c0392b", s=50, zorder=3,
                   label="the paper's claimed improvement at our base rate")
        ax.use_sticky_edges = False  # the bands' ends get a margin too
        ax.axvline(0.0, color="black", linewidth=0.8)
        if mean.any() and (~mean).any():
            ax.axhline(float(y[mean].max()) + 0.5, color="#7f8c8d", linewidth=0.6, linestyle="--")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(f"difference to base ({unit})", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0][0].set_yticks(list(y_of.values()), labels)
    for label in axes[0][0].get_yticklabels():
        if label.get_text() == "Mean over variants":
            label.set_fontweight("bold")
    handles, names = axes[0][0].get_legend_handles_labels()
    order = sorted(range(len(names)), key=lambda i: (not names[i].startswith("difference"), i))
    fig.legend([handles[i] for i in order], [names[i] for i in order], loc="lower center", ncol=3, fontsize=8,
               frameon=False)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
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
    series: dict[tuple[str, str, str], list[tuple[np.ndarray, np.ndarray]]] = {}
    for d in run_dirs:
        run = read_run(d, model="final") if _has_model(d) else None
        if run is None:
            continue
        log = read_training_log(d)
        for what in ("loss", "score"):
            df = log[["episode", what]].dropna()
            if len(df) >= 2:
                series.setdefault((what, run.state, canonical_variant(run.variant)), []).append(
                    (df["episode"].to_numpy(float), _smooth(df[what].to_numpy(float))))
    plt = _pyplot()
    paths = {}
    for what in ("loss", "score"):
        for state in sorted({k[1] for k in series if k[0] == what},
                            key=lambda s: STATE_MODES.index(s) if s in STATE_MODES else 99):
            fig, ax = plt.subplots(figsize=(7, 4))
            variants = sorted({k[2] for k in series if k[:2] == (what, state)},
                              key=lambda v: variant_names().index(v) if v in variant_names() else 99)
            for v in variants:
                runs = series[(what, state, v)]
                end = min(x[-1] for x, _ in runs)
                start = max(x[0] for x, _ in runs)
                grid = np.linspace(start, end, 200) if end > start else np.array([start])
                ys = np.vstack([np.interp(grid, x, y) for x, y in runs])
                line, = ax.plot(grid, ys.mean(axis=0), label=f"{variant_label(v)} ({len(runs)} seeds)")
                if len(runs) > 1:
                    ax.fill_between(grid, ys.min(axis=0), ys.max(axis=0), color=line.get_color(), alpha=0.2)
            ax.set_xlabel("training episode")
            ax.set_ylabel("TD loss (mean over the episode's updates)" if what == "loss"
                          else "episode score (return)")
            if what == "loss" and all((y > 0).all() for k, runs in series.items() if k[:2] == (what, state)
                                      for _, y in runs):
                ax.set_yscale("log")
            ax.set_title(f"{'Loss' if what == 'loss' else 'Score'} comparison of methods: "
                         f"{state_label(state)}")
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
            fig.tight_layout()
            paths[f"{what}_{state}"] = _save(fig, Path(out_dir) / f"{what}_{state}.png")
    return paths


def _has_model(run_dir: str | Path) -> bool:
    try:
        read_run(run_dir, model="final")
    except (FileNotFoundError, ValueError):
        return False
    return True
