"""Shared fixtures: small hand-made HighD roots, and running the real CLI in a subprocess."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from highd2sumo import fixtures

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def small_root(tmp_path_factory) -> Path:
    """A HighD root with recording 01 (3+3 lanes, both directions, known lane changes)."""
    return fixtures.write_small(tmp_path_factory.mktemp("highd-small") / "highd", 1)


@pytest.fixture
def small_copy(small_root, tmp_path) -> Path:
    """A private copy of ``small_root`` to break or change."""
    dst = tmp_path / "highd"
    shutil.copytree(small_root, dst)
    return dst


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``python -m highd2sumo ARGS`` from the repository root."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "highd2sumo", *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=REPO, timeout=120)


def run_main(capsys, *args: str) -> subprocess.CompletedProcess:
    """``highd2sumo.cli.main(ARGS)`` in this process (faster than run_cli; same code path)."""
    from highd2sumo.cli import main

    capsys.readouterr()
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return subprocess.CompletedProcess(args, rc, cap.out, cap.err)
