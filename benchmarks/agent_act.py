"""An agent's greedy action in evaluation: SB3's ``predict`` against ``runs.load_agent``'s direct call, in one run.

    PYTHONPATH=. python benchmarks/agent_act.py [--run docs/results/agents/Highway-v0__dqn__base__s1__*] [--episodes 60]

Plays the same test episodes of the synthetic default with both, twice, and prints the faster time of
each and their ratio; the per-episode rows must be identical (``load_agent`` sets eval mode once
instead of on every call). Needs ``make convert-highd``.
"""

from __future__ import annotations

import argparse
import glob
import time

from pdrl.experiments.evaluate import EvalConfig, _env_for, episodes_for, methods_for, run_episode
from pdrl.experiments.runs import load_agent, load_policy, read_run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", default="docs/results/agents/Highway-v0__dqn__base__s1__*")
    ap.add_argument("--episodes", type=int, default=60)
    args = ap.parse_args()
    run = sorted(glob.glob(args.run))[0]
    cfg = EvalConfig(episodes=args.episodes, rule_based=(), traffics=("replay",))
    methods = methods_for([run], cfg)
    specs = episodes_for(methods, cfg)[: args.episodes]
    env = _env_for(methods[0])
    info = read_run(run)
    policy = load_policy(info, env.observation_space, env.action_space)

    def sb3(obs):
        return int(policy.predict(obs, deterministic=True)[0])

    ours = load_agent(info, env.observation_space, env.action_space)
    times: dict[str, list[float]] = {"sb3 predict": [], "load_agent": []}
    rows = {}
    for _ in range(2):
        for name, act in (("sb3 predict", sb3), ("load_agent", ours)):
            t0 = time.perf_counter()
            rows[name] = [run_episode(env, act, s) for s in specs]
            times[name].append(time.perf_counter() - t0)
    if rows["sb3 predict"] != rows["load_agent"]:
        raise SystemExit("the two give different episodes")
    a, b = min(times["sb3 predict"]), min(times["load_agent"])
    print(f"{len(specs)} episodes of {run}: sb3 predict {a:.2f} s, load_agent {b:.2f} s ({a / b:.2f}x); rows identical")


if __name__ == "__main__":
    main()
