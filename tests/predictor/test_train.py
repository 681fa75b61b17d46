"""Training is seeded and deterministic, writes its run directory; evaluation writes the report."""

import csv
from dataclasses import replace

import numpy as np
import torch

from pdrl.predictor.bev import BevConfig
from pdrl.predictor.cli import main as cli_main
from pdrl.predictor.dataset import load_split
from pdrl.predictor.train import PredictorTrainConfig, train

SMALL = BevConfig(behind=32.0, ahead=32.0, half_width=8.0)


def _small_sets(toy):
    base, cfg = toy
    tr = load_split(cfg, "train", root=base)
    va = load_split(cfg, "validation", root=base)
    rng = np.random.default_rng(0)
    return tr.subset(np.sort(rng.choice(len(tr), 192, replace=False))), va.subset(np.arange(min(len(va), 96)))


def test_training_is_deterministic_and_writes_a_run(toy, tmp_path):
    base, cfg = toy
    tr, va = _small_sets(toy)
    tc = PredictorTrainConfig(epochs=2, batch_size=64, bev=SMALL, threads=1, seed=3)
    runs = []
    for k in range(2):
        rd = train(
            tc, config=cfg, root=base, run_dir=tmp_path / f"r{k}", progress=False, train_set=tr, val_set=va
        )
        runs.append(rd)
    for name in ("best.pt", "last.pt", "metrics.csv", "config.json"):
        assert (runs[0] / name).exists()
    rows = [list(csv.DictReader(open(r / "metrics.csv"))) for r in runs]
    assert len(rows[0]) == 2
    assert rows[0][-1]["val_loss"] == rows[1][-1]["val_loss"]
    a = torch.load(runs[0] / "last.pt", weights_only=True)["state_dict"]
    b = torch.load(runs[1] / "last.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    other = train(PredictorTrainConfig(epochs=1, batch_size=64, bev=SMALL, threads=1, seed=4), config=cfg, root=base,
                  run_dir=tmp_path / "r_other", progress=False, train_set=tr, val_set=va)  # fmt: skip
    c = torch.load(other / "last.pt", weights_only=True)["state_dict"]
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_cli_train_and_evaluate(toy, tmp_path, monkeypatch, capsys):
    base, cfg = toy
    monkeypatch.setenv("PDRL_ROOT", str(base))
    rd = tmp_path / "run"
    assert cli_main(["train", "--config", str(cfg), "--epochs", "1", "--threads", "1", "--run-dir", str(rd),
                     "--quiet", "--batch-size", "256"]) == 0  # fmt: skip
    assert (rd / "best.pt").exists()
    assert cli_main(["evaluate", str(rd), "--quiet", "--threads", "1"]) == 0
    out = rd / "eval_test"
    for name in ("report.md", "metrics.csv", "confusion.png", "ttlc_error.png"):
        assert (out / name).stat().st_size > 0
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [r["method"].split()[0] for r in rows] == ["attention-cnn", "kinematic", "state-mlp"]
    assert rows[0]["method"] == "attention-cnn + state"  # the default model has state inputs
    for r in rows:
        assert 0.0 <= float(r["accuracy"]) <= 1.0 and float(r["ttlc_rmse"]) >= 0.0
    assert "attention-cnn" in (out / "report.md").read_text()
    assert "report:" in capsys.readouterr().out


def test_epoch_samples_redraw_lane_keeping():
    from pdrl.predictor.train import epoch_samples

    label = np.array([0] * 300 + [1] * 40 + [2] * 20)
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(epoch_samples(label, False, rng), np.arange(label.size))
    draws = [epoch_samples(label, True, rng) for _ in range(3)]
    lk = [set(d[label[d] == 0]) for d in draws]
    for d in draws:
        assert np.all(np.diff(d) > 0)  # sorted, no repeats
        np.testing.assert_array_equal(np.bincount(label[d]), [30, 40, 20])  # every lane change, LK balanced
    assert lk[0] != lk[1] and len(lk[0] | lk[1] | lk[2]) > 60  # fresh lane keeping each epoch
    again = np.random.default_rng(0)
    epoch_samples(label, False, again)
    np.testing.assert_array_equal(epoch_samples(label, True, again), draws[0])  # seeded


def test_ema_update():
    from pdrl.predictor.train import ema_update

    model, ema = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in ema.parameters()]
    ema_update(ema, model, 0.99, step=1)  # warm-up: d = 2 / 11
    for e, b, m in zip(ema.parameters(), before, model.parameters(), strict=True):
        torch.testing.assert_close(e, 2 / 11 * b + 9 / 11 * m)
    before = [p.detach().clone() for p in ema.parameters()]
    ema_update(ema, model, 0.99, step=10_000)  # d = decay
    for e, b, m in zip(ema.parameters(), before, model.parameters(), strict=True):
        torch.testing.assert_close(e, 0.99 * b + 0.01 * m)


def test_training_with_every_option_is_deterministic(toy, tmp_path):
    """EMA weights, a fresh lane-keep draw per epoch and the track branch: same seed, same weights;
    the checkpoint holds the EMA weights (they differ from the raw ones after training)."""
    base, cfg = toy
    tr, va = _small_sets(toy)
    tc = PredictorTrainConfig(epochs=2, batch_size=64, bev=SMALL, threads=1, seed=3, ema_decay=0.9, redraw_lk=True,
                     track_cols=8)  # fmt: skip
    sd = [
        torch.load(train(tc, config=cfg, root=base, run_dir=tmp_path / f"r{k}", progress=False, train_set=tr,
                         val_set=va) / "last.pt", weights_only=True)["state_dict"]  # fmt: skip
        for k in range(2)
    ]
    assert all(torch.equal(sd[0][k], sd[1][k]) for k in sd[0])
    assert "track.weight" in sd[0]
    plain = torch.load(train(replace(tc, ema_decay=0.0), config=cfg, root=base, run_dir=tmp_path / "raw",
                             progress=False, train_set=tr, val_set=va) / "last.pt", weights_only=True)  # fmt: skip
    assert not all(torch.equal(sd[0][k], plain["state_dict"][k]) for k in sd[0])


def test_bad_option_values_are_refused():
    import pytest

    from pdrl.predictor.model import ModelConfig

    with pytest.raises(ValueError, match="ema_decay"):
        PredictorTrainConfig(ema_decay=1.0)
    with pytest.raises(ValueError, match="track_cols"):
        ModelConfig(track_cols=7)
