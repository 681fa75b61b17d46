"""Training speed of each DQN variant beside the raw env speed, measured in the same run.

    PYTHONPATH=. python benchmarks/train_speed.py                # pdrl/Highway-v0, every variant
    PYTHONPATH=. python benchmarks/train_speed.py --steps 5000 --n-envs 2
    PYTHONPATH=. python benchmarks/train_speed.py --env-id CartPole-v1

Prints, per variant: decision steps/s and gradient updates/s while training (SB3 learn with the
default preset: train_freq 1, 1 gradient step per decision, batch 32), the ratio to the raw env
(random actions through the same vectorised env), the update speed alone, and the projected wall
time of the paper's 7,000 training episodes from the time per episode of that training run, both
in wall-clock time and in CPU seconds (this process plus the env subprocesses): on a machine shared
with other jobs the CPU figure is the one that says what an idle machine would do.

Scenarios: the synthetic default (``make convert-highd``) when it exists, else two recordings of
crafted free-flowing traffic written to a temporary folder (pdrl.sim.scenes), which has the
same 420 m stretch and so about the same episode length.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pdrl.agents import AgentConfig, make_agent, variant_names  # noqa: E402
from pdrl.experiments.train import TrainConfig, make_vec_env  # noqa: E402

PAPER_EPISODES = 7_000
TARGET_MIN = 30.0


def scenario_kwargs(cfg: TrainConfig, tmp: Path) -> dict:
    try:
        if cfg.scenario_dir().is_dir():
            return {}
    except Exception:  # noqa: BLE001 - fall back to crafted traffic
        pass
    from pdrl.sim import scenes

    for rec in (1, 2):
        scenes.write_scene(tmp, scenes.traffic(seed=rec, minutes=3.0), recording=rec, stretch=(0.0, 420.0))
    print(f"(no converted scenarios: using crafted traffic in {tmp})")
    return {"scenario_dir": str(tmp), "recordings": [1, 2]}


def raw_speed(venv, steps: int, seed: int) -> tuple[float, float]:
    """Random actions through the vectorised env: (decision steps/s, mean episode length)."""
    rng = np.random.default_rng(seed)
    venv.seed(seed)
    venv.reset()
    lengths, cur = [], np.zeros(venv.num_envs, dtype=int)
    n = venv.num_envs
    t0, c0 = time.perf_counter(), cpu_seconds(venv)
    for _ in range(steps // n):
        _, _, dones, _ = venv.step(rng.integers(0, venv.action_space.n, n))
        cur += 1
        for i in np.flatnonzero(dones):
            lengths.append(cur[i])
            cur[i] = 0
    dt, dc = time.perf_counter() - t0, cpu_seconds(venv) - c0
    done = (steps // n) * n
    return done / dt, done / dc, float(np.mean(lengths)) if lengths else float("nan")


def cpu_seconds(venv) -> float:
    """CPU time of this process plus the env worker processes (a SubprocVecEnv's), in s.

    On a machine shared with other jobs the wall time says little; the pipeline is synchronous
    (the agent waits for the env and vice versa), so with one env the CPU seconds are the wall
    seconds an otherwise idle machine would need."""
    tick = os.sysconf("SC_CLK_TCK")
    total = time.process_time()
    for proc in getattr(venv, "processes", []):
        with open(f"/proc/{proc.pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    return total


def update_speed(model, n: int = 500) -> float:
    t0 = time.perf_counter()
    model.train(gradient_steps=n, batch_size=model.batch_size)
    return n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env-id", default="pdrl/Highway-v0")
    ap.add_argument("--state", default="base")
    ap.add_argument("--steps", type=int, default=3000, help="decision steps per variant")
    ap.add_argument("--n-envs", type=int, default=1)
    ap.add_argument("--train-freq", type=int, default=1)
    ap.add_argument("--gradient-steps", type=int, default=1)
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--variants", nargs="+", default=variant_names())
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.torch_threads)

    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(env_id=args.env_id, state=args.state, n_envs=args.n_envs)
        if cfg.is_pdrl_env:
            cfg = TrainConfig(
                env_id=args.env_id, state=args.state, n_envs=args.n_envs,
                env_kwargs=json.dumps(scenario_kwargs(cfg, Path(tmp))),
            )  # fmt: skip
        venv = make_vec_env(cfg, "train", args.n_envs, seed=0)
        try:
            raw_sps, raw_cpu_sps, ep_len = raw_speed(venv, args.steps, seed=0)
            print(f"env {args.env_id} state={args.state} n_envs={args.n_envs} torch_threads={args.torch_threads} "
                  f"train_freq={args.train_freq} gradient_steps={args.gradient_steps}")
            print(f"raw env (random actions): {raw_sps:8.1f} decision steps/s wall, {raw_cpu_sps:8.1f} per CPU-s; "
                  f"mean episode {ep_len:.1f} decisions")
            print(f"{'':<10} {'---------- wall clock ----------':>34} {'------ per CPU second ------':>31}")
            print(f"{'variant':<10} {'steps/s':>8} {'upd/s':>8} {'vs raw':>7} {'7000ep min':>10} "
                  f"{'steps/s':>8} {'vs raw':>7} {'7000ep min':>10} {'upd/s alone':>11}")
            results = {"raw_steps_per_s": raw_sps, "raw_steps_per_cpu_s": raw_cpu_sps,
                       "mean_episode_length": ep_len, "variants": {}}
            for v in args.variants:
                agent_cfg = AgentConfig(
                    variant=v, learning_starts=200, train_freq=args.train_freq, gradient_steps=args.gradient_steps
                )
                model = make_agent(agent_cfg, venv, seed=0)
                t0, c0 = time.perf_counter(), cpu_seconds(venv)
                model.learn(args.steps)
                dt, dc = time.perf_counter() - t0, cpu_seconds(venv) - c0
                sps, ups, cps = model.num_timesteps / dt, model._n_updates / dt, model.num_timesteps / dc
                alone = update_speed(model)
                # time per training episode of this run (its own episode lengths, not the random policy's)
                episodes = max(model._episode_num, 1)
                minutes, cpu_minutes = PAPER_EPISODES * dt / episodes / 60, PAPER_EPISODES * dc / episodes / 60
                flag = "ok" if cpu_minutes < TARGET_MIN else "over"
                print(f"{v:<10} {sps:8.1f} {ups:8.1f} {sps / raw_sps:7.2f} {minutes:10.1f} "
                      f"{cps:8.1f} {cps / raw_cpu_sps:7.2f} {cpu_minutes:10.1f} {alone:11.1f}  {flag}")
                results["variants"][v] = dict(steps_per_s=sps, updates_per_s=ups, ratio=sps / raw_sps,
                                              steps_per_cpu_s=cps, cpu_ratio=cps / raw_cpu_sps,
                                              updates_alone_per_s=alone, minutes_7000=minutes,
                                              cpu_minutes_7000=cpu_minutes)
            raw2, raw2_cpu, _ = raw_speed(venv, args.steps, seed=1)  # again, to see drift on a shared machine
            print(f"raw env again:            {raw2:8.1f} decision steps/s wall, {raw2_cpu:8.1f} per CPU-s")
            results["raw_steps_per_s_after"] = raw2
        finally:
            venv.close()
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
