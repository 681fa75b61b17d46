"""``pdrl conditions``: real runs and rule drivers per condition, the table's means against the episodes."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from pdrl.experiments import conditions
from pdrl.experiments.conditions import ConditionsConfig
from pdrl.experiments.episodes import read_episodes


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory, trained_runs, scenario):
    out = tmp_path_factory.mktemp("conditions")
    # two "conditions" on the crafted scenario set: the flow and the statistics, not the traffic
    cfg = ConditionsConfig(conditions=("default", "dense"), episodes=4, workers=2, progress=False,
                           scenarios=(("default", str(scenario)), ("dense", str(scenario))))
    return out, cfg, conditions.run(trained_runs, out, cfg)


def test_table_means_match_the_episodes(evaluated):
    out, _, table = evaluated
    assert list(table["condition"].unique()) == ["default", "dense"]
    assert set(table["measure"]) == {m for m, _ in conditions.MEASURES}
    eps = read_episodes(out / "default" / "episodes.parquet")
    agents = eps[(eps["kind"] == "agent")]
    # base: the mean over the variants that have a base cell of the cell's mean over seeds
    base = agents[agents["state"] == "base"].groupby(["variant", "seed"])["collision"].mean().groupby("variant").mean()
    row = table[(table["condition"] == "default") & (table["measure"] == "collisions_per_100")].iloc[0]
    assert row["base"] == pytest.approx(100 * base.mean())
    assert row["episodes"] == 4
    mobil = eps[eps["method"] == "mobil"]
    assert row["mobil"] == pytest.approx(100 * mobil["collision"].mean())
    assert not math.isnan(row["intention-mobil"])  # read the recorded intentions
    low, high = row["ground_truth_minus_base_low"], row["ground_truth_minus_base_high"]
    assert low <= row["ground_truth_minus_base"] <= high and row["ground_truth_minus_base_mdd"] > 0


def test_written_files_and_resume(evaluated, trained_runs):
    out, cfg, table = evaluated
    md = (out / "conditions.md").read_text()
    assert "| default | 4 |" in md and "Unsafe lane changes per 100" in md
    assert (out / "conditions.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    before = (out / "dense" / "episodes.parquet").stat().st_mtime_ns
    again = conditions.run(trained_runs, out, cfg)  # nothing left to play: read back
    assert (out / "dense" / "episodes.parquet").stat().st_mtime_ns == before
    assert again.equals(table)


def test_bad_conditions_are_refused(capsys):
    assert conditions.main(["--conditions", "default,jam", "--out", "/nonexistent/x"]) == 2
    assert "expected distinct names of ['default', 'dense', 'congested']" in capsys.readouterr().err
    with pytest.raises(ValueError, match="episodes"):
        ConditionsConfig(episodes=-1)


@pytest.fixture(scope="module")
def trained_for(tmp_path_factory, trained_runs, scenario):
    """The dqn runs as if trained for "dense", tested there beside the grid's (all four runs)."""
    out = tmp_path_factory.mktemp("trained_for")
    own = tuple(r for r in trained_runs if "__dqn__" in r)
    cfg = ConditionsConfig(conditions=("default", "dense"), episodes=4, workers=2, progress=False,
                           scenarios=(("default", str(scenario)), ("dense", str(scenario))),
                           trained_for=(("dense", own),))
    return out, conditions.run(trained_runs, out, cfg)


def test_trained_for_a_condition_sits_beside_the_grid_s_same_variants(trained_for):
    out, table = trained_for
    trained = pd.read_csv(out / "trained_for.csv")
    assert list(trained["trained_on"].unique()) == ["default", "dense"]
    assert set(trained["condition"]) == {"dense"}
    grid = read_episodes(out / "dense" / "episodes.parquet")
    own = read_episodes(out / "trained-dense" / "episodes.parquet")
    col = trained[trained["measure"] == "collisions_per_100"].set_index("trained_on")
    # the grid's row holds only the variants trained for the condition (dqn): no predicted state (only
    # noisy has one), which the condition table's row has; the same runs played twice on the same
    # episodes give the same numbers
    main = table[(table["condition"] == "dense") & (table["measure"] == "collisions_per_100")].iloc[0]
    assert not math.isnan(main["predicted"]) and math.isnan(col.loc["default", "predicted"])
    dqn_base = grid[(grid["variant"] == "dqn") & (grid["state"] == "base")].groupby("seed")["collision"].mean().mean()
    assert col.loc["default", "base"] == pytest.approx(100 * dqn_base)
    assert col.loc["dense", "base"] == pytest.approx(col.loc["default", "base"])
    assert set(own.loc[own["kind"] == "agent", "variant"]) == {"dqn"}
    assert col.loc["dense", "mobil"] == pytest.approx(100 * grid[grid["method"] == "mobil"]["collision"].mean())
    md = (out / "conditions.md").read_text()
    assert "## Trained for the condition" in md and "| dense (trained on dense) | 4 |" in md
    assert (out / "trained_for.png").read_bytes()[:4] == b"\x89PNG"
    assert table.equals(conditions.condition_table({c: read_episodes(out / c / "episodes.parquet")
                                                    for c in ("default", "dense")}))


def test_the_results_page_carries_the_conditions_section(trained_for, tmp_path, trained_runs):
    from pdrl.experiments import report

    out, _ = trained_for
    grid = out / "default"  # an evaluation folder: the page's runs
    page = report.write_report(grid, tmp_path / "page", conditions=out)["README.md"].read_text()
    assert "## By traffic condition (replay)" in page and "### Trained for the condition" in page
    assert "![conditions](conditions.png)" in page and (tmp_path / "page" / "conditions.png").exists()
    assert (tmp_path / "page" / "trained_for.csv").exists() and (tmp_path / "page" / "conditions.csv").exists()
    assert page.count("conditions.png") == 1
    # a page rebuilt from that page keeps the section without being told
    again = report.write_report(tmp_path / "page", tmp_path / "page2")["README.md"].read_text()
    assert "## By traffic condition (replay)" in again and (tmp_path / "page2" / "trained_for.png").exists()
    with pytest.raises(FileNotFoundError, match="no condition table"):
        report.write_report(grid, tmp_path / "page3", conditions=tmp_path)


def test_trained_for_needs_a_tested_condition_and_runs():
    with pytest.raises(ValueError, match="trained_for"):
        ConditionsConfig(conditions=("default",), trained_for=(("dense", ("x",)),))
    with pytest.raises(ValueError, match="trained_for"):
        ConditionsConfig(conditions=("dense",), trained_for=(("dense", ()),))
