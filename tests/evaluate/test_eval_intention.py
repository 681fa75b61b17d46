"""`pdrl evaluate --rule-based ...,intention-mobil --state ...`: the intention rule on the same episodes as
the others, in the env state it reads; the other rules' rows unchanged."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from pdrl.experiments import evaluate
from pdrl.experiments.results import write_results
from pdrl.experiments.tables import method_label
from tests.evaluate.conftest import eval_config


def test_intention_mobil_with_ground_truth_beside_the_others(scenario, process_pool, tmp_path):
    plain = evaluate.evaluate_runs([], tmp_path / "plain", eval_config(scenario, rule_based=("idm", "mobil")),
                                   pool=process_pool)
    cfg = eval_config(scenario, rule_based=("idm", "mobil", "intention-mobil"), state="ground_truth")
    df = evaluate.evaluate_runs([], tmp_path / "gt", cfg, pool=process_pool)
    assert sorted(df["method"].unique()) == ["idm", "intention-mobil/ground_truth", "mobil"]
    intent = df[df.method == "intention-mobil/ground_truth"]
    assert set(intent["state"]) == {"ground_truth"} and set(intent["kind"]) == {"rule"}
    episodes = df.groupby("method")[["scenario", "ego_id", "episode_seed"]].apply(
        lambda g: tuple(map(tuple, g.to_numpy())))
    assert episodes.nunique() == 1  # the same test episodes for every method
    # idm and mobil keep state base: their rows are the ones of an evaluation without intention-mobil
    pd.testing.assert_frame_equal(df[df.method != "intention-mobil/ground_truth"].reset_index(drop=True),
                                  plain.reset_index(drop=True))
    assert method_label(intent.iloc[0]) == "MOBIL + intentions / Ground-truth TTLC"
    paths = write_results(df, tmp_path / "gt", figures=False)
    assert "MOBIL + intentions / Ground-truth TTLC" in paths["methods_md"].read_text()
    meta = json.loads((tmp_path / "gt" / "evaluation.json").read_text())
    assert meta["state"] == "ground_truth"
    assert "state" not in json.loads((tmp_path / "plain" / "evaluation.json").read_text())  # as before


def test_intention_mobil_with_predicted_intentions(scenario, checkpoint, process_pool, tmp_path):
    cfg = eval_config(scenario, episodes=4, rule_based=("intention-mobil",), state="predicted",
                      predictor_checkpoint=str(checkpoint))
    df = evaluate.evaluate_runs([], tmp_path, cfg, pool=process_pool)
    assert list(df["method"].unique()) == ["intention-mobil/predicted"] and len(df) == 4


def test_state_is_validated(scenario, tmp_path, capsys):
    with pytest.raises(ValueError, match=r"EvalConfig.state: rule-based policies \['intention-mobil'\] read"):
        evaluate.EvalConfig(rule_based=("mobil", "intention-mobil"))
    with pytest.raises(ValueError, match="unknown StateMode 'truth'"):
        evaluate.EvalConfig(state="truth")
    with pytest.raises(ValueError, match="state 'ground_truth' needs traffic 'replay'"):
        evaluate.EvalConfig(rule_based=("intention-mobil",), state="ground_truth",
                            rule_env_kwargs=(("traffic", "reactive"),))
    with pytest.raises(ValueError, match="state 'predicted' needs the TTLC predictor's checkpoint"):
        evaluate.EvalConfig(rule_based=("intention-mobil",), state="predicted")
    with pytest.raises(ValueError, match=r"read with state 'predicted' \(or 'ground_truth' in reactive traffic\)"):
        evaluate.EvalConfig(state="base", predictor_checkpoint="p.pt")
    with pytest.raises(ValueError, match="EvalConfig.traffics: expected distinct traffic modes"):
        evaluate.EvalConfig(traffics=("replay", "replay"))
    with pytest.raises(ValueError, match="EvalConfig.traffics: expected distinct traffic modes"):
        evaluate.EvalConfig(traffics=("blind",))
    # the CLI says so and exits 2; a missing checkpoint file too
    common = ["--out", str(tmp_path), "--scenario", str(scenario), "--recordings", "3", "--no-progress"]
    assert evaluate.main([*common, "--rule-based", "intention-mobil"]) == 2
    assert "read the neighbours' intentions" in capsys.readouterr().err
    assert evaluate.main([*common, "--rule-based", "intention-mobil", "--state", "ground_truth",
                          "--traffic", "reactive"]) == 2
    assert "needs traffic 'replay'" in capsys.readouterr().err
    assert evaluate.main([*common, "--rule-based", "intention-mobil", "--state", "predicted",
                          "--predictor-checkpoint", str(tmp_path / "missing.pt")]) == 2
    assert "missing.pt not found" in capsys.readouterr().err


def test_cli_runs_the_three_rules_with_ground_truth(scenario, tmp_path, capsys):
    assert evaluate.main(["--rule-based", "idm,mobil,intention-mobil", "--state", "ground_truth", "--episodes", "4",
                          "--scenario", str(scenario), "--recordings", "3", "--workers", "1", "--out", str(tmp_path),
                          "--no-progress", "--no-figures"]) == 0
    df = pd.read_csv(tmp_path / "episodes.csv", keep_default_na=False)
    assert df.groupby("method").size().to_dict() == {"idm": 4, "intention-mobil/ground_truth": 4, "mobil": 4}
    assert "MOBIL + intentions / Ground-truth TTLC" in (tmp_path / "methods.md").read_text()


def test_runs_tested_in_both_traffic_modes(scenario, checkpoint, trained_runs, process_pool, tmp_path):
    """--traffics replay,reactive: every run in both, except ground truth (replay only); the rules
    in both, intention-mobil with the recorded intentions in replay and the predicted ones in
    reactive traffic. A run's replay rows are those of an evaluation in replay alone."""
    cfg = eval_config(scenario, episodes=3, rule_based=("idm", "intention-mobil"), state="ground_truth",
                      predictor_checkpoint=str(checkpoint), traffics=("replay", "reactive"))
    methods = evaluate.methods_for(trained_runs, cfg)
    got = sorted((m.method, m.traffic, m.seed) for m in methods)
    assert got == sorted([
        ("dqn/base", "replay", 1), ("dqn/base", "reactive", 1), ("dqn/base", "replay", 2), ("dqn/base", "reactive", 2),
        ("dqn/ground_truth", "replay", 1), ("noisy/predicted", "replay", 1), ("noisy/predicted", "reactive", 1),
        ("idm", "replay", 0), ("idm", "reactive", 0),
        ("intention-mobil/ground_truth", "replay", 0), ("intention-mobil/predicted", "reactive", 0)])
    assert all(dict(m.env_kwargs)["traffic"] == m.traffic for m in methods)
    # without a checkpoint intention-mobil has no intentions in reactive traffic: it is not run there
    no_ckpt = evaluate.methods_for(trained_runs, evaluate.EvalConfig(**{**vars(cfg), "predictor_checkpoint": None}))
    assert ("intention-mobil/predicted", "reactive") not in {(m.method, m.traffic) for m in no_ckpt}

    runs = trained_runs[:1]
    both = evaluate.evaluate_runs(runs, tmp_path / "both", cfg, pool=process_pool)
    alone = evaluate.evaluate_runs(runs, tmp_path / "alone", eval_config(scenario, episodes=3, rule_based=("idm",)),
                                   pool=process_pool)
    assert set(both["traffic"]) == {"replay", "reactive"}
    pd.testing.assert_frame_equal(both[(both.traffic == "replay") & both.method.isin(["dqn/base", "idm"])]
                                  .reset_index(drop=True), alone.reset_index(drop=True))
    paths = write_results(both, tmp_path / "both", figures=False)
    assert "table2_reactive_md" in paths


def test_fewer_episodes_in_one_traffic_mode_are_the_first_of_the_list(scenario, trained_runs, process_pool, tmp_path):
    """traffic_episodes=(("reactive", 1),): the reactive rows are the first episode of the full
    evaluation's, the replay rows all of them."""
    cfg = eval_config(scenario, episodes=3, rule_based=("idm",), traffics=("replay", "reactive"))
    runs = trained_runs[:1]
    full = evaluate.evaluate_runs(runs, tmp_path / "full", cfg, pool=process_pool)
    capped = evaluate.evaluate_runs(runs, tmp_path / "capped",
                                    evaluate.EvalConfig(**{**vars(cfg), "traffic_episodes": (("reactive", 1),)}),
                                    pool=process_pool)
    assert capped.groupby("traffic").size().to_dict() == {"reactive": 2, "replay": 6}  # a run and idm
    expected = full[(full.traffic == "replay") | (full.episode < 1)]
    pd.testing.assert_frame_equal(capped.reset_index(drop=True), expected.reset_index(drop=True))
    with pytest.raises(ValueError, match="traffic_episodes"):
        evaluate.EvalConfig(traffic_episodes=(("blind", 3),))
    with pytest.raises(ValueError, match="traffic_episodes"):
        evaluate.EvalConfig(traffic_episodes=(("reactive", 0),))
    assert evaluate.parse_traffic_episodes("reactive=1000") == (("reactive", 1000),)
    with pytest.raises(SystemExit, match="MODE=N"):
        evaluate.parse_traffic_episodes("reactive")
