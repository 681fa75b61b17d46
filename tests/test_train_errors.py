"""The training command's errors as a user sees them: an env that fails inside its worker subprocess
reaches stderr as the env's own message on the last line (no worker traceback, no ConnectionResetError),
and a partial HighD copy that lacks a split's recordings is said in one line with the way out."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.failing_env import MESSAGE

ROOT = Path(__file__).resolve().parents[1]
FAILING = "tests.failing_env:Failing-v0"
FAST = ["--timesteps", "60", "--learning-starts", "20", "--no-progress", "--checkpoint-every", "0",
        "--net-arch", "16"]


def train_cli(*args: str, cwd: Path, pdrl_root: Path | None = None, timeout: float = 180):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if pdrl_root is not None:
        env["PDRL_ROOT"] = str(pdrl_root)
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def last_line(p: subprocess.CompletedProcess) -> str:
    lines = p.stderr.strip().splitlines()
    return lines[-1] if lines else ""


@pytest.mark.parametrize(
    "fail_at, vec_env, n_envs, message",
    [
        ("init", "subproc", 1, MESSAGE.format(where="init")),
        ("reset", "subproc", 1, MESSAGE.format(where="reset")),
        ("step", "subproc", 2, "RuntimeError: " + MESSAGE.format(where="step")),  # not an input error: type named
        ("step", "dummy", 1, "RuntimeError: " + MESSAGE.format(where="step")),  # in-process, the same line
    ],
)
def test_env_error_in_its_worker_is_the_last_line(tmp_path, fail_at, vec_env, n_envs, message):
    runs = tmp_path / "runs"
    p = train_cli("--env-id", FAILING, "--env-kwargs", f'{{"fail_at": "{fail_at}"}}', "--vec-env", vec_env,
                  "--n-envs", str(n_envs), "--eval-every", "30", "--eval-episodes", "1", *FAST,
                  "--runs-dir", str(runs), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert last_line(p) == f"pdrl train: error: {message}", p.stderr
    assert "Traceback" not in p.stderr and "ConnectionResetError" not in p.stderr and "EOFError" not in p.stderr
    (run,) = runs.iterdir()
    log = (run / "env_error.log").read_text()  # the traceback is kept for whoever debugs the env
    assert "Traceback" in log and "failing_env.py" in log and str(run / "env_error.log") in p.stderr


def test_worker_that_dies_without_a_message(tmp_path):
    p = train_cli("--env-id", FAILING, "--env-kwargs", '{"fail_at": "crash"}', "--vec-env", "subproc",
                  "--eval-every", "0", *FAST, "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert last_line(p) == (f"pdrl train: error: the {FAILING} env of the train split (worker 0) died without "
                            "a message (exit code 7)"), p.stderr
    assert "Traceback" not in p.stderr


@pytest.fixture(scope="module")
def partial_highd(tmp_path_factory) -> Path:
    """A data root (PDRL_ROOT) laid out like scenarios/highd.toml, holding a partial HighD copy:
    synthetic HighD-format recordings 1, 2 and 20, converted."""
    from highd2sumo import synth
    from highd2sumo.convert import convert

    root = tmp_path_factory.mktemp("pdrl-root")
    synth.generate(root / "data" / "highD", [1, 2, 20], minutes=0.4, seed=5)
    convert(root / "data" / "highD", root / "data" / "scenarios" / "highd")
    return root


def test_partial_highd_copy_says_which_recordings_it_holds(partial_highd, tmp_path):
    """`python train.py --scenario highd` from another folder: the validation split (16-18) is missing."""
    runs = tmp_path / "runs"
    p = train_cli("--scenario", "highd", *FAST, "--runs-dir", str(runs), cwd=tmp_path, pdrl_root=partial_highd)
    assert p.returncode == 2, p.stderr
    scen = partial_highd / "data" / "scenarios" / "highd"
    assert p.stderr.strip().splitlines() == [
        f"pdrl train: error: the validation split of scenario config 'highd' is recordings 16-18, none of which "
        f"is in {scen} (it holds recordings 1-2, 20); pick recordings it has with --scenario MY.toml (a copy of "
        f"{ROOT / 'scenarios' / 'highd.toml'} whose [splits.drl] validation lists them), or train without "
        "validation: --eval-every 0"
    ]
    assert not runs.exists()  # said before any run directory or subprocess


def test_partial_highd_copy_trains_with_the_way_out(partial_highd, tmp_path):
    """The way out the message names: a copy of the config whose validation split the copy holds."""
    toml = (ROOT / "scenarios" / "highd.toml").read_text().replace("validation = [16, 17, 18]", "validation = [20]")
    mine = tmp_path / "mine.toml"
    mine.write_text(toml)
    p = train_cli("--scenario", str(mine), *FAST, "--eval-every", "30", "--eval-episodes", "1",
                  "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path, pdrl_root=partial_highd)
    assert p.returncode == 0, p.stderr[-3000:]
    scen = partial_highd / "data" / "scenarios" / "highd"
    assert (f"pdrl train: note: the train split of scenario config '{mine}' lists recordings 3-15, which {scen} "
            "does not hold; using 1-2") in p.stderr
    assert p.stdout.startswith("run directory: ")
