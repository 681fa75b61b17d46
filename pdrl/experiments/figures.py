"""The figures (PNG, Agg backend): collisions per method, and the paper's loss and score curves
from the runs' training logs."""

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
