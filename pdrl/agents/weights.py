"""A saved agent's policy, rebuilt from its JSON config and its tensors only: nothing is unpickled.

A stable-baselines3 zip (``PDRLDQN.save``) holds two kinds of entries:

- ``data``: JSON, whose fields SB3 cannot write as JSON (the policy class and its keyword
  arguments, the spaces, the schedules, ...) are base64 cloudpickle. ``PDRLDQN.load`` unpickles
  them, so loading a zip runs whatever code they name;
- ``policy.pth`` (and ``policy.optimizer.pth``, ``pytorch_variables.pth``): ``torch.save`` of
  state dicts, tensors only.

Here the policy is built from the run's config (``AgentConfig``: variant switches, network
sizes) and the env's spaces, and only its tensors are read: ``policy.pth`` with
``torch.load(weights_only=True)`` (tensors and plain containers, no code), a published agent's
``model.safetensors`` with safetensors (no pickle at all). Of ``data`` one field is looked at,
without unpickling it: ``policy_class`` must be a plain reference to ``PDRLPolicy`` (read from the
pickle's opcodes); every other field is left unread, the config stands in for it. A file that is
malformed or does not fit its config (keys, shapes, dtypes: the variant's layers, the widths, the
observation size) is a :class:`ModelFileError` naming the file.

The published-agent folder (``pdrl publish``, docs/agents.md): ``model.safetensors`` (the online
Q-network's tensors), ``config.json`` (the run's config, byte for byte) and ``manifest.json``
(what the agent is, where it comes from, and the sha256 and size of the two other files, checked
before they are read).
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import io
import json
import pickletools
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch as th
from gymnasium import spaces

from pdrl.agents.config import AgentConfig, policy_kwargs
from pdrl.agents.policies import PDRLPolicy

MAX_BYTES = 256 * 2**20
"""Largest weights file (or zip entry) read: far above any of these networks, below a zip bomb."""
POLICY_ENTRY = "policy.pth"
"""The policy's state dict in an SB3 zip."""
DATA_ENTRY = "data"
POLICY_CLASS = ("pdrl.agents.policies", "PDRLPolicy")
"""What the ``policy_class`` field of a zip's ``data`` must name."""
Q_NET = "q_net."
"""Prefix of the online Q-network's tensors in the policy's state dict."""

MANIFEST = "manifest.json"
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
TRAINING_LOG_FILE = "training.csv.gz"
"""A published agent's training log (episode, timesteps, score, loss), gzip without a timestamp."""
FORMAT = "pdrl-agent"
FORMAT_VERSION = 1
_SHA256 = re.compile(r"[0-9a-f]{64}")


class ModelFileError(ValueError):
    """A model or published-agent file that is refused: ``<file>: <what>``, one line."""

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = str(path)
        self.what = what
        super().__init__(f"{path}: {what}")

    def __reduce__(self) -> tuple[type[ModelFileError], tuple[str, str]]:  # across worker processes
        return type(self), (self.path, self.what)


def _one_line(exc: BaseException, limit: int = 160) -> str:
    text = " ".join(str(exc).split())
    text = text if len(text) <= limit else text[: limit - 3] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_capped(path: Path) -> bytes:
    """The file's bytes (at most MAX_BYTES)."""
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ModelFileError(path, f"{size} bytes, more than any model file ({MAX_BYTES}); refused")
        return path.read_bytes()
    except OSError as exc:
        raise ModelFileError(path, f"cannot read it ({_one_line(exc)})") from None


# --- SB3 zips -------------------------------------------------------------------------------------


def pickled_reference(raw: bytes) -> tuple[tuple[str, str] | None, str]:
    """What a pickle does, read from its opcodes (nothing is executed): ``((module, name), "")``
    when it only names one global (a class by reference), else ``(None, description)``."""
    strings: list[str] = []
    memo: dict[int, Any] = {}
    found: list[tuple[str, str]] = []
    plain = {"PROTO", "FRAME", "STOP", "MEMOIZE", "BINPUT", "LONG_BINPUT", "PUT", "BINGET", "LONG_BINGET", "GET",
             "SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE", "GLOBAL", "STACK_GLOBAL"}
    other: list[str] = []
    last: Any = None
    try:
        for op, arg, _ in pickletools.genops(raw):
            name = op.name
            if name in ("SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE"):
                strings.append(str(arg))
                last = str(arg)
            elif name == "MEMOIZE":
                memo[len(memo)] = last
            elif name in ("BINPUT", "LONG_BINPUT", "PUT") and isinstance(arg, int):
                memo[arg] = last
            elif name in ("BINGET", "LONG_BINGET", "GET") and isinstance(arg, int):
                last = memo.get(arg)
                if isinstance(last, str):
                    strings.append(last)
            elif name == "GLOBAL":
                module, _, attr = str(arg).partition(" ")
                found.append((module, attr))
                last = found[-1]
            elif name == "STACK_GLOBAL":
                if len(strings) < 2:
                    return None, "a malformed pickle"
                found.append((strings[-2], strings[-1]))
                del strings[-2:]
                last = found[-1]
            if name not in plain:
                other.append(name)
    except Exception as exc:  # genops parses untrusted bytes: any failure means "not a pickle"
        return None, f"not a readable pickle ({_one_line(exc)})"
    names = ", ".join(f"{m}.{n}" for m, n in found) or "no global"
    if other:
        calls = "calls" if {"REDUCE", "INST", "OBJ", "NEWOBJ", "NEWOBJ_EX"} & set(other) else "builds"
        return None, f"a pickle that {calls} {names} (opcodes {', '.join(sorted(set(other)))})"
    if len(found) != 1:
        return None, f"a pickle naming {names}"
    return found[0], ""


def check_policy_class(path: Path, data: bytes | None) -> None:
    """The zip's ``data`` names ``PDRLPolicy`` as its policy class (read as JSON and pickle opcodes;
    nothing is unpickled)."""
    if data is None:
        raise ModelFileError(path, f"no {DATA_ENTRY!r} entry: not a model saved by PDRLDQN.save")
    try:
        fields = json.loads(data.decode())
        field = fields.get("policy_class") if isinstance(fields, dict) else None
        raw = base64.b64decode(field[":serialized:"], validate=True) if isinstance(field, dict) else None
    except (UnicodeDecodeError, json.JSONDecodeError, binascii.Error, TypeError, KeyError) as exc:
        raise ModelFileError(path, f"its {DATA_ENTRY!r} entry is not SB3's JSON ({_one_line(exc)})") from None
    if raw is None:
        raise ModelFileError(path, f"its {DATA_ENTRY!r} entry has no serialised policy_class: not a model saved "
                                   "by PDRLDQN.save")
    ref, what = pickled_reference(raw)
    if ref != POLICY_CLASS:
        if ref is not None:
            what = f"a reference to {ref[0]}.{ref[1]}"
        raise ModelFileError(path, f"the policy_class in its {DATA_ENTRY!r} entry is {what}, not a reference to "
                                   f"{'.'.join(POLICY_CLASS)}; refused (nothing in the file was unpickled)")


def read_zip_state(path: Path) -> dict[str, th.Tensor]:
    """The policy's state dict of an SB3 zip: ``policy.pth`` through ``torch.load(weights_only=True)``,
    after :func:`check_policy_class`; the zip's other entries are not read."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if POLICY_ENTRY not in names:
                raise ModelFileError(path, f"no {POLICY_ENTRY} in the zip: not a model saved by PDRLDQN.save")
            check_policy_class(path, zf.read(DATA_ENTRY) if DATA_ENTRY in names else None)
            size = zf.getinfo(POLICY_ENTRY).file_size
            if size > MAX_BYTES:
                raise ModelFileError(path, f"its {POLICY_ENTRY} unpacks to {size} bytes; refused")
            raw = zf.read(POLICY_ENTRY)
    except ModelFileError:
        raise
    except Exception as exc:  # a damaged or foreign file: BadZipFile, zlib.error, OSError, EOFError, ...
        raise ModelFileError(path, f"not a readable model zip ({_one_line(exc)})") from None
    if th.__version__ < "2.6":  # CVE-2025-32434: weights_only can be bypassed before torch 2.6
        raise ModelFileError(path, f"reading {POLICY_ENTRY} safely needs torch >= 2.6 (this is {th.__version__})")
    try:
        obj = th.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ModelFileError(path, f"its {POLICY_ENTRY} is not a state dict of tensors ({_one_line(exc)})") from None
    return _tensors(path, obj, POLICY_ENTRY)


def _tensors(path: Path, obj: Any, what: str) -> dict[str, th.Tensor]:
    if not isinstance(obj, Mapping) or not all(isinstance(k, str) and isinstance(v, th.Tensor) for k, v in obj.items()):
        raise ModelFileError(path, f"{what} is not a state dict (names to tensors)")
    return dict(obj)


# --- safetensors ----------------------------------------------------------------------------------


def read_safetensors(path: Path, data: bytes) -> dict[str, th.Tensor]:
    from safetensors.torch import load

    try:
        return _tensors(path, load(data), "the file")
    except ModelFileError:
        raise
    except Exception as exc:  # the Rust parser's SafetensorError, or a dtype torch lacks
        raise ModelFileError(path, f"not a safetensors file ({_one_line(exc)})") from None


def safetensors_bytes(state: Mapping[str, th.Tensor], metadata: Mapping[str, str] | None = None) -> bytes:
    """``state`` as safetensors bytes (tensors copied to contiguous CPU memory; same input, same bytes)."""
    from safetensors.torch import save

    tensors = {k: v.detach().to("cpu").contiguous().clone() for k, v in sorted(state.items())}
    return bytes(save(tensors, metadata=dict(metadata) if metadata else None))


def q_net_state(policy: PDRLPolicy) -> dict[str, th.Tensor]:
    """The online Q-network's tensors, named as in the policy's state dict (``q_net.*``): all a
    greedy policy needs."""
    return {k: v for k, v in policy.state_dict().items() if k.startswith(Q_NET)}


# --- the policy -----------------------------------------------------------------------------------


def build_policy(agent: AgentConfig, observation_space: spaces.Space[Any], action_space: spaces.Space[Any]
                 ) -> PDRLPolicy:
    """The untrained ``PDRLPolicy`` that ``make_agent(agent, env)`` builds for an env with these spaces, in
    eval mode. Torch's global RNG is left as it was (the initial weights draw from a fork of it)."""
    r = agent.resolved()
    if not isinstance(action_space, spaces.Discrete):
        raise ValueError(f"a DQN policy needs a Discrete action space, got {action_space}")
    with th.random.fork_rng(devices=[]):
        policy = PDRLPolicy(observation_space, action_space, lambda _: r.learning_rate, **policy_kwargs(r))
    policy.set_training_mode(False)
    return policy


def spaces_from_state(path: Path, state: Mapping[str, th.Tensor]) -> tuple[spaces.Box, spaces.Discrete]:
    """Flat observation and action spaces that fit the Q-network's first and last layers (for a run
    whose env is not at hand)."""
    def weight(*names: str) -> th.Tensor | None:
        for n in names:
            for suffix in (".weight", ".weight_mu"):
                if f"{Q_NET}q_net.{n}{suffix}" in state:
                    return state[f"{Q_NET}q_net.{n}{suffix}"]
        return None

    first, last = weight("trunk.0"), weight("out", "advantage")
    if first is None or last is None or first.ndim != 2 or last.ndim != 2:
        raise ModelFileError(path, "no Q-network layers (q_net.q_net.trunk.0, q_net.q_net.out/advantage) in it")
    obs = spaces.Box(-np.inf, np.inf, shape=(int(first.shape[1]),), dtype=np.float32)
    return obs, spaces.Discrete(int(last.shape[0]))


def describe(agent: AgentConfig, observation_space: spaces.Space[Any], action_space: spaces.Space[Any]) -> str:
    r = agent.resolved()
    n = int(action_space.n) if isinstance(action_space, spaces.Discrete) else action_space
    return (f"variant {r.variant} (dueling={r.dueling}, noisy={r.noisy}, averaged_k={r.averaged_k}), net_arch "
            f"{list(r.net_arch)}, observation shape {observation_space.shape}, {n} actions")


def load_state(policy: PDRLPolicy, state: Mapping[str, th.Tensor], path: Path, part: Literal["policy", "q_net"],
               what: str) -> None:
    """Put ``state`` into ``policy``: every tensor of the whole policy (``part`` "policy", an SB3 zip's
    ``policy.pth``) or of its online Q-network (``q_net``, a published agent), with exactly the
    policy's names, shapes and dtypes; else a ModelFileError saying what does not fit ``what``."""
    expected = policy.state_dict() if part == "policy" else q_net_state(policy)
    missing = sorted(expected.keys() - state.keys())
    extra = sorted(state.keys() - expected.keys())
    wrong = [f"{k} {tuple(state[k].shape)} {str(state[k].dtype).removeprefix('torch.')} (expected "
             f"{tuple(v.shape)} {str(v.dtype).removeprefix('torch.')})"
             for k, v in expected.items() if k in state and (state[k].shape != v.shape or state[k].dtype != v.dtype)]
    if missing or extra or wrong:
        def listed(label: str, items: list[str]) -> str:
            return f"{label} {', '.join(items[:3])}" + (f" (+{len(items) - 3} more)" if len(items) > 3 else "")

        parts = [listed(label, items) for label, items in
                 (("missing", missing), ("unexpected", extra), ("wrong shape/dtype:", wrong)) if items]
        raise ModelFileError(path, f"does not fit its run's config ({what}): {'; '.join(parts)}")
    with th.no_grad():
        if part == "policy":
            policy.load_state_dict(dict(state), strict=True)
        else:
            policy.q_net.load_state_dict({k[len(Q_NET):]: v for k, v in state.items()}, strict=True)
    policy.set_training_mode(False)


# --- the published-agent folder -------------------------------------------------------------------


MANIFEST_KEYS: dict[str, type | tuple[type, ...]] = {
    "format": str, "format_version": int, "run": str, "variant": str, "state": str, "seed": int,
    "weights_file": str, "weights_sha256": str, "weights_bytes": int, "config_file": str, "config_sha256": str,
}
"""The manifest's keys that loading checks (the others describe the agent)."""


def read_manifest(folder: Path) -> dict[str, Any]:
    """A published agent's ``manifest.json``, checked key by key."""
    path = folder / MANIFEST
    try:
        manifest = json.loads(read_capped(path).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(path, f"not valid JSON ({_one_line(exc)})") from None
    if not isinstance(manifest, dict):
        raise ModelFileError(path, "not a JSON object")
    if manifest.get("format") != FORMAT or manifest.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(path, f"not a published agent of format {FORMAT!r} version {FORMAT_VERSION} "
                                   f"(format {manifest.get('format')!r}, version {manifest.get('format_version')!r})")
    for key, kind in MANIFEST_KEYS.items():
        value = manifest.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ModelFileError(path, f"{key!r} missing or not a {getattr(kind, '__name__', kind)}")
    for key, name in (("weights_file", WEIGHTS), ("config_file", CONFIG)):
        if manifest[key] != name:
            raise ModelFileError(path, f"{key} must be {name!r}, got {manifest[key]!r}")
    for key in ("weights_sha256", "config_sha256"):
        if not _SHA256.fullmatch(manifest[key]):
            raise ModelFileError(path, f"{key} is not a sha256 (64 lower-case hex digits)")
    if not manifest["run"] or "/" in manifest["run"] or "\\" in manifest["run"] or manifest["run"] in (".", ".."):
        raise ModelFileError(path, f"'run' must be a run directory's name, got {manifest['run']!r}")
    return manifest


def checked_bytes(path: Path, sha256: str, size: int | None = None) -> bytes:
    """The file's bytes, when their sha256 (and size) are those the manifest recorded."""
    data = read_capped(path)
    if size is not None and len(data) != size:
        raise ModelFileError(path, f"{len(data)} bytes, but {MANIFEST} says {size}: the file changed after "
                                   "publishing; refused")
    got = sha256_hex(data)
    if got != sha256:
        raise ModelFileError(path, f"sha256 {got[:16]}... does not match {MANIFEST} ({sha256[:16]}...): the file "
                                   "changed after publishing; refused")
    return data
