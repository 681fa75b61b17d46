"""Evaluation of a trained predictor on the test split, next to the two baselines.

Writes ``report.md``, ``metrics.csv`` (one row per method), ``confusion.png``
(one matrix per method) and ``ttlc_error.png`` (TTLC RMSE against the true
TTLC, per method) into the output folder (default ``<run>/eval_<split>/``).
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np
import torch

from highd2sumo.atomic import atomic_file, atomic_path
from pdrl.predictor.baselines import Kinematic, StateMLP
from pdrl.predictor.checkpoint import load_checkpoint
from pdrl.predictor.dataset import CLASSES, DatasetConfig, SampleSet, load_split
from pdrl.predictor.metrics import summary
from pdrl.predictor.train import predict

COLUMNS = (
    "method", "samples", "accuracy", "f1_macro", "auc", "ttlc_rmse", "early_s", "recognised", "events",
    *[f"{m}_{c}" for c in CLASSES for m in ("precision", "recall", "f1")],
)  # fmt: skip


def event_ids(ss: SampleSet, frame_rate: int = 25) -> np.ndarray:
    """One id per lane change: (scene, track, frame of the lane-index change)."""
    g = ss.frame + np.rint(np.nan_to_num(ss.ttlc) * frame_rate).astype(np.int64)
    return (ss.scene * 1_000_000 + ss.track.astype(np.int64)) * 10_000_000 + g


def evaluate(
    checkpoint: str | Path,
    *,
    config: str | Path | None = None,
    split: str = "test",
    root: Path | None = None,
    out: Path | None = None,
    threads: int = 2,
    progress: bool = True,
    sets: dict[str, SampleSet] | None = None,
) -> tuple[Path, list[dict]]:
    """Evaluate ``checkpoint`` and the baselines on ``split``; returns (output folder, rows)."""
    torch.set_num_threads(threads)
    model, bev, payload = load_checkpoint(checkpoint)
    config = config if config is not None else payload.get("config", "synthetic")
    seed = int(payload.get("train", {}).get("seed", 0))
    dcfg = DatasetConfig(frames=bev.frames, seed=seed)
    sets = dict(sets or {})
    for name in ("train", "validation", split):
        if name not in sets:
            sets[name] = load_split(config, name, root=root, dcfg=dcfg, verbose=progress)
    test = sets[split]
    if len(test) == 0:
        raise ValueError(f"the {split} split has no samples")
    events = event_ids(test)
    results: list[tuple[str, np.ndarray, np.ndarray, float]] = []
    t = time.perf_counter()
    prob, tp = predict(model, test, bev, progress=progress)
    name = "attention-cnn" + (" + state" if model.cfg.state_dim else "")
    results.append((name, prob, tp, time.perf_counter() - t))
    kin = Kinematic().fit(sets["train"])
    t = time.perf_counter()
    p, q = kin.predict(test)
    results.append((f"kinematic (dead band {kin.dead_band:g} m/s)", p, q, time.perf_counter() - t))
    mlp = StateMLP(seed=seed).fit(sets["train"], sets["validation"])
    t = time.perf_counter()
    p, q = mlp.predict(test)
    results.append(("state-mlp", p, q, time.perf_counter() - t))

    rows, cms = [], []
    for name, p, q, _ in results:
        s = summary(p, q, test.label, test.ttlc, events)
        cms.append(s.pop("confusion"))
        rows.append({"method": name, **s})
    out = Path(out) if out is not None else Path(checkpoint).parent / f"eval_{split}"
    out.mkdir(parents=True, exist_ok=True)
    with atomic_file(out / "metrics.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=list(COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    _plot_confusions(out / "confusion.png", [r["method"] for r in rows], cms)
    _plot_ttlc(out / "ttlc_error.png", results, test)
    _write_report(out / "report.md", checkpoint, config, split, test, rows, payload)
    return out, rows


def _plot_confusions(path: Path, names: list[str], cms: list[np.ndarray]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cms), figsize=(4 * len(cms), 3.8))
    for ax, name, cm in zip(np.atleast_1d(axes), names, cms, strict=True):
        norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
        ax.imshow(norm, vmin=0, vmax=1, cmap="Blues")
        for i in range(cm.shape[0]):
            for j in range(cm.shape[1]):
                ax.text(j, i, f"{norm[i, j]:.2f}\n({cm[i, j]})", ha="center", va="center",
                        color="white" if norm[i, j] > 0.5 else "black", fontsize=8)  # fmt: skip
        ax.set_xticks(range(3), CLASSES)
        ax.set_yticks(range(3), CLASSES)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(name, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def _plot_ttlc(path: Path, results, test: SampleSet) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lc = test.label != 0
    bins = np.arange(0.0, 5.01, 0.5)
    centre = 0.5 * (bins[1:] + bins[:-1])
    fig, ax = plt.subplots(figsize=(6, 3.8))
    which = np.clip(np.digitize(test.ttlc[lc], bins) - 1, 0, centre.size - 1)
    for name, _, q, _ in results:
        err = q[lc] - test.ttlc[lc]
        rmse = [
            np.sqrt(np.mean(err[which == b] ** 2)) if (which == b).any() else np.nan
            for b in range(centre.size)
        ]
        ax.plot(centre, rmse, marker="o", label=name)
    ax.set_xlabel("true TTLC (s)")
    ax.set_ylabel("TTLC RMSE (s)")
    ax.set_title("TTLC error on lane-change samples")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def _write_report(path, checkpoint, config, split, test, rows, payload) -> None:
    counts = test.class_counts()
    lines = [
        f"# Predictor evaluation: {split} split",
        "",
        f"- checkpoint: `{checkpoint}` (epoch {payload.get('epoch')})",
        f"- scenario config: `{config}`; scenes: {', '.join(test.scene_names)}",
        f"- samples: {len(test)} ({', '.join(f'{c} {n}' for c, n in zip(CLASSES, counts, strict=True))}),"
        " lane keeping undersampled to balance the classes",
        "- F1: macro mean over the three classes; AUC: one-vs-rest, macro; TTLC RMSE over lane-change samples;",
        "  early: mean time before the lane change from which the class stays right (s), over lane changes;",
        "  recognised: share of lane changes classified right at the last sample before the change",
        "",
        "| method | accuracy | F1 | AUC | TTLC RMSE (s) | early (s) | recognised |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['accuracy']:.3f} | {r['f1_macro']:.3f} | {r['auc']:.3f} | "
            f"{r['ttlc_rmse']:.3f} | {r['early_s']:.2f} | {r['recognised']:.2f} |"
        )
    lines += ["", "Per class (precision / recall / F1):", "", "| method | " + " | ".join(CLASSES) + " |",
              "|---|" + "---|" * len(CLASSES)]  # fmt: skip
    for r in rows:
        cells = [f"{r[f'precision_{c}']:.3f} / {r[f'recall_{c}']:.3f} / {r[f'f1_{c}']:.3f}" for c in CLASSES]
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    lines += ["", "![confusion](confusion.png)", "", "![ttlc error](ttlc_error.png)", ""]
    with atomic_file(path) as fh:
        fh.write("\n".join(lines))
