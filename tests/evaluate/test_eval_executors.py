"""The worker pool's argument checks and the optional Ray import (no processes started here)."""

from __future__ import annotations

import sys

import pytest

from pdrl.experiments.executors import WorkerPool, import_ray, run_tasks


def test_pool_argument_checks():
    with pytest.raises(ValueError, match="unknown backend 'dask'"):
        WorkerPool("dask")
    with pytest.raises(ValueError, match="only meaningful with the ray backend"):
        WorkerPool("process", address="10.0.0.1:6379")
    with pytest.raises(ValueError, match="workers must be >= 1"):
        WorkerPool("process", workers=0)
    with pytest.raises(ValueError, match="one entry per task"):
        WorkerPool("process", workers=1).map(abs, [1, 2], weights=[1])
    assert run_tasks(abs, [], workers=1) == []  # nothing to do starts nothing


def test_missing_ray_gives_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail as if not installed
    with pytest.raises(RuntimeError, match=r"pip install 'pdrl\[ray\]'"):
        import_ray()
