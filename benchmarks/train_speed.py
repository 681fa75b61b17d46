"""Training speed of each DQN variant beside the raw env speed, measured in the same run.

    PYTHONPATH=. python benchmarks/train_speed.py                # pdrl/Highway-v0, every variant
    PYTHONPATH=. python benchmarks/train_speed.py --steps 5000 --n-envs 2
    PYTHONPATH=. python benchmarks/train_speed.py --env-id CartPole-v1
    PYTHONPATH=. python benchmarks/train_speed.py --breakdown --steps 4000 --repeats 3   # per part
    PYTHONPATH=. python benchmarks/train_speed.py --whole --steps 15000 --repeats 3      # vs plain SB3

Prints, per variant: decision steps/s and gradient updates/s while training (SB3 learn with the
default preset: train_freq 1, 1 gradient step per decision, batch 32), the ratio to the raw env
(random actions through the same vectorised env), the update speed alone, and the projected wall
time of the paper's 7,000 training episodes from the time per episode of that training run, both
in wall-clock time and in CPU seconds (this process plus the env subprocesses): on a machine shared
with other jobs the CPU figure is the one that says what an idle machine would do.

``--breakdown``: where the time of one decision goes (ms per decision per part: env step, vec-env
round trip, action, replay sampling, tensor conversion, forward/backward/optimiser, target copies
and snapshots, callbacks; see ``_breakdown.py``), for our trainer (its vec env, agent and run
callback as ``pdrl train`` builds them) and for plain ``stable_baselines3.DQN`` with the same
hyperparameters and the env in-process, interleaved ``--repeats`` times in this process.

``--whole``: whole processes, as a user runs them: ``python train.py --variant V --timesteps N``
(its defaults: checkpoint, final evaluation, logs, progress bar) against a plain SB3 DQN script with
the same hyperparameters (MLP 128-128, lr 1e-4, buffer 10,000, batch 32, gamma 0.95, 1,000 warm-up,
target every 1,000, one update per step, one torch thread, the env in-process), alternated
``--repeats`` times; wall and CPU seconds of each process tree (its env subprocesses included, read
from /proc) and the ratio within each pair.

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
from typing import Any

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


SB3_HYPER = dict(
    learning_rate=1e-4, buffer_size=10_000, batch_size=32, gamma=0.95, learning_starts=1_000,
    target_update_interval=1_000, train_freq=1, gradient_steps=1, exploration_fraction=0.2,
    exploration_initial_eps=1.0, exploration_final_eps=0.01, policy_kwargs=dict(net_arch=[128, 128]),
)  # fmt: skip
"""The paper's hyperparameters as plain SB3 arguments (its DQN keeps its Huber loss)."""


def plain_sb3_process(steps: int, seed: int, env_kwargs: dict) -> int:
    """What a user of plain SB3 would write: the env in-process, DQN with the same hyperparameters."""
    import gymnasium as gym
    from stable_baselines3 import DQN

    import pdrl  # noqa: F401 - registers the env

    torch.set_num_threads(1)
    env = gym.make("pdrl/Highway-v0", split="train", seed=seed, **env_kwargs)
    model = DQN("MlpPolicy", env, seed=seed, device="cpu", **SB3_HYPER)
    model.learn(steps)
    return 0


def tree_cpu_seconds(proc: Any, every: float = 0.05) -> float:
    """Wait for ``proc``; the CPU seconds of it and of every process below it (env subprocesses, which
    multiprocessing's forkserver starts as its own children, so that the parent's rusage misses them),
    from /proc, polled every ``every`` s (a process that ends loses at most its last interval)."""
    tick = os.sysconf("SC_CLK_TCK")
    seen: dict[int, float] = {}
    root = proc.pid
    while True:
        parents: dict[int, int] = {}
        cpu: dict[int, float] = {}
        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            try:
                with open(f"/proc/{d}/stat") as fh:
                    f = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(d)] = int(f[1])
            cpu[int(d)] = (int(f[11]) + int(f[12])) / tick
        for pid, c in cpu.items():
            p, depth = pid, 0
            while p not in (root, 0, 1) and depth < 20:
                p, depth = parents.get(p, 0), depth + 1
            if p == root:
                seen[pid] = max(seen.get(pid, 0.0), c)
        if proc.poll() is not None:
            break
        time.sleep(every)
    return sum(seen.values())


def run_whole(args: argparse.Namespace, env_kwargs: dict) -> dict:
    """Alternate ``train.py`` and the plain SB3 process; wall and CPU seconds (children included)."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out: dict = {"ours": [], "sb3": [], "before": [], "ratio_wall": [], "ratio_cpu": [],
                 "before_ratio_wall": [], "before_ratio_cpu": []}
    with tempfile.TemporaryDirectory() as runs:
        cmds = {
            "ours": [sys.executable, str(ROOT / "train.py"), "--variant", args.variants[0], "--timesteps",
                     str(args.steps), "--runs-dir", runs, "--seed", "1", "--vec-env", args.vec_env,
                     *(["--env-kwargs", json.dumps(env_kwargs)] if env_kwargs else [])],
            "sb3": [sys.executable, str(Path(__file__).resolve()), "--plain-sb3-process", "--steps", str(args.steps),
                    "--plain-env-kwargs", json.dumps(env_kwargs)],
        }  # fmt: skip
        order = ["ours", "sb3"]
        if args.before:  # another checkout's train.py (e.g. a git worktree of an older commit), same data
            before = Path(args.before).resolve()
            cmds["before"] = [sys.executable, str(before / "train.py"), *cmds["ours"][2:]]
            cmds["before"].remove("--vec-env")
            cmds["before"].remove(args.vec_env)
            order.append("before")
        for who, cmd in cmds.items():
            print(f"{who + ':':<8}", " ".join(cmd[1:]))
        for r in range(args.repeats):
            times = {}
            for who in (order if r % 2 == 0 else order[::-1]):
                env["PYTHONPATH"] = str(Path(args.before).resolve()) if who == "before" else str(ROOT)
                cwd = Path(args.before).resolve() if who == "before" else ROOT
                t0 = time.perf_counter()
                with tempfile.TemporaryFile("w+") as err:
                    p = subprocess.Popen(cmds[who], cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=err, text=True)
                    cpu = tree_cpu_seconds(p)
                    wall = time.perf_counter() - t0
                    if p.returncode != 0:
                        err.seek(0)
                        raise SystemExit(f"{who} failed:\n{err.read()[-3000:]}")
                times[who] = (wall, cpu)
                out[who].append({"wall_s": wall, "cpu_s": cpu})
            rw, rc = times["sb3"][0] / times["ours"][0], times["sb3"][1] / times["ours"][1]
            out["ratio_wall"].append(rw)
            out["ratio_cpu"].append(rc)
            line = (f"repeat {r + 1}: ours {times['ours'][0]:6.1f} s wall {times['ours'][1]:6.1f} s CPU | "
                    f"sb3 {times['sb3'][0]:6.1f} s wall {times['sb3'][1]:6.1f} s CPU | "
                    f"ours vs SB3 {rw:.2f}x wall, {rc:.2f}x CPU")
            if "before" in times:
                bw, bc = times["sb3"][0] / times["before"][0], times["sb3"][1] / times["before"][1]
                out["before_ratio_wall"].append(bw)
                out["before_ratio_cpu"].append(bc)
                line += (f" | before {times['before'][0]:6.1f} s wall {times['before'][1]:6.1f} s CPU, "
                         f"vs SB3 {bw:.2f}x wall, {bc:.2f}x CPU")
            print(f"{line}   (load {os.getloadavg()[0]:.1f})", flush=True)
    for k in ("ratio_wall", "ratio_cpu", "before_ratio_wall", "before_ratio_cpu"):
        if not out[k]:
            continue
        v = np.array(out[k])
        print(f"{k}: median {np.median(v):.2f}x, min {v.min():.2f}x, max {v.max():.2f}x over {len(v)} pairs")
    return out


def run_breakdown(args: argparse.Namespace, env_kwargs: dict) -> dict:
    """Per-part ms per decision, ours and plain SB3, interleaved in this process."""
    from _breakdown import PARTS, breakdown, timed_thunk
    from stable_baselines3 import DQN
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from pdrl.agents.callbacks import RunCallback
    from pdrl.experiments import train as train_mod
    from pdrl.experiments.train import env_factory

    cfg = TrainConfig(env_id=args.env_id, state=args.state, env_kwargs=json.dumps(env_kwargs), vec_env=args.vec_env)
    kw = cfg.env_kwargs_for("train", 1)
    # our trainer's vec env class, as make_vec_env picks it
    ours_cls = SubprocVecEnv if train_mod.uses_subprocesses(cfg, "train", 1) else DummyVecEnv
    results: dict = {"ours": [], "sb3": []}
    with tempfile.TemporaryDirectory() as runs:
        for r in range(args.repeats):
            for who in (("ours", "sb3") if r % 2 == 0 else ("sb3", "ours")):
                cls = ours_cls if who == "ours" else DummyVecEnv
                venv = cls([timed_thunk(env_factory(cfg.env_id, kw))])
                try:
                    if who == "ours":
                        model = make_agent(AgentConfig(variant=args.variants[0]), venv, seed=1)
                        cb = RunCallback(Path(runs) / f"r{r}", episode_budget=None, timestep_budget=args.steps,
                                         checkpoint_every=0, eval_every=0, eval_env=None, eval_episodes=1,
                                         eval_seed=None, progress=False)
                        (Path(runs) / f"r{r}").mkdir()
                    else:
                        model = DQN("MlpPolicy", venv, seed=1, device="cpu", **SB3_HYPER)
                        cb = None
                    res = breakdown(model, venv, args.steps, callback=cb)
                    if cb is not None:
                        cb.close()
                finally:
                    venv.close()
                results[who].append(res)
                print(f"  repeat {r + 1} {who:<4} total {res['total']:.3f} ms/decision", flush=True)
    print(f"ms per decision over {args.steps} decisions (first {SB3_HYPER['learning_starts']} without updates), "
          f"median [min, max] of {args.repeats}; ours: {args.variants[0]}, {ours_cls.__name__}")
    print(f"{'part':<20} {'ours':>22} {'plain SB3':>22}")
    for part in (*PARTS, "total"):
        cells = []
        for who in ("ours", "sb3"):
            v = np.array([x[part] for x in results[who]])
            cells.append(f"{np.median(v):6.3f} [{v.min():6.3f},{v.max():6.3f}]")
        print(f"{part:<20} {cells[0]:>22} {cells[1]:>22}")
    tot = {w: np.array([x["total"] for x in results[w]]) for w in results}
    ratios = tot["sb3"] / tot["ours"]
    print(f"speed vs plain SB3 (same repeat): median {np.median(ratios):.2f}x [{ratios.min():.2f}, {ratios.max():.2f}]")
    return results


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
    ap.add_argument("--breakdown", action="store_true", help="per-part ms per decision, ours beside plain SB3")
    ap.add_argument("--whole", action="store_true", help="whole processes: train.py against a plain SB3 script")
    ap.add_argument("--repeats", type=int, default=3, help="--breakdown / --whole: interleaved repeats")
    ap.add_argument("--vec-env", default="auto", choices=("auto", "subproc", "dummy"),
                    help="--breakdown / --whole: our trainer's vec env (train.py's --vec-env)")
    ap.add_argument("--before", default=None, metavar="CHECKOUT",
                    help="--whole: also time CHECKOUT/train.py (another checkout, e.g. a git worktree of an "
                         "older commit), in the same alternation")
    ap.add_argument("--plain-sb3-process", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--plain-env-kwargs", default="{}", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    if args.plain_sb3_process:
        return plain_sb3_process(args.steps, 1, json.loads(args.plain_env_kwargs))
    if args.breakdown or args.whole:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = TrainConfig(env_id=args.env_id, state=args.state)
            kw = scenario_kwargs(cfg, Path(tmp))
            if args.breakdown:
                results = run_breakdown(args, kw)
            if args.whole:
                results = run_whole(args, kw)
        if args.json:
            Path(args.json).write_text(json.dumps(results, indent=2))
        return 0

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
