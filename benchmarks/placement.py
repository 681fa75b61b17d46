"""Collisions per 100 episodes of rule-based drivers under both ego placements, replay and reactive traffic.

Every ego slot of the data (the converted synthetic scenarios' ``--split`` when present, else crafted
traffic from ``pdrl.sim.scenes.traffic``, say which with ``--crafted``) is played once per cell with
reset seed 0; prints a Markdown table: episodes, collisions per 100 with the 95 % Wilson interval,
those the ego caused and those the blind replay / other vehicles caused, by cause, and for insert how long the ego
waited for its gap and how often it entered in its slot car's lane.

    PYTHONPATH=. python benchmarks/placement.py [--rules idm] [--crafted] [--split test] [--every K]
        [--traffic replay,reactive] [--scenario-dir DIR]

``--every K`` plays every K-th slot of each placement's sorted slot list (a spread subset);
``--scenario-dir`` reads converted synthetic scenarios from another folder.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import pdrl  # noqa: E402, F401
from highd2sumo.splits import load_config  # noqa: E402
from pdrl.envs.rules import make_policy  # noqa: E402
from pdrl.experiments.stats import wilson_interval  # noqa: E402
from pdrl.paths import project_root  # noqa: E402
from pdrl.sim import scenes  # noqa: E402

CRAFTED = dict(seeds=(11, 12, 13, 14), minutes=3.0, headway=1.5)


def data(args: argparse.Namespace) -> tuple[dict, str]:
    cfg = load_config("synthetic", base=project_root())
    src = Path(args.scenario_dir) if args.scenario_dir else cfg.scenario_dir
    if not args.crafted and (src / "index.json").exists():
        return ({"split": args.split, "scenario_dir": str(src.resolve())},
                f"converted synthetic scenarios, split {args.split} {cfg.split('drl', args.split)} ({src})")
    d = Path(tempfile.mkdtemp(prefix="pdrl-placement-"))
    for rec, seed in enumerate(CRAFTED["seeds"], 1):
        scenes.write_scene(d, scenes.traffic(seed=seed, minutes=CRAFTED["minutes"], headway=CRAFTED["headway"]),
                           recording=rec, stretch=(0.0, 420.0))
    return ({"scenario_dir": str(d), "recordings": list(range(1, len(CRAFTED["seeds"]) + 1))},
            f"CRAFTED traffic: pdrl.sim.scenes.traffic(seed={list(CRAFTED['seeds'])}, minutes={CRAFTED['minutes']}, "
            f"headway={CRAFTED['headway']}), 3 lanes")


def cell(kwargs: dict, rule: str, every: int) -> dict:
    env = gym.make("pdrl/Highway-v0", **kwargs)
    u = env.unwrapped
    slots = [(e.name, s) for e in u.entries for s in u.ego_slots(e.name)]
    slots = slots[::every]
    policy = make_policy(rule, 0)
    ego_fault = other = 0
    causes: Counter[str] = Counter()
    waits, same_lane = [], 0
    t = time.perf_counter()
    for name, slot in slots:
        env.reset(seed=0, options={"scenario": name, "ego_id": slot})
        s = u.start
        waits.append(s.wait)
        same_lane += s.lane == int(u.scn.lane_first[s.slot])
        while True:
            _, _, term, trunc, info = env.step(policy.act(env))
            if term or trunc:
                break
        if info["collision"]:
            ego_fault += bool(info["at_fault"])
            other += not info["at_fault"]
            causes[info["cause"]] += 1
    env.close()
    n = len(slots)
    return {"n": n, "ego": ego_fault, "other": other, "wait": np.array(waits), "same_lane": same_lane, "causes": causes,
            "seconds": time.perf_counter() - t}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rules", default="idm", help="comma-separated rule-based policies (default idm: keep lane)")
    p.add_argument("--crafted", action="store_true", help="crafted traffic even when converted data exist")
    p.add_argument("--split", default="test")
    p.add_argument("--traffic", default="replay,reactive", help="traffic modes (default both)")
    p.add_argument("--every", type=int, default=1, help="every K-th slot only (default 1: all)")
    p.add_argument("--scenario-dir", default=None, help="converted synthetic scenarios (default: the config's)")
    args = p.parse_args()
    base, what = data(args)
    print(f"data: {what}\n")
    print("| rule | traffic | placement | episodes | collisions / 100 [95 %] | ego's fault | others' | "
          "causes | insert wait mean / max (s) | entered in the slot car's lane |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rule in args.rules.split(","):
        for traffic in args.traffic.split(","):
            for where in ("replace", "insert"):
                r = cell({**base, "traffic": traffic, "ego_placement": where}, rule, args.every)
                ci = wilson_interval(r["ego"] + r["other"], r["n"])
                w = r["wait"]
                extra = (f"{w.mean():.2f} / {w.max():.2f} | {100 * r['same_lane'] / r['n']:.0f} %"
                         if where == "insert" else "- | -")
                print(f"| {rule} | {traffic} | {where} | {r['n']} | {100 * ci.estimate:.1f} "
                      f"[{100 * ci.low:.1f}, {100 * ci.high:.1f}] | {r['ego']} | {r['other']} | "
                      f"{', '.join(f'{c} {k}' for c, k in sorted(r['causes'].items())) or '-'} | {extra} |", flush=True)


if __name__ == "__main__":
    main()
