"""Evaluation of tiny trained runs (real env, real SB3 DQN, real worker processes) end to end."""

from __future__ import annotations

import pandas as pd
import pytest

from pdrl.experiments import evaluate
from pdrl.experiments.episodes import EPISODE_COLUMNS, read_episodes
from tests.evaluate.conftest import EPISODES, RULES, RUN_CELLS

TABLE_FILES = ("episodes.csv", "episode_list.csv", "runs.csv", "methods.csv", "methods.md", "table2.csv",
               "table2.md", "evaluation.json", "collisions.png", "loss_base.png", "score_predicted.png")


def test_per_episode_file(evaluated):
    out, df, paths = evaluated
    csv = pd.read_csv(out / "episodes.csv", keep_default_na=False)
    assert list(csv.columns) == EPISODE_COLUMNS
    pd.testing.assert_frame_equal(read_episodes(out / "episodes.parquet"), df)
    pd.testing.assert_frame_equal(read_episodes(out / "episodes.csv"), df)
    # every run and every rule-based policy, each on the same EPISODES test episodes
    assert df.groupby(["method", "seed"]).size().to_dict() == {
        **{(f"{v}/{s}", k): EPISODES for v, s, k in RUN_CELLS}, **{(r, 0): EPISODES for r in RULES}}
    tests = df.groupby(["method", "seed"])[["scenario", "ego_id", "episode_seed"]].apply(
        lambda g: tuple(map(tuple, g.to_numpy())))
    assert tests.nunique() == 1
    assert set(df["recording"]) == {3}
    assert set(df["result"]) <= {"success", "collision", "timeout"}
    assert (df.loc[df.collision, "fault"].isin(["ego", "other"])).all()
    assert (df.loc[~df.collision, "fault"] == "").all()
    assert (~df["collision"]).any() and (df["result"] == "success").any()
    assert df.loc[df.method == "random", "lane_changes"].sum() > 0
    # each episode says which CPU kind played it (predicted-state numbers depend on it)
    import torch

    assert set(df["cpu_capability"]) == {torch.backends.cpu.get_cpu_capability()}


def test_a_per_episode_file_written_before_the_cpu_kind_reads_as_not_recorded(evaluated, tmp_path):
    out, df, _ = evaluated
    old = pd.read_csv(out / "episodes.csv", keep_default_na=False).drop(columns=["cpu_capability"])
    old.to_csv(tmp_path / "episodes.csv", index=False)
    back = read_episodes(tmp_path / "episodes.csv")
    assert (back["cpu_capability"] == "").all()
    pd.testing.assert_frame_equal(back.drop(columns=["cpu_capability"]), df.drop(columns=["cpu_capability"]))
    old.drop(columns=["decisions"]).to_csv(tmp_path / "episodes.csv", index=False)  # others are still required
    with pytest.raises(ValueError, match=r"missing column\(s\) \['decisions'\]"):
        read_episodes(tmp_path / "episodes.csv")


def test_table2_agrees_with_the_file(evaluated):
    out, _, paths = evaluated
    eps = pd.read_csv(out / "episodes.csv", keep_default_na=False)
    t2 = pd.read_csv(paths["table2_csv"])
    assert t2.shape[0] == 5 and list(t2["variant"]) == ["dqn", "double", "averaged", "duelling", "noisy"]
    # recompute the collision number from the raw rows: per run collisions/episodes*100, mean over seeds
    agents = eps[eps.kind == "agent"]
    per_run = agents.groupby(["variant", "state", "seed"])["collision"].agg(lambda c: 100 * c.mean())
    per_cell = per_run.groupby(["variant", "state"]).mean()
    for (variant, state), value in per_cell.items():
        got = t2.loc[t2.variant == variant, state].iloc[0]
        assert got == pytest.approx(value, abs=1e-6), (variant, state)
    dqn = t2[t2.variant == "dqn"].iloc[0]
    base = per_cell[("dqn", "base")]
    if base > 0:
        assert dqn["ground_truth_improvement_pct"] == pytest.approx(
            100 * (base - per_cell[("dqn", "ground_truth")]) / base, abs=1e-4)
    assert dqn["base_seeds"] == 2 and dqn["ground_truth_seeds"] == 1
    assert t2.loc[t2.variant == "double", ["base", "ground_truth", "predicted"]].isna().all(axis=None)
    md = (out / "table2.md").read_text()
    assert md.count("\n| ") == 7  # header, five variants, mean improvement
    assert f"{EPISODES} test episodes per run" in md


def test_methods_table_and_figures(evaluated):
    out, df, paths = evaluated
    meth = pd.read_csv(paths["methods_csv"])
    assert list(meth["method"]) == ["dqn/base", "dqn/ground_truth", "noisy/predicted", *RULES]
    idm = meth[meth.method == "idm"].iloc[0]
    rows = df[df.method == "idm"]
    assert idm["collisions_per_100"] == pytest.approx(100 * rows.collision.mean())
    assert idm["lane_changes_per_km"] == 0.0  # keep lane never changes lanes
    assert idm["ego_fault_per_100"] + idm["other_fault_per_100"] == pytest.approx(idm["collisions_per_100"])
    for name in ("collisions_png", "loss_base", "score_base", "loss_ground_truth", "score_predicted"):
        assert paths[name].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_same_seed_same_files_via_cli(evaluated, trained_runs, scenario, tmp_path):
    out, _, _ = evaluated
    # the CLI with one worker instead of two: worker count and chunking must not change a byte
    rc = evaluate.main([*trained_runs, "--episodes", str(EPISODES), "--seed", "0", "--out", str(tmp_path),
                        "--scenario", str(scenario), "--recordings", "3", "--workers", "1",
                        "--rule-based", ",".join(RULES), "--no-progress"])
    assert rc == 0
    for name in TABLE_FILES:
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name


def test_other_seed_other_episodes(scenario):
    slots = evaluate.ego_slots("pdrl/Highway-v0", {"scenario": str(scenario), "recordings": (3,)})
    a = evaluate.episode_list(slots, EPISODES, seed=0)
    b = evaluate.episode_list(slots, EPISODES, seed=1)
    assert [(e.scenario, e.ego_id) for e in a] != [(e.scenario, e.ego_id) for e in b]


def test_cli_errors(tmp_path, capsys):
    assert evaluate.main([str(tmp_path / "nope"), "--out", str(tmp_path)]) == 2
    assert f"run directory {tmp_path / 'nope'} does not exist" in capsys.readouterr().err
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text('{"variant": "dqn"}')
    assert evaluate.main([str(tmp_path / "run"), "--out", str(tmp_path)]) == 2
    assert "missing field(s) ['state', 'seed']" in capsys.readouterr().err
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        evaluate.EvalConfig(episodes=-3)
    with pytest.raises(ValueError, match="unknown rule-based"):
        evaluate.EvalConfig(rule_based=("gipps",))
