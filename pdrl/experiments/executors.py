"""Run independent tasks in worker processes: a local spawn pool, or Ray.

libsumo allows one simulation per process and never releases the GIL, so every
task runs in a process of its own pool; the env is created inside the worker.
Results come back in task order whatever the completion order, so the backend
never changes a result.

A worker that dies (``kill -9``, the out-of-memory killer, a SUMO crash) does not end the
map: its task runs again on a new worker, up to ``max_retries`` times, then
:class:`WorkerLost` names it. The process backend rebuilds its pool (a dead worker breaks a
ProcessPoolExecutor) and resubmits every unfinished task; only the tasks whose own worker
died count a death (the pool's other workers are stopped with SIGTERM and are told apart by
their exit code). Ray retries a task whose worker or node died by itself (``max_retries``).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import tempfile
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

BACKENDS = ("process", "ray")
MAX_RETRIES = 2
"""Runs of a task after the first whose worker died, before the map gives up (WorkerLost)."""

log = logging.getLogger(__name__)


class WorkerLost(RuntimeError):
    """A task's worker process died more often than the pool retries it."""

    def __init__(self, index: int, deaths: int, detail: str = "") -> None:
        self.index, self.deaths = index, deaths
        super().__init__(f"task {index}: its worker process died {deaths} time(s)"
                         + (f" ({detail})" if detail else ""))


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
    ``max_retries``: how often a task whose worker died runs again (then :class:`WorkerLost`).
    Use as a context manager."""

    def __init__(self, backend: str = "process", workers: int | None = None, address: str | None = None,
                 progress: bool = True, max_retries: int = MAX_RETRIES) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        if address is not None and backend != "ray":
            raise ValueError("an address is only meaningful with the ray backend")
        self.workers = default_workers() if workers is None else workers
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        self.backend, self.address, self.progress = backend, address, progress
        self.max_retries = max_retries
        self.task_nodes: list[str] = []
        """(ray) The node id each task of the last map ran on, in task order."""
        self.running_dir: Path | None = None
        """(process) During a map: one file per task being run, named by its index and holding the
        worker's pid (how a dead worker's task is found; tests kill workers through it)."""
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
            weights: Sequence[int] | None = None, bar: bool = True) -> list[Any]:
        """``[fn(t) for t in tasks]`` computed by the workers, in task order.
        ``weights``: units of work per task for the progress bar (e.g. episodes). ``bar``: False
        when the caller shows progress itself."""
        weights = [1] * len(tasks) if weights is None else list(weights)
        if len(weights) != len(tasks):
            raise ValueError("weights must have one entry per task")
        if not tasks:
            return []
        unit = "ep" if sum(weights) != len(tasks) else "task"
        with tqdm(total=sum(weights), desc=desc, unit=unit, disable=not (self.progress and bar),
                  dynamic_ncols=True) as pbar:
            if self.backend == "process":
                return self._map_process(fn, tasks, pbar, weights)
            return self._map_ray(fn, tasks, pbar, weights, desc)

    def _map_process(self, fn, tasks, bar, weights) -> list[Any]:
        results: list[Any] = [None] * len(tasks)
        todo = set(range(len(tasks)))
        deaths = [0] * len(tasks)
        idle_breaks = 0
        with tempfile.TemporaryDirectory(prefix="pdrl-running-") as running:
            self.running_dir = Path(running)
            try:
                while todo:
                    if self._pool is None:
                        self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_init_worker,
                                                         mp_context=multiprocessing.get_context("spawn"))
                    futures = {self._pool.submit(_tracked_call, fn, tasks[i], i, running): i for i in sorted(todo)}
                    broken = got = False
                    try:
                        for fut in as_completed(futures):
                            i = futures[fut]
                            if isinstance(fut.exception(), BrokenProcessPool):
                                broken = True
                                continue
                            results[i] = fut.result()
                            todo.discard(i)
                            got = True
                            bar.update(weights[i])
                    except BaseException:
                        for fut in futures:
                            fut.cancel()
                        raise
                    if broken:
                        charged = self._after_break(Path(running))
                        idle_breaks = 0 if charged or got else idle_breaks + 1
                        if not charged:
                            if idle_breaks > self.max_retries:
                                raise RuntimeError(f"worker processes died {idle_breaks} times in a row "
                                                   "without running a task")
                            log.warning("a worker died between tasks; starting new workers")
                        for i, detail in charged.items():
                            deaths[i] += 1
                            if deaths[i] > self.max_retries:
                                raise WorkerLost(i, deaths[i], detail)
                            log.warning("a worker died running task %d (%s); running it again on a new "
                                        "worker (retry %d of %d)", i, detail, deaths[i], self.max_retries)
            finally:
                self.running_dir = None
        return results

    def _after_break(self, running: Path) -> dict[int, str]:
        """Shut the broken pool down; the tasks whose own worker died, index -> what happened.

        The pool stops its other workers with SIGTERM: a task in one of those is not charged.
        When the exit codes cannot be read, every task that was running is charged."""
        pool, self._pool = self._pool, None
        assert pool is not None
        procs = dict(getattr(pool, "_processes", None) or {})
        pool.shutdown(wait=True, cancel_futures=True)
        codes = {pid: p.exitcode for pid, p in procs.items()}
        inflight: dict[int, int] = {}
        for marker in running.iterdir():
            try:
                inflight[int(marker.name)] = int(marker.read_text() or 0)
            except (OSError, ValueError):
                pass  # a marker being written as the worker died: no pid, not charged
            marker.unlink(missing_ok=True)
        charged = {i: _death(pid, codes[pid]) for i, pid in inflight.items()
                   if pid in codes and codes[pid] not in (None, 0, -signal.SIGTERM)}
        if not charged and inflight and not codes:
            charged = {i: f"worker pid {pid}" for i, pid in inflight.items()}
        return charged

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

    def _map_ray(self, fn, tasks, bar, weights, desc: str = "tasks") -> list[Any]:
        ray = self._ray or self._start_ray()
        # Ray runs a task again by itself when its worker process or node dies (max_retries);
        # an exception raised by the task is not retried.
        remote = ray.remote(num_cpus=1, max_retries=self.max_retries)(_ray_call)
        refs = [remote.remote(fn, t) for t in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(tasks)
        nodes = [""] * len(tasks)
        pending = list(refs)
        lost = tuple(getattr(ray.exceptions, name) for name in (
            "WorkerCrashedError", "NodeDiedError", "OutOfMemoryError", "LocalRayletDiedError")
            if hasattr(ray.exceptions, name))
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = index[ref]
                    try:
                        nodes[i], results[i] = ray.get(ref)
                    except lost as exc:
                        raise WorkerLost(i, self.max_retries + 1, type(exc).__name__) from exc
                    bar.update(weights[i])
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        self.task_nodes = nodes
        log.info("ray: %s, %d tasks on %s", desc, len(tasks), ", ".join(
            f"node {n[:8]} x{k}" for n, k in sorted(Counter(nodes).items())))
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
    import ray

    _init_worker()
    return ray.get_runtime_context().get_node_id(), fn(task)


def _tracked_call(fn, task, index: int, running: str):
    """Worker side of the process backend: ``fn(task)``, with a file saying which worker runs
    task ``index`` while it runs (left behind when the worker dies)."""
    marker = Path(running, str(index))
    tmp = marker.with_name(f".{index}.tmp")
    tmp.write_text(str(os.getpid()))
    os.replace(tmp, marker)
    try:
        return fn(task)
    finally:
        marker.unlink(missing_ok=True)


def _death(pid: int, exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f"worker pid {pid} killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            pass
    return f"worker pid {pid} exited with code {exitcode}"
