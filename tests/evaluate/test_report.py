"""`pdrl report`: Table II beside the paper, the differences and their verdicts, from a per-episode
table built by hand (so every number can be checked by arithmetic)."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from pdrl.experiments import report, run_sources
from pdrl.experiments.episodes import episodes_frame, write_episodes
from pdrl.experiments.run_sources import read_run_table
from pdrl.experiments.stats import t_interval, wilson_interval
from pdrl.experiments.tables import method_metrics, run_metrics

N = 100  # test episodes per run
# collisions out of N per (variant, state) and seed 1, 2, 3
AGENTS = {
    ("dqn", "base"): (20, 22, 18), ("dqn", "ground_truth"): (5, 6, 4), ("dqn", "predicted"): (19, 24, 17),
    ("averaged", "base"): (10, 12, 14), ("averaged", "ground_truth"): (11, 9, 13),
    ("averaged", "predicted"): (30, 31, 32),
}
RULES = {"idm": 3, "mobil": 1, "intention-mobil": 1}


def over_seeds(counts) -> report.Interval:
    """A cell's interval by hand: t over the seeds' rates, widened to the pooled episodes' Wilson."""
    t = t_interval([100 * k / N for k in counts])
    w = wilson_interval(sum(counts), N * len(counts))
    return report.Interval(t.estimate, max(0.0, min(t.low, 100 * w.low)), min(100.0, max(t.high, 100 * w.high)),
                           len(counts))


def _row(method, kind, variant, state, traffic, seed, episode, collided):
    return dict(method=method, kind=kind, variant=variant, state=state, traffic=traffic, seed=seed,
                run=f"{method}-s{seed}" if kind == "agent" else "", episode=episode, scenario="09-d1", recording=9,
                ego_id=episode, episode_seed=episode, result="collision" if collided else "success",
                collision=collided, fault="ego" if collided else "", cause="rear_end" if collided else "",
                distance_m=400.0, duration_s=13.0, mean_speed_mps=400 / 13, lane_changes=1, **{"return": 1.0},
                decisions=32)


def episodes(traffics=("replay",)) -> pd.DataFrame:
    rows = []
    for traffic in traffics:
        for (v, s), counts in AGENTS.items():
            if s == "ground_truth" and traffic != "replay":
                continue
            for seed, k in zip((1, 2, 3), counts, strict=True):
                rows += [_row(f"{v}/{s}", "agent", v, s, traffic, seed, e, e < k) for e in range(N)]
        for name, k in RULES.items():
            state = "ground_truth" if name == "intention-mobil" else "base"
            method = f"{name}/{state}" if name == "intention-mobil" else name
            rows += [_row(method, "rule", name, state, traffic, 0, e, e < k) for e in range(N)]
    return episodes_frame(rows)


def test_comparison_numbers_follow_from_the_episodes():
    meth = method_metrics(run_metrics(episodes()))
    cmp = report.comparison(meth).set_index("variant")
    base = over_seeds(AGENTS["dqn", "base"])
    assert cmp.loc["dqn", "base"] == pytest.approx(20.0)
    assert (cmp.loc["dqn", "base_low"], cmp.loc["dqn", "base_high"]) == pytest.approx((base.low, base.high))
    gt = over_seeds(AGENTS["dqn", "ground_truth"])
    assert gt.high == pytest.approx(100 * wilson_interval(15, 3 * N).high)  # the pooled episodes' doubt
    assert gt.high > t_interval([5, 6, 4]).high
    d = report.difference(gt, base)
    assert cmp.loc["dqn", "ground_truth_minus_base"] == pytest.approx(-15.0)
    assert cmp.loc["dqn", "ground_truth_minus_base_high"] == pytest.approx(d.high) and d.high < 0
    assert cmp.loc["dqn", "ground_truth_verdict"] == "lower"
    assert cmp.loc["dqn", "ground_truth_improvement_pct"] == pytest.approx(75.0)
    assert cmp.loc["dqn", "predicted_verdict"] == "no detectable difference"
    assert cmp.loc["averaged", "predicted_verdict"] == "higher"
    assert cmp.loc["dqn", "paper_base"] == 12.73 and cmp.loc["averaged", "paper_ground_truth_pct"] == 29.3
    # a variant with no run has no numbers and no verdict; the mean runs over the variants that have them
    assert math.isnan(cmp.loc["noisy", "base"]) and cmp.loc["noisy", "ground_truth_verdict"] == "–"
    assert cmp.loc["mean", "ground_truth_minus_base"] == pytest.approx((-15.0 + -1.0) / 2)
    assert cmp.loc["mean", "paper_ground_truth_pct"] == pytest.approx(15.518)


def test_agents_against_mobil_use_its_wilson_interval():
    meth = method_metrics(run_metrics(episodes()))
    vs = report.against_rules(meth).set_index("method")
    mobil = wilson_interval(1, N)
    dqn_base = over_seeds(AGENTS["dqn", "base"])
    d = report.difference(dqn_base, report.Interval(100 * mobil.estimate, 100 * mobil.low, 100 * mobil.high, N))
    assert vs.loc["DQN / Base", "minus_rule"] == pytest.approx(19.0)
    assert vs.loc["DQN / Base", "minus_rule_low"] == pytest.approx(d.low)
    assert vs.loc["DQN / Base", "verdict"] == "more"


def test_the_page_and_its_files(tmp_path):
    df = episodes(("replay", "reactive"))
    write_episodes(df, tmp_path)
    paths = report.write_report(tmp_path, tmp_path / "page")
    page = paths["README.md"].read_text()
    assert "| DQN | 20.00 [" in page and "-15.00 [" in page and "(lower)" in page
    assert "12.73 / 10.84 (17.4) / 12.44 (2.3)" in page
    assert "## Trained on replay, tested on reactive traffic" in page
    assert "Of 6 agent cells: 0 collide less than MOBIL" in page
    for name in ("comparison.csv", "agents_vs_mobil.csv", "reactive.csv", "methods.csv", "runs.csv"):
        assert (tmp_path / "page" / name).exists()
    # the forest plot of Table II, embedded under it; these runs lack the safety measures: one line, one plot
    assert paths["forest.png"].read_bytes()[:4] == b"\x89PNG" and paths["forest.png"].stat().st_size > 10_000
    assert page.index("![forest](forest.png)") < page.index("## What the ego causes")
    assert "Not in these runs: Unsafe lane changes; Unsafe share of lane changes; TET 1.5 s; TET 3 s" in page
    assert sorted(p.name for p in (tmp_path / "page").glob("forest*")) == ["forest.png"]
    assert not list((tmp_path / "page").glob(".*.tmp"))
    assert report.main([str(tmp_path / "missing")]) == 2


def _part(df: pd.DataFrame, seeds, folder, sweep=None):
    """The rule drivers and the agents of ``seeds``, as an evaluation of part of the grid would write them."""
    part = df[(df["kind"] == "rule") | df["seed"].isin(seeds)]
    write_episodes(part, folder)
    if sweep is not None:
        (folder / "sweep.json").write_text(json.dumps({"sweep": sweep, "runs": []}))
    return folder


def test_a_grid_evaluated_in_parts_gives_the_page_of_the_whole(tmp_path):
    df = episodes(("replay", "reactive"))
    whole = report.write_report(_part(df, (1, 2, 3), tmp_path / "whole"), tmp_path / "whole-page")
    first = report.write_report(_part(df, (1, 2), tmp_path / "s1-2"), tmp_path / "page-s1-2")
    merged = report.write_report([tmp_path / "page-s1-2", _part(df, (3,), tmp_path / "s3")], tmp_path / "merged")
    for name in ("comparison", "comparison_ego_fault", "methods", "runs", "agents_vs_mobil", "reactive"):
        a, b = pd.read_csv(whole[name]), pd.read_csv(merged[name])
        pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-5)
    assert pd.read_csv(first["methods"])["seeds"].max() == 2  # the first part alone has two seeds
    assert merged["table2.md"].read_text() == whole["table2.md"].read_text()
    page = merged["README.md"].read_text()
    assert "3 training seeds (1, 2, 3)" in page and "Merged from" in page
    assert page.split("## Table II")[1] == whole["README.md"].read_text().split("## Table II")[1]
    record = json.loads(merged["page.json"].read_text())
    assert [s["read"] for s in record["sources"]] == ["runs.csv", "episodes"]
    # a page is a source itself: rebuilt from its own folder it gives the same tables
    again = report.write_report(tmp_path / "merged", tmp_path / "again")
    assert again["comparison"].read_text() == merged["comparison"].read_text()
    # its forest plot is redrawn, not taken for a training curve of its source
    assert "forest.png" in again and json.loads(again["page.json"].read_text())["curves"] == ""


def test_the_page_says_which_cpu_kind_played_each_seed(tmp_path):
    df = episodes()
    df["cpu_capability"] = df["seed"].map({0: "AVX2", 1: "AVX512", 2: "AVX512", 3: "AVX2"})
    old = _part(df, (1, 2), tmp_path / "s1-2")
    page = report.write_report(old, tmp_path / "page-s1-2")
    # a page written before the CPU kind was recorded: its runs are "not recorded"
    runs = pd.read_csv(page["runs"]).drop(columns=["cpu_capability"])
    runs.to_csv(page["runs"], index=False)
    (tmp_path / "s1-2" / "episodes.csv").unlink()
    assert (read_run_table(page["runs"])["cpu_capability"] == "").all()
    rules_again = df.copy()
    rules_again.loc[rules_again["kind"] == "rule", "cpu_capability"] = "AVX2"
    merged = report.write_report([tmp_path / "page-s1-2", _part(rules_again, (3,), tmp_path / "s3")],
                                 tmp_path / "merged")
    text = merged["README.md"].read_text()
    assert "CPU kind that played the agents' test episodes" in text
    assert "AVX2: seed 3; not recorded: seeds 1, 2." in text
    m = read_run_table(merged["runs"])
    assert set(m.loc[m["kind"] == "rule", "cpu_capability"]) == {"AVX2"}  # the rule drivers: now known
    assert set(m.loc[m["seed"] == 3, "cpu_capability"]) == {"AVX2"}
    # a run with the same results on two kinds is reproduced on both
    both = report.write_report([tmp_path / "merged", _part(df, (3,), tmp_path / "s3-avx512")], tmp_path / "both")
    b = read_run_table(both["runs"])
    assert set(b.loc[b["kind"] == "rule", "cpu_capability"]) == {"AVX2"}
    df512 = df.copy()
    df512["cpu_capability"] = "AVX512"
    again = report.write_report([tmp_path / "merged", _part(df512, (3,), tmp_path / "s3-512")], tmp_path / "again")
    a = read_run_table(again["runs"])
    assert set(a.loc[a["seed"] == 3, "cpu_capability"]) == {"AVX2+AVX512"}
    # no kind recorded anywhere: the page says nothing of it
    plain = report.write_report(_part(episodes(), (1, 2, 3), tmp_path / "plain"), tmp_path / "plain-page")
    assert "CPU kind" not in plain["README.md"].read_text()


def test_parts_that_disagree_are_refused(tmp_path):
    df = episodes()
    a = _part(df, (1, 2), tmp_path / "a", sweep={"episodes": 7000, "traffic": "replay"})
    other = df.copy()
    other.loc[(other["method"] == "idm") & (other["episode"] == 50), "collision"] = True  # the same driver, other results
    b = _part(other, (3,), tmp_path / "b", sweep={"episodes": 7000, "traffic": "replay"})
    with pytest.raises(ValueError, match=r"run idm \(replay\) is in .*a and in .*b with different results: field 'collisions' is 3 in one and 4"):
        report.write_report([a, b], tmp_path / "page")
    assert not (tmp_path / "page" / "README.md").exists()
    c = _part(df, (3,), tmp_path / "c", sweep={"episodes": 300, "traffic": "replay"})
    with pytest.raises(ValueError, match="not parts of one grid: sweep setting 'episodes' is 7000 in one and 300"):
        report.write_report([a, c], tmp_path / "page")
    short = _part(df[df["episode"] < 50], (3,), tmp_path / "short")
    with pytest.raises(ValueError, match="different numbers of test episodes per run"):
        report.write_report([a, short], tmp_path / "page")


def test_a_broken_run_table_names_the_file_and_the_field(tmp_path, capsys):
    page = report.write_report(_part(episodes(), (1,), tmp_path / "s1"), tmp_path / "page")
    runs = page["runs"]
    text = runs.read_text().splitlines()
    head = text[0].split(",")
    row = text[1].split(",")
    row[head.index("episodes")] = "many"
    runs.write_text("\n".join([text[0], ",".join(row), *text[2:]]) + "\n")
    with pytest.raises(ValueError, match=r"runs\.csv: field 'episodes', row 2: expected a number, got 'many'"):
        read_run_table(runs)
    runs.write_text("kind,method\nagent,dqn/base\n")
    assert report.main([str(tmp_path / "page")]) == 2
    assert "column 'variant' missing" in capsys.readouterr().err


def test_the_training_curves_say_whose_runs_they_show(tmp_path):
    df = episodes()
    s3 = _part(df, (3,), tmp_path / "s3")
    (s3 / "loss_base.png").write_bytes(b"\x89PNG seed 3's curves")
    first = report.write_report(_part(df, (1, 2), tmp_path / "s1-2"), tmp_path / "page-s1-2")
    (tmp_path / "page-s1-2" / "loss_base.png").write_bytes(b"\x89PNG the first seeds' curves")
    merged = report.write_report([tmp_path / "page-s1-2", s3], tmp_path / "merged")
    assert merged["loss_base.png"].read_bytes() == b"\x89PNG the first seeds' curves"  # the first part's
    assert f"show the runs of {tmp_path / 'page-s1-2'}." in merged["README.md"].read_text()
    assert first["collisions.png"].read_bytes()[:4] == b"\x89PNG"
    # a page rebuilt from a page keeps the record of whose runs its curves show
    again = report.write_report(tmp_path / "merged", tmp_path / "again")
    assert f"show the runs of {tmp_path / 'page-s1-2'}." in again["README.md"].read_text()


def test_a_page_says_which_cells_lack_a_seed(tmp_path):
    df = episodes()
    report.write_report(_part(df, (1, 2), tmp_path / "s1-2"), tmp_path / "page-s1-2")
    dqn_s3 = df[(df["kind"] == "rule") | ((df["seed"] == 3) & (df["variant"] == "dqn"))]
    merged = report.write_report([tmp_path / "page-s1-2", _part(dqn_s3, (3,), tmp_path / "s3")], tmp_path / "merged")
    page = merged["README.md"].read_text()
    assert ("Not every cell has every seed (the grid is not finished): Averaged DQN / Base has seeds 1, 2; "
            "Averaged DQN / Ground-truth TTLC has seeds 1, 2; Averaged DQN / Predicted TTLC has seeds 1, 2.") in page
    meth = pd.read_csv(merged["methods"]).set_index("method")
    assert meth.loc["dqn/base", "seeds"] == 3 and meth.loc["averaged/base", "seeds"] == 2
    assert "Not every cell" not in (tmp_path / "page-s1-2" / "README.md").read_text()


def test_the_training_commits_come_from_run_folders_and_published_agents(tmp_path):
    """A sweep evaluated from published agents (no run_info.json) still names their training commits."""
    run, agent, bare = tmp_path / "run", tmp_path / "agent", tmp_path / "bare"
    for d in (run, agent, bare):
        d.mkdir()
    (run / "run_info.json").write_text(json.dumps({"git_commit": "1111111aaaa"}))
    (agent / "manifest.json").write_text(json.dumps({"training_commit": "2222222bbbb"}))
    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"runs": [str(run), str(agent), str(bare)]}))
    assert run_sources._run_commits(sweep) == ("1111111", "2222222")


def test_the_intentions_question_in_reactive_traffic_is_the_reactive_comparison(tmp_path):
    """Predicted minus base in reactive traffic: the mean row of comparison(..., "reactive") on the page."""
    df = episodes(("replay", "reactive"))
    runs = run_metrics(df)
    react = report.reactive_intentions(runs).set_index("measure")
    cmp = report.comparison(method_metrics(runs), "reactive", runs=runs).set_index("variant")
    row = react.loc["Collisions per 100 episodes"]
    assert row["predicted_minus_base"] == pytest.approx(cmp.loc["mean", "predicted_minus_base"])
    assert row["predicted_minus_base"] == pytest.approx(((19 + 24 + 17) - (20 + 22 + 18) + (93 - 36)) / 3 / N * 100 / 2)
    assert row["verdict"] == cmp.loc["mean", "predicted_verdict"]
    write_episodes(df, tmp_path)
    page = report.write_report(tmp_path, tmp_path / "page")["README.md"].read_text()
    assert "### The intentions question in reactive traffic (predicted TTLC only)" in page
    assert (tmp_path / "page" / "intentions_reactive.csv").exists()
    assert report.reactive_intentions(runs[runs["traffic"] == "replay"]).empty
    # each traffic's Table II names its own test episodes per run (reactive: fewer, as on the page)
    fewer = df[(df["traffic"] == "replay") | (df["episode"] < N // 2)]
    write_episodes(fewer, tmp_path / "fewer")
    paths = report.write_report(tmp_path / "fewer", tmp_path / "fewer-page")
    assert f" {N // 2} test episodes per run." in paths["table2_reactive.md"].read_text()
    assert f" {N} test episodes per run." in paths["table2.md"].read_text()
