"""Tables from hand-made per-episode tables with known answers."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from pdrl.agents import canonical_variant
from pdrl.experiments.episodes import EPISODE_COLUMNS, episodes_frame, read_episodes, write_episodes
from pdrl.experiments.results import write_results
from pdrl.experiments.stats import t_interval, wilson_interval
from pdrl.experiments.tables import method_metrics, run_metrics, table2, table2_markdown


def _episodes(method_specs):
    """method_specs: (variant, state, seed, n_episodes, n_ego_collisions, n_other_collisions)."""
    rows = []
    for variant, state, seed, n, ego, other in method_specs:
        for i in range(n):
            col = i < ego + other
            rows.append({
                "method": f"{variant}/{state}", "kind": "agent", "variant": variant, "state": state,
                "traffic": "replay", "seed": seed, "run": f"{variant}-{state}-{seed}", "episode": i,
                "scenario": "01-d1", "recording": 1, "ego_id": 100 + i, "episode_seed": i,
                "result": "collision" if col else "success", "collision": col,
                "fault": ("ego" if i < ego else "other") if col else "", "cause": "x" if col else "",
                "distance_m": 200.0 if col else 400.0, "duration_s": 10.0, "mean_speed_mps": 25.0,
                "lane_changes": 2, "return": -1.0 if col else 1.0, "decisions": 10,
            })
    return episodes_frame(rows)


SPECS = [
    ("dqn", "base", 1, 50, 4, 2),            # 12 / 100
    ("dqn", "base", 2, 50, 5, 2),            # 14 / 100
    ("dqn", "ground_truth", 1, 50, 2, 3),    # 10 / 100
    ("dqn", "ground_truth", 2, 50, 2, 2),    #  8 / 100
    ("averaged", "base", 1, 40, 8, 0),       # 20 / 100
    ("averaged", "predicted", 1, 40, 4, 1),  # 12.5 / 100
]


def test_run_metrics_by_hand():
    runs = run_metrics(_episodes(SPECS))
    r = runs[(runs.variant == "dqn") & (runs.state == "base") & (runs.seed == 1)].iloc[0]
    assert r["episodes"] == 50 and r["collisions"] == 6
    assert r["collisions_per_100"] == pytest.approx(12.0)
    assert r["ego_fault_per_100"] == pytest.approx(8.0) and r["other_fault_per_100"] == pytest.approx(4.0)
    assert r["success_pct"] == pytest.approx(88.0)
    w = wilson_interval(6, 50)
    assert (r["collisions_per_100_low"], r["collisions_per_100_high"]) == pytest.approx((100 * w.low, 100 * w.high))
    # 100 lane changes over 6 * 0.2 + 44 * 0.4 km
    assert r["lane_changes_per_km"] == pytest.approx(100 / (6 * 0.2 + 44 * 0.4))
    assert r["return_mean"] == pytest.approx((44 - 6) / 50)
    # canonical order: dqn before averaged (Table II order), states base, ground_truth, predicted
    assert list(runs.variant) == ["dqn"] * 4 + ["averaged"] * 2


def test_method_metrics_t_over_seeds_and_wilson_for_one_seed():
    meth = method_metrics(run_metrics(_episodes(SPECS)))
    dqn = meth[(meth.variant == "dqn") & (meth.state == "base")].iloc[0]
    iv = t_interval([12.0, 14.0])  # wider than the pooled episodes' Wilson interval (13 of 100)
    assert 100 * wilson_interval(13, 100).low > iv.low
    assert dqn["seeds"] == 2 and dqn["ci"] == "t over seeds, at least wilson over the pooled episodes"
    assert (dqn["collisions_per_100"], dqn["collisions_per_100_low"], dqn["collisions_per_100_high"]) == pytest.approx(
        (13.0, max(0.0, iv.low), min(100.0, max(iv.high, 100 * wilson_interval(13, 100).high))))
    avg = meth[(meth.variant == "averaged") & (meth.state == "base")].iloc[0]
    w = wilson_interval(8, 40)
    assert avg["ci"] == "wilson over episodes"
    assert avg["collisions_per_100_low"] == pytest.approx(100 * w.low)
    assert math.isnan(avg["mean_speed_mps_low"])  # not a proportion: no interval from one seed


def test_seeds_that_agree_keep_the_episodes_doubt():
    """Two seeds with the same rate: the t interval has no width, the cell's interval is the
    Wilson interval of the pooled episodes; a t interval reaching below 0 is cut at 0."""
    specs = [("dqn", "base", 1, 50, 1, 0), ("dqn", "base", 2, 50, 1, 0),  # 2 / 100 twice
             ("dqn", "predicted", 1, 50, 0, 0), ("dqn", "predicted", 2, 50, 3, 0)]  # 0 and 6 / 100
    meth = method_metrics(run_metrics(_episodes(specs))).set_index("state")
    w = wilson_interval(2, 100)
    assert t_interval([2.0, 2.0]).low == t_interval([2.0, 2.0]).high == 2.0
    assert (meth.loc["base", "collisions_per_100_low"], meth.loc["base", "collisions_per_100_high"]) == pytest.approx(
        (100 * w.low, 100 * w.high))
    assert t_interval([0.0, 6.0]).low < 0
    assert meth.loc["predicted", "collisions_per_100_low"] == 0.0
    assert meth.loc["predicted", "collisions_per_100_high"] == pytest.approx(t_interval([0.0, 6.0]).high)
    assert meth.loc["base", "mean_speed_mps_low"] == meth.loc["base", "mean_speed_mps"]  # not a proportion: plain t


def test_table2_layout_and_numbers():
    t2 = table2(_episodes(SPECS))
    assert list(t2.variant) == ["dqn", "double", "averaged", "duelling", "noisy"]
    assert list(t2.label) == ["DQN", "Double DQN", "Averaged DQN", "Duelling DQN", "Noisy DQN"]
    dqn = t2.iloc[0]
    assert dqn["base"] == pytest.approx(13.0) and dqn["ground_truth"] == pytest.approx(9.0)
    assert dqn["ground_truth_improvement_pct"] == pytest.approx(100 * 4 / 13)
    assert math.isnan(dqn["predicted"]) and math.isnan(dqn["predicted_improvement_pct"])
    avg = t2.iloc[2]
    assert avg["predicted_improvement_pct"] == pytest.approx(100 * (20 - 12.5) / 20)
    assert t2.iloc[1][["base", "ground_truth", "predicted"]].isna().all()
    md = table2_markdown(t2, episodes=50)
    assert "| DQN | 13.00 [" in md and "| 30.77 |" in md
    assert "| Double DQN | – | – | – | – | – |" in md
    # mean improvement over the variants that have one: gt (30.77), predicted (37.5)
    assert "| Mean improvement | | | 30.77 | | 37.50 |" in md


def test_table2_rejects_two_methods_in_one_cell():
    df = _episodes([("double", "base", 1, 10, 1, 0), ("double_dqn", "base", 1, 10, 2, 0)])
    with pytest.raises(ValueError, match="map to one cell"):
        table2(df)


def test_canonical_variant_names():
    assert canonical_variant("Double_DQN") == "double"
    assert canonical_variant("dueling") == "duelling"
    assert canonical_variant("DQN") == "dqn"
    assert canonical_variant("noisy-dqn") == "noisy"
    assert canonical_variant("rainbow") == "rainbow"


def test_per_episode_file_roundtrip_and_results_from_file(tmp_path):
    df = _episodes(SPECS)
    paths = write_episodes(df, tmp_path)
    for p in paths.values():
        back = read_episodes(p)
        pd.testing.assert_frame_equal(back, df)
    assert list(pd.read_csv(paths["episodes_csv"]).columns) == EPISODE_COLUMNS
    written = write_results(paths["episodes_parquet"], tmp_path / "r", figures=False)
    assert pd.read_csv(written["table2_csv"])["base"].iloc[0] == pytest.approx(13.0)


def test_read_episodes_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="pdrl evaluate"):
        read_episodes(tmp_path)
    pd.DataFrame({"method": ["a"]}).to_csv(tmp_path / "episodes.csv", index=False)
    with pytest.raises(ValueError, match="missing column"):
        read_episodes(tmp_path / "episodes.csv")


def test_results_cli_rebuilds_tables_from_the_file(tmp_path, capsys):
    from pdrl.experiments import results

    write_episodes(_episodes(SPECS), tmp_path)
    assert results.main([str(tmp_path), "--no-figures"]) == 0
    assert "table2_md" in capsys.readouterr().out
    assert pd.read_csv(tmp_path / "table2.csv")["ground_truth"].iloc[0] == pytest.approx(9.0)
    assert results.main([str(tmp_path / "nothing")]) == 2
