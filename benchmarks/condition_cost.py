"""What a traffic condition's scenario set costs to generate, against the default's, in one run.

    PYTHONPATH=. python benchmarks/condition_cost.py [--recordings 1,2] [--minutes 10]

For each shipped condition config (synthetic, synthetic-dense, synthetic-congested) simulates the
same recording numbers with that config's seed and condition (``highd2sumo.synth.simulate_recording``:
SUMO, the memory effect, the HighD columns) and counts the CPU seconds of this process (libsumo runs
in it). Prints the CPU seconds per recording, the set's estimate (per recording x the recordings its
config generates) and the ratio to the default's set: the issue's target is at most 2x. Conversion to
scenarios costs seconds per set and is left out.
"""

from __future__ import annotations

import argparse
import time

from highd2sumo import synth
from highd2sumo.splits import load_config

CONFIGS = ("synthetic", "synthetic-dense", "synthetic-congested")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recordings", default="1,2", help="recording numbers simulated per condition")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="scenario configs, the default's first")
    ap.add_argument("--minutes", type=float, default=None, help="minutes per recording (default: the config's)")
    args = ap.parse_args()
    recs = [int(r) for r in args.recordings.split(",")]
    rows = []
    for name in args.configs.split(","):
        cfg = load_config(name)
        assert cfg.synth is not None
        minutes = args.minutes or cfg.synth.minutes
        cpu = []
        for r in recs:
            plan = synth.plan_recording(r, minutes, cfg.synth.seed, condition=cfg.synth.condition)
            t0 = time.process_time()
            tracks, _, _ = synth.simulate_recording(plan)
            cpu.append(time.process_time() - t0)
            print(f"{name:20s} recording {r}: {cpu[-1]:6.1f} CPU s, {tracks['id'].nunique():5d} vehicles", flush=True)
        per = sum(cpu) / len(cpu)
        rows.append((name, per, cfg.synth.recordings, per * cfg.synth.recordings))
    base = rows[0][3]
    print(f"\n{'config':20s} {'CPU s/recording':>16s} {'recordings':>10s} {'set CPU s':>10s} {'vs default set':>14s}")
    for name, per, n, total in rows:
        print(f"{name:20s} {per:16.1f} {n:10d} {total:10.0f} {total / base:13.2f}x")


if __name__ == "__main__":
    main()
