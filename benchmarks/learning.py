"""What the agents learn: train each variant, evaluate on held-out recordings beside two baselines.

    PYTHONPATH=. python benchmarks/learning.py                       # 7000 episodes per variant (long)
    PYTHONPATH=. python benchmarks/learning.py --episodes 300 --eval-episodes 50 --variants dqn noisy

Trains every variant with ``pdrl train``'s defaults (the paper's preset) on the scenario config's
DRL train split (synthetic by default), then runs the deterministic policy (best model on the
validation split, else the final model), the keep-lane IDM policy (action 0 always: the ego only
follows its IDM), MOBIL lane changes on the same IDM and a random policy (uniform over the actions
that have an effect), from ``pdrl.envs.rules``, on the same episodes of the test split (episode i
resets with seed ``--eval-seed + i``, so every policy meets the same recordings and ego starts).
Prints collisions per 100 episodes with Wilson 95 % intervals, the share the ego caused, goal rate,
mean lane changes and score, and writes them to ``results/learning-<state>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pdrl.agents import PDRLDQN, AgentConfig, variant_names  # noqa: E402
from pdrl.experiments.train import TrainConfig, TrainError, train  # noqa: E402


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k/n, in per-100 units."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (100 * max(0.0, centre - half), 100 * min(1.0, centre + half))


def run_policy(env, act, episodes: int, seed: int) -> dict:
    """``act(obs, env) -> action`` on ``episodes`` episodes; per-episode outcomes summarised."""
    coll = fault = goal = 0
    lcs, scores, speeds = [], [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, score, info = False, 0.0, {}
        while not done:
            obs, r, term, trunc, info = env.step(act(obs, env))
            score += float(r)
            done = term or trunc
        coll += bool(info.get("collision"))
        fault += bool(info.get("at_fault"))
        goal += info.get("end") == "goal"
        lcs.append(float(info.get("lane_changes") or 0))
        scores.append(score)
        speeds.append(float(info.get("mean_speed") or 0.0))
    return {
        "episodes": episodes,
        "collisions_per_100": 100 * coll / episodes,
        "collisions_ci95": wilson(coll, episodes),
        "ego_caused_per_100": 100 * fault / episodes,
        "ego_caused_ci95": wilson(fault, episodes),
        "goal_per_100": 100 * goal / episodes,
        "mean_lane_changes": float(np.mean(lcs)),
        "mean_score": float(np.mean(scores)),
        "mean_speed_kmh": 3.6 * float(np.mean(speeds)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", nargs="+", default=variant_names())
    ap.add_argument("--state", default="base", choices=["base", "ground_truth", "predicted"])
    ap.add_argument("--traffic", default="replay", choices=["replay", "reactive"])
    ap.add_argument("--scenario", default="synthetic")
    ap.add_argument("--episodes", type=int, default=7000, help="training episodes per variant")
    ap.add_argument("--n-envs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--eval-episodes", type=int, default=200, help="test episodes per policy")
    ap.add_argument("--eval-seed", type=int, default=100_000)
    ap.add_argument("--env-kwargs", default="", help="JSON, passed to every env (e.g. a scenario_dir)")
    ap.add_argument("--runs-dir", default="runs/learning")
    ap.add_argument("--out", default=None, help="JSON output (default results/learning-<state>.json)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--evaluate-runs", nargs="+", default=None, metavar="RUN_DIR",
                    help="skip training: evaluate these run directories (their best or final model)")
    args = ap.parse_args(argv)

    base = TrainConfig(
        state=args.state, traffic=args.traffic, scenario=args.scenario, seed=args.seed, episodes=args.episodes,
        n_envs=args.n_envs, env_kwargs=args.env_kwargs, runs_dir=args.runs_dir, progress=not args.no_progress,
    )  # fmt: skip
    results: dict = {"config": {k: v for k, v in vars(args).items()}, "policies": {}}
    models: dict[str, Path] = {}
    for run in map(Path, args.evaluate_runs or []):
        label = json.loads((run / "config.json").read_text())["agent"]["variant"]
        models[label] = run / "best_model.zip" if (run / "best_model.zip").exists() else run / "final_model.zip"
    for v in [] if args.evaluate_runs else args.variants:
        cfg = dataclasses.replace(base, agent=AgentConfig(variant=v))
        t0 = time.time()
        try:
            run = train(cfg, argv=["benchmarks/learning.py", *(argv or sys.argv[1:])])
        except TrainError as exc:
            print(f"learning.py: {exc}", file=sys.stderr)
            return 2
        models[v] = run / "best_model.zip" if (run / "best_model.zip").exists() else run / "final_model.zip"
        results.setdefault("training_minutes", {})[v] = (time.time() - t0) / 60
        print(f"trained {v} in {(time.time() - t0) / 60:.1f} min: {run}")

    import gymnasium as gym

    import pdrl  # noqa: F401 - registers the env ids

    env = gym.make(base.env_id, **base.env_kwargs_for("test", args.eval_seed))
    from pdrl.envs.rules import make_policy

    policies = {}
    for label, name in (("keep-lane IDM", "keep"), ("MOBIL", "mobil"), ("random", "random")):
        ref = make_policy(name, seed=args.eval_seed)
        policies[label] = lambda obs, e, p=ref: p.act(e)
    for v, path in models.items():
        model = PDRLDQN.load(path, device="cpu")
        policies[v] = lambda obs, e, m=model: int(m.predict(obs, deterministic=True)[0])
    try:
        for name, act in policies.items():
            res = run_policy(env, act, args.eval_episodes, args.eval_seed)
            results["policies"][name] = res
    finally:
        env.close()

    print(f"\ntest split, {args.eval_episodes} episodes per policy, state={args.state}, traffic={args.traffic}, "
          f"{args.episodes} training episodes per variant")
    print(f"{'policy':<15} {'coll/100':>8} {'95% CI':>15} {'ego-caused/100':>14} {'goal/100':>8} {'LC/ep':>6} {'score':>7} {'km/h':>6}")
    for name, r in results["policies"].items():
        lo, hi = r["collisions_ci95"]
        print(f"{name:<15} {r['collisions_per_100']:8.1f} {f'[{lo:.1f}, {hi:.1f}]':>15} {r['ego_caused_per_100']:14.1f} "
              f"{r['goal_per_100']:8.1f} {r['mean_lane_changes']:6.2f} {r['mean_score']:7.2f} {r['mean_speed_kmh']:6.1f}")
    out = Path(args.out or ROOT / "results" / f"learning-{args.state}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"\nwritten {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
