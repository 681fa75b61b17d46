"""`pdrl report`: the intentions question on the ego-caused measures (unsafe lane changes per 100
episodes and as a share of the lane changes, TET per km) and the forest plots, from per-episode
tables built by hand: every difference, interval and MDD is recomputed here by scalar arithmetic."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from pdrl.experiments import report
from pdrl.experiments.episodes import episodes_frame, write_episodes
from pdrl.experiments.figures import forest_frame
from pdrl.experiments.stats import t_quantile
from pdrl.experiments.tables import SAFETY_COLUMNS, method_metrics, run_metrics

N = 20  # test episodes per run, 400 m each: 8 km per run
KM = N * 0.4
# per (variant, state), per seed 1, 2, 3: (unsafe lane changes, lane changes, TET below 3 s in s)
RUNS = {
    ("dqn", "base"): ((12, 30, 8.0), (15, 34, 9.6), (9, 28, 7.2)),
    ("dqn", "ground_truth"): ((5, 26, 4.0), (7, 30, 4.8), (4, 24, 5.6)),
    ("dqn", "predicted"): ((10, 32, 7.2), (13, 30, 8.8), (11, 34, 8.0)),
    ("averaged", "base"): ((20, 36, 12.0), (18, 38, 10.4), (24, 40, 13.6)),
    ("averaged", "ground_truth"): ((16, 34, 9.6), (14, 36, 11.2), (19, 38, 10.4)),
    ("averaged", "predicted"): ((25, 40, 14.4), (21, 36, 12.8), (23, 38, 16.0)),
}


def _row(method, kind, variant, state, seed, e, *, lane_changes, unsafe, tet_3, safety=True):
    row = dict(method=method, kind=kind, variant=variant, state=state, traffic="replay", seed=seed,
               run=f"{method}-s{seed}" if kind == "agent" else "", episode=e, scenario="09-d1", recording=9, ego_id=e,
               episode_seed=e, result="success", collision=False, fault="", cause="", distance_m=400.0,
               duration_s=13.0, mean_speed_mps=400 / 13, lane_changes=lane_changes, **{"return": 1.0}, decisions=32)
    if safety:
        row.update(fault_nuplan="", cause_nuplan="", ttc_min_s=2.0, tet_1_5_s=tet_3 / 2 if e % (seed + 1) == 0 else 0.0,
                   tet_3_s=tet_3,
                   tit_3_s2=tet_3 / 2, lane_changes_unsafe=unsafe, hard_brakes=0, decel_max_mps2=2.0)
    return row


def episodes(safety=True) -> pd.DataFrame:
    """Every run's lane changes two per episode from the first, its unsafe ones two per episode from
    the first (so episodes have two: more unsafe lane changes than episodes in a run), its TET below
    3 s spread evenly over its episodes (below 1.5 s: half of it in every (seed + 1)-th episode);
    MOBIL with 10 lane changes, none unsafe, no TET."""
    rows = []
    for (v, s), per_seed in RUNS.items():
        for seed, (unsafe, lcs, tet) in enumerate(per_seed, start=1):
            for e in range(N):
                rows.append(_row(f"{v}/{s}", "agent", v, s, seed, e, lane_changes=min(2, max(0, lcs - 2 * e)),
                                 unsafe=min(2, max(0, unsafe - 2 * e)), tet_3=tet / N, safety=safety))
    rows += [_row("mobil", "rule", "mobil", "base", 0, e, lane_changes=int(e < 10), unsafe=0, tet_3=0.0, safety=safety)
             for e in range(N)]
    return episodes_frame(rows)


def _by_hand(variant_cells, within):
    """The page's arithmetic for one variant, scalar: per state the rate m (mean of the runs'
    values), B = sum_i within(m) / n_i / r^2, the excess s^2 - mean_i within(m) / n_i and its variance
    2 s^4 / (r + 1); the variant's pooled excess X and the loadings m^2 / (sum m^2 r)."""
    cells = {}
    for s, runs in variant_cells.items():  # runs: [(value, trials or None)]
        r = len(runs)
        m = sum(x for x, _ in runs) / r
        s2 = sum((x - m) ** 2 for x, _ in runs) / (r - 1)
        inv = [0.0 if n is None else 1.0 / n for _, n in runs]
        cells[s] = dict(m=m, r=r, b=within(m) * sum(inv) / r**2, ex=s2 - within(m) * sum(inv) / r, vx=2 * s2**2 / (r + 1))
    x, vx = sum(c["ex"] for c in cells.values()), sum(c["vx"] for c in cells.values())
    sq = sum(c["m"] ** 2 for c in cells.values())
    for c in cells.values():
        c["load"] = c["m"] ** 2 / (sq * c["r"])
    return cells, x, vx


def _interval(est, b, groups):
    """est, B and [(a_g, X_g, VX_g)] -> (low, high, se, df): var B + max(0, sum a X), Satterthwaite."""
    e = max(0.0, sum(a * x for a, x, _ in groups))
    var_e = sum(a * a * vx for a, _, vx in groups)
    var = b + e
    df = 2 * max(var**2 - var_e, b**2) / var_e if e > 0 and var_e > 0 else math.inf
    q = t_quantile(0.975, df) if math.isfinite(df) else 1.959963984540054
    half = q * math.sqrt(var)
    return est - half, est + half, math.sqrt(var), df


def expected(metric):
    """(per variant and state: difference, low, high, MDD; the mean's) of ``metric`` by hand, in its unit."""
    if metric == "unsafe_lane_changes_per_100":  # Poisson: an episode can have two
        value, within, scale = (lambda u, lc, t: (u / N, N)), (lambda m: m), 100.0
    elif metric == "unsafe_lane_change_pct":  # binomial over the run's lane changes
        value, within, scale = (lambda u, lc, t: (u / lc, lc)), (lambda m: m * (1 - m)), 100.0
    else:  # tet_3_per_km, a per-run value
        value, within, scale = (lambda u, lc, t: (t / KM, None)), (lambda m: 0.0), 1.0
    out, mean_terms = {}, {s: [] for s in ("ground_truth", "predicted")}
    for v in ("dqn", "averaged"):
        cells, x, vx = _by_hand({s: [value(*run) for run in RUNS[v, s]] for s in ("base", "ground_truth", "predicted")},
                                within)
        for s in ("ground_truth", "predicted"):
            d = cells[s]["m"] - cells["base"]["m"]
            b, a = cells[s]["b"] + cells["base"]["b"], cells[s]["load"] + cells["base"]["load"]
            low, high, se, df = _interval(d, b, [(a, x, vx)])
            out[v, s] = (scale * d, scale * low, scale * high, scale * se * _mdd_factor(df))
            mean_terms[s].append((d, b, a, x, vx, cells["base"]["m"]))
    for s, terms in mean_terms.items():
        k = len(terms)
        d = sum(t[0] for t in terms) / k
        low, high, se, df = _interval(d, sum(t[1] for t in terms) / k**2, [(t[2] / k**2, t[3], t[4]) for t in terms])
        out["mean", s] = (scale * d, scale * low, scale * high, scale * se * _mdd_factor(df))
    return out


def _mdd_factor(df):
    return t_quantile(0.975, df) + t_quantile(0.8, df) if math.isfinite(df) else 1.959963984540054 + 0.8416212335729143


@pytest.mark.parametrize("metric", ["unsafe_lane_changes_per_100", "unsafe_lane_change_pct", "tet_3_per_km"])
def test_the_ego_measure_tables_follow_from_the_episodes(metric):
    runs = run_metrics(episodes())
    cmp = report.comparison(method_metrics(runs), metric=metric, runs=runs).set_index("variant")
    want = expected(metric)
    for (v, s), (d, low, high, mdd) in want.items():
        got = cmp.loc[v, [f"{s}_minus_base", f"{s}_minus_base_low", f"{s}_minus_base_high", f"{s}_minus_base_mdd"]]
        assert list(got) == pytest.approx([d, low, high, mdd], rel=1e-9, abs=1e-12), (metric, v, s)
    # the relative difference: to its variant's base; the mean's: the mean difference over the mean base
    base = {v: cmp.loc[v, "base"] for v in ("dqn", "averaged")}
    assert cmp.loc["dqn", "ground_truth_minus_base_rel_pct"] == pytest.approx(100 * want["dqn", "ground_truth"][0] / base["dqn"])
    assert cmp.loc["mean", "predicted_minus_base_rel_pct"] == pytest.approx(
        100 * want["mean", "predicted"][0] / ((base["dqn"] + base["averaged"]) / 2))


def test_the_numbers_behind_the_expectations():
    """The hand-made runs are what they should be: 25 unsafe lane changes in 20 episodes (more than
    one per episode, which the binomial would refuse), shares of the lane changes, TET per km."""
    runs = run_metrics(episodes()).set_index("run")
    r = runs.loc["averaged/predicted-s1"]
    assert r["unsafe_lane_changes_per_100"] == pytest.approx(125.0)
    assert r["unsafe_lane_change_pct"] == pytest.approx(62.5) and r["unsafe_lane_change_pct_trials"] == 40
    assert r["tet_3_per_km"] == pytest.approx(14.4 / 8.0) and r["tet_1_5_per_km"] == pytest.approx(10 * 0.36 / 8.0)
    assert report.family_of("unsafe_lane_changes_per_100") == "poisson"
    assert report.family_of("unsafe_lane_change_pct") == "binomial"
    assert report.family_of("tet_1_5_per_km") == "value" and report.family_of("collisions_per_100") == "binomial"


def test_the_page_s_ego_sections_and_forest_plots(tmp_path):
    write_episodes(episodes(), tmp_path)
    paths = report.write_report(tmp_path, tmp_path / "page")
    page = paths["README.md"].read_text()
    for m in report.EGO_MEASURES:
        assert f"### {m.title}" in page
        assert (tmp_path / "page" / f"comparison_{m.key}.csv").exists()
    assert "Not in these runs" not in page
    want = expected("unsafe_lane_changes_per_100")
    d, low, high, _ = want["dqn", "ground_truth"]
    assert f"{d:+.2f} [{low:+.2f}, {high:+.2f}]" in page
    assert ("- Unsafe lane changes, ground-truth TTLC (mean over variants), the paper's mean improvement in "
            "collisions applied: the claimed -15.5 % is") in page
    assert "lane changes per arm" in page or "lies inside what it resolves" in page
    assert "TET 3 s, predicted TTLC (mean over variants)" in page
    # the collision forest plot, and the ego-caused measure that resolves most
    forests = {p.name for p in (tmp_path / "page").glob("forest*.png")}
    scores = {m.key: report._resolving(pd.read_csv(tmp_path / "page" / f"comparison_{m.key}.csv"))
              for m in report.EGO_MEASURES}
    scores = {k: s for k, s in scores.items() if not math.isnan(s)}
    best = min(scores, key=lambda k: scores[k])
    assert set(forests) == {"forest.png", f"forest_{best}.png"}
    for name in forests:
        png = tmp_path / "page" / name
        assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 10_000
        assert f"]({name})" in page
    assert not list((tmp_path / "page").glob("forest_*.csv"))


def test_the_forest_plot_s_numbers_are_the_comparison_s():
    runs = run_metrics(episodes())
    cmp = report.comparison(method_metrics(runs), metric="unsafe_lane_changes_per_100", runs=runs)
    frame = forest_frame(cmp)
    # two variants with runs (the others are skipped) and the mean, each in both states
    assert list(frame["variant"]) == ["dqn", "dqn", "averaged", "averaged", "mean", "mean"]
    idx = cmp.set_index("variant")
    for _, f in frame.iterrows():
        r, s = idx.loc[f["variant"]], f["state"]
        assert [f["difference"], f["low"], f["high"], f["mdd"]] == pytest.approx(
            [r[f"{s}_minus_base"], r[f"{s}_minus_base_low"], r[f"{s}_minus_base_high"], r[f"{s}_minus_base_mdd"]])
        assert f["verdict"] == r[f"{s}_verdict"]
        base = r["base"] if f["variant"] != "mean" else (idx.loc["dqn", "base"] + idx.loc["averaged", "base"]) / 2
        assert f["claimed"] == pytest.approx(-r[f"paper_{s}_pct"] / 100 * base)
    # the paper's printed improvement of DQN with ground truth, 17.43 %, at our DQN base rate
    dqn = frame[(frame["variant"] == "dqn") & (frame["state"] == "ground_truth")].iloc[0]
    assert dqn["claimed"] == pytest.approx(-0.1743 * 100 * (12 + 15 + 9) / 3 / N)
    assert dqn["claimed_relative_pct"] == pytest.approx(-17.43)


def test_a_page_without_the_safety_measures_says_so_in_one_line(tmp_path):
    # episodes made without the measures: NaN TET, but 0 unsafe lane changes (not measured, not none)
    write_episodes(episodes(safety=False), tmp_path / "old")
    page = report.write_report(tmp_path / "old", tmp_path / "page")
    text = page["README.md"].read_text()
    line = ("Not in these runs: Unsafe lane changes; Unsafe share of lane changes; TET 1.5 s; TET 3 s (the runs "
            "were evaluated before the safety measures existed, so their columns are empty): no table.")
    assert line in text
    assert "### Ego at fault: collisions per 100 test episodes" in text
    assert "### Unsafe lane changes" not in text and not (tmp_path / "page" / "comparison_unsafe_lane_changes.csv").exists()
    assert set(p.name for p in (tmp_path / "page").glob("forest*.png")) == {"forest.png"}
    # a page's run table written before the measures (their columns absent) renders the same way
    runs = pd.read_csv(page["runs"])
    runs.drop(columns=[c for c in SAFETY_COLUMNS if c in runs]).to_csv(page["runs"], index=False)
    again = report.write_report(tmp_path / "page", tmp_path / "again")
    assert line in again["README.md"].read_text()
    assert set(p.name for p in (tmp_path / "again").glob("forest*.png")) == {"forest.png"}


def test_a_merged_page_says_how_many_runs_have_a_measure(tmp_path):
    old = episodes(safety=False)
    new = episodes()
    part = pd.concat([new[new["seed"].isin([0, 1, 2])], old[old["seed"] == 3]], ignore_index=True)
    write_episodes(episodes_frame(part.to_dict("records")), tmp_path)
    text = report.write_report(tmp_path, tmp_path / "page")["README.md"].read_text()
    assert "From the 12 of 18 agent runs that have it (the others were evaluated before it existed)." in text


def test_the_resolution_summary_is_the_mean_rows_half_widths(tmp_path):
    """The page's "How much this test resolves" table: each measure's mean-over-variants interval,
    its half-width against the issue's target (15 % of base; 0.3 per 100 for collisions)."""
    write_episodes(episodes(), tmp_path)
    paths = report.write_report(tmp_path, tmp_path / "page")
    res = pd.read_csv(tmp_path / "page" / "resolution.csv").set_index(["key", "state"])
    want = expected("unsafe_lane_changes_per_100")
    d, low, high, mdd = want["mean", "ground_truth"]
    r = res.loc[("comparison_unsafe_lane_changes", "ground_truth")]
    cmp = pd.read_csv(tmp_path / "page" / "comparison_unsafe_lane_changes.csv").set_index("variant")
    base = cmp.loc["mean", "base"]
    assert [r["difference"], r["low"], r["high"]] == pytest.approx([d, low, high], rel=1e-5)
    assert r["half_width"] == pytest.approx((high - low) / 2, rel=1e-5)
    assert r["half_width_pct_of_base"] == pytest.approx(100 * (high - low) / 2 / base, rel=1e-5)
    assert r["mdd_pct_of_base"] == pytest.approx(100 * mdd / base, rel=1e-5)
    assert bool(r["meets_target"]) == ((high - low) / 2 <= 0.15 * base)
    assert r["paper_change_pct"] == pytest.approx(-15.5, abs=0.05)
    col = res.loc[("comparison", "predicted")]
    assert col["target_half_width"] == 0.3 and bool(col["meets_target"]) == (col["half_width"] <= 0.3)
    page = paths["README.md"].read_text()
    assert "## How much this test resolves" in page and "An ego-caused measure within target: ground truth" in page


def test_seeds_for_target_projects_the_variance_as_one_over_seeds():
    """3 seeds with a half-width twice the target need 4x the seeds; met is the seeds as they are."""
    assert report.seeds_for_target(0.2, 0.1, 3) == 12
    assert report.seeds_for_target(0.15, 0.1, 3) == 7  # 3 * 2.25 = 6.75
    assert report.seeds_for_target(0.1, 0.1, 3) == 3
    assert report.seeds_for_target(0.05, 0.1, 3) == 3
    assert math.isnan(report.seeds_for_target(math.nan, 0.1, 3))
    assert math.isnan(report.seeds_for_target(0.2, 0.1, 0))


def test_a_half_width_just_over_its_target_prints_apart_from_it():
    """The 10-seed page's predicted collision half-width, 0.301067 against 0.30, printed "0.30"."""
    assert report._digits_apart(0.301067, 0.3, 2) == 3
    assert report._digits_apart(0.2886, 0.3, 2) == 2
    assert report._digits_apart(0.3, 0.3, 2) == 2
    assert report._digits_apart(0.30000001, 0.3, 2) == 5


def test_the_resolution_table_says_how_many_seeds_its_targets_need(tmp_path):
    write_episodes(episodes(), tmp_path)
    paths = report.write_report(tmp_path, tmp_path / "page")
    res = pd.read_csv(tmp_path / "page" / "resolution.csv")
    seeds = res["seeds"].iloc[0]
    for _, r in res.iterrows():
        want = report.seeds_for_target(r["half_width"], r["target_half_width"], int(r["seeds"]))
        assert r["seeds_for_target"] == pytest.approx(want, nan_ok=True)
        if not math.isnan(want):
            assert (r["seeds_for_target"] == r["seeds"]) == bool(r["meets_target"])
    page = paths["README.md"].read_text()
    assert f"Fewest seeds per cell that put an ego-caused measure within target (now {seeds}):" in page


def test_the_others_collisions_are_table_two_less_the_ego_s(tmp_path):
    """The page's "What the others cause": per cell and for the mean, collisions minus ego-at-fault."""
    df = episodes()
    agent = df["kind"] == "agent"
    # per run: (seed + episode) % 7 == 0 rear-ended by a replayed follower, e % 9 == 4 its own lane change
    hit = agent & ((df["seed"] + df["episode"]) % 7 == 0)
    own = agent & (df["episode"] % 9 == 4) & (df["state"] != "ground_truth")
    df.loc[hit | own, ["collision", "result"]] = [True, "collision"]
    df.loc[hit, ["fault", "cause"]] = ["other", "rear_end_by_other"]
    df.loc[own & ~hit, ["fault", "cause"]] = ["ego", "ego_lane_change"]
    write_episodes(df, tmp_path)
    paths = report.write_report(tmp_path, tmp_path / "page")
    assert "### What the others cause" in paths["README.md"].read_text()
    read = lambda k: pd.read_csv(tmp_path / "page" / f"{k}.csv").set_index("variant")  # noqa: E731
    total, ego, other = read("comparison"), read("comparison_ego_fault"), read("comparison_other_fault")
    for col in ("base", "ground_truth", "predicted", "ground_truth_minus_base", "predicted_minus_base"):
        assert list(other[col]) == pytest.approx(list(total[col] - ego[col]), rel=1e-4, abs=1e-6, nan_ok=True), col
    assert other.loc["mean", "base"] > 0 and ego.loc["mean", "base"] > 0 and ego.loc["mean", "ground_truth"] == 0
