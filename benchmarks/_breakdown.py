"""Where the time of a training decision goes: timers wrapped around the parts of SB3's DQN loop.

``breakdown(model, venv, steps)`` runs ``model.learn(steps)`` with a timer around each part and returns
milliseconds per decision for each. The parts (nested ones are reported without their children):

- ``env step``: the env's own ``step`` (and its resets), timed inside the env process by a wrapper;
- ``vec-env round trip``: the vectorised env's ``step`` minus the env's own time (pipes, pickling,
  the subprocess' wake-up, auto-reset bookkeeping; for an in-process env just the wrapper layers);
- ``action``: choosing the action (``_sample_action``: obs to tensor, forward, argmax / epsilon);
- ``store``: ``_store_transition`` (copies into the replay buffer);
- ``sample``: replay-buffer sampling (``_get_samples``) without SB3's tensor conversion (``to_torch``,
  ``to tensor``; PDRLReplayBuffer wraps the arrays inside ``sample`` instead);
- ``target fwd``, ``online fwd``: the forward passes of the target / online network during updates
  (both networks and, for Averaged DQN, the snapshots);
- ``backward``, ``clip grad``, ``optimiser``: ``loss.backward()``, the gradient clip, ``optimizer.step()``;
- ``update rest``: the rest of ``train()`` (loss, zero_grad, ``.item()``, logger records, lr schedule);
- ``target/snapshots``: ``_on_step`` (target copy, Averaged-DQN snapshots, epsilon schedule);
- ``callbacks``: ``callback.on_step`` / ``on_rollout_*`` (episode CSV, TensorBoard, progress bar);
- ``loop rest``: everything else of ``learn`` (SB3's rollout loop, info buffer, progress).

The wrappers cost about a microsecond per call (some 20 calls per decision), so the total is
within a few percent of an unwrapped run.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from contextlib import ExitStack, contextmanager
from typing import Any

import gymnasium as gym
import torch as th

PARTS = (
    "env step", "vec-env round trip", "action", "store", "sample", "to tensor", "target fwd", "online fwd",
    "backward", "clip grad", "optimiser", "update rest", "target/snapshots", "callbacks", "loop rest",
)


class StepTimer(gym.Wrapper):
    """Counts the seconds spent in the wrapped env's step and reset (read back with ``get_attr``)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.env_seconds = 0.0

    def step(self, action: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.env.step(action)
        finally:
            self.env_seconds += time.perf_counter() - t0

    def reset(self, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.env.reset(**kwargs)
        finally:
            self.env_seconds += time.perf_counter() - t0


def timed_thunk(thunk: Callable[[], gym.Env]) -> Callable[[], gym.Env]:
    def make() -> gym.Env:
        return StepTimer(thunk())

    return make


class Timers:
    def __init__(self) -> None:
        self.s: dict[str, float] = defaultdict(float)
        self.stack: list[str] = []
        self.child: dict[str, float] = defaultdict(float)  # seconds of nested timers, per parent

    def wrap(self, fn: Callable[..., Any], name: str) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            self.stack.append(name)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t0
                self.stack.pop()
                self.s[name] += dt
                if self.stack:
                    self.child[self.stack[-1]] += dt

        return timed

    def own(self, name: str) -> float:
        return self.s[name] - self.child[name]


@contextmanager
def _patched(obj: Any, attr: str, new: Any) -> Any:
    old = obj.__dict__.get(attr, None) if not isinstance(obj, type) else obj.__dict__[attr]
    setattr(obj, attr, new)
    try:
        yield
    finally:
        if old is None:
            delattr(obj, attr)
        else:
            setattr(obj, attr, old)


def breakdown(model: Any, venv: Any, steps: int, callback: Any = None) -> dict[str, float]:
    """``model.learn(steps)`` with timers; ms per decision for each of ``PARTS`` and ``total``.

    ``venv``'s envs must be wrapped in ``StepTimer`` (``timed_thunk``)."""
    tm = Timers()
    policy = model.policy
    in_train: list[bool] = [False]

    def fwd_timer(net: Any, name: str) -> Any:
        inner = net.forward

        def forward(*a: Any, **k: Any) -> Any:
            return tm.wrap(inner, name)(*a, **k) if in_train[0] else inner(*a, **k)

        return forward

    orig_train = model.train

    def train(*a: Any, **k: Any) -> Any:
        in_train[0] = True
        try:
            return tm.wrap(orig_train, "train")(*a, **k)
        finally:
            in_train[0] = False

    rb_holder: dict[str, Any] = {}
    orig_setup = model._setup_learn

    def setup_learn(*a: Any, **k: Any) -> Any:
        out = orig_setup(*a, **k)
        env = model.env  # the vec env as the model steps it (a wrapper, if the model put one around it)
        env.step = tm.wrap(env.step, "vec step")
        rb_holder["env"] = env
        rb = model.replay_buffer
        rb_holder["rb"] = rb
        rb._get_samples = tm.wrap(rb._get_samples, "sample")
        rb.to_torch = tm.wrap(rb.to_torch, "to tensor")
        return out

    backward = th.Tensor.backward
    clip = th.nn.utils.clip_grad_norm_
    with ExitStack() as stack:
        e = stack.enter_context
        e(_patched(model, "train", train))
        e(_patched(model, "_setup_learn", setup_learn))
        e(_patched(model, "_sample_action", tm.wrap(model._sample_action, "action")))
        e(_patched(model, "_store_transition", tm.wrap(model._store_transition, "store")))
        e(_patched(model, "_on_step", tm.wrap(model._on_step, "target/snapshots")))
        nets = [(policy.q_net_target, "target fwd"), *[(n, "target fwd") for n in getattr(policy, "target_snapshots", [])],
                (policy.q_net, "online fwd")]
        for net, name in nets:
            e(_patched(net, "forward", fwd_timer(net, name)))
        e(_patched(policy.optimizer, "step", tm.wrap(policy.optimizer.step, "optimiser")))
        e(_patched(th.Tensor, "backward", tm.wrap(backward, "backward")))
        e(_patched(th.nn.utils, "clip_grad_norm_", tm.wrap(clip, "clip grad")))
        if callback is not None:
            for hook in ("on_step", "on_rollout_start", "on_rollout_end"):
                e(_patched(callback, hook, tm.wrap(getattr(callback, hook), "callbacks")))
        env0 = sum(venv.get_attr("env_seconds"))
        n0 = model.num_timesteps
        t0 = time.perf_counter()
        model.learn(steps, callback=callback, reset_num_timesteps=False, log_interval=None)
        total = time.perf_counter() - t0
        env_s = sum(venv.get_attr("env_seconds")) - env0
        if "rb" in rb_holder:
            for attr in ("_get_samples", "to_torch"):
                rb_holder["rb"].__dict__.pop(attr, None)
        rb_holder["env"].__dict__.pop("step", None)
    n = model.num_timesteps - n0
    ms = 1000.0 / n
    # "sample" includes "to tensor" (a child); the forwards are children of "train" (or of td_target)
    train_children = sum(tm.s[k] for k in ("sample", "target fwd", "online fwd", "backward", "clip grad", "optimiser"))
    out = {
        "env step": env_s * ms,
        "vec-env round trip": (tm.s["vec step"] - env_s) * ms,
        "action": tm.s["action"] * ms,
        "store": tm.s["store"] * ms,
        "sample": (tm.s["sample"] - tm.s["to tensor"]) * ms,
        "to tensor": tm.s["to tensor"] * ms,
        "target fwd": tm.s["target fwd"] * ms,
        "online fwd": tm.s["online fwd"] * ms,
        "backward": tm.s["backward"] * ms,
        "clip grad": tm.s["clip grad"] * ms,
        "optimiser": tm.s["optimiser"] * ms,
        "update rest": (tm.s["train"] - train_children) * ms,
        "target/snapshots": tm.s["target/snapshots"] * ms,
        "callbacks": tm.s["callbacks"] * ms,
    }
    out["loop rest"] = total * ms - sum(out.values())
    out["total"] = total * ms
    return out
