"""How much of the predictor's label is predictable from observation windows of different lengths.

Issue #5's attention CNN (2 s bird's-eye history) ties a small MLP on the current 23-number state
vector. This benchmark asks whether a longer look back holds more information: the same MLP
(``pdrl.predictor.baselines.StateMLP``: architecture, loss, 60 epochs, best validation epoch) is
trained on the state vector (``pdrl.predictor.dataset.state_vector``, neighbours re-selected at each
instant) of the last ``H * 5 + 1`` instants, concatenated oldest first, for each window H (s).
With ``--relative`` each older instant also gets the target's displacement from its newest
position, (x - x_newest) / 100 m and y - y_newest (m). ``--stride`` thins the window to fewer
instants, ``--older target`` keeps only the target's own numbers at the older instants (both
narrow the input of long windows). H = 0 is the plain state MLP.

Every window is evaluated on ONE sample set: the ``[splits.predictor]`` splits of the scenario
config, restricted to samples whose target has a full history of the longest window, lane keeping
undersampled (seed ``--sample-seed``) to balance the classes as the project does. Model seeds
vary only the MLP's initialisation and batch order. Metrics from ``pdrl.predictor.metrics``;
accuracy per true-TTLC bin is the share of lane-change samples of that bin classified right, LK
the share of lane-keep samples classified right. ``--train-longest 2`` is a control: training and
validation samples need only a 2 s history (2.7 times as many), the test set stays the same.
Results: ``runs/ceiling/ceiling-L<longest>[-T<train>]-s<stride>-<older>[-rel].{csv,md}`` (per
seed, then mean and spread over the seeds). About 1.5 min CPU for the first command:

    PYTHONPATH=. nice -n 10 python benchmarks/predictor_ceiling.py \
        --windows 0 1 2 4 6 8 --seeds 0 1 --relative
    # narrower long windows: one instant a second, neighbours only at the newest instant
    ... --windows 0 1 2 4 6 8 --stride 1 --older target --relative
    # control: the same 8 s test set, models trained on every sample with a 2 s history
    ... --windows 0 1 2 --longest 8 --train-longest 2 --stride 1 --older target --relative
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from highd2sumo.atomic import atomic_file  # noqa: E402
from highd2sumo.splits import load_config  # noqa: E402
from pdrl.paths import project_root  # noqa: E402
from pdrl.predictor.baselines import StateMLP  # noqa: E402
from pdrl.predictor.dataset import (  # noqa: E402
    CLASSES,
    LK,
    STATE_DIM,
    DatasetConfig,
    SampleSet,
    build_samples,
    scenes_of_split,
    state_vector,
)
from pdrl.predictor.evaluate import event_ids  # noqa: E402
from pdrl.predictor.metrics import summary  # noqa: E402

RATE = 5
"""Sample instants per second (25 Hz recordings, step 5)."""
SPLITS = {"train": 0, "validation": 1, "test": 2}
"""Split -> undersampling seed offset, as ``dataset.load_split``."""
TTLC_BINS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
"""Edges (s) of the true-TTLC bins of the per-bin accuracy; the last bin includes 5 s."""
TARGET_DIM = 5
"""The target's own numbers at the head of the state vector (the rest are the six neighbours)."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="synthetic", help="scenario config name or path (default: synthetic)")
    p.add_argument(
        "--windows",
        type=float,
        nargs="+",
        default=[0, 2, 4, 6, 8],
        help="observation windows H in s; each uses the last H*5+1 instants (default: 0 2 4 6 8)",
    )
    p.add_argument(
        "--longest",
        type=float,
        default=None,
        help="history (s) every sample's target must have; default: the longest window",
    )
    p.add_argument(
        "--train-longest",
        type=float,
        default=None,
        help="history (s) the training and validation samples must have (a control: more training samples "
        "for short windows); the test samples keep --longest; default: --longest",
    )
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="MLP seeds (default: 0 1)")
    p.add_argument(
        "--sample-seed",
        type=int,
        default=0,
        help="seed of the lane-keep undersampling, shared by all windows and seeds (default: 0)",
    )
    p.add_argument(
        "--relative",
        action="store_true",
        help="also give each older instant the target's (x, y) displacement from its newest position",
    )
    p.add_argument(
        "--stride",
        type=float,
        default=1 / RATE,
        help="time (s) between the instants a window uses: newest, newest - stride, ... (default: 0.2, all)",
    )
    p.add_argument(
        "--older",
        choices=("state", "target"),
        default="state",
        help="what each older instant gives: the full state vector, or only the target's own first 5 "
        "numbers (lane offset, lateral speed, speed, lane flags); the newest always gives all 23",
    )
    p.add_argument("--epochs", type=int, default=60, help="MLP epochs (StateMLP default: 60)")
    p.add_argument(
        "--out", type=Path, default=Path("runs/ceiling"), help="output folder (default: runs/ceiling)"
    )
    a = p.parse_args(argv)
    if any(h < 0 for h in a.windows) or any(abs(h * RATE - round(h * RATE)) > 1e-9 for h in a.windows):
        p.error(f"--windows must be >= 0 and multiples of {1 / RATE:g} s, got {a.windows}")
    k = a.stride * RATE
    if (
        k < 1 - 1e-9
        or abs(k - round(k)) > 1e-9
        or any(abs(h / a.stride - round(h / a.stride)) > 1e-9 for h in a.windows)
    ):
        p.error(f"--stride must be a multiple of {1 / RATE:g} s dividing every window, got {a.stride}")
    a.longest = max(a.windows) if a.longest is None else a.longest
    if a.longest < max(a.windows):
        p.error(f"--longest {a.longest} s is shorter than the longest window {max(a.windows)} s")
    a.train_longest = a.longest if a.train_longest is None else a.train_longest
    if a.train_longest < max(a.windows):
        p.error(f"--train-longest {a.train_longest} s is shorter than the longest window {max(a.windows)} s")
    return a


def state_at(ss: SampleSet, col: int) -> np.ndarray:
    """The state vector of every sample at history instant ``col`` of ``ss.rows`` (as SampleSet.state
    does for the newest), float32 (N, STATE_DIM)."""
    t = ss.rows[:, col]
    gframes = np.searchsorted(ss.frame_start, t, side="right") - 1
    rows, owner = ss._frame_rows(gframes)
    return state_vector(
        tx=ss.x[t], ty=ss.y[t], tspeed=ss.speed[t], tvy=ss.vy[t], tlane=ss.lane[t],
        lanes=ss.lanes, owner=owner, is_target=rows == t[owner],
        x=ss.x[rows], speed=ss.speed[rows], lane=ss.lane[rows],
    )  # fmt: skip


class Windowed:
    """A sample set seen through a window: what ``StateMLP`` reads (``state()``, ``label``, ``ttlc``)."""

    def __init__(
        self,
        ss: SampleSet,
        states: list[np.ndarray],
        window: float,
        stride: float,
        relative: bool,
        older: str,
    ) -> None:
        k = round(stride * RATE)
        n = round(window / stride) + 1
        F = ss.rows.shape[1]
        cols = range(F - 1 - k * (n - 1), F, k)
        width = STATE_DIM if older == "state" else TARGET_DIM
        parts = [states[c][:, :width] for c in cols[:-1]] + [states[F - 1]]
        if relative and n > 1:
            new = ss.rows[:, -1]
            for c in cols[:-1]:
                old = ss.rows[:, c]
                parts.append(((ss.x[old] - ss.x[new]) / 100.0)[:, None])
                parts.append((ss.y[old] - ss.y[new])[:, None])
        self.x = np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=np.float32)
        self.label, self.ttlc = ss.label, ss.ttlc

    def state(self) -> np.ndarray:
        return self.x

    def __len__(self) -> int:
        return int(self.label.size)


def bin_accuracy(pred: np.ndarray, label: np.ndarray, ttlc: np.ndarray) -> dict[str, float]:
    """Share classified right per true-TTLC bin (lane changes) and on lane keeping."""
    ok = pred == label
    lc = label != LK
    out = {}
    for lo, hi in zip(TTLC_BINS[:-1], TTLC_BINS[1:], strict=True):
        m = lc & (ttlc >= lo) & ((ttlc < hi) | (hi == TTLC_BINS[-1]))
        out[f"acc_{lo:g}-{hi:g}s"] = float(ok[m].mean()) if m.any() else float("nan")
    out["acc_LK"] = float(ok[~lc].mean()) if (~lc).any() else float("nan")
    return out


def main(argv: list[str] | None = None) -> None:
    a = parse_args(argv)
    torch.set_num_threads(1)
    root = project_root()
    cfg = load_config(a.config, base=root)
    history = {"train": a.train_longest, "validation": a.train_longest, "test": a.longest}
    print(f"samples: targets with a full history of {a.longest:g} s (test), {a.train_longest:g} s (train, "
          f"validation), lane keeping undersampled (seed {a.sample_seed})")  # fmt: skip
    sets: dict[str, SampleSet] = {}
    for split, offset in SPLITS.items():
        scenes = scenes_of_split(cfg.scenario_dir, cfg.split("predictor", split))
        dcfg = DatasetConfig(
            frames=round(history[split] * RATE) + 1, step=5, balance=True, seed=a.sample_seed
        )
        ss = build_samples(scenes, dcfg, split_seed=offset)
        sets[split] = ss
        counts = ", ".join(f"{c} {n}" for c, n in zip(CLASSES, ss.class_counts(), strict=True))
        print(f"  {split:<10} {len(ss):>6} samples ({counts}) from {len(scenes)} scenes")
    # the state vector at every history instant, once per split (the windows slice it)
    need = round(max(a.windows) * RATE) + 1
    states = {}
    for s, ss in sets.items():
        F = ss.rows.shape[1]
        states[s] = [None] * (F - need) + [state_at(ss, c) for c in range(F - need, F)]
    events = event_ids(sets["test"])
    test = sets["test"]

    rows = []
    jobs = [(h, s) for h in a.windows for s in a.seeds]
    bar = tqdm(jobs, desc="fits", unit="fit")
    for h, seed in bar:
        bar.set_postfix(window=f"{h:g}s", seed=seed)
        view = {s: Windowed(ss, states[s], h, a.stride, a.relative, a.older) for s, ss in sets.items()}
        t0 = time.process_time()
        mlp = StateMLP(seed=seed, epochs=a.epochs).fit(view["train"], view["validation"])
        fit_s = time.process_time() - t0
        prob, tp = mlp.predict(view["test"])
        m = summary(prob, tp, test.label, test.ttlc, events)
        rows.append({
            "window_s": h, "seed": seed, "inputs": view["test"].x.shape[1],
            "accuracy": m["accuracy"], "f1_macro": m["f1_macro"], "auc": m["auc"], "ttlc_rmse": m["ttlc_rmse"],
            "early_s": m["early_s"], **bin_accuracy(prob.argmax(axis=1), test.label, test.ttlc), "fit_cpu_s": fit_s,
        })  # fmt: skip
        tqdm.write(
            f"  H={h:g} s seed {seed}: F1 {m['f1_macro']:.3f}, RMSE {m['ttlc_rmse']:.3f} s ({fit_s:.0f} s CPU)"
        )

    a.out.mkdir(parents=True, exist_ok=True)
    train_tag = "" if a.train_longest == a.longest else f"-T{a.train_longest:g}"
    tag = f"ceiling-L{a.longest:g}{train_tag}-s{a.stride:g}-{a.older}{'-rel' if a.relative else ''}"
    with atomic_file(a.out / f"{tag}.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    md = markdown(rows, a, {s: ss.class_counts() for s, ss in sets.items()})
    with atomic_file(a.out / f"{tag}.md") as fh:
        fh.write(md)
    print()
    print(md)
    print(f"written: {a.out / tag}.csv, .md")


def markdown(rows: list[dict], a: argparse.Namespace, counts: dict[str, np.ndarray]) -> str:
    bins = [k for k in rows[0] if k.startswith("acc_")]
    lines = [
        f"Windows on one sample set: targets with a full {a.longest:g} s history "
        f"({a.train_longest:g} s for training and validation); "
        + "; ".join(
            f"{s} {int(c.sum())} ({'/'.join(str(int(n)) for n in c)} LK/RLC/LLC)" for s, c in counts.items()
        )
        + f". Instants every {a.stride:g} s; older instants give: {a.older}"
        + f"; relative displacement features: {'yes' if a.relative else 'no'}.",
        "",
        "| window (s) | seed | inputs | accuracy | macro F1 | AUC | TTLC RMSE (s) | early (s) | "
        + " | ".join(b.removeprefix("acc_") for b in bins)
        + " |",
        "|" + "---|" * (8 + len(bins)),
    ]
    for r in rows:
        lines.append(
            f"| {r['window_s']:g} | {r['seed']} | {r['inputs']} | {r['accuracy']:.3f} | {r['f1_macro']:.3f} | "
            f"{r['auc']:.3f} | {r['ttlc_rmse']:.3f} | {r['early_s']:.2f} | "
            + " | ".join(f"{r[b]:.3f}" for b in bins)
            + " |"
        )
    lines += ["", summary_table(rows, bins)]
    return "\n".join(lines) + "\n"


def summary_table(rows: list[dict], bins: list[str]) -> str:
    """Per window, mean (and standard deviation over seeds) of F1 and RMSE, F1 against the first window."""
    windows = sorted({r["window_s"] for r in rows})
    by = {h: [r for r in rows if r["window_s"] == h] for h in windows}
    mean = {
        h: {k: float(np.mean([r[k] for r in rs])) for k in ("f1_macro", "ttlc_rmse", *bins)}
        for h, rs in by.items()
    }
    sd = {
        h: {k: float(np.std([r[k] for r in rs])) for k in ("f1_macro", "ttlc_rmse")} for h, rs in by.items()
    }
    ref = mean[windows[0]]["f1_macro"]
    lines = [
        f"Mean over seeds ({', '.join(str(r['seed']) for r in by[windows[0]])}; +- population standard deviation):",
        "",
        f"| window (s) | macro F1 | F1 - F1(H={windows[0]:g}) | TTLC RMSE (s) | "
        + " | ".join(b.removeprefix("acc_") for b in bins)
        + " |",
        "|" + "---|" * (4 + len(bins)),
    ]
    for h in windows:
        m = mean[h]
        lines.append(
            f"| {h:g} | {m['f1_macro']:.3f} +- {sd[h]['f1_macro']:.3f} | {m['f1_macro'] - ref:+.3f} | "
            f"{m['ttlc_rmse']:.3f} +- {sd[h]['ttlc_rmse']:.3f} | "
            + " | ".join(f"{m[b]:.3f}" for b in bins)
            + " |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
