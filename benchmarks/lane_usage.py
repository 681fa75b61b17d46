"""What one driver parameter does to the synthetic traffic's lane use (and to what must stay).

Generates a small synthetic dataset with some of ``highd2sumo.synth``'s constants
overridden, then prints the lane-use figures of ``highd2sumo stats`` beside the
HighD-like traffic figures (headways, cut-ins, speeds, lane changes, overlaps):

    PYTHONPATH=. python benchmarks/lane_usage.py --recordings 6 --minutes 10 --seed 2026 \\
        --set 'CAR_KEEP_RIGHT=(0.2, 0.9)' --set 'CAR_KEEP_RIGHT_ACCEPTANCE=(2.0, 10.0)'

Each ``--set NAME=VALUE`` is a Python literal assigned to ``synth.NAME`` in every worker.
Recordings run in parallel (``--workers``); one line of figures per call, ``--csv`` appends it.
"""

from __future__ import annotations

import argparse
import ast
import csv
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from highd2sumo import stats, synth


def _apply(overrides: dict) -> None:
    for name, value in overrides.items():
        if not hasattr(synth, name):
            raise SystemExit(f"lane_usage: synth has no constant {name}")
        setattr(synth, name, value)


def _one(job: tuple[str, int, float, int, dict]) -> int:
    out, recording, minutes, seed, overrides = job
    _apply(overrides)
    synth.generate(out, [recording], minutes, seed, force=True)
    return recording


def parse_set(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"lane_usage: --set wants NAME=VALUE, got {item!r}")
        out[name.strip()] = ast.literal_eval(value.strip())
    return out


def figures(root: Path) -> dict[str, float]:
    """The lane-use and HighD-like traffic figures of a generated folder."""
    parts, total = stats.summarise(root)
    use = stats.lane_use_summary(total.lane_use, 3)
    u = total.lane_use
    out: dict[str, float] = {
        "intervals": use.intervals,
        "low_left_%": 100 * use.low_left,
        "low_right_%": 100 * use.low_right,
        "rank_flow_left": use.rank_flow_left,
        "peak5": use.peak5,
    }
    for lo, hi in zip(stats.FLOW_CLASSES, stats.FLOW_CLASSES[1:], strict=False):
        sel = u[(u["flow"] >= lo) & (u["flow"] < hi)]
        out[f"left_%_{lo:.0f}"] = 100 * float(sel["share_2"].mean()) if len(sel) else float("nan")
        out[f"right_%_{lo:.0f}"] = 100 * float(sel["share_0"].mean()) if len(sel) else float("nan")
    car = total.speed["Car"]
    lanes = stats.lane_mean_speeds(total) * 3.6
    out.update(
        {
            "thw_mode": stats.histogram_mode(total.thw, stats.THW_BIN),
            "thw_<1_%": 100 * stats.share_below(total.thw, 1.0),
            "cut_median": float(np.median(total.cut_thw)) if len(total.cut_thw) else float("nan"),
            "cut_<0.5_%": 100 * stats.share_below(total.cut_thw, 0.5),
            "car_kmh": float(car.mean() * 3.6),
            "lane_kmh_r": lanes[0],
            "lane_kmh_m": lanes[1],
            "lane_kmh_l": lanes[2],
            "complete_lc_per_100": 100 * len(total.lc_durations) / total.vehicles,
            "vehicles": total.vehicles,
        }
    )
    import pandas as pd

    from highd2sumo import schema

    out["overlaps"] = sum(
        synth.overlapping_pairs(pd.read_csv(schema.recording_files(root, int(p.name))["tracks"], engine="pyarrow"))
        for p in parts
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", default="1,2,4,6,8,10", help="recording numbers, comma-separated")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--label", default="", help="name of this line in the output")
    ap.add_argument("--csv", type=Path, help="append the figures to this CSV file")
    ap.add_argument("--keep", type=Path, help="generate into this folder (kept) instead of a temporary one")
    args = ap.parse_args(argv)
    overrides = parse_set(args.set)
    numbers = [int(r) for r in args.recordings.split(",")]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="lane-usage-") as tmp:
        root = args.keep or Path(tmp)
        jobs = [(str(root), r, args.minutes, args.seed, overrides) for r in numbers]
        with mp.get_context("spawn").Pool(args.workers) as pool:
            list(pool.imap_unordered(_one, jobs))
        fig = figures(root)
    fig["seconds"] = time.perf_counter() - t0
    label = args.label or " ".join(args.set) or "default"
    print(label)
    print("  " + "  ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in fig.items()))
    if args.csv:
        new = not args.csv.exists()
        with args.csv.open("a", newline="") as fh:
            w = csv.writer(fh)
            if new:
                w.writerow(["label", *fig])
            w.writerow([label, *(f"{v:.4g}" if isinstance(v, float) else v for v in fig.values())])
    return 0


if __name__ == "__main__":
    sys.exit(main())
