"""The safety measures' columns and aggregates, on hand-made per-episode tables with known answers."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from pdrl.experiments.episodes import episodes_frame, outcome, read_episodes, write_episodes
from pdrl.experiments.stats import t_interval, wilson_interval
from pdrl.experiments.tables import method_metrics, methods_markdown, run_metrics


def _row(seed, i, *, lane_changes, unsafe, ttc_min, tet_1_5, tet_3, tit_3, hard_brakes, fault_nuplan="",
         distance=500.0):
    collision = fault_nuplan != ""
    return {
        "method": "dqn/base", "kind": "agent", "variant": "dqn", "state": "base", "traffic": "replay",
        "seed": seed, "run": f"r{seed}", "episode": i, "scenario": "01-d1", "recording": 1, "ego_id": i,
        "episode_seed": i, "result": "collision" if collision else "success", "collision": collision,
        "fault": "other" if collision else "", "cause": "cut_in" if collision else "", "distance_m": distance,
        "duration_s": 16.0, "mean_speed_mps": distance / 16.0, "lane_changes": lane_changes, "return": 1.0,
        "decisions": 40, "fault_nuplan": fault_nuplan, "cause_nuplan": "active_front" if collision else "",
        "ttc_min_s": ttc_min, "tet_1_5_s": tet_1_5, "tet_3_s": tet_3, "tit_3_s2": tit_3,
        "lane_changes_unsafe": unsafe, "hard_brakes": hard_brakes, "decel_max_mps2": 2.0,
    }


def _runs():
    # seed 1: 4 episodes, 2 km, 6 lane changes of which 2 unsafe; seed 2: 4 episodes, 2 km, 4 changes, 1 unsafe
    rows = [
        _row(1, 0, lane_changes=3, unsafe=2, ttc_min=1.2, tet_1_5=0.4, tet_3=2.0, tit_3=1.5, hard_brakes=1,
             fault_nuplan="ego"),
        _row(1, 1, lane_changes=1, unsafe=0, ttc_min=math.inf, tet_1_5=0.0, tet_3=0.0, tit_3=0.0, hard_brakes=0),
        _row(1, 2, lane_changes=2, unsafe=0, ttc_min=2.5, tet_1_5=0.0, tet_3=1.0, tit_3=0.25, hard_brakes=2),
        _row(1, 3, lane_changes=0, unsafe=0, ttc_min=1.5, tet_1_5=0.08, tet_3=0.6, tit_3=0.5, hard_brakes=0),
        _row(2, 0, lane_changes=2, unsafe=1, ttc_min=0.9, tet_1_5=0.2, tet_3=0.4, tit_3=0.75, hard_brakes=0),
        _row(2, 1, lane_changes=2, unsafe=0, ttc_min=math.inf, tet_1_5=0.0, tet_3=0.0, tit_3=0.0, hard_brakes=0),
        _row(2, 2, lane_changes=0, unsafe=0, ttc_min=4.0, tet_1_5=0.0, tet_3=0.0, tit_3=0.0, hard_brakes=0),
        _row(2, 3, lane_changes=0, unsafe=0, ttc_min=5.0, tet_1_5=0.0, tet_3=0.0, tit_3=0.0, hard_brakes=1),
    ]
    return episodes_frame(rows)


def test_run_metrics_of_the_safety_measures_by_hand():
    runs = run_metrics(_runs()).set_index("seed")
    r1, r2 = runs.loc[1], runs.loc[2]
    assert r1["unsafe_lane_changes_per_100"] == pytest.approx(50.0)      # 2 in 4 episodes
    assert r1["unsafe_lane_change_pct"] == pytest.approx(100 * 2 / 6)   # of its 6 lane changes
    w = wilson_interval(2, 6)
    assert (r1["unsafe_lane_change_pct_low"], r1["unsafe_lane_change_pct_high"]) == pytest.approx(
        (100 * w.low, 100 * w.high))
    assert r1["unsafe_lane_change_pct_trials"] == 6 and r2["unsafe_lane_change_pct_trials"] == 4
    assert r1["tet_1_5_per_km"] == pytest.approx(0.48 / 2.0) and r1["tet_3_per_km"] == pytest.approx(3.6 / 2.0)
    assert r1["tit_3_per_km"] == pytest.approx(2.25 / 2.0)
    assert r1["hard_brakes_per_km"] == pytest.approx(1.5) and r2["hard_brakes_per_km"] == pytest.approx(0.5)
    assert r1["ttc_1_5_pct"] == pytest.approx(50.0)  # 1.2 and 1.5 (at the threshold counts), not inf or 2.5
    assert r2["ttc_1_5_pct"] == pytest.approx(25.0)
    assert r1["ego_fault_nuplan_per_100"] == pytest.approx(25.0) and r2["ego_fault_nuplan_per_100"] == 0.0


def test_method_metrics_pool_lane_changes_for_the_share():
    meth = method_metrics(run_metrics(_runs())).iloc[0]
    t = t_interval([100 * 2 / 6, 100 * 1 / 4])
    pooled = wilson_interval(3, 10)  # 3 unsafe of 10 lane changes
    assert meth["unsafe_lane_change_pct"] == pytest.approx(t.estimate)
    assert meth["unsafe_lane_change_pct_low"] == pytest.approx(max(0.0, min(t.low, 100 * pooled.low)))
    assert meth["unsafe_lane_change_pct_high"] == pytest.approx(min(100.0, max(t.high, 100 * pooled.high)))
    u = t_interval([50.0, 25.0])
    assert (meth["unsafe_lane_changes_per_100"], meth["unsafe_lane_changes_per_100_low"]) == pytest.approx(
        (u.estimate, u.low))
    assert "Unsafe lane changes %" in methods_markdown(method_metrics(run_metrics(_runs())))


def test_a_run_without_lane_changes_has_no_share():
    df = _runs()
    df = df[(df["seed"] == 2) & (df["lane_changes"] == 0)]
    r = run_metrics(df).iloc[0]
    assert math.isnan(r["unsafe_lane_change_pct"]) and r["unsafe_lane_changes_per_100"] == 0.0


def test_inf_survives_the_files(tmp_path):
    df = _runs()
    paths = write_episodes(df, tmp_path)
    for p in paths.values():
        back = read_episodes(p)
        pd.testing.assert_frame_equal(back, df)
        assert back["ttc_min_s"].tolist().count(math.inf) == 2


def test_rows_without_the_measures_get_defaults():
    row = _row(1, 0, lane_changes=1, unsafe=0, ttc_min=1.0, tet_1_5=0.0, tet_3=0.0, tit_3=0.0, hard_brakes=0,
               fault_nuplan="ego")
    for k in ("fault_nuplan", "cause_nuplan", "ttc_min_s", "tet_1_5_s", "tet_3_s", "tit_3_s2",
              "lane_changes_unsafe", "hard_brakes", "decel_max_mps2"):
        del row[k]
    df = episodes_frame([row])
    assert df["fault_nuplan"].iloc[0] == "unknown" and df["cause_nuplan"].iloc[0] == ""  # a collision: unknown
    assert df["lane_changes_unsafe"].iloc[0] == 0 and df["hard_brakes"].iloc[0] == 0
    assert math.isnan(df["ttc_min_s"].iloc[0])
    r = run_metrics(df).iloc[0]
    assert math.isnan(r["tet_3_per_km"]) and math.isnan(r["ttc_1_5_pct"])  # not measured, not zero


def test_outcome_reads_the_measures_from_info():
    info = {"collision": True, "at_fault": False, "cause": "cut_in", "at_fault_nuplan": True,
            "cause_nuplan": "active_front", "ttc_min": 0.0, "tet_1_5": 0.32, "tet_3": 0.4, "tit_3": 1.0,
            "lane_changes": 2, "lane_changes_unsafe": 1, "hard_brakes": 1, "decel_max": 9.0}
    row = outcome(info, True, False)
    assert (row["fault"], row["fault_nuplan"], row["cause_nuplan"]) == ("other", "ego", "active_front")
    assert (row["ttc_min_s"], row["tet_1_5_s"], row["tet_3_s"], row["tit_3_s2"]) == (0.0, 0.32, 0.4, 1.0)
    assert (row["lane_changes_unsafe"], row["hard_brakes"], row["decel_max_mps2"]) == (1, 1, 9.0)
    row = outcome({"collision": True, "at_fault": None}, True, False)
    assert row["fault_nuplan"] == "unknown" and row["lane_changes_unsafe"] == 0 and math.isnan(row["ttc_min_s"])
    assert outcome({"collision": False, "at_fault_nuplan": None}, True, False)["fault_nuplan"] == ""
