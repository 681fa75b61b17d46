"""``pdrl train`` / ``python train.py``: train one DQN variant on the highway env.

Examples::

    python train.py --variant duelling --state ground_truth --seed 1
    python train.py --variant noisy --episodes 500 --n-envs 2
    python train.py --resume runs/Highway-v0__duelling__ground_truth__s1__20260101-120000
    python train.py --env-id CartPole-v1 --variant double --timesteps 20000   # any gymnasium env

A run directory ``runs/<env>__<variant>__<state>__s<seed>__<YYYYmmdd-HHMMSS>`` receives
``config.json`` (the resolved config), ``run_info.json`` (versions, seed, command line),
``episodes.csv`` (one row per training episode), ``eval.csv``, ``tb/`` (TensorBoard),
``checkpoints/latest/`` (model + replay buffer + counters), ``best_model.zip`` and ``final_model.zip``.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Literal

from pdrl.agents.config import AgentConfig, variant_names
from pdrl.agents.config_cli import add_dataclass_arguments, build_dataclass, from_dict, to_dict
from pdrl.envs.config import StateMode, TrafficMode, check_modes

PDRL_ENV_PREFIX = "pdrl/"
DEFAULT_EPISODES = 7_000  # the paper's budget to convergence


class TrainError(Exception):
    """A configuration problem, reported as one line without a traceback."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run: environment, budget, logging; the agent in ``agent``."""

    env_id: str = "pdrl/Highway-v0"
    """Gymnasium env id. Any registered env works (e.g. CartPole-v1); the pdrl options below apply to pdrl/ envs."""
    state: StateMode = StateMode.BASE
    """State given to the agent: base (positions, speeds), ground_truth (+ true lane-change intention and TTLC, replay traffic only) or predicted (+ the predictor's intention and TTLC)."""
    traffic: TrafficMode = TrafficMode.REPLAY
    """Other vehicles: replay (follow the recording exactly, cannot react to the ego) or reactive (SUMO drives them from the recorded starts)."""
    predictor_checkpoint: str | None = None
    """Trained lane-change intention / TTLC predictor for --state predicted (default: the env's)."""
    decision_period: float | None = None
    """Time between the agent's decisions in s, a multiple of the 0.04 s simulation step (default: the env's, 0.4 s)."""
    scenario: str = "synthetic"
    """Scenario config: a name in scenarios/ (synthetic, highd) or a path to a .toml; it names the converted scenario directory and the splits."""
    seed: int = 1
    """Seed of torch, numpy, the exploration and the envs (env i gets seed + i)."""
    episodes: int | None = None
    """Training budget in episodes (default 7000, the paper's; exclusive with --timesteps)."""
    timesteps: int | None = None
    """Training budget in decision steps (exclusive with --episodes)."""
    n_envs: int = 1
    """Parallel environments, each in its own subprocess (libsumo runs one simulation per process); one runs in-process."""
    vec_env: Literal["auto", "subproc", "dummy"] = "auto"
    """auto: one training env in-process, several in subprocesses; a pdrl evaluation env in a subprocess (libsumo runs one simulation per process)."""
    env_kwargs: str = ""
    """Extra keyword arguments for gymnasium.make as JSON, e.g. '{"decision_period": 1.0}'."""
    checkpoint_every: int = 10_000
    """Decision steps between checkpoints (model, replay buffer, counters); 0 = none. A kill loses at most this much."""
    eval_every: int = 25_000
    """Decision steps between evaluations on the validation split (best model kept); 0 = none."""
    eval_episodes: int = 10
    """Episodes per evaluation (deterministic policy, same seeds every time)."""
    runs_dir: str = "runs"
    """Folder that receives the run directory."""
    progress: bool = True
    """Show a progress bar with live figures (epsilon, loss, score and collisions over the last 100 episodes, steps/s)."""
    torch_threads: int = 1
    """torch CPU threads (1 is as fast as 2 for this small MLP and leaves a core to the env)."""
    device: str = "cpu"
    """torch device (cpu; cuda if you have one)."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """The agent: variant and hyperparameters."""

    def __post_init__(self) -> None:
        for name, enum in (("state", StateMode), ("traffic", TrafficMode)):
            try:
                object.__setattr__(self, name, enum(getattr(self, name)))
            except ValueError:
                raise TrainError(f"--{name} {getattr(self, name)!r}: expected one of {', '.join(enum)}") from None

    @property
    def is_pdrl_env(self) -> bool:
        return self.env_id.startswith(PDRL_ENV_PREFIX)

    def with_budget(self) -> TrainConfig:
        if self.episodes is not None and self.timesteps is not None:
            raise TrainError("give --episodes or --timesteps, not both")
        if self.episodes is None and self.timesteps is None:
            return dataclasses.replace(self, episodes=DEFAULT_EPISODES)
        return self

    def validate(self) -> None:
        if (self.episodes is not None and self.episodes < 1) or (self.timesteps is not None and self.timesteps < 1):
            raise TrainError("the budget (--episodes / --timesteps) must be >= 1")
        if self.n_envs < 1:
            raise TrainError(f"--n-envs must be >= 1, got {self.n_envs}")
        if self.eval_episodes < 1:
            raise TrainError(f"--eval-episodes must be >= 1, got {self.eval_episodes}")
        if self.checkpoint_every < 0 or self.eval_every < 0:
            raise TrainError("--checkpoint-every and --eval-every must be >= 0 (0 = off)")
        if self.torch_threads < 1:
            raise TrainError(f"--torch-threads must be >= 1, got {self.torch_threads}")
        self.extra_env_kwargs()
        try:
            self.agent.resolved()
        except ValueError as exc:
            raise TrainError(str(exc)) from None
        if self.is_pdrl_env:
            if self.predictor_checkpoint is not None:
                if not StateMode(self.state).needs_checkpoint:
                    raise TrainError("--predictor-checkpoint only applies to --state predicted")
                if not Path(self.predictor_checkpoint).exists():
                    raise TrainError(f"--predictor-checkpoint {self.predictor_checkpoint}: no such file")
            if self.decision_period is not None and self.decision_period <= 0:
                raise TrainError(f"--decision-period must be > 0 s, got {self.decision_period}")
            try:
                check_modes(self.state, self.traffic, owner="pdrl train")
            except ValueError as exc:
                raise TrainError(str(exc)) from None
            self.check_env_options()
            scenario_dir = self.scenario_dir()
            if not scenario_dir.is_dir():
                raise TrainError(
                    f"scenario directory {scenario_dir} (from scenario config '{self.scenario}') does not exist; "
                    "build it first: `make convert-highd` (synthetic default) or "
                    "`make convert-highd HIGHD_DIR=/path/to/highD`"
                )
            self.check_recordings(scenario_dir)

    def check_env_options(self) -> None:
        """Validate the env options here, where an error reads well (not in an env subprocess)."""
        try:
            from pdrl.envs.config import EnvConfig
        except ImportError:  # an env package without a config class: the env checks its own options
            return
        kw = self.env_kwargs_for("train", self.seed)
        kw.pop("render_mode", None)
        try:
            EnvConfig.from_kwargs(**kw)
        except (TypeError, ValueError) as exc:
            raise TrainError(f"env option: {exc}") from None

    def scenario_dir(self) -> Path:
        """The converted scenario folder the env will read (an env_kwargs scenario_dir wins; a relative
        one resolves against $PDRL_ROOT or the current folder, as in the env)."""
        from pdrl.paths import project_root

        override = self.extra_env_kwargs().get("scenario_dir")
        if override:
            return project_root() / override
        return Path(self.scenario_config().scenario_dir)

    def scenario_config(self) -> Any:
        from highd2sumo.splits import load_config
        from pdrl.paths import project_root

        try:
            return load_config(self.scenario, base=project_root())
        except (FileNotFoundError, ValueError) as exc:
            raise TrainError(str(exc)) from None

    def check_recordings(self, scenario_dir: Path) -> None:
        """Every split the run uses (train; validation unless --eval-every 0) has converted scenarios in
        ``scenario_dir``; otherwise its env would fail in its worker. Says which recordings the folder
        holds and how to pick others (a partial HighD copy misses whole splits)."""
        from highd2sumo.errors import ScenarioError
        from pdrl.sim.scenario import read_index

        try:
            have = sorted({e.recording for e in read_index(scenario_dir)})
        except (FileNotFoundError, ScenarioError) as exc:
            raise TrainError(str(exc)) from None
        override = self.extra_env_kwargs().get("recordings")
        notes = []
        for split in ("train", "validation") if self.eval_every > 0 else ("train",):
            if override is not None:
                want, what, fix = tuple(override), "the recordings of --env-kwargs", "list recordings it has there"
            else:
                sc = self.scenario_config()
                try:
                    want = sc.split("drl", split)
                except KeyError as exc:
                    raise TrainError(exc.args[0]) from None
                what = f"the {split} split of scenario config '{self.scenario}'"
                fix = (f"pick recordings it has with --scenario MY.toml (a copy of {sc.source} whose [splits.drl] "
                       f"{split} lists them)")
                if split == "validation":
                    fix += ", or train without validation: --eval-every 0"
            missing = [r for r in want if r not in have]
            if len(missing) == len(want):
                raise TrainError(
                    f"{what} is recordings {_ranges(want)}, none of which is in {scenario_dir} (it holds "
                    f"recordings {_ranges(have) or 'none'}); {fix}"
                )
            if missing:
                notes.append(f"pdrl train: note: {what} lists recordings {_ranges(missing)}, which {scenario_dir} "
                             f"does not hold; using {_ranges([r for r in want if r in have])}")
        for note in notes:  # after the checks, so that an error stays the only line
            print(note, file=sys.stderr)

    def extra_env_kwargs(self) -> dict[str, Any]:
        if not self.env_kwargs:
            return {}
        try:
            kw = json.loads(self.env_kwargs)
        except json.JSONDecodeError as exc:
            raise TrainError(f"--env-kwargs is not valid JSON ({exc}): {self.env_kwargs!r}") from None
        if not isinstance(kw, dict):
            raise TrainError(f"--env-kwargs must be a JSON object, got {self.env_kwargs!r}")
        return kw

    def env_kwargs_for(self, split: str, seed: int) -> dict[str, Any]:
        """Keyword arguments for gymnasium.make for one env of ``split``."""
        kw: dict[str, Any] = {}
        if self.is_pdrl_env:
            kw = dict(traffic=self.traffic, state=self.state, split=split, seed=seed, scenario=self.scenario)
            if self.predictor_checkpoint is not None:
                kw["predictor_checkpoint"] = self.predictor_checkpoint
            if self.decision_period is not None:
                kw["decision_period"] = self.decision_period
        kw.update(self.extra_env_kwargs())
        return kw


def _ranges(recordings: Any) -> str:
    """``[1, 2, 3, 5, 7, 8]`` -> ``"1-3, 5, 7-8"``."""
    runs: list[list[int]] = []
    for r in sorted(set(recordings)):
        if runs and r == runs[-1][-1] + 1:
            runs[-1].append(r)
        else:
            runs.append([r])
    return ", ".join(str(g[0]) if len(g) == 1 else f"{g[0]}-{g[-1]}" for g in runs)


# --- environments ----------------------------------------------------------------------------------
# An env that fails inside its worker subprocess would otherwise kill the worker with a traceback and
# leave the parent a bare ConnectionResetError / EOFError. The worker side (env_factory's thunk and its
# ReportErrors wrapper) catches the exception at construction, reset and step, writes its message and traceback
# to a report file and ends the worker quietly; the parent (EnvWorkers.failure) turns the broken pipe
# into a TrainError carrying that message. In-process envs (DummyVecEnv) raise EnvFailure directly.


class EnvFailure(TrainError):
    """The env's own error, as one line; its traceback and when it happened are kept beside."""

    def __init__(self, message: str, traceback_text: str = "", during: str = "") -> None:
        super().__init__(message)
        self.traceback = traceback_text
        self.during = during


def env_message(exc: BaseException) -> str:
    """The exception's own message on one line; the type is named unless it is a plain input error."""
    if isinstance(exc, KeyError) and len(exc.args) == 1 and isinstance(exc.args[0], str):
        text = exc.args[0]  # str(KeyError) would quote it
    else:
        text = str(exc)
    text = " ".join(text.split()) or "(no message)"
    if isinstance(exc, EnvFailure | ValueError | OSError | LookupError):
        return text
    return f"{type(exc).__name__}: {text}"


def _fail(exc: BaseException, report: str | None, during: str) -> Any:
    import traceback

    failure = EnvFailure(env_message(exc), traceback.format_exc(), during)
    if report is None:  # in-process: the caller gets the one-line error
        raise failure from exc
    from highd2sumo.atomic import atomic_file

    with atomic_file(Path(report)) as fh:
        json.dump({"message": str(failure), "during": during, "traceback": failure.traceback}, fh)
    raise SystemExit(1)  # multiprocessing ends the worker quietly on SystemExit (no traceback)


@functools.cache
def _report_errors_wrapper() -> type:
    import gymnasium as gym

    class ReportErrors(gym.Wrapper):
        """Reports an exception from reset / step through ``_fail`` (worker: report file, in-process: EnvFailure)."""

        def __init__(self, env: Any, report: str | None) -> None:
            super().__init__(env)
            self._report = report

        def reset(self, **kwargs: Any) -> Any:
            try:
                return self.env.reset(**kwargs)
            except Exception as exc:
                return _fail(exc, self._report, "reset")

        def step(self, action: Any) -> Any:
            try:
                return self.env.step(action)
            except Exception as exc:
                return _fail(exc, self._report, "step")

    return ReportErrors


def env_factory(env_id: str, kwargs: dict[str, Any], report: str | None = None) -> Callable[[], Any]:
    """A picklable thunk that creates the env (in the subprocess, so libsumo starts there).

    ``report``: a file for the env's error when it runs in a worker subprocess (None: in-process)."""

    def make() -> Any:
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        try:
            if env_id.startswith(PDRL_ENV_PREFIX):
                import pdrl  # noqa: F401 - registers the pdrl/ env ids
            env = gym.make(env_id, **kwargs)
        except Exception as exc:
            return _fail(exc, report, "construction")
        return Monitor(_report_errors_wrapper()(env, report))

    return make


class EnvWorkers:
    """The report files of one training run's worker subprocesses, and reading them back."""

    def __init__(self) -> None:
        import tempfile

        self.dir = Path(tempfile.mkdtemp(prefix="pdrl-env-reports-"))
        self.venvs: dict[str, Any] = {}

    def report(self, split: str, i: int) -> str:
        return str(self.dir / f"{split}-{i}.json")

    def failure(self, env_id: str, exc: BaseException) -> EnvFailure:
        """The worker's own error behind a broken pipe ``exc`` (or what is known without one)."""
        for f in sorted(self.dir.glob("*.json")):
            data = json.loads(f.read_text())
            return EnvFailure(data["message"], data.get("traceback", ""), data.get("during", ""))
        for split, venv in self.venvs.items():
            for i, proc in enumerate(getattr(venv, "processes", [])):
                proc.join(timeout=5)
                if proc.exitcode not in (None, 0):
                    how = f"killed by signal {-proc.exitcode}" if proc.exitcode < 0 else f"exit code {proc.exitcode}"
                    return EnvFailure(f"the {env_id} env of the {split} split (worker {i}) died without a message ({how})")
        return EnvFailure(f"the {env_id} env's worker subprocess died without a message ({exc!r})")

    def close(self) -> None:
        import shutil

        for venv in self.venvs.values():
            close_vec_env(venv)
        shutil.rmtree(self.dir, ignore_errors=True)


WORKER_DIED = (EOFError, ConnectionError, BrokenPipeError)
"""What the parent sees when a worker subprocess has ended (SB3's SubprocVecEnv pipes)."""


def close_vec_env(venv: Any) -> None:
    """Close a vec env, also one whose worker died (a broken pipe: the other workers are terminated)."""
    try:
        venv.close()
    except WORKER_DIED:
        for proc in getattr(venv, "processes", []):
            if proc.is_alive():
                proc.terminate()
            proc.join(timeout=5)
        venv.closed = True


def uses_subprocesses(cfg: TrainConfig, split: str, n: int) -> bool:
    """Whether ``make_vec_env`` runs the ``n`` envs of ``split`` in subprocesses.

    ``auto``: several envs step in parallel subprocesses. One training env runs in this process: the
    pipeline is synchronous (the agent waits for the env, the env for the agent), so a subprocess buys
    no parallelism and costs a pipe round trip per decision (pickling, two wake-ups; 0.3-2 ms here,
    more than the update). A pdrl env's libsumo simulation is one per process, so every other pdrl env
    (the evaluation env) runs in a subprocess and never shares the training env's simulation."""
    if cfg.vec_env != "auto":
        return cfg.vec_env == "subproc"
    return n > 1 or (cfg.is_pdrl_env and split != "train")


def make_vec_env(cfg: TrainConfig, split: str, n: int, seed: int, workers: EnvWorkers | None = None,
                 *, subproc: bool | None = None) -> Any:
    """``n`` envs of ``split`` (in subprocesses when ``subproc``; None: ``uses_subprocesses``). With
    ``workers``, an env's error in its subprocess becomes an EnvFailure with the env's message, and
    ``workers.close()`` closes the vec env."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if subproc is None:
        subproc = uses_subprocesses(cfg, split, n)
    kwargs = [cfg.env_kwargs_for(split, seed + i) for i in range(n)]
    if not subproc:
        venv: DummyVecEnv | SubprocVecEnv = DummyVecEnv([env_factory(cfg.env_id, kw) for kw in kwargs])
    else:
        reports = [workers.report(split, i) if workers is not None else None for i in range(n)]
        try:
            venv = SubprocVecEnv([env_factory(cfg.env_id, kw, r) for kw, r in zip(kwargs, reports, strict=True)])
        except WORKER_DIED as exc:
            if workers is None:
                raise
            raise workers.failure(cfg.env_id, exc) from None
    if workers is not None:
        workers.venvs[split] = venv
    return venv


# --- run directory --------------------------------------------------------------------------------
def run_name(cfg: TrainConfig, now: time.struct_time | None = None) -> str:
    env = cfg.env_id.split(":")[-1].split("/")[-1]
    stamp = time.strftime("%Y%m%d-%H%M%S", now or time.localtime())
    return f"{env}__{cfg.agent.variant_label()}__{cfg.state}__s{cfg.seed}__{stamp}"


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def git_commit() -> str | None:
    """The commit of the checkout this code runs from (None outside a git checkout)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def cpu_model() -> str | None:
    """The CPU's model name (``/proc/cpuinfo``; else ``platform.processor()``), None when unknown."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.partition(":")[2].strip() or None
    except OSError:
        pass
    return platform.processor() or None


def cpu_capability() -> str | None:
    """The instruction set torch's CPU kernels use here ("AVX512", "AVX2", ...): results that run a
    convolution (the predictor in the predicted state) can differ in the last bits between kinds."""
    import torch

    try:
        return str(torch.backends.cpu.get_cpu_capability())
    except (AttributeError, RuntimeError):
        return None


def run_info(cfg: TrainConfig, argv: list[str]) -> dict[str, Any]:
    import torch

    dists = ("pdrl", "stable-baselines3", "gymnasium", "torch", "numpy", "eclipse-sumo", "libsumo", "sumolib")
    info: dict[str, Any] = {
        "seed": cfg.seed,
        "argv": argv,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "cpu_model": cpu_model(),
        "cpu_capability": cpu_capability(),
        "torch_threads": cfg.torch_threads,
        "versions": {d: _version(d) for d in dists},
    }
    info["versions"]["torch"] = torch.__version__
    info["git_commit"] = git_commit()
    try:
        import pdrl

        info["versions"]["pdrl"] = pdrl.__version__
    except (ImportError, AttributeError):
        pass
    return info


def _write_json(path: Path, data: dict[str, Any]) -> None:
    from highd2sumo.atomic import atomic_file

    with atomic_file(path) as fh:
        json.dump(data, fh, indent=2, default=str)


def config_from_json(path: Path) -> TrainConfig:
    try:
        return from_dict(TrainConfig, json.loads(path.read_text()))
    except (OSError, ValueError, TypeError) as exc:
        raise TrainError(f"{path}: cannot read the run config ({exc})") from None


# --- the command ------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pdrl train",
        description=(
            "Train a DQN variant (" + ", ".join(variant_names()) + ") to choose lane keep / left / right "
            "on the highway env. Defaults are the paper's hyperparameters; the budget defaults to 7000 "
            "episodes. Every run writes a run directory with its config, logs (CSV, TensorBoard), "
            "checkpoints, the best model on the validation split and the final model."
        ),
        epilog=(
            "examples:\n"
            "  python train.py --variant duelling --state ground_truth --seed 1\n"
            "  python train.py --variant noisy --episodes 500 --n-envs 2\n"
            "  python train.py --variant double --dueling            # compose: double + duelling\n"
            "  python train.py --resume runs/<run dir>                # continue after a kill\n"
            "  python train.py --env-id CartPole-v1 --timesteps 20000 # any gymnasium env\n"
            "Run directories: runs/<env>__<variant>__<state>__s<seed>__<YYYYmmdd-HHMMSS>/"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--resume",
        metavar="RUN_DIR",
        default=None,
        help="continue the run in RUN_DIR from its latest checkpoint (its config.json is used; other options are ignored)",
    )
    add_dataclass_arguments(parser, TrainConfig)
    return parser


def parse_config(argv: list[str]) -> tuple[TrainConfig, Path | None]:
    args = vars(build_parser().parse_args(argv))
    resume = args.pop("resume")
    if resume is not None:
        if args:
            ignored = ", ".join("--" + k.replace("_", "-") for k in args)
            print(f"pdrl train: note: --resume uses the run's config.json; ignoring {ignored}", file=sys.stderr)
        run_dir = Path(resume)
        if not (run_dir / "config.json").exists():
            raise TrainError(f"--resume {run_dir}: no config.json there (is it a run directory?)")
        return config_from_json(run_dir / "config.json"), run_dir
    cfg = build_dataclass(TrainConfig, args).with_budget()
    return cfg, None


def _learn(cfg: TrainConfig, run_dir: Path, ckpt: Path | None, workers: EnvWorkers) -> None:
    """Build the envs and the agent (fresh or from ``ckpt``), train, evaluate, save the final model."""
    from pdrl.agents.callbacks import RunCallback, load_state, truncate_csv
    from pdrl.agents.config import make_agent
    from pdrl.agents.dqn import PDRLDQN

    env = make_vec_env(cfg, "train", cfg.n_envs, cfg.seed, workers)

    def make_eval_env() -> Any:  # at the first evaluation: a run without one before the end needs no subprocess
        return make_vec_env(cfg, "validation", 1, cfg.seed + 10_000, workers)

    eval_env = make_eval_env if cfg.eval_every > 0 else None
    if ckpt is None:
        model = make_agent(cfg.agent, env, seed=cfg.seed, episode_budget=cfg.episodes, device=cfg.device)
        state = None
    else:
        model = PDRLDQN.load(ckpt / "model.zip", env=env, device=cfg.device)
        model.load_replay_buffer(ckpt / "replay_buffer.pkl")
        state = load_state(ckpt)
        model.set_random_seed(cfg.seed + state.timesteps)  # fresh, reproducible streams after a resume
        truncate_csv(run_dir / "episodes.csv", state.episodes)
        truncate_csv(run_dir / "eval.csv", state.eval_rows)
        print(
            f"resuming {run_dir} at step {model.num_timesteps}, episode {state.episodes}, "
            f"epsilon {model.exploration_rate:.3f}",
            file=sys.stderr,
        )
    callback = RunCallback(
        run_dir,
        episode_budget=cfg.episodes,
        timestep_budget=cfg.timesteps,
        checkpoint_every=cfg.checkpoint_every,
        eval_every=cfg.eval_every,
        eval_env=eval_env,
        eval_episodes=cfg.eval_episodes,
        eval_seed=cfg.seed + 10_000,
        state=state,
        progress=cfg.progress,
    )
    if cfg.timesteps is not None:
        remaining = cfg.timesteps - model.num_timesteps
    else:
        remaining = 10**12  # stopped by the episode budget in the callback
    if remaining > 0 and not (cfg.episodes and callback.state.episodes >= cfg.episodes):
        model.learn(
            total_timesteps=remaining,
            callback=callback,
            log_interval=None,  # type: ignore[arg-type]  # SB3 takes None (no log dumps), annotates int
            reset_num_timesteps=ckpt is None,
        )
    if eval_env is not None:  # the final policy competes for best_model too
        if not callback.eval_env_made and not uses_subprocesses(cfg, "train", cfg.n_envs):
            # no evaluation yet and training is over: the training env's simulation (in this process) is
            # closed, so the evaluation env can run here instead of starting a subprocess (the same episodes)
            close_vec_env(env)
            callback.eval_env = make_vec_env(cfg, "validation", 1, cfg.seed + 10_000, workers, subproc=False)
        callback.init_callback(model)
        callback.open()
        callback.run_evaluation()
    callback.close()
    from highd2sumo.atomic import atomic_file

    with atomic_file(run_dir / "final_model.zip", mode="wb") as fh:
        model.save(fh)


ENV_ERROR_LOG = "env_error.log"
"""Written into the run directory when the env fails: its traceback (the terminal shows its message)."""


def _keep_traceback(run_dir: Path, failure: EnvFailure) -> None:
    if failure.traceback:
        (run_dir / ENV_ERROR_LOG).write_text(failure.traceback)
        during = f" at {failure.during}" if failure.during else ""
        print(f"pdrl train: the env failed{during}; its traceback: {run_dir / ENV_ERROR_LOG}", file=sys.stderr)


def train(cfg: TrainConfig, *, resume_dir: Path | None = None, argv: list[str] | None = None) -> Path:
    """Run (or continue) one training run; returns its run directory."""
    import torch

    from pdrl.agents.callbacks import find_checkpoint

    cfg.validate()
    torch.set_num_threads(cfg.torch_threads)
    if resume_dir is None:
        cfg = dataclasses.replace(cfg, agent=cfg.agent.resolved())
        run_dir = Path(cfg.runs_dir) / run_name(cfg)
        while run_dir.exists():  # two runs started in the same second
            run_dir = run_dir.with_name(run_dir.name + "x")
        run_dir.mkdir(parents=True)
        _write_json(run_dir / "config.json", to_dict(cfg))
        _write_json(run_dir / "run_info.json", run_info(cfg, argv or []))
    else:
        run_dir = resume_dir
    print(f"run directory: {run_dir}", file=sys.stderr)
    ckpt = find_checkpoint(run_dir) if resume_dir is not None else None
    if resume_dir is not None and ckpt is None:
        raise TrainError(f"--resume {run_dir}: no complete checkpoint in {run_dir / 'checkpoints'}")

    workers = EnvWorkers()
    try:
        _learn(cfg, run_dir, ckpt, workers)
    except WORKER_DIED as exc:
        failure = workers.failure(cfg.env_id, exc)
        _keep_traceback(run_dir, failure)
        raise failure from None
    except EnvFailure as failure:
        _keep_traceback(run_dir, failure)
        raise
    finally:
        workers.close()
    return run_dir


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        cfg, resume_dir = parse_config(argv)
        run_dir = train(cfg, resume_dir=resume_dir, argv=argv)
    except TrainError as exc:
        print(f"pdrl train: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "\npdrl train: interrupted; continue from the last checkpoint with --resume RUN_DIR", file=sys.stderr
        )
        return 130
    print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
