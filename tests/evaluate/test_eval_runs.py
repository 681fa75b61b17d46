"""Reading run directories as `pdrl train` writes them."""

from __future__ import annotations

import json

import pytest

from pdrl.experiments import runs as ad
from pdrl.experiments.episodes import outcome


def _run(tmp_path, name="Highway-v0__dqn__base__s3__20260101-120000", models=("best_model.zip", "final_model.zip"),
         **cfg):
    d = tmp_path / name
    d.mkdir()
    base = {"env_id": "pdrl/Highway-v0", "state": "base", "traffic": "replay", "scenario": "synthetic", "seed": 3,
            "env_kwargs": "", "agent": {"variant": "dqn", "double": False, "dueling": False, "noisy": False,
                                        "averaged_k": 1}}
    base.update(cfg)
    (d / "config.json").write_text(json.dumps(base))
    for m in models:
        (d / m).write_bytes(b"")
    return d


def test_read_run_as_pdrl_train_writes_it(tmp_path):
    d = _run(tmp_path, env_kwargs='{"decision_period": 1.0, "recordings": [9, 10]}')
    run = ad.read_run(d)
    assert (run.variant, run.state, run.traffic, run.seed) == ("dqn", "base", "replay", 3)
    assert run.model_path == d / "best_model.zip"
    assert ad.read_run(d, model="final").model_path == d / "final_model.zip"
    # what pdrl.experiments.train passes to gymnasium.make, lists frozen to tuples
    assert dict(run.env_kwargs) == {"traffic": "replay", "state": "base", "scenario": "synthetic",
                                    "decision_period": 1.0, "recordings": (9, 10)}


def test_read_run_variant_label_and_fallbacks(tmp_path):
    composed = _run(tmp_path, name="Highway-v0__double+duelling__base__s1__20260101-120000",
                    agent={"variant": "double", "double": True, "dueling": True}, models=("final_model.zip",))
    run = ad.read_run(composed)
    assert run.variant == "double+duelling"
    assert run.model_path.name == "final_model.zip"  # no best model yet: the final one
    with pytest.raises(FileNotFoundError, match="no saved model"):
        ad.read_run(_run(tmp_path, name="nomodel", models=()))
    with pytest.raises(ValueError, match="env_kwargs is not valid JSON"):
        ad.read_run(_run(tmp_path, name="badkw", env_kwargs="{nope"))
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        ad.read_run(tmp_path / "broken")
    with pytest.raises(FileNotFoundError, match="no run config"):
        ad.read_run(tmp_path)


def test_outcome_from_final_info():
    col = outcome({"collision": True, "at_fault": False, "cause": "rear_end", "distance": 120.0, "time": 4.0,
                      "mean_speed": 30.0, "lane_changes": 1}, terminated=True, truncated=False)
    assert (col["result"], col["fault"], col["cause"], col["duration_s"]) == ("collision", "other", "rear_end", 4.0)
    assert outcome({"collision": True, "at_fault": None}, True, False)["fault"] == "unknown"
    assert outcome({"collision": False}, True, False)["result"] == "success"
    assert outcome({"collision": False}, False, True)["result"] == "timeout"
