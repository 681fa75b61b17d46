"""Training of the attention CNN: seeded, deterministic, early stopping on the validation split.

A run directory ``runs/predictor__<dataset>__s<seed>__<time>/`` holds
``config.json``, ``metrics.csv`` (one row per epoch), ``best.pt`` (lowest
validation loss) and ``last.pt``. Rasters are drawn from the compact samples
batch by batch.
"""

from __future__ import annotations

import copy
import csv
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from highd2sumo.atomic import atomic_file
from pdrl.predictor.bev import BevConfig
from pdrl.predictor.checkpoint import save_checkpoint
from pdrl.predictor.dataset import STATE_DIM, DatasetConfig, SampleSet, balance, load_split
from pdrl.predictor.metrics import confusion, per_class
from pdrl.predictor.model import AttentionCNN, ModelConfig, loss_fn


@dataclass(frozen=True)
class PredictorTrainConfig:
    """Training settings."""

    seed: int = 0
    epochs: int = 20
    """Most epochs (also the cosine schedule's length)."""
    batch_size: int = 128
    lr: float = 2e-3
    """Adam learning rate."""
    weight_decay: float = 1e-5
    ttlc_weight: float = 0.5
    """Weight of the TTLC MSE (s^2) against the cross-entropy."""
    patience: int = 5
    """Epochs without a better validation loss before stopping."""
    max_minutes: float = 20.0
    """Wall-clock budget (min); training stops after the epoch that crosses it."""
    threads: int = 2
    """torch CPU threads."""
    bev: BevConfig = field(default_factory=BevConfig)
    c1: int = 8
    """Channels of the first convolution."""
    c2: int = 16
    """Channels of the later convolutions."""
    dim: int = 64
    """Width of the quadrant / target / hidden features."""
    dropout: float = 0.2
    """Dropout on the features before and in the heads' hidden layer."""
    quadrant_pool: tuple[int, int] | None = (2, 3)
    """Max-pool each quadrant to these cells before its projection (None: no pooling)."""
    jitter_x: float = 4.0
    """Training augmentation: the window centre moves by up to this much along the road (m)."""
    jitter_y: float = 0.5
    """Training augmentation: the window centre moves by up to this much across the road (m)."""
    state_inputs: bool = True
    """Join the state vector (dataset.state_vector) to the heads' input (False: the raster only, as in
    the paper)."""
    track_cols: int = 0
    """Track branch (ModelConfig.track_cols): the target's lateral profile per history frame from the
    raster's middle columns (pixels); 0: off."""
    state_hidden: int = 64
    """Encode the state vector with a ReLU layer this wide before joining it (ModelConfig.state_hidden);
    0: join it raw."""
    ema_decay: float = 0.998
    """Keep an exponential moving average of the weights (per optimiser step, this decay); it is what
    is validated, early-stopped on and saved. 0: the raw weights."""
    redraw_lk: bool = True
    """Draw a fresh lane-keep undersample every epoch from all the training split's lane keeping (the
    lane-change samples every epoch, the class balance as before); False: one fixed undersample."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "patience", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"PredictorTrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0 or self.max_minutes <= 0 or self.ttlc_weight < 0:
            raise ValueError("PredictorTrainConfig: lr and max_minutes must be > 0 and ttlc_weight >= 0")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"PredictorTrainConfig.ema_decay must be in [0, 1), got {self.ema_decay}")

    def model_config(self) -> ModelConfig:
        b = self.bev
        return ModelConfig(
            channels=b.channels, rows=b.rows, cols=b.cols, c1=self.c1, c2=self.c2, dim=self.dim,
            patch_rows=round(b.px_per_m_y), patch_cols=round(4 * b.px_per_m_x),
            state_dim=STATE_DIM if self.state_inputs else 0, dropout=self.dropout,
            quadrant_pool=self.quadrant_pool, track_cols=self.track_cols,
            state_hidden=self.state_hidden,
        )  # fmt: skip


def batches(n: int, size: int, rng: np.random.Generator | None):
    order = rng.permutation(n) if rng is not None else np.arange(n)
    for i in range(0, n, size):
        yield order[i : i + size]


def epoch_samples(label: np.ndarray, redraw_lk: bool, rng: np.random.Generator) -> np.ndarray:
    """The training samples of one epoch (sorted indices): all of them, or with ``redraw_lk`` every
    lane-change sample and a fresh lane-keep draw of the balanced size (``dataset.balance``)."""
    if not redraw_lk:
        return np.arange(len(label))
    return balance(label, seed=int(rng.integers(2**31)))


def ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float, step: int) -> None:
    """``ema <- d ema + (1 - d) model`` for every parameter, ``d = min(decay, (1 + step) / (10 +
    step))`` so the first steps' weights do not dominate the average."""
    d = min(decay, (1.0 + step) / (10.0 + step))
    with torch.no_grad():
        for pe, p in zip(ema.parameters(), model.parameters(), strict=True):
            pe.lerp_(p, 1.0 - d)


def predict(
    model: AttentionCNN, ss: SampleSet, bev: BevConfig, batch_size: int = 256, progress: bool = False
):
    """Probabilities (n, 3), TTLC (n,) for every sample."""
    model.eval()
    probs, ttlcs = [], []
    with torch.inference_mode():
        for idx in tqdm(
            list(batches(len(ss), batch_size, None)), disable=not progress, desc="predict", leave=False
        ):
            st = torch.from_numpy(ss.state(idx)) if model.cfg.state_dim else None
            logits, tp, _ = model(torch.from_numpy(ss.bev(idx, bev)), st)
            probs.append(torch.softmax(logits, dim=1).numpy())
            ttlcs.append(tp.numpy())
    if not probs:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
    return np.concatenate(probs), np.concatenate(ttlcs)


def _evaluate_loss(model, ss: SampleSet, cfg: PredictorTrainConfig) -> dict:
    prob, tp = predict(model, ss, cfg.bev)
    label = torch.from_numpy(ss.label)
    ttlc = torch.from_numpy(np.nan_to_num(ss.ttlc))
    logp = torch.log(torch.from_numpy(prob).clamp_min(1e-12))
    ce = float(torch.nn.functional.nll_loss(logp, label))
    lc = ss.label != 0
    mse = float(np.mean((tp[lc] - ss.ttlc[lc]) ** 2)) if lc.any() else 0.0
    f1 = float(per_class(confusion(ss.label, prob.argmax(axis=1)))["f1"].mean())
    _ = ttlc
    return {"loss": ce + cfg.ttlc_weight * mse, "ce": ce, "ttlc_rmse": float(np.sqrt(mse)), "f1": f1,
            "accuracy": float((prob.argmax(axis=1) == ss.label).mean())}  # fmt: skip


def run_dir_for(dataset: str, seed: int, runs: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return Path(runs) / f"predictor__{dataset}__s{seed}__{stamp}"


def train(
    cfg: PredictorTrainConfig,
    *,
    config: str | Path = "synthetic",
    root: Path | None = None,
    run_dir: Path | None = None,
    runs: Path = Path("runs"),
    progress: bool = True,
    train_set: SampleSet | None = None,
    val_set: SampleSet | None = None,
) -> Path:
    """Train and return the run directory (``best.pt`` in it)."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    torch.use_deterministic_algorithms(True)
    dcfg = DatasetConfig(frames=cfg.bev.frames, seed=cfg.seed)
    # with redraw_lk the whole training split (every lane-keep sample); each epoch balances a draw
    tdcfg = replace(dcfg, balance=False) if cfg.redraw_lk else dcfg
    tr = (
        train_set
        if train_set is not None
        else load_split(config, "train", root=root, dcfg=tdcfg, verbose=progress)
    )
    va = (
        val_set
        if val_set is not None
        else load_split(config, "validation", root=root, dcfg=dcfg, verbose=progress)
    )
    if len(tr) == 0 or len(va) == 0:
        raise ValueError(f"no samples: train {len(tr)}, validation {len(va)}")
    name = Path(config).stem if str(config).endswith(".toml") else str(config)
    run_dir = Path(run_dir) if run_dir is not None else run_dir_for(name, cfg.seed, runs)
    run_dir.mkdir(parents=True, exist_ok=True)
    with atomic_file(run_dir / "config.json") as fh:
        json.dump({"config": str(config), "train": {**asdict(cfg)}, "train_counts": tr.class_counts().tolist(),
                   "validation_counts": va.class_counts().tolist()}, fh, indent=1)  # fmt: skip
    model = AttentionCNN(cfg.model_config())
    # the weights validated and saved: an EMA copy (ema_decay > 0) or the trained model itself
    ema = copy.deepcopy(model) if cfg.ema_decay > 0 else model
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
    rng = np.random.default_rng(cfg.seed)
    label = torch.from_numpy(tr.label)
    ttlc = torch.from_numpy(np.nan_to_num(tr.ttlc))
    buf = np.zeros((cfg.batch_size, *cfg.bev.shape), dtype=np.float32)
    best, since_best, rows, steps = np.inf, 0, [], 0
    t0 = time.monotonic()
    for epoch in range(1, cfg.epochs + 1):
        model.train()
        tot, nb = 0.0, 0
        pool = epoch_samples(tr.label, cfg.redraw_lk, rng)
        bar = tqdm(
            [pool[b] for b in batches(pool.size, cfg.batch_size, rng)],
            disable=not progress,
            desc=f"epoch {epoch}",
            leave=False,
        )
        for idx in bar:
            shift = np.stack([rng.uniform(-cfg.jitter_x, cfg.jitter_x, idx.size),
                              rng.uniform(-cfg.jitter_y, cfg.jitter_y, idx.size)], axis=1)  # fmt: skip
            x = torch.from_numpy(tr.bev(idx, cfg.bev, out=buf[: idx.size], shift=shift))
            bi = torch.from_numpy(idx)
            st = torch.from_numpy(tr.state(idx)) if model.cfg.state_dim else None
            logits, tp, _ = model(x, st)
            loss, _, _ = loss_fn(logits, tp, label[bi], ttlc[bi], cfg.ttlc_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if ema is not model:
                steps += 1
                ema_update(ema, model, cfg.ema_decay, steps)
            tot, nb = tot + loss.detach().item(), nb + 1
            bar.set_postfix(loss=f"{tot / nb:.3f}")
        sched.step()
        val = _evaluate_loss(ema, va, cfg)
        elapsed = time.monotonic() - t0
        row = {"epoch": epoch, "train_loss": tot / max(nb, 1), **{f"val_{k}": v for k, v in val.items()},
               "minutes": elapsed / 60}  # fmt: skip
        rows.append(row)
        improved = val["loss"] < best
        if improved:
            best, since_best = val["loss"], 0
            save_checkpoint(
                run_dir / "best.pt", ema, cfg, {"epoch": epoch, "validation": val, "config": str(config)}
            )
        else:
            since_best += 1
        save_checkpoint(
            run_dir / "last.pt", ema, cfg, {"epoch": epoch, "validation": val, "config": str(config)}
        )
        with atomic_file(run_dir / "metrics.csv") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        if progress:
            print(f"epoch {epoch}: train {row['train_loss']:.3f}  val loss {val['loss']:.3f}  F1 {val['f1']:.3f}  "
                  f"TTLC RMSE {val['ttlc_rmse']:.2f} s  ({elapsed / 60:.1f} min){'  *' if improved else ''}")  # fmt: skip
        if since_best >= cfg.patience or elapsed > cfg.max_minutes * 60:
            break
    return run_dir
