"""What a congested carriageway costs SUMO, by where the vehicles enter and where the work zone is.

    PYTHONPATH=. python benchmarks/congested_entry.py [--recording 1] [--minutes 10] [--seed 4026]
        [--variants off0,off300,bn600+off0,bn600+off300,as0.2+off0]

Simulates the first carriageway of one congested recording (``highd2sumo.synth``) per variant:
``offN`` enters the vehicles N m further down the road (``Condition.entry_offset``), ``bnX`` puts the
work zone at x = X m (500 m long), ``asT`` gives SUMO an action step of T s. Prints the CPU seconds of
the simulation and the mean speed near the stretch per minute (the jam must still form).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

import sumo_net
from highd2sumo import synth


def run(recording: int, minutes: float, seed: int, variant: str) -> str:
    import libsumo

    cond = synth.get_condition("congested")
    extra: list[str] = []
    for part in variant.split("+"):
        if part.startswith("off"):
            cond = dataclasses.replace(cond, entry_offset=float(part[3:]))
        elif part.startswith("bn"):
            x = float(part[2:])
            cond = dataclasses.replace(cond, bottleneck=sumo_net.Bottleneck(
                start_x=x, through_lanes=2, speed=80 / 3.6, end_x=x + 500.0))
        elif part.startswith("as"):
            extra = ["--default.action-step-length", part[2:]]
        else:
            raise SystemExit(f"unknown variant part {part!r}")
    plan = synth.plan_recording(recording, minutes, seed, condition=cond)
    rng = np.random.default_rng(plan.seed)
    cw = plan.carriageways[0]
    dem = synth._demand(rng, cw, plan.speed_limit, plan.lanes, cond.warmup + minutes * 60.0, cond.entry_offset)
    start = libsumo.start

    def start_with(cmd, *args, **kwargs):  # _simulate's command line plus the variant's options
        return start([*cmd, *extra], *args, **kwargs)

    with tempfile.TemporaryDirectory() as tmp:
        net = synth.road(plan.lanes, Path(tmp), cond.bottleneck)
        routes = Path(tmp) / "routes.xml"
        routes.write_text(synth._routes_xml(dem, sumo_net.route_edges(cond.bottleneck), cond.depart_pos,
                                            cond.depart_speed))
        libsumo.start = start_with
        t0 = time.process_time()
        try:
            sim = synth._simulate(plan, cw, routes, net, dem["tau"])
        finally:
            libsumo.start = start
        cpu = time.process_time() - t0
    v, frame = sim["speed"] * 3.6, sim["frame"]
    per_frame = round(60.0 / synth.STEP)
    per_min = [v[(frame > m * per_frame) & (frame <= (m + 1) * per_frame)].mean() for m in range(int(minutes))]
    return (f"{variant:14s} {cpu:6.1f} CPU s  mean km/h per minute {np.round(per_min).astype(int).tolist()}  "
            f"below 60 km/h {np.mean(v < 60):.0%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recording", type=int, default=1)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=4026, help="the synthetic-congested config's seed (default 4026)")
    ap.add_argument("--variants", default="off0,off300,bn600+off0,bn600+off300,as0.2+off0")
    args = ap.parse_args()
    for variant in args.variants.split(","):
        print(run(args.recording, args.minutes, args.seed, variant), flush=True)


if __name__ == "__main__":
    main()
