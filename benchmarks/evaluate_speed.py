"""Evaluation throughput: the parallel harness against a bare episode loop, in one run.

Plays the keep-lane IDM policy and a random policy on the same test episodes three ways:
(a) a bare loop in this process (one env, reset/step until done: the floor of what evaluation
costs); (b) ``pdrl.experiments.evaluate`` with one worker process; (c) with two workers. Prints episodes/s,
decisions/s and the ratios to (a). Also checks that (b) and (c) give identical per-episode rows.

    python benchmarks/evaluate_speed.py [--episodes 40] [--scenario synthetic]
                                        [--scenario-dir DIR --recordings 9,10]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from pdrl.experiments.evaluate import (
    EvalConfig,
    episodes_for,
    evaluate_runs,
    make_env,
    make_rule_policy,
    methods_for,
    run_episode,
)


def bare_loop(methods, specs) -> tuple[float, int]:
    decisions = 0
    t0 = time.perf_counter()
    for m in methods:
        env = make_env(m.env_id, dict(m.env_kwargs))
        policy = make_rule_policy(m.variant, env)
        for spec in specs:
            decisions += run_episode(env, policy, spec)["decisions"]
        env.close()
    return time.perf_counter() - t0, decisions


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--scenario", default=None)
    p.add_argument("--scenario-dir", default=None)
    p.add_argument("--recordings", default=None)
    args = p.parse_args()
    recs = tuple(int(r) for r in args.recordings.split(",")) if args.recordings else None
    kw = dict(episodes=args.episodes, scenario=args.scenario, scenario_dir=args.scenario_dir, recordings=recs,
              rule_based=("idm", "random"), progress=False)
    if args.scenario_dir:
        kw["rule_env_kwargs"] = (("scenario_dir", args.scenario_dir),)
    cfg = EvalConfig(**kw)
    methods = methods_for([], cfg)
    specs = episodes_for(methods, cfg)
    n = len(methods) * len(specs)
    print(f"{len(methods)} policies x {len(specs)} test episodes = {n} episodes")
    t_bare, decisions = bare_loop(methods, specs)
    rows = {}
    times = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            rows[workers] = evaluate_runs([], out, cfg, workers=workers)
            times[workers] = time.perf_counter() - t0
    same = rows[1].equals(rows[2])
    print(f"{'':<26}{'s':>8}{'episodes/s':>12}{'decisions/s':>13}{'vs bare':>9}")
    print(f"{'bare loop (1 process)':<26}{t_bare:8.2f}{n / t_bare:12.1f}{decisions / t_bare:13.0f}{1.0:9.2f}")
    for workers, t in times.items():
        print(f"{f'pdrl.experiments.evaluate, {workers} worker(s)':<26}{t:8.2f}{n / t:12.1f}{decisions / t:13.0f}"
              f"{t_bare / t:9.2f}")
    print(f"1 worker and 2 workers give identical rows: {same}")


if __name__ == "__main__":
    main()
