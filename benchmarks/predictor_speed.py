"""Speed of the ``predicted`` state: rasterising + predicting six targets per decision, one core.

Part 1 times ``PredictedProvider.features`` on realistic histories (ten 5 Hz snapshots of every
vehicle, six neighbour targets of a random ego, walked decision by decision: two new snapshots each,
as in the env) drawn from the synthetic test split when it is converted (else from toy traffic),
split into rasterising and the forward pass, as wall time and as this process's CPU time (the
machine is shared: CPU time is the steadier figure). Target: <= 2 ms per decision.

Part 2 (when the env is installed) runs the env with random actions, ``state='ground_truth'`` and
``state='predicted'`` interleaved in rounds (in round r both drive the episodes of seed r with the
same actions), and prints the decisions/s ratio (target >= 0.5).

    PYTHONPATH=. python benchmarks/predictor_speed.py [--checkpoint runs/.../best.pt] [--decisions 400]
"""

from __future__ import annotations

import argparse
import glob
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pdrl.predictor.dataset import DatasetConfig, SampleSet, build_samples, scenes_of_split
from pdrl.predictor.provider import PredictedProvider
from pdrl.sim.history import NO_VEHICLE, History, Snapshot
from sumo_net import LANE_WIDTH

BUDGET_MS = 2.0


def _checkpoint(arg: str | None) -> tuple[Path, str]:
    if arg:
        return Path(arg), "given"
    found = sorted(glob.glob("runs/predictor__*/best.pt"), key=os.path.getmtime)
    if found:
        return Path(found[-1]), "newest run"
    from pdrl.predictor.checkpoint import save_checkpoint
    from pdrl.predictor.model import AttentionCNN
    from pdrl.predictor.train import PredictorTrainConfig

    tc = PredictorTrainConfig()
    path = Path(tempfile.mkdtemp()) / "untrained.pt"
    save_checkpoint(path, AttentionCNN(tc.model_config()), tc, {"epoch": 0})
    return path, "untrained default model (same cost as a trained one)"


def _samples() -> tuple[SampleSet, str]:
    from highd2sumo.splits import load_config
    from pdrl.paths import project_root

    dcfg = DatasetConfig(balance=False)
    try:
        cfg = load_config("synthetic", base=project_root())
        scenes = scenes_of_split(cfg.scenario_dir, cfg.split("predictor", "test"))[:2]
        return build_samples(scenes, dcfg), f"synthetic test scenes {[p.name for p in scenes]}"
    except Exception:  # noqa: BLE001 - no converted data yet: toy traffic
        from pdrl.predictor import toytraffic

        root = Path(tempfile.mkdtemp())
        toytraffic.write_dataset(root, [1], seconds=180, seed=0, flow=0.9)
        return build_samples(
            scenes_of_split(root, (1,)), dcfg
        ), "toy traffic (no converted synthetic data found)"


def _snapshot(ss: SampleSet, g: int) -> Snapshot:
    a, b = ss.frame_start[g], ss.frame_start[g + 1]
    f = np.float64
    return Snapshot(time=g * 0.2, ids=ss.id[a:b].astype(np.int64), x=ss.x[a:b].astype(f), y=ss.y[a:b].astype(f),
                    speed=ss.speed[a:b].astype(f), vy=ss.vy[a:b].astype(f), length=ss.length[a:b].astype(f),
                    width=ss.width[a:b].astype(f), lane=ss.lane[a:b])  # fmt: skip


def _six_neighbours(snap: Snapshot, ego: int) -> np.ndarray:
    e = int(np.flatnonzero(snap.ids == ego)[0])
    out = np.full(6, NO_VEHICLE, dtype=np.int64)
    dx = snap.x - snap.x[e]
    rel = np.floor(snap.y / LANE_WIDTH).astype(int) - int(np.floor(snap.y[e] / LANE_WIDTH))
    for s, (dl, front) in enumerate(((1, True), (1, False), (0, True), (0, False), (-1, True), (-1, False))):
        m = (rel == dl) & ((dx > 0) if front else (dx < 0)) & (np.abs(dx) <= 250) & (snap.ids != ego)
        if m.any():
            out[s] = snap.ids[m][np.argmin(np.abs(dx[m]))]
    return out


def part1(checkpoint: Path, ss: SampleSet, n: int, seed: int = 0, walk: int = 20) -> dict:
    """Walks of ``walk`` decisions (two 5 Hz snapshots each, as in the env) behind random egos; per
    decision the six neighbours' features and, separately, their rasters alone."""
    rng = np.random.default_rng(seed)
    G = ss.frame_start.size - 1
    prov = PredictedProvider(checkpoint)
    times = {"features": ([], []), "rasters": ([], [])}
    h0 = History(maxlen=10, period=0.2)
    for k in range(10):  # warm up (the compiled rasteriser loads on its first call)
        h0.append(_snapshot(ss, 10 + k))
    prov.features(h0, -1, h0.latest.ids[:6])
    targets, vehicles = [], []
    while len(targets) < n:
        g = int(rng.integers(10, G - 2 * walk))
        if ss.frame_start[g + 1] - ss.frame_start[g] < 8:
            continue
        h = History(maxlen=10, period=0.2)
        for k in range(g - 9, g + 1):
            h.append(_snapshot(ss, k))
        ego = int(h.latest.ids[rng.integers(h.latest.ids.size)])
        for d in range(walk):
            if ego not in h.latest.ids:
                break
            t = _six_neighbours(h.latest, ego)
            for name in times:
                w0, c0 = time.perf_counter(), time.process_time()
                if name == "rasters":
                    prov.inputs(h, t, with_state=False)
                else:
                    prov.features(h, -1, t)
                times[name][0].append(time.perf_counter() - w0)
                times[name][1].append(time.process_time() - c0)
            targets.append((t != NO_VEHICLE).sum())
            vehicles.append(h.latest.ids.size)
            for k in (1, 2):
                h.append(_snapshot(ss, g + 2 * d + k))
    res = {k: (1e3 * np.median(w), 1e3 * np.mean(w), 1e3 * np.mean(c)) for k, (w, c) in times.items()}
    res["targets"] = float(np.mean(targets))
    res["vehicles"] = float(np.mean(vehicles))
    return res


def part2(checkpoint: Path, decisions: int, rounds: int) -> dict | None:
    try:
        import gymnasium as gym

        import pdrl.envs  # noqa: F401 - registers pdrl/Highway-v0
    except ImportError as exc:
        print(f"\nenv comparison skipped: the env is not installed here ({exc})")
        return None
    envs = {}
    for state in ("ground_truth", "predicted"):
        kw = {"state": state}
        if state == "predicted":
            kw["predictor_checkpoint"] = str(checkpoint)
        envs[state] = gym.make("pdrl/Highway-v0", **kw).unwrapped
    for env in envs.values():  # warm up: scenario caches, the compiled rasteriser
        env.reset(seed=10_000)
        for _ in range(20):
            if any(env.step(0)[2:4]):
                env.reset()
    t_run = dict.fromkeys(envs, 0.0)
    c_run = dict.fromkeys(envs, 0.0)
    n_dec = dict.fromkeys(envs, 0)
    for r in range(rounds):  # both envs drive the same episodes with the same actions (paired)
        for state, env in envs.items():
            rng = np.random.default_rng(r)
            env.reset(seed=r)
            t0, c0 = time.perf_counter(), time.process_time()
            t_reset = c_reset = 0.0
            for _ in range(decisions):
                _, _, term, trunc, _ = env.step(int(rng.integers(3)))
                if term or trunc:
                    tr, cr = time.perf_counter(), time.process_time()
                    env.reset()
                    t_reset += time.perf_counter() - tr
                    c_reset += time.process_time() - cr
            t_run[state] += time.perf_counter() - t0 - t_reset
            c_run[state] += time.process_time() - c0 - c_reset
            n_dec[state] += decisions
    return {s: (n_dec[s] / t_run[s], n_dec[s] / c_run[s]) for s in envs}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--decisions", type=int, default=400, help="decisions timed in part 1")
    ap.add_argument("--env-decisions", type=int, default=150, help="decisions per env and round in part 2")
    ap.add_argument("--rounds", type=int, default=12, help="rounds of part 2 (round r: episodes from seed r)")
    ap.add_argument("--skip-env", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    ckpt, how = _checkpoint(args.checkpoint)
    provider = PredictedProvider(ckpt)
    ss, source = _samples()
    print(f"checkpoint: {ckpt} ({how}); raster {provider.bev.shape}; data: {source}; torch threads 1")
    r = part1(ckpt, ss, args.decisions)
    f, ra = r["features"], r["rasters"]
    print(f"\nper decision ({r['targets']:.1f} targets of 6 on average, {r['vehicles']:.0f} vehicles per snapshot, "
          f"10 snapshots):")  # fmt: skip
    print(f"  {'':<24} {'median ms':>10} {'mean ms':>10} {'CPU ms':>10}")
    print(f"  {'rasterise (as tiled)':<24} {ra[0]:10.3f} {ra[1]:10.3f} {ra[2]:10.3f}")
    print(f"  {'rasterise + predict':<24} {f[0]:10.3f} {f[1]:10.3f} {f[2]:10.3f}")
    print(f"  budget {BUDGET_MS} ms: median / budget = {f[0] / BUDGET_MS:.2f}, CPU / budget = {f[2] / BUDGET_MS:.2f}"
          f"  -> {'OK' if min(f[0], f[2]) <= BUDGET_MS else 'OVER'}")  # fmt: skip
    if not args.skip_env:
        d = part2(ckpt, args.env_decisions, args.rounds)
        if d:
            for k, what in ((0, "wall"), (1, "CPU")):
                gt, pr = d["ground_truth"][k], d["predicted"][k]
                print(f"\nenv decisions/s by {what} time: ground_truth {gt:.0f}, predicted {pr:.0f}; ratio "
                      f"{pr / gt:.2f} (target >= 0.5) -> {'OK' if pr / gt >= 0.5 else 'UNDER'}", end="")  # fmt: skip
            print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
