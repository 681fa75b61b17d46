"""``pdrl predictor train|evaluate``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pdrl.predictor.bev import BevConfig
from pdrl.predictor.train import PredictorTrainConfig


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pdrl predictor", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    d = PredictorTrainConfig()
    t = sub.add_parser("train", help="train the attention CNN (early stopping on the validation split)")
    t.add_argument(
        "--config", default="synthetic", help="scenario config name or TOML path (default: synthetic)"
    )
    t.add_argument("--seed", type=int, default=d.seed)
    t.add_argument("--epochs", type=int, default=d.epochs)
    t.add_argument("--batch-size", type=int, default=d.batch_size)
    t.add_argument("--lr", type=float, default=d.lr)
    t.add_argument("--ttlc-weight", type=float, default=d.ttlc_weight)
    t.add_argument("--patience", type=int, default=d.patience)
    t.add_argument("--max-minutes", type=float, default=d.max_minutes, help="wall-clock budget (min)")
    t.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    t.add_argument("--c1", type=int, default=d.c1)
    t.add_argument("--c2", type=int, default=d.c2)
    b = BevConfig()
    t.add_argument("--behind", type=float, default=b.behind, help="raster window behind the target (m)")
    t.add_argument("--ahead", type=float, default=b.ahead, help="raster window ahead of the target (m)")
    t.add_argument("--half-width", type=float, default=b.half_width, help="raster half-width across (m)")
    t.add_argument("--px-per-m-y", type=float, default=b.px_per_m_y, help="raster pixels per metre across")
    t.add_argument("--dropout", type=float, default=d.dropout)
    t.add_argument("--weight-decay", type=float, default=d.weight_decay)
    t.add_argument("--jitter-x", type=float, default=d.jitter_x, help="augmentation along the road (m)")
    t.add_argument("--jitter-y", type=float, default=d.jitter_y, help="augmentation across the road (m)")
    t.add_argument("--state-inputs", action=argparse.BooleanOptionalAction, default=d.state_inputs,
                   help="join the state vector (the MLP baseline's inputs) to the heads' input; "
                        "--no-state-inputs: the raster only, as in the paper")  # fmt: skip
    t.add_argument("--track-cols", type=int, default=d.track_cols,
                   help="track branch: the target's lateral profile per frame from this many middle "
                        "raster columns (0: off)")  # fmt: skip
    t.add_argument("--state-hidden", type=int, default=d.state_hidden,
                   help="encode the state vector with a ReLU layer this wide before joining it (0: raw)")
    t.add_argument("--ema-decay", type=float, default=d.ema_decay,
                   help="validate and save an exponential moving average of the weights (decay per step; "
                        "0: the raw weights)")  # fmt: skip
    t.add_argument("--redraw-lk", action=argparse.BooleanOptionalAction, default=d.redraw_lk,
                   help="a fresh lane-keep undersample of the training split every epoch")
    t.add_argument("--runs", type=Path, default=Path("runs"), help="parent of the run directory")
    t.add_argument("--run-dir", type=Path, default=None, help="exact run directory (default: a new one)")
    t.add_argument("--evaluate", action="store_true", help="evaluate best.pt on the test split afterwards")
    t.add_argument("--quiet", action="store_true")
    e = sub.add_parser("evaluate", help="test-split report of a checkpoint next to the two baselines")
    e.add_argument("checkpoint", type=Path, help="best.pt of a run (or a run directory)")
    e.add_argument("--config", default=None, help="scenario config (default: the one it was trained on)")
    e.add_argument("--split", default="test")
    e.add_argument("--out", type=Path, default=None, help="output folder (default: <run>/eval_<split>)")
    e.add_argument("--threads", type=int, default=2)
    e.add_argument("--quiet", action="store_true")
    return p


def _print_rows(rows) -> None:
    print(f"{'method':<36} {'acc':>6} {'F1':>6} {'AUC':>6} {'RMSE':>6} {'early':>6}")
    for r in rows:
        print(f"{r['method']:<36} {r['accuracy']:6.3f} {r['f1_macro']:6.3f} {r['auc']:6.3f} "
              f"{r['ttlc_rmse']:6.2f} {r['early_s']:6.2f}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    from pdrl.paths import project_root
    from pdrl.predictor.evaluate import evaluate
    from pdrl.predictor.train import train

    root = project_root()
    if args.cmd == "train":
        cfg = PredictorTrainConfig(
            seed=args.seed, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, ttlc_weight=args.ttlc_weight,
            patience=args.patience, max_minutes=args.max_minutes, threads=args.threads,
            bev=BevConfig(behind=args.behind, ahead=args.ahead, half_width=args.half_width, px_per_m_y=args.px_per_m_y),
            c1=args.c1, c2=args.c2, state_inputs=args.state_inputs, dropout=args.dropout,
            weight_decay=args.weight_decay, jitter_x=args.jitter_x, jitter_y=args.jitter_y,
            ema_decay=args.ema_decay, redraw_lk=args.redraw_lk, track_cols=args.track_cols,
            state_hidden=args.state_hidden,
        )  # fmt: skip
        runs = args.runs if args.runs.is_absolute() else root / args.runs
        run_dir = train(
            cfg, config=args.config, root=root, run_dir=args.run_dir, runs=runs, progress=not args.quiet
        )
        print(f"run: {run_dir}  (best checkpoint: {run_dir / 'best.pt'})")
        if args.evaluate:
            out, rows = evaluate(
                run_dir / "best.pt", root=root, threads=args.threads, progress=not args.quiet
            )
            _print_rows(rows)
            print(f"report: {out / 'report.md'}")
        return 0
    ckpt = args.checkpoint / "best.pt" if args.checkpoint.is_dir() else args.checkpoint
    out, rows = evaluate(ckpt, config=args.config, split=args.split, root=root, out=args.out, threads=args.threads,
                         progress=not args.quiet)  # fmt: skip
    _print_rows(rows)
    print(f"report: {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
