"""A tiny highway env and trainer with the interfaces of pdrl's env and ``pdrl train``.

Used by the evaluation tests so that evaluation, results and sweeps run for real
(real gymnasium env, real SB3 DQN models trained for a few hundred steps, real
worker processes) without SUMO. The env reads converted-scenario folders
(``index.json``, ``vehicles.parquet``, ``manifest.json``, docs/formats.md) written by
:func:`make_scenarios` through highd2sumo.scenario_format, exposes ``entries`` and ``ego_slots(name)`` like pdrl's env,
takes ``reset(options={"scenario", "ego_id"})`` and ends episodes with the info keys
evaluation reads. The trainer writes run directories laid out like ``pdrl train``'s.

Import path ``tests.evaluate.toy`` (a namespace package: run with PYTHONPATH=.).
"""

from __future__ import annotations

import json
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import numpy as np
import pandas as pd
from gymnasium import spaces

from highd2sumo import scenario_format
from highd2sumo.roadframe import RoadTable

ENV_ID = "tests.evaluate.toy:ToyHighway-v0"
LANES = 3
LENGTH_M = 300.0
SPEED = 20.0
PERIOD_S = 1.0
KEEP, LEFT, RIGHT = 0, 1, 2


def make_scenarios(root: Path, recordings=(1,), directions=(1, 2), cars: int = 8, trucks: int = 2) -> Path:
    """Converted-scenario folders ``NN-dD`` (highd2sumo.scenario_format): ``cars`` cars crossing the
    whole stretch (ego slots) plus trucks and one car that leaves early (not slots)."""
    root = Path(root)
    for rec in recordings:
        for d in directions:
            n = cars + trucks + 1
            cls = ["Car"] * cars + ["Truck"] * trucks + ["Car"]
            x_last = np.full(n, 420.0)
            x_last[-1] = 200.0  # leaves the stretch early: not an ego slot
            rows: dict[str, list] = {k: [] for k in ("frame", "id", "x", "y", "speed", "vy", "lane", "class",
                                                      "length", "width")}
            for i in range(n):
                frames = int((x_last[i] - 4.5) / (SPEED * 0.04)) + 1
                lane = i % LANES
                for k, v in (("frame", np.arange(1, frames + 1)), ("id", np.full(frames, 100 * d + i + 1)),
                             ("x", np.linspace(4.5, x_last[i], frames)), ("y", np.full(frames, 3.75 * (lane + 0.5))),
                             ("speed", np.full(frames, SPEED)), ("vy", np.zeros(frames)),
                             ("lane", np.full(frames, lane)), ("class", np.full(frames, cls[i], dtype=object)),
                             ("length", np.full(frames, 4.5)), ("width", np.full(frames, 1.8))):
                    rows[k].append(v)
            table = RoadTable.from_rows({k: np.concatenate(v) for k, v in rows.items()}, recording=rec,
                                        direction=d, lanes=LANES)
            scenario_format.write_scenario(root / scenario_format.scenario_name(rec, d), table,
                                           converter_version="tests.evaluate.toy", sources={}, stretch=(4.5, 420.0))
    scenario_format.write_index(root)
    return root


@dataclass(frozen=True)
class Entry:
    name: str
    recording: int


def _slots(scenario_dir: Path, entries: list[Entry], margin: float = 10.0) -> pd.DataFrame:
    """Cars seen within ``margin`` of both ends of the stretch, like pdrl's ego_candidates."""
    rows = []
    for e in entries:
        veh = pd.read_parquet(scenario_dir / e.name / "vehicles.parquet")
        lo, hi = scenario_format.read_manifest(scenario_dir / e.name)["stretch"]
        ok = (veh["class"] == "Car") & (veh["x_first"] <= lo + margin) & (veh["x_last"] >= hi - margin)
        rows += [(e.name, e.recording, int(v)) for v in veh.loc[ok, "id"]]
    return pd.DataFrame(rows, columns=["scenario", "recording", "ego_id"])


class ToyHighway(gymnasium.Env):
    """3 lanes, 300 m, ego at 20 m/s deciding every second; obstacles placed from the seed,
    the scenario and the ego slot. Some obstacles are 'cut-ins': hitting those is the other
    vehicle's fault."""

    metadata = {"render_modes": []}

    def __init__(self, scenario_dir: str, split: str = "train", state: str = "base",
                 traffic: str = "replay", seed: int | None = None, scenario: str = "toy",
                 recordings: tuple[int, ...] | None = None):
        if state not in ("base", "ground_truth", "predicted"):
            raise ValueError(f"state must be base, ground_truth or predicted, got {state!r}")
        self.scenario_dir, self.split, self.state, self.traffic = Path(scenario_dir), split, state, traffic
        index = scenario_format.read_index(self.scenario_dir)
        self.entries = [Entry(e["name"], e["recording"]) for e in index
                        if recordings is None or e["recording"] in recordings]
        self.slots = _slots(self.scenario_dir, self.entries)
        n = 4 + (3 if state != "base" else 0)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self._np_random_seed = seed
        self._base_seed = seed

    def ego_slots(self, name: str) -> list[int]:
        return [int(v) for v in self.slots.loc[self.slots.scenario == name, "ego_id"]]

    def rule_policy(self, name: str):
        if name == "idm":
            return lambda obs: KEEP

        def mobil(obs):
            lane = int(round(self.lane))
            ahead = self._gap(lane)
            if ahead > 2 * SPEED:
                return KEEP
            best = max((g, a) for a, ln in ((LEFT, lane + 1), (RIGHT, lane - 1)) if 0 <= ln < LANES
                       for g in [self._gap(ln)])
            return best[1] if best[0] > ahead else KEEP

        return mobil

    def _gap(self, lane: int) -> float:
        ahead = self.obstacles[(self.obstacles[:, 1] == lane) & (self.obstacles[:, 0] > self.x)]
        return float(ahead[:, 0].min() - self.x) if len(ahead) else LENGTH_M

    def _obs(self):
        lane = int(self.lane)
        gaps = [self._gap(ln) / LENGTH_M if 0 <= ln < LANES else -1.0 for ln in (lane - 1, lane, lane + 1)]
        obs = [lane / 2.0, *gaps]
        if self.state != "base":
            cut = [float(self._cut_ahead(ln)) for ln in (lane - 1, lane, lane + 1)]
            obs += cut
        return np.asarray(obs, dtype=np.float32)

    def _cut_ahead(self, lane: int) -> bool:
        ahead = self.obstacles[(self.obstacles[:, 1] == lane) & (self.obstacles[:, 0] > self.x)]
        return bool(len(ahead) and ahead[np.argmin(ahead[:, 0]), 2] > 0)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        if "scenario" in options:
            hit = self.slots[(self.slots.scenario == options["scenario"]) & (self.slots.ego_id == options["ego_id"])]
            if hit.empty:
                raise ValueError(f"{self.scenario_dir}: no ego slot {options['ego_id']} in {options['scenario']}")
            row = hit.iloc[0]
        else:
            row = self.slots.iloc[int(self.np_random.integers(len(self.slots)))]
        self.scenario, self.recording, self.ego_id = str(row.scenario), int(row.recording), int(row.ego_id)
        salt = zlib.crc32(f"{self.scenario}/{self.ego_id}".encode())
        rng = np.random.default_rng([salt, int(self.np_random.integers(2**31))])
        k = 3
        self.obstacles = np.column_stack([rng.uniform(40, LENGTH_M - 10, k), rng.integers(0, LANES, k),
                                          rng.random(k) < 0.3])
        self.lane = int(rng.integers(0, LANES))
        self.x, self.t, self.lane_changes = 0.0, 0.0, 0
        return self._obs(), {}

    def step(self, action):
        action = int(action)
        reward = 0.0
        target = self.lane + (1 if action == LEFT else -1 if action == RIGHT else 0)
        if action != KEEP and 0 <= target < LANES:
            self.lane = target
            self.lane_changes += 1
            reward -= 0.05
        x_new = self.x + SPEED * PERIOD_S
        hit = self.obstacles[(self.obstacles[:, 1] == self.lane) & (self.obstacles[:, 0] > self.x)
                             & (self.obstacles[:, 0] <= x_new)]
        self.x, self.t = x_new, self.t + PERIOD_S
        collision = len(hit) > 0
        done = collision or self.x >= LENGTH_M
        truncated = not done and self.t >= 40.0
        info = {}
        if collision:
            reward -= 1.0
        elif done:
            reward += 1.0
        if done or truncated:
            cut = bool(collision and hit[0, 2] > 0)
            info = {"collision": collision, "at_fault": (not cut) if collision else None,
                    "cause": ("cut_in" if cut else "rear_end") if collision else "",
                    "recording": self.recording, "ego_id": self.ego_id, "distance": self.x,
                    "time": self.t, "mean_speed": SPEED, "lane_changes": self.lane_changes}
        return self._obs(), reward, done, truncated, info


gymnasium.register(id="ToyHighway-v0", entry_point=ToyHighway)


def train(spec) -> str:
    """A ``pdrl train`` stand-in: SB3 DQN on the toy env for ``spec.timesteps`` steps; writes a run
    directory like ``pdrl train``'s (config.json, episodes.csv, best_model.zip, final_model.zip)."""
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)
    extra = dict(spec.extra)
    env_kwargs = {"scenario_dir": extra["scenario_dir"], "state": spec.state, "traffic": spec.traffic}
    run_dir = Path(spec.runs_dir) / f"Toy__{spec.variant}__{spec.state}__s{spec.seed}__{time.time_ns()}"
    run_dir.mkdir(parents=True)
    env = Monitor(gymnasium.make(ENV_ID, split="train", **env_kwargs), str(run_dir / "monitor"))
    model = DQN("MlpPolicy", env, learning_starts=50, buffer_size=1000, batch_size=16, train_freq=1,
                target_update_interval=50, exploration_fraction=0.5, policy_kwargs={"net_arch": [16, 16]},
                seed=spec.seed, device="cpu", verbose=0)
    model.set_logger(configure(str(run_dir), ["csv"]))
    model.learn(total_timesteps=spec.timesteps or 300, log_interval=1)
    model.save(run_dir / "final_model.zip")
    model.save(run_dir / "best_model.zip")
    mon = pd.read_csv(run_dir / "monitor.monitor.csv", skiprows=1)
    prog = pd.read_csv(run_dir / "progress.csv")
    steps = mon["l"].cumsum().to_numpy()
    loss = prog.dropna(subset=["train/loss"])
    pd.DataFrame({"episode": np.arange(1, len(mon) + 1), "timesteps": steps, "score": mon["r"],
                  "loss": np.interp(steps, loss["time/total_timesteps"], loss["train/loss"],
                                    left=np.nan) if len(loss) else np.nan}).to_csv(
        run_dir / "episodes.csv", index=False)
    (run_dir / "config.json").write_text(json.dumps({
        "env_id": ENV_ID, "state": spec.state, "traffic": spec.traffic, "scenario": "toy", "seed": spec.seed,
        "timesteps": spec.timesteps, "episodes": spec.episodes,
        "env_kwargs": json.dumps(env_kwargs), "agent": {"variant": spec.variant},
        "algo": "stable_baselines3:DQN"}, indent=2))
    env.close()
    return str(run_dir)
