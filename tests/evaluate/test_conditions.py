"""``pdrl conditions``: real runs and rule drivers per condition, the table's means against the episodes."""

from __future__ import annotations

import math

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
