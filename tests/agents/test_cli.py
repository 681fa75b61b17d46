"""The real training command in subprocesses: every variant, resume after a kill, determinism,
and the errors a newcomer is likely to hit."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pdrl.agents import PDRLDQN, variant_names
from pdrl.experiments.train import main

ROOT = Path(__file__).resolve().parents[2]
TINY = "tests.agents.tiny_env:TinyHighway-v0"
FAST = ["--net-arch", "32", "32", "--learning-starts", "50", "--no-progress", "--env-id", TINY]


def launch(runs: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), "--runs-dir", str(runs), *FAST, *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(p: subprocess.Popen, timeout: float = 120) -> str:
    out, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, f"train.py failed ({p.returncode}):\n{err[-3000:]}"
    return out


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def only_run_dir(runs: Path) -> Path:
    dirs = [d for d in runs.iterdir() if d.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


def test_every_variant_trains_through_the_cli(tmp_path):
    """One tiny run per variant, launched at once (one test, so pytest-xdist does not repeat them)."""
    procs = {}
    for v in variant_names():
        procs[v] = launch(
            tmp_path / v, "--variant", v, "--timesteps", "200", "--seed", "3",
            "--eval-every", "100", "--eval-episodes", "2", "--checkpoint-every", "100",
            "--target-update-interval", "50",
        )  # fmt: skip
    for p in procs.values():
        finish(p)
    for v in procs:
        check_variant_run(only_run_dir(tmp_path / v), v)


def check_variant_run(run: Path, variant: str) -> None:
    assert run.name.startswith(f"TinyHighway-v0__{variant}__base__s3__")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"]["variant"] == variant and cfg["timesteps"] == 200
    assert cfg["agent"]["averaged_k"] == (5 if variant == "averaged" else 1)
    info = json.loads((run / "run_info.json").read_text())
    assert info["seed"] == 3 and info["versions"]["stable-baselines3"] and info["versions"]["eclipse-sumo"]
    eps = rows(run / "episodes.csv")
    assert len(eps) >= 8
    assert {r["collision"] for r in eps} <= {"0", "1"} and any(r["collision"] == "1" for r in eps)
    assert all(r["lane_changes"] != "" and r["mean_speed"] != "" for r in eps)
    assert any(r["loss"] != "" for r in eps)
    if variant == "noisy":
        assert all(float(r["epsilon"]) == 0.0 for r in eps)
    else:
        assert float(eps[0]["epsilon"]) > 0.5 > float(eps[-1]["epsilon"])
    ev = rows(run / "eval.csv")
    assert [int(r["timesteps"]) for r in ev] == [100, 200]
    assert any(r["best"] == "1" for r in ev)
    assert list((run / "tb").glob("events.out.tfevents.*"))
    assert (run / "checkpoints/latest/replay_buffer.pkl").exists()
    for name in ("final_model.zip", "best_model.zip"):
        model = PDRLDQN.load(run / name)
        assert model.policy.noisy == (variant == "noisy")
        assert model.policy.dueling == (variant == "duelling")
    assert PDRLDQN.load(run / "final_model.zip").num_timesteps == 200


def test_resume_after_kill_continues_counters_and_schedule(tmp_path):
    total, every = 1500, 300
    p = launch(
        tmp_path, "--timesteps", str(total), "--checkpoint-every", str(every), "--eval-every", "0",
        "--exploration-fraction", "1.0", "--seed", "5",
    )  # fmt: skip
    deadline = time.time() + 90
    state = None
    while time.time() < deadline and p.poll() is None:
        runs = [d for d in tmp_path.iterdir() if d.is_dir()]
        f = runs[0] / "checkpoints/latest/state.json" if runs else None
        if f is not None and f.exists():
            try:
                state = json.loads(f.read_text())
            except json.JSONDecodeError:
                state = None
            if state and state["timesteps"] >= every:
                break
        time.sleep(0.05)
    assert p.poll() is None, "training ended before the kill; raise the budget"
    p.send_signal(signal.SIGKILL)
    p.communicate()
    run = only_run_dir(tmp_path)
    killed_rows = rows(run / "episodes.csv")
    ckpt = json.loads((run / "checkpoints/latest/state.json").read_text())
    assert ckpt["timesteps"] % every == 0 and ckpt["timesteps"] >= every

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), "--resume", str(run)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"resuming {run} at step {ckpt['timesteps']}" in r.stderr
    eps = rows(run / "episodes.csv")
    # the rows written after the checkpoint by the killed process were replaced, none duplicated
    assert [int(e["episode"]) for e in eps] == list(range(1, len(eps) + 1))
    assert eps[: ckpt["episodes"]] == killed_rows[: ckpt["episodes"]]
    t = [int(e["timesteps"]) for e in eps]
    assert t == sorted(t) and t[ckpt["episodes"]] > ckpt["timesteps"]
    # epsilon follows one schedule over the whole run: 1 -> 0.01 linearly over all steps
    for e in eps:
        expected = 1.0 - 0.99 * int(e["timesteps"]) / total
        assert abs(float(e["epsilon"]) - expected) <= 0.99 * 2 / total + 1e-6, e
    final = PDRLDQN.load(run / "final_model.zip")
    assert final.num_timesteps == total
    assert final._n_calls == total - 1 or final._n_calls == total


def test_same_seed_same_losses_and_scores(tmp_path):
    # in-process through main(): the same code path as the CLI without three interpreter start-ups
    args = [*FAST, "--timesteps", "400", "--eval-every", "0", "--checkpoint-every", "0"]
    for name, seed in (("a", "7"), ("b", "7"), ("c", "8")):
        assert main([*args, "--seed", seed, "--runs-dir", str(tmp_path / name)]) == 0
    a, b, c = (rows(only_run_dir(tmp_path / n) / "episodes.csv") for n in "abc")
    keys = ("score", "length", "loss", "epsilon", "collision")
    assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b]
    assert any(r["loss"] for r in a)
    assert [r["score"] for r in a] != [r["score"] for r in c]


# --- errors and help (in-process: they fail before any env is made) ---------------------------------
def run_main(capsys, *argv: str) -> tuple[int, str]:
    rc = main(list(argv))
    return rc, capsys.readouterr().err


def test_unknown_variant(capsys):
    rc, err = run_main(capsys, "--env-id", TINY, "--variant", "rainbow", "--timesteps", "10")
    assert rc == 2 and "unknown variant 'rainbow'" in err and "duelling" in err


def test_ground_truth_needs_replay_traffic(capsys):
    rc, err = run_main(capsys, "--state", "ground_truth", "--traffic", "reactive")
    assert rc == 2 and "ground_truth" in err and "use traffic replay" in err


def test_missing_scenario_directory(tmp_path, capsys):
    toml = tmp_path / "mine.toml"
    toml.write_text(
        '[dataset]\nname = "mine"\nhighd_dir = "nowhere"\nscenario_dir = "%s"\n'
        "[splits.drl]\ntrain = [1]\nvalidation = [2]\ntest = [3]\n" % (tmp_path / "absent")
    )
    rc, err = run_main(capsys, "--scenario", str(toml), "--runs-dir", str(tmp_path / "runs"))
    assert rc == 2 and str(tmp_path / "absent") in err and "make convert-highd" in err
    assert not (tmp_path / "runs").exists()


def test_budget_conflict_and_bad_resume(tmp_path, capsys):
    rc, err = run_main(capsys, "--env-id", TINY, "--episodes", "5", "--timesteps", "5")
    assert rc == 2 and "not both" in err
    rc, err = run_main(capsys, "--resume", str(tmp_path))
    assert rc == 2 and "config.json" in err


def test_help_explains_the_command(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    out = capsys.readouterr().out
    assert exc.value.code == 0
    for text in ("--variant", "duelling", "--resume", "--n-envs", "examples:", "runs/<env>__<variant>"):
        assert text in out
    from pdrl.cli import main as pdrl_main

    with pytest.raises(SystemExit):
        pdrl_main(["train", "--help"])
    assert "--episodes" in capsys.readouterr().out


def test_cli_on_the_pdrl_env_with_parallel_subprocess_envs(tmp_path):
    """The real env (libsumo, one simulation per subprocess) on a crafted two-recording scene."""
    from pdrl.sim import scenes

    scn = tmp_path / "scenes"
    for rec in (1, 2):
        scenes.write_scene(scn, scenes.traffic(seed=rec, minutes=1.0), recording=rec, stretch=(0.0, 420.0))
    env_kwargs = json.dumps({"scenario_dir": str(scn), "recordings": [1, 2]})
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), "--variant", "duelling", "--state", "ground_truth",
         "--n-envs", "2", "--timesteps", "160", "--learning-starts", "40", "--eval-every", "80",
         "--eval-episodes", "2", "--checkpoint-every", "80", "--env-kwargs", env_kwargs,
         "--runs-dir", str(tmp_path / "runs"), "--no-progress", "--seed", "2"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    run = only_run_dir(tmp_path / "runs")
    assert run.name.startswith("Highway-v0__duelling__ground_truth__s2__")
    eps = rows(run / "episodes.csv")
    assert eps and all(e["end"] in ("goal", "collision", "time_limit", "recording_end") for e in eps)
    assert all(float(e["distance"]) > 0 and float(e["mean_speed"]) > 0 for e in eps)
    assert all((e["cause"] != "") == (e["collision"] == "1") for e in eps)
    assert len(rows(run / "eval.csv")) == 2
    model = PDRLDQN.load(run / "final_model.zip")
    assert model.observation_space.shape == (55,) and model.n_envs == 2


def test_episode_budget_and_episode_schedule(tmp_path):
    args = [*FAST, "--episodes", "30", "--exploration-fraction", "0.5", "--eval-every", "0", "--checkpoint-every", "0"]
    assert main([*args, "--runs-dir", str(tmp_path)]) == 0
    eps = rows(only_run_dir(tmp_path) / "episodes.csv")
    assert len(eps) == 30
    # epsilon decays over episodes: 1 -> 0.01 during the first 15, flat afterwards
    def schedule(done: int) -> float:
        return max(0.01, 1.0 - 0.99 * done / 15)

    for e in eps:
        # epsilon was set at the previous decision step: after episode-1 finished episodes, or
        # episode-2 when this episode lasted a single step
        done = int(e["episode"]) - 1
        assert min(abs(float(e["epsilon"]) - schedule(d)) for d in (done, done - 1)) < 1e-6, e
    assert float(eps[-1]["epsilon"]) == 0.01 and float(eps[5]["epsilon"]) > 0.5


def test_bad_env_option_is_reported_before_any_subprocess(capsys, tmp_path):
    rc, err = run_main(capsys, "--decision-period", "0.5", "--runs-dir", str(tmp_path))
    assert rc == 2 and "decision_period" in err and "0.04" in err
    rc, err = run_main(capsys, "--env-kwargs", '{"colour": "red"}', "--runs-dir", str(tmp_path))
    assert rc == 2 and "colour" in err
    rc, err = run_main(capsys, "--predictor-checkpoint", "p.pt", "--runs-dir", str(tmp_path))
    assert rc == 2 and "--state predicted" in err
    assert not list(tmp_path.iterdir())


def test_pdrl_env_in_process_and_in_a_subprocess_train_the_same(tmp_path):
    """One env in-process (the default; the final evaluation then runs in-process too, after the training
    env closed) and in a subprocess (the evaluation too) give the same episodes, losses and evaluation."""
    from pdrl.sim import scenes

    scn = tmp_path / "scenes"
    scenes.write_scene(scn, scenes.traffic(seed=1, minutes=1.0), recording=1, stretch=(0.0, 420.0))
    env_kwargs = json.dumps({"scenario_dir": str(scn), "recordings": [1]})
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = {
        vec: subprocess.Popen(
            [sys.executable, str(ROOT / "train.py"), "--variant", "noisy", "--timesteps", "150",
             "--learning-starts", "30", "--buffer-size", "100", "--target-update-interval", "40",
             "--eval-every", "1000", "--eval-episodes", "2", "--checkpoint-every", "0", "--env-kwargs", env_kwargs,
             "--runs-dir", str(tmp_path / vec), "--no-progress", "--seed", "4", "--vec-env", vec],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        for vec in ("auto", "subproc")
    }
    for p in procs.values():
        finish(p, timeout=180)
    runs = {vec: only_run_dir(tmp_path / vec) for vec in procs}
    eps = {vec: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows(run / "episodes.csv")]
           for vec, run in runs.items()}
    assert eps["auto"] == eps["subproc"] and any(r["loss"] for r in eps["auto"])
    assert rows(runs["auto"] / "eval.csv") == rows(runs["subproc"] / "eval.csv")
    assert len(rows(runs["auto"] / "eval.csv")) == 1
