"""Where dense demand is lost: vehicles inserted and the flow through the stretch, by insertion rule.

    PYTHONPATH=. python benchmarks/dense_insertion.py [--recording 1] [--minutes 6] [--seed 3026]
        [--variants max,avg,last,free]

Simulates the first carriageway of one recording of the dense condition (``highd2sumo.synth``) once
per variant of how vehicles enter: ``departSpeed`` max / avg / last, or ``departLane="free"``. Prints,
per variant, the vehicles the demand plans, those libsumo inserted (``simulation.getDepartedNumber``;
the others waited more than --max-depart-delay and were dropped), the flow per lane through x = 200 m
in each minute, the highest flow held for 5 consecutive minutes, and the mean speed near the stretch.
A flow limited by the entry shows as inserted < planned with a fast, thin stream at the stretch.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import tempfile
from pathlib import Path

import numpy as np

import sumo_net
from highd2sumo import synth

VARIANTS = ("max", "avg", "last", "free")


def run(recording: int, minutes: float, seed: int, variant: str) -> str:
    import libsumo

    cond = synth.get_condition("dense")
    speed = variant if variant in ("max", "avg", "last") else "max"
    cond = dataclasses.replace(cond, depart_speed=speed)
    plan = synth.plan_recording(recording, minutes, seed, condition=cond)
    rng = np.random.default_rng(plan.seed)
    cw = plan.carriageways[0]
    dem = synth._demand(rng, cw, plan.speed_limit, plan.lanes, plan.condition.warmup + minutes * 60.0)
    xml = synth._routes_xml(dem, sumo_net.route_edges(None), None, speed)
    if variant == "free":
        xml = re.sub(r'departLane="\d"', 'departLane="free"', xml)
    inserted = 0
    step = libsumo.simulation.step

    def counting_step(*args):  # _simulate steps libsumo.simulation.step; count what it inserts
        nonlocal inserted
        step(*args)
        inserted += libsumo.simulation.getDepartedNumber()

    with tempfile.TemporaryDirectory() as tmp:
        net = synth.road(plan.lanes, Path(tmp), None)
        routes = Path(tmp) / "routes.xml"
        routes.write_text(xml)
        libsumo.simulation.step = counting_step
        try:
            sim = synth._simulate(plan, cw, routes, net, dem["tau"])
        finally:
            libsumo.simulation.step = step
    order = np.lexsort((sim["frame"], sim["vid"]))
    x, vid, frame = sim["x_front"][order], sim["vid"][order], sim["frame"][order]
    cross = (vid[1:] == vid[:-1]) & (x[:-1] < 200.0) & (x[1:] >= 200.0)
    t = frame[1:][cross] * synth.STEP
    n_min = int(minutes)
    per_min = np.bincount((t // 60).astype(int), minlength=n_min)[:n_min] * 60.0 / plan.lanes
    held = max(per_min[i:i + 5].min() for i in range(n_min - 4)) if n_min >= 5 else float("nan")
    return (f"{variant:5s} demand {cw.flow / plan.lanes:5.0f} veh/h/lane  inserted {inserted:4d} of "
            f"{len(dem['depart']):4d}  flow per minute {np.round(per_min).astype(int).tolist()}  "
            f"held 5 min {held:5.0f}  mean {sim['speed'].mean() * 3.6:3.0f} km/h")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recording", type=int, default=1)
    ap.add_argument("--minutes", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=3026, help="the synthetic-dense config's seed (default 3026)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    args = ap.parse_args()
    for variant in args.variants.split(","):
        if variant not in VARIANTS:
            ap.error(f"unknown variant {variant!r}; known: {', '.join(VARIANTS)}")
        print(run(args.recording, args.minutes, args.seed, variant), flush=True)


if __name__ == "__main__":
    main()
