"""Conversion throughput on a full-size recording against a bare pandas read of its tracks CSV.

    PYTHONPATH=. python benchmarks/convert.py [--highd DIR --recording N] [--repeat 3]

Without --highd, generates a ~17-minute recording (~1,000 vehicles) into a temporary
folder with ``highd2sumo.synth.generate`` (SUMO microsimulation), or, with
``--source fixture``, with ``highd2sumo.fixtures`` (simple kinematics, no SUMO).
Prints rows/s of ``highd2sumo.convert.convert`` (read, validate, road frame, labels,
Parquet, routes; best of --repeat) and its ratio to ``pandas.read_csv(tracks,
engine="pyarrow")`` (best of --repeat). Targets: >= 500k rows/s, <= 3x the bare read.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from highd2sumo import schema  # noqa: E402
from highd2sumo.convert import convert  # noqa: E402
from highd2sumo.readers.highd import read_recording  # noqa: E402

TARGET_ROWS_PER_S = 500_000
TARGET_RATIO = 3.0


def _generate(tmp: Path, source: str, minutes: float, seed: int) -> tuple[Path, int, str]:
    root = tmp / "highd"
    if source == "synth":
        from highd2sumo.synth import generate

        generate(root, recordings=1, minutes=minutes, seed=seed)
        return root, schema.list_recordings(root)[0], "synth"
    from highd2sumo.fixtures import make_traffic, write_recording

    write_recording(root, 1, make_traffic(vehicles=int(1000 * minutes / 17), minutes=minutes, seed=seed))
    return root, 1, "fixture"


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--highd", default=None, help="HighD root (default: generate one)")
    p.add_argument("--recording", type=int, default=None, help="recording number (default: the first found)")
    p.add_argument("--source", choices=("synth", "fixture"), default="synth", help="generator without --highd")
    p.add_argument("--minutes", type=float, default=17.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-convert-") as tmpname:
        tmp = Path(tmpname)
        if args.highd:
            root = Path(args.highd)
            rec = args.recording or schema.list_recordings(root)[0]
        else:
            t0 = time.perf_counter()
            root, rec, used = _generate(tmp, args.source, args.minutes, args.seed)
            print(f"generated recording {rec:02d} ({used}, {args.minutes:g} min) in {time.perf_counter() - t0:.1f} s")
        tracks = schema.recording_files(root, rec)["tracks"]
        rows = len(pd.read_csv(tracks, engine="pyarrow", usecols=["id"]))
        vehicles = len(pd.read_csv(schema.recording_files(root, rec)["tracksMeta"], engine="pyarrow"))
        size_mb = tracks.stat().st_size / 1e6
        n = [0]

        def conv():
            n[0] += 1
            convert(root, tmp / f"out{n[0]}", recordings=[rec])

        # interleaved, best of each: the machine's load changes between runs
        bare = full = read = float("inf")
        for _ in range(args.repeat):
            bare = min(bare, _timed(lambda: pd.read_csv(tracks, engine="pyarrow")))
            read = min(read, _timed(lambda: read_recording(root, rec)))
            full = min(full, _timed(conv))
    rate = rows / full
    ratio = full / bare
    print(f"recording {rec:02d}: {rows} track rows, {vehicles} vehicles, tracks CSV {size_mb:.1f} MB")
    print(f"bare pandas.read_csv(engine='pyarrow'): {bare:.3f} s  ({rows / bare:,.0f} rows/s)")
    print(f"highd2sumo convert:                     {full:.3f} s  ({rate:,.0f} rows/s)")
    print(f"  its read + validate alone:            {read:.3f} s  ({read / bare:.2f}x the bare read)")
    print(f"ratio convert / bare read: {ratio:.2f}x")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average during the run: {load:.1f} on {os.cpu_count()} CPUs (absolute rates scale with it)")
    ok = rate >= TARGET_ROWS_PER_S and ratio <= TARGET_RATIO
    print(f"targets (>= {TARGET_ROWS_PER_S:,} rows/s, <= {TARGET_RATIO:.0f}x): {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
