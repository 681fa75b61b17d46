"""`pdrl demo --preset ci`: the whole demo pipeline at a tiny budget, in a fresh folder."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_demo_ci_preset_runs_the_whole_pipeline(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "pdrl.experiments.demo", "--preset", "ci"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert (tmp_path / "runs/ci/predictor/best.pt").exists()
    episodes = pd.read_csv(tmp_path / "results/ci/episodes.csv")
    # one variant in the three state modes, plus the rule-based policies, on the same 4 test episodes
    assert set(episodes["method"]) >= {"averaged/base", "averaged/ground_truth", "averaged/predicted", "idm"}
    assert episodes.groupby(["method", "traffic"]).size().eq(4).all()
    table2 = pd.read_csv(tmp_path / "results/ci/table2.csv").set_index("variant")
    for state in ("base", "ground_truth", "predicted"):
        mine = episodes[(episodes["method"] == f"averaged/{state}") & (episodes["traffic"] == "replay")]
        assert table2.loc["averaged", state] == 100 * mine["collision"].mean()
    assert "Table II" in proc.stdout
    # tested on reactive traffic too: the runs that can be (not ground truth), and the rule-based drivers
    reactive = episodes[episodes["traffic"] == "reactive"]
    assert set(reactive["method"]) == {"averaged/base", "averaged/predicted", "idm", "mobil",
                                       "intention-mobil/predicted"}
    assert (tmp_path / "results/ci/table2_reactive.md").exists()
    # the results page: the paper's numbers beside ours, and the CSV behind it
    page = (tmp_path / "results/ci/report/README.md").read_text()
    assert "12.73 / 10.84 (17.4)" in page and "## Trained on replay, tested on reactive traffic" in page
    cmp = pd.read_csv(tmp_path / "results/ci/report/comparison.csv").set_index("variant")
    assert cmp.loc["averaged", "base"] == table2.loc["averaged", "base"]


def _fake_predictor_training(calls: list):
    """Stands in for `pdrl predictor train` (test_demo_ci_preset_runs_the_whole_pipeline runs the real one): a
    finished run's best.pt and test report."""

    def train(argv):
        calls.append(argv)
        out = Path(argv[argv.index("--run-dir") + 1])
        (out / "eval_test").mkdir(parents=True)
        (out / "best.pt").write_bytes(b"finished")
        (out / "eval_test" / "report.md").write_text("report")
        return 0

    return train


def test_an_interrupted_predictor_is_trained_again(tmp_path, monkeypatch):
    """A best.pt without the finished run's test report (a training killed after some epochs) is moved aside,
    not reused: the grid's predicted-state agents must read the preset's predictor."""
    from pdrl.experiments import demo
    from pdrl.predictor import cli as predictor_cli

    cfg = demo.DemoConfig(runs_dir=str(tmp_path / "runs"))
    run = tmp_path / "runs" / "predictor"
    run.mkdir(parents=True)
    (run / "best.pt").write_bytes(b"epoch 3")
    calls = []

    monkeypatch.setattr(predictor_cli, "main", _fake_predictor_training(calls))
    assert demo.train_predictor(cfg).read_bytes() == b"finished" and len(calls) == 1
    aside = [p for p in (tmp_path / "runs").iterdir() if p.name.startswith("predictor.interrupted-")]
    assert len(aside) == 1 and (aside[0] / "best.pt").read_bytes() == b"epoch 3"  # kept, not deleted
    assert demo.train_predictor(cfg).read_bytes() == b"finished" and len(calls) == 1  # finished: reused


def test_the_preset_predictor_is_published_and_reused_from_there(tmp_path, monkeypatch):
    """With predictor_published the finished predictor is copied there with a manifest and read from there
    (a fresh clone with the committed folder trains nothing); a checkpoint there that does not match its
    manifest is refused and left as it is."""
    from pdrl.experiments import demo
    from pdrl.predictor import cli as predictor_cli

    monkeypatch.chdir(tmp_path)
    cfg = demo.DemoConfig(runs_dir="runs", predictor_published="shelf/predictor")
    calls = []

    monkeypatch.setattr(predictor_cli, "main", _fake_predictor_training(calls))
    path = demo.train_predictor(cfg)
    assert path == Path("shelf/predictor/best.pt") and not path.is_absolute()  # the cells' configs name it so
    assert path.read_bytes() == b"finished" and (path.parent / "report.md").read_text() == "report"
    shutil.rmtree("runs")  # a fresh clone: only the published folder
    assert demo.train_predictor(cfg) == path and len(calls) == 1
    path.write_bytes(b"changed")
    with pytest.raises(ValueError, match="sha256"):
        demo.train_predictor(cfg)
    assert path.read_bytes() == b"changed" and len(calls) == 1
