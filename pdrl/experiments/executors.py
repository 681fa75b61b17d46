"""Run independent tasks in worker processes: a local spawn pool, or Ray.

libsumo allows one simulation per process and never releases the GIL, so every
task runs in a process of its own pool; the env is created inside the worker.
Results come back in task order whatever the completion order, so the backend
never changes a result.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from tqdm.auto import tqdm

BACKENDS = ("process", "ray")


def default_workers() -> int:
    return max(1, (os.cpu_count() or 1))


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


class WorkerPool:
    """Worker processes kept for several :meth:`map` calls (training, then evaluation).

    backend "process": a ProcessPoolExecutor with the 'spawn' context and ``workers``
    processes (1 worker still uses a separate process: libsumo stays out of the caller).
    backend "ray": one Ray task per item (1 CPU each) on the cluster at ``address``,
    or on a local Ray started with ``workers`` CPUs when ``address`` is None.
    Use as a context manager."""

    def __init__(self, backend: str = "process", workers: int | None = None, address: str | None = None,
                 progress: bool = True) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        if address is not None and backend != "ray":
            raise ValueError("an address is only meaningful with the ray backend")
        self.workers = default_workers() if workers is None else workers
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        self.backend, self.address, self.progress = backend, address, progress
        self._pool: ProcessPoolExecutor | None = None
        self._ray: Any = None
        """The ray module once imported (lazily: ray is optional)."""
        self._ray_started = False

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._ray_started:
            self._ray.shutdown()
            self._ray_started = False

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any], *, desc: str = "tasks",
            weights: Sequence[int] | None = None) -> list[Any]:
        """``[fn(t) for t in tasks]`` computed by the workers, in task order.
        ``weights``: units of work per task for the progress bar (e.g. episodes)."""
        weights = [1] * len(tasks) if weights is None else list(weights)
        if len(weights) != len(tasks):
            raise ValueError("weights must have one entry per task")
        if not tasks:
            return []
        unit = "ep" if sum(weights) != len(tasks) else "task"
        with tqdm(total=sum(weights), desc=desc, unit=unit, disable=not self.progress,
                  dynamic_ncols=True) as bar:
            if self.backend == "process":
                return self._map_process(fn, tasks, bar, weights)
            return self._map_ray(fn, tasks, bar, weights)

    def _map_process(self, fn, tasks, bar, weights) -> list[Any]:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_init_worker,
                                             mp_context=multiprocessing.get_context("spawn"))
        results: list[Any] = [None] * len(tasks)
        futures = {self._pool.submit(fn, t): i for i, t in enumerate(tasks)}
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                bar.update(weights[i])
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        return results

    def _start_ray(self):
        ray = import_ray()
        if not ray.is_initialized():
            init: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                    "configure_logging": False}
            if self.address is None:
                init["num_cpus"] = self.workers
            else:
                init["address"] = self.address
            # Workers import the project from the caller's folder (a cluster needs it installed).
            init["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(
                p for p in (os.getcwd(), os.environ.get("PYTHONPATH", "")) if p)}}
            ray.init(**init)
            self._ray_started = True
        self._ray = ray
        return ray

    def _map_ray(self, fn, tasks, bar, weights) -> list[Any]:
        ray = self._ray or self._start_ray()
        remote = ray.remote(num_cpus=1)(_ray_call)
        refs = [remote.remote(fn, t) for t in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(tasks)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                i = index[ref]
                results[i] = ray.get(ref)
                bar.update(weights[i])
        return results


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], *, backend: str = "process",
              workers: int | None = None, address: str | None = None, desc: str = "tasks",
              weights: Sequence[int] | None = None, progress: bool = True) -> list[Any]:
    """``[fn(t) for t in tasks]`` on a :class:`WorkerPool` made for this call."""
    with WorkerPool(backend, workers, address, progress) as pool:
        return pool.map(fn, tasks, desc=desc, weights=weights)


def import_ray():
    """Ray, or a clear message saying how to install the optional extra."""
    try:
        import ray
    except ModuleNotFoundError:
        raise RuntimeError(
            "the Ray backend needs Ray, an optional extra: pip install 'pdrl[ray]' "
            "(or pip install \"ray[tune]\")"
        ) from None
    return ray


def _ray_call(fn, task):
    _init_worker()
    return fn(task)
