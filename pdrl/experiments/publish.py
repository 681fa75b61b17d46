"""``pdrl publish RUN_DIR... [--out docs/results/agents]``: trained agents as small folders that
evaluate without training, without the stable-baselines3 zip and without unpickling anything.

One folder per run, named as the run (docs/agents.md, "Published agents"):

- ``model.safetensors``: the online Q-network's tensors (``q_net.*`` of the policy's state dict,
  float32), all a greedy policy needs; tens to a few hundred kB;
- ``config.json``: the run's config, byte for byte (variant and switches, network sizes, state
  mode, traffic, env options: what evaluation rebuilds the policy and the env from);
- ``training.csv.gz``: the training log's episode, timesteps, score and loss columns (the page's
  loss and score figures), gzip without a timestamp;
- ``manifest.json``: what the agent is (variant, state, seed, network), where it comes from
  (training episodes and timesteps, commit, CPU model, the source model's sha256) and the sha256
  and size of the other files, checked before any is read.

``pdrl evaluate OUT/<run>`` evaluates such a folder as it evaluates the run (the same rows in
``episodes.csv`` and ``runs.csv`` on the same kind of CPU); a folder whose files do not match its
manifest is refused.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import platform
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import torch as th

from highd2sumo.atomic import atomic_dir
from pdrl.agents.weights import (
    CONFIG,
    FORMAT,
    FORMAT_VERSION,
    MANIFEST,
    TRAINING_LOG_FILE,
    WEIGHTS,
    ModelFileError,
    q_net_state,
    read_manifest,
    safetensors_bytes,
    sha256_hex,
)
from pdrl.experiments.runs import (
    LOG_COLUMNS,
    MODEL_FILES,
    RUN_CONFIG,
    RunInfo,
    agent_config,
    load_policy,
    published_log_bytes,
    read_run,
    read_training_log,
)
from pdrl.experiments.train import cpu_capability, cpu_model, git_commit

DEFAULT_OUT = "docs/results/agents"


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _training(run: RunInfo) -> dict[str, Any]:
    """Training episodes and timesteps (the run's log), commit and CPU (its run_info.json); a published
    folder passes on its manifest's."""
    if (run.run_dir / MANIFEST).exists():
        prior = read_manifest(run.run_dir)
        return {k: prior.get(k) for k in ("training_episodes", "training_timesteps", "training_commit",
                                          "cpu_model", "cpu_capability", "versions", "model", "source_model",
                                          "source_model_sha256")}
    log = read_training_log(run.run_dir)
    steps = log["timesteps"].max() if len(log) else math.nan
    info = _json(run.run_dir / "run_info.json")
    model = next((kind for kind, name in MODEL_FILES.items() if name == run.model_path.name), None)
    return {
        "training_episodes": int(len(log)) if len(log) else None,
        "training_timesteps": None if math.isnan(float(steps)) else int(steps),
        "training_commit": info.get("git_commit"),
        "cpu_model": info.get("cpu_model"),
        "cpu_capability": info.get("cpu_capability"),
        "versions": info.get("versions"),
        "model": model,
        "source_model": run.model_path.name,
        "source_model_sha256": sha256_hex(run.model_path.read_bytes()),
    }


def training_log_bytes(run: RunInfo) -> bytes | None:
    """The run's training log (episode, timesteps, score, loss) as gzip'd CSV, the same bytes for the
    same log; a published folder passes on its own; None without a log."""
    if (run.run_dir / MANIFEST).exists():
        return published_log_bytes(run.run_dir)
    log = read_training_log(run.run_dir)
    if log.empty:
        return None
    text = log[list(LOG_COLUMNS)].to_csv(index=False, float_format="%.6g", lineterminator="\n")
    return gzip.compress(text.encode(), compresslevel=9, mtime=0)


def agent_files(run: RunInfo) -> tuple[bytes, bytes, bytes | None, dict[str, Any], dict[str, th.Tensor]]:
    """(weights, config, training log, manifest, the Q-network's tensors) of the run's published folder;
    the model is loaded as evaluation loads it (no unpickling, checked against the config)."""
    policy = load_policy(run)
    agent = agent_config(run)
    state = q_net_state(policy)
    # one metadata key: safetensors writes the metadata map in no fixed order, and the bytes must repeat
    weights = safetensors_bytes(state, {"format": FORMAT})
    config = (run.run_dir / RUN_CONFIG).read_bytes()
    log = training_log_bytes(run)
    ckpt = dict(run.env_kwargs).get("predictor_checkpoint")
    ckpt_path = Path(str(ckpt)) if ckpt is not None else None
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "run": run.name,
        "variant": run.variant,
        "state": run.state,
        "traffic": run.traffic,
        "seed": run.seed,
        "env_id": run.env_id,
        **_training(run),
        "network": {
            "observation_shape": list(policy.observation_space.shape or ()),
            "n_actions": int(getattr(policy.action_space, "n", 0)),
            "net_arch": list(agent.net_arch),
            "activation": "relu",
            "dueling": bool(agent.dueling),
            "noisy": bool(agent.noisy),
            "sigma0": agent.sigma0,
        },
        "weights_file": WEIGHTS,
        "weights_sha256": sha256_hex(weights),
        "weights_bytes": len(weights),
        "config_file": CONFIG,
        "config_sha256": sha256_hex(config),
        "training_log_file": None if log is None else TRAINING_LOG_FILE,
        "training_log_sha256": None if log is None else sha256_hex(log),
        "predictor_checkpoint": None if ckpt_path is None else str(ckpt_path),
        "predictor_checkpoint_sha256": (sha256_hex(ckpt_path.read_bytes())
                                        if ckpt_path is not None and ckpt_path.is_file() else None),
        "published_with": {"commit": git_commit(), "cpu_model": cpu_model(), "cpu_capability": cpu_capability(),
                           "python": platform.python_version(),
                           "torch": _version("torch"), "safetensors": _version("safetensors")},
    }
    return weights, config, log, manifest, state


def publish(run_dirs: Sequence[str | Path], out: str | Path = DEFAULT_OUT, *, model: str = "best",
            force: bool = False) -> list[Path]:
    """Write one published folder per run under ``out`` (named as the run); returns them. Every run is
    read and checked before anything is written; each folder appears whole or not at all, and is read
    back as ``pdrl evaluate`` reads it."""
    runs = [read_run(d, model=model) for d in run_dirs]
    names = [r.name for r in runs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"two runs share the name {twice[0]!r}: their published folders would collide")
    out = Path(out)
    if not force:
        for n in names:
            if (out / n).exists():
                raise FileExistsError(f"{out / n} exists; pass --force to overwrite it")
    files = [agent_files(r) for r in runs]
    written = []
    for run, (weights, config, log, manifest, state) in zip(runs, files, strict=True):
        target = out / run.name
        with atomic_dir(target, force=force) as tmp:
            (tmp / WEIGHTS).write_bytes(weights)
            (tmp / CONFIG).write_bytes(config)
            if log is not None:
                (tmp / TRAINING_LOG_FILE).write_bytes(log)
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        back = q_net_state(load_policy(read_run(target)))  # as evaluation will read it
        if back.keys() != state.keys() or any(not v.equal(back[k]) for k, v in state.items()):
            raise RuntimeError(f"{target}: the published weights read back differently")  # a bug, not a user error
        written.append(target)
    return written


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdrl publish",
        description="Write each trained run as a published agent: OUT/<run>/ with model.safetensors (the "
                    "Q-network's weights), config.json (the run's config) and manifest.json (provenance, "
                    "sha256 and sizes). `pdrl evaluate OUT/<run>` evaluates it like the run; nothing is "
                    "unpickled, neither here nor there.",
    )
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories written by `pdrl train`")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"folder that receives one folder per run (default {DEFAULT_OUT})")
    p.add_argument("--model", choices=tuple(MODEL_FILES), default="best",
                   help="which saved model of each run (default best, as `pdrl evaluate`)")
    p.add_argument("--force", action="store_true", help="replace published folders that exist")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        written = publish(args.run_dirs, args.out, model=args.model, force=args.force)
    except (ModelFileError, FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"pdrl publish: error: {exc}", file=sys.stderr)
        return 2
    for target in written:
        m = json.loads((target / MANIFEST).read_text())
        print(f"{target}: {m['variant']}/{m['state']} seed {m['seed']}, {WEIGHTS} {m['weights_bytes'] / 1024:.0f} kB "
              f"(sha256 {m['weights_sha256'][:12]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
