"""Training-run callbacks: per-episode CSV + TensorBoard logs, live progress bar, checkpoints,
periodic evaluation with the best model kept, and the episode budget.

All of them are in one ``RunCallback`` so the order is fixed: episodes are logged in ``on_step``
(where SB3 exposes ``infos``/``dones``); checkpoints and evaluations happen in ``on_rollout_end``,
the one point where the model, its counters and the replay buffer agree.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from highd2sumo.atomic import atomic_dir, atomic_file

if TYPE_CHECKING:
    from pdrl.agents.dqn import PDRLDQN

# keys of the env's info dict at the end of an episode (the env defines them; missing ones are blank)
INFO_KEYS = ("collision", "at_fault", "lane_changes", "mean_speed", "distance")
TEXT_KEYS = ("cause", "end")  # collision cause (e.g. rear-end, cut-in) and how the episode ended
EPISODE_COLUMNS = ("episode", "timesteps", "score", "length", *INFO_KEYS, *TEXT_KEYS, "loss", "epsilon", "wall_s")
EVAL_COLUMNS = (
    "timesteps", "episodes", "eval_episodes", "mean_score", "collisions_per_100",
    "at_fault_per_100", "mean_lane_changes", "mean_speed", "best",
)
CHECKPOINT = "checkpoints/latest"


def _num(v: Any) -> float | None:
    if v is None:
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def truncate_csv(path: Path, keep: int) -> None:
    """Keep the header and the first ``keep`` data rows of ``path`` (rows after a checkpoint)."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    with atomic_file(path, mode="w") as fh:
        csv.writer(fh).writerows(rows[: keep + 1])


def count_rows(path: Path) -> int:
    if not path.exists():
        return 0
    with open(path, newline="") as fh:
        return max(0, sum(1 for _ in fh) - 1)


class CsvLog:
    """Append-only CSV with a fixed header, flushed every row (survives a kill)."""

    def __init__(self, path: Path, columns: tuple[str, ...]) -> None:
        new = not path.exists() or path.stat().st_size == 0
        self.fh = open(path, "a", newline="")  # noqa: SIM115 - closed in close()
        self.writer = csv.writer(self.fh)
        self.columns = columns
        if new:
            self.writer.writerow(columns)
            self.fh.flush()

    def write(self, row: dict[str, Any]) -> None:
        self.writer.writerow([_cell(row.get(c)) for c in self.columns])
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


@dataclass
class RunState:
    """What a checkpoint remembers beside the model and the replay buffer."""

    timesteps: int = 0
    episodes: int = 0
    eval_rows: int = 0
    best_collisions: float = math.inf
    best_score: float = -math.inf
    next_checkpoint: int = 0
    next_eval: int = 0


def evaluate(model: Any, env: VecEnv, episodes: int, seed: int | None) -> dict[str, float]:
    """Deterministic policy on ``env`` for ``episodes`` episodes; mean figures and collision rates."""
    if seed is not None:
        env.seed(seed)
    obs = env.reset()
    scores: list[float] = []
    coll: list[float] = []
    fault: list[float] = []
    lcs: list[float] = []
    speeds: list[float] = []
    while len(scores) < episodes:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, dones, infos = env.step(action)
        for done, info in zip(dones, infos, strict=True):
            if not done or len(scores) >= episodes:
                continue
            scores.append(float(info.get("episode", {}).get("r", np.nan)))
            coll.append(float(bool(info.get("collision", False))))
            fault.append(float(bool(info.get("at_fault", False))))
            lc, speed = _num(info.get("lane_changes")), _num(info.get("mean_speed"))
            lcs.append(0.0 if lc is None else lc)
            speeds.append(np.nan if speed is None else speed)
    return {
        "eval_episodes": episodes,
        "mean_score": float(np.mean(scores)),
        "collisions_per_100": 100.0 * float(np.mean(coll)),
        "at_fault_per_100": 100.0 * float(np.mean(fault)),
        "mean_lane_changes": float(np.mean(lcs)),
        "mean_speed": float(np.nanmean(speeds)) if not np.all(np.isnan(speeds)) else float("nan"),
    }


class RunCallback(BaseCallback):
    """Logs, progress bar, checkpoints, evaluation and the episode budget for one run directory."""

    model: PDRLDQN
    """The model being trained (set by SB3 when training starts; it reads the DQN's loss and epsilon)."""

    def __init__(
        self,
        run_dir: Path,
        *,
        episode_budget: int | None,
        timestep_budget: int | None,
        checkpoint_every: int,
        eval_every: int,
        eval_env: VecEnv | Callable[[], VecEnv] | None,
        eval_episodes: int,
        eval_seed: int | None,
        state: RunState | None = None,
        progress: bool = True,
    ) -> None:
        super().__init__()
        self.run_dir = Path(run_dir)
        self.episode_budget = episode_budget
        self.timestep_budget = timestep_budget
        self.checkpoint_every = checkpoint_every
        self.eval_every = eval_every
        self._eval_env = eval_env
        self.eval_episodes = eval_episodes
        self.eval_seed = eval_seed
        self.state = state or RunState(next_checkpoint=checkpoint_every, next_eval=eval_every)
        self.progress = progress
        self.recent_scores: deque[float] = deque(maxlen=100)
        self.recent_collisions: deque[float] = deque(maxlen=100)
        self._losses: list[float] = []
        self._last_updates = 0
        self._bar: Any = None
        self._t0 = time.time()
        self._open = False

    @property
    def eval_env(self) -> VecEnv | None:
        """The evaluation env; one given as a factory is made at the first evaluation."""
        if callable(self._eval_env) and not isinstance(self._eval_env, VecEnv):
            self._eval_env = self._eval_env()
        return self._eval_env

    @eval_env.setter
    def eval_env(self, env: VecEnv | Callable[[], VecEnv] | None) -> None:
        self._eval_env = env

    @property
    def eval_env_made(self) -> bool:
        return self._eval_env is None or isinstance(self._eval_env, VecEnv)

    # --- lifecycle ---------------------------------------------------------------------------
    def _on_training_start(self) -> None:
        self.open()
        self._last_updates = self.model._n_updates
        self._steps_at_start = self.model.num_timesteps
        if self.progress and self._bar is None:
            from tqdm.auto import tqdm

            total, done = (
                (self.episode_budget, self.state.episodes)
                if self.episode_budget
                else (self.timestep_budget, self.model.num_timesteps)
            )
            unit = "ep" if self.episode_budget else "step"
            self._bar = tqdm(total=total, initial=done, unit=unit, dynamic_ncols=True, smoothing=0.05)

    def open(self) -> None:
        """Open the logs (appending; after a resume TensorBoard drops events past the checkpoint)."""
        if self._open:
            return
        from torch.utils.tensorboard import SummaryWriter

        self.episodes_csv = CsvLog(self.run_dir / "episodes.csv", EPISODE_COLUMNS)
        self.eval_csv = CsvLog(self.run_dir / "eval.csv", EVAL_COLUMNS)
        self.tb = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.model.num_timesteps or None)
        self._open = True

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self._open:
            self.episodes_csv.close()
            self.eval_csv.close()
            self.tb.close()
            self._open = False

    # --- per step ---------------------------------------------------------------------------
    def _collect_loss(self) -> None:
        if self.model._n_updates != self._last_updates:
            self._losses.append(self.model.last_loss)
            self._last_updates = self.model._n_updates

    def _on_step(self) -> bool:
        self._collect_loss()
        t = self.num_timesteps
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self._log_episode(info, t)
        if self._bar is not None and not self.episode_budget:
            self._bar.update(t - self._bar.n)
        if self.episode_budget and self.state.episodes >= self.episode_budget:
            return False
        return not (self.timestep_budget and t >= self.timestep_budget)

    def _log_episode(self, info: dict[str, Any], t: int) -> None:
        self.state.episodes += 1
        ep = info.get("episode", {})
        loss = float(np.mean(self._losses)) if self._losses else float("nan")
        self._losses = []
        row: dict[str, Any] = {
            "episode": self.state.episodes,
            "timesteps": t,
            "score": _num(ep.get("r")),
            "length": ep.get("l"),
            "loss": loss,
            "epsilon": float(self.model.exploration_rate),
            "wall_s": round(time.time() - self._t0, 3),
        }
        for key in INFO_KEYS:
            v = info.get(key)
            row[key] = int(v) if isinstance(v, bool | np.bool_) else _num(v)
        for key in TEXT_KEYS:
            row[key] = None if info.get(key) is None else str(info[key])
        self.episodes_csv.write(row)
        for key in ("score", "length", *INFO_KEYS):
            if row[key] is not None:
                self.tb.add_scalar(f"episode/{key}", row[key], t)
        if not math.isnan(loss):
            self.tb.add_scalar("train/loss", loss, t)
        self.tb.add_scalar("train/epsilon", row["epsilon"], t)
        if row["score"] is not None:
            self.recent_scores.append(row["score"])
        self.recent_collisions.append(float(bool(info.get("collision", False))))
        if self._bar is not None:
            if self.episode_budget:
                self._bar.update(1)
            sps = (t - self._steps_at_start) / max(time.time() - self._t0, 1e-9)
            self._bar.set_postfix(
                eps=f"{row['epsilon']:.2f}",
                loss=f"{loss:.3g}",
                score100=f"{np.mean(self.recent_scores):.2f}" if self.recent_scores else "-",
                coll100=f"{100 * np.mean(self.recent_collisions):.0f}%",
                sps=f"{sps:.0f}",
                refresh=False,
            )

    # --- consistent points: checkpoints and evaluation -----------------------------------------
    def _on_rollout_end(self) -> None:
        t = self.model.num_timesteps
        if self._eval_env is not None and self.eval_every > 0 and t >= self.state.next_eval:
            self.state.next_eval = (t // self.eval_every + 1) * self.eval_every
            self.run_evaluation()
        if self.checkpoint_every > 0 and t >= self.state.next_checkpoint:
            self.state.next_checkpoint = (t // self.checkpoint_every + 1) * self.checkpoint_every
            self.save_checkpoint()

    def run_evaluation(self) -> dict[str, float]:
        if self.eval_env is None:
            raise RuntimeError("RunCallback.run_evaluation needs an eval_env")
        res = evaluate(self.model, self.eval_env, self.eval_episodes, self.eval_seed)
        s = self.state
        better = (res["collisions_per_100"], -res["mean_score"]) < (s.best_collisions, -s.best_score)
        if better:
            s.best_collisions, s.best_score = res["collisions_per_100"], res["mean_score"]
            with atomic_file(self.run_dir / "best_model.zip", mode="wb") as fh:
                self.model.save(fh)
        row = {"timesteps": self.model.num_timesteps, "episodes": s.episodes, **res, "best": int(better)}
        self.eval_csv.write(row)
        s.eval_rows += 1
        for key, v in res.items():
            self.tb.add_scalar(f"eval/{key}", v, self.model.num_timesteps)
        return res

    def save_checkpoint(self) -> None:
        """Model, replay buffer and run state into ``checkpoints/latest`` in one atomic rename."""
        self.state.timesteps = self.model.num_timesteps
        self.tb.flush()
        with atomic_dir(self.run_dir / CHECKPOINT, force=True) as tmp:
            self.model.save(tmp / "model.zip")
            self.model.save_replay_buffer(tmp / "replay_buffer.pkl")
            (tmp / "state.json").write_text(json.dumps(self.state.__dict__, indent=1))


def find_checkpoint(run_dir: Path) -> Path | None:
    """The latest complete checkpoint folder (or the one left aside by an interrupted replace)."""
    for p in (run_dir / CHECKPOINT, (run_dir / CHECKPOINT).with_name(".latest.old")):
        if (p / "state.json").exists() and (p / "model.zip").exists() and (p / "replay_buffer.pkl").exists():
            return p
    return None


def load_state(ckpt: Path) -> RunState:
    return RunState(**json.loads((ckpt / "state.json").read_text()))
