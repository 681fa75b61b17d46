"""Sweeps: training in worker processes then evaluation, on the process pool and on local Ray."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from pdrl.experiments import sweep
from pdrl.experiments.sweep import SweepConfig, existing_runs, run_sweep
from tests.evaluate.conftest import TIMESTEPS, TRAIN_EXTRA, eval_config, spec_for

CELLS = dict(variants=("dqn",), states=("base", "ground_truth"), seeds=(1,))


def _config(tmp_path, scenario, **kw):
    return SweepConfig(**{**CELLS, **kw}, timesteps=TIMESTEPS, runs_dir=str(tmp_path / "runs"),
                       scenario=str(scenario), train_extra=TRAIN_EXTRA)


def _sweep(tmp_path, scenario, backend, workers, pool=None, out="out"):
    return run_sweep(_config(tmp_path, scenario), tmp_path / out, eval_config(scenario),
                     backend=backend, workers=workers, progress=False, pool=pool)


def _same_numbers(sweep_df: pd.DataFrame, reference: pd.DataFrame) -> None:
    """The sweep's rows equal the reference evaluation's rows for the same methods (run names aside)."""
    keep = reference["method"].isin(set(sweep_df["method"])) & reference["seed"].isin([0, 1])
    ref = reference[keep].drop(columns="run").reset_index(drop=True)
    pd.testing.assert_frame_equal(sweep_df.drop(columns="run").reset_index(drop=True), ref)


def test_sweep_on_process_pool_matches_in_process_training(tmp_path, scenario, evaluated, process_pool):
    """Runs trained in worker processes give exactly the numbers of the same runs trained here
    (on the warm workers that already evaluated: training there must close their envs first)."""
    run_dirs, df, paths = _sweep(tmp_path, scenario, "process", 2, pool=process_pool)
    assert [p.rsplit("/", 1)[-1].split("__")[1:3] for p in run_dirs] == [["dqn", "base"], ["dqn", "ground_truth"]]
    assert set(df["method"]) == {"dqn/base", "dqn/ground_truth", "idm", "mobil", "random"}
    _same_numbers(df, evaluated[1])
    assert paths["table2_md"].exists() and paths["sweep_json"].exists()
    # a second sweep over the same runs_dir keeps the finished runs instead of training them again
    stamps = [Path(d, "final_model.zip").stat().st_mtime_ns for d in run_dirs]
    again, df2, _ = _sweep(tmp_path, scenario, "process", 2, pool=process_pool, out="out2")
    assert again == run_dirs
    assert [Path(d, "final_model.zip").stat().st_mtime_ns for d in again] == stamps
    pd.testing.assert_frame_equal(df2, df)


def test_existing_runs_match_the_whole_cell(tmp_path, scenario, trained_runs):
    cells = {(c.variant, c.state, c.seed): c for c in _config(tmp_path, scenario).cells()}
    spec = replace(cells[("dqn", "base", 1)], runs_dir=str(Path(trained_runs[0]).parent))
    done, unfinished = existing_runs(spec)
    assert [str(d) for d in done] == [trained_runs[0]] and unfinished == []
    assert existing_runs(replace(spec, timesteps=TIMESTEPS + 1)) == ([], [])  # other budget: not this cell
    assert existing_runs(replace(spec, variant="double")) == ([], [])
    assert existing_runs(replace(spec, seed=7)) == ([], [])


def test_published_cells_are_not_trained_again(tmp_path, scenario, trained_runs):
    """A cell trained with ``published`` is published there at once; a later sweep whose run folders
    are gone (a fresh clone with the committed folder) takes the published agent, trains nothing and
    counts the cell as done."""
    shelf = tmp_path / "agents"
    local = Path(trained_runs[0])
    spec = replace(spec_for("dqn", "base", 1, local.parent, scenario), published=str(shelf))
    pub = Path(sweep.train_spec(spec))  # the finished run: published, not retrained
    assert pub == shelf / local.name and (pub / "manifest.json").exists() and (pub / "training.csv.gz").exists()
    assert existing_runs(spec)[0][-1] == pub
    fresh = replace(spec, runs_dir=str(tmp_path / "gone"))
    assert existing_runs(fresh) == ([pub], []) and sweep.cell_progress(fresh) == TIMESTEPS
    assert Path(sweep.train_spec(fresh)) == pub and not (tmp_path / "gone").exists()
    assert existing_runs(replace(fresh, seed=2)) == ([], [])  # another cell is not taken for it
    # a folder of that name that is not this run's published agent is not overwritten
    other = replace(spec_for("dqn", "base", 2, local.parent, scenario), published=str(tmp_path / "clash"))
    (tmp_path / "clash" / Path(trained_runs[1]).name).mkdir(parents=True)
    with pytest.raises(RuntimeError, match="move it away"):
        sweep.train_spec(other)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                    reason="Ray is an optional extra (pip install 'pdrl[ray]'); not installed here")
def test_sweep_on_local_ray_gives_the_process_pool_numbers(tmp_path, scenario, evaluated):
    run_dirs, df, paths = _sweep(tmp_path, scenario, "ray", 1)
    _same_numbers(df, evaluated[1])
    ref = evaluated[0]
    # the Table II cells the sweep has are the reference's, to the byte
    t_ray = pd.read_csv(paths["table2_csv"])
    t_ref = pd.read_csv(ref / "table2.csv")
    cols = ["variant", "ground_truth"]
    pd.testing.assert_frame_equal(t_ray[cols], t_ref[cols])


def test_sweep_config_validation():
    assert len(SweepConfig().cells()) == 5 * 3 * 3
    cells = SweepConfig(variants=("dqn", "noisy"), states=("base",), seeds=(1, 2), timesteps=10).cells()
    assert [(c.variant, c.seed) for c in cells] == [("dqn", 1), ("dqn", 2), ("noisy", 1), ("noisy", 2)]
    with pytest.raises(ValueError, match="unknown StateMode"):
        SweepConfig(states=("oracle",))
    with pytest.raises(ValueError, match="needs traffic 'replay'"):
        SweepConfig(traffic="reactive", states=("ground_truth",))
    with pytest.raises(ValueError, match="not both"):
        SweepConfig(timesteps=10, episodes=10)
    with pytest.raises(ValueError, match="seeds must not be empty"):
        SweepConfig(seeds=())


def test_sweep_cli(capsys):
    with pytest.raises(SystemExit) as exc:
        sweep.main(["--help"])
    assert exc.value.code == 0
    assert "--backend" in capsys.readouterr().out
    assert sweep.main(["--states", "oracle"]) == 2
    assert "unknown StateMode 'oracle'" in capsys.readouterr().err
    assert sweep.main(["--address", "127.0.0.1:6379"]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err


def test_grid_trains_seed_by_seed():
    cells = SweepConfig(variants=("dqn", "double"), states=("base", "ground_truth"), seeds=(1, 2),
                        timesteps=10).cells()
    order = sweep.training_order(cells)
    assert sorted(order) == list(range(len(cells)))
    assert [cells[i].seed for i in order] == [1] * 4 + [2] * 4
    assert [(cells[i].variant, cells[i].state) for i in order[:4]] == [
        ("dqn", "base"), ("dqn", "ground_truth"), ("double", "base"), ("double", "ground_truth")]


def test_spec_budget_is_episodes_else_timesteps():
    """The unit a cell's progress is counted in: its episode budget when it has one."""
    assert sweep.TrainSpec("dqn", "base", 1, timesteps=300, episodes=7).budget == 7
    assert sweep.TrainSpec("dqn", "base", 1, timesteps=300).budget == 300
    assert sweep.TrainSpec("dqn", "base", 1).budget is None


def test_cell_progress_reads_the_run_directories(tmp_path, scenario, trained_runs):
    """A finished cell counts its whole budget, an unfinished one what its episodes.csv logged
    (a half-written last line is not counted), a cell without a run nothing."""
    import shutil

    from pdrl.experiments.grid_progress import last_row

    runs = tmp_path / "runs"
    runs.mkdir()
    done = Path(shutil.copytree(trained_runs[0], runs / Path(trained_runs[0]).name))
    cells = {(c.variant, c.state, c.seed): c for c in _config(tmp_path, scenario).cells()}
    spec = cells[("dqn", "base", 1)]
    assert sweep.cell_progress(spec) == TIMESTEPS
    assert sweep.cell_progress(cells[("dqn", "ground_truth", 1)]) == 0

    (done / "final_model.zip").unlink()  # now an unfinished run: its log says how far it got
    lines = (done / "episodes.csv").read_text().splitlines()
    assert len(lines) > 3
    (done / "episodes.csv").write_text("\n".join(lines[:3]) + "\n" + lines[3][:5])
    row = last_row(done / "episodes.csv")
    assert row is not None and row == dict(zip(lines[0].split(","), lines[2].split(","), strict=True))
    assert sweep.cell_progress(spec) == int(row["timesteps"]) < TIMESTEPS


def test_train_only_publishes_and_evaluates_nothing(tmp_path, scenario, trained_runs, capsys):
    """``pdrl sweep --train-only``: the grid's cells are trained (here: found finished) and published,
    and no results folder is written."""
    local = Path(trained_runs[0])
    shelf, out = tmp_path / "agents", tmp_path / "out"
    argv = ["--variants", "dqn", "--states", "base", "--seeds", "1", "--timesteps", str(TIMESTEPS),
            "--scenario", str(scenario), "--runs-dir", str(local.parent), "--published", str(shelf),
            "--out", str(out), "--workers", "1", "--no-progress", "--train-only"]
    argv += [a for k, v in TRAIN_EXTRA for a in ("--set", f"{k}={v}")]
    assert sweep.main(argv) == 0
    assert (shelf / local.name / "manifest.json").exists() and not out.exists()
    assert "not evaluated: --train-only" in capsys.readouterr().out
