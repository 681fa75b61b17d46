"""`pdrl sweep --backend ray --address` on a real two-node Ray cluster started with `ray start`
(benchmarks/ray_cluster.py starts and stops it): the tables are the process pool's, byte for byte,
also when a Ray worker is killed during the evaluation. About 2 minutes on 2 cores: slow."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is an optional extra (pip install 'pdrl[ray]')")
def test_two_node_cluster_gives_the_process_pool_tables(tmp_path):
    r = subprocess.run([sys.executable, "benchmarks/ray_cluster.py", "--keep", str(tmp_path), "--kill-worker"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-4000:]
    assert "DIFFERENT" not in r.stdout and r.stdout.rstrip().endswith("OK"), out[-4000:]
    assert "Ray tasks ran on 2 node(s)" in r.stdout
    assert "killed Ray worker pid [" in r.stdout
    assert "still running" not in r.stderr
