"""``pdrl report RESULTS``: the published results page of a sweep, beside the paper's numbers.

Reads what ``pdrl sweep`` / ``make reproduce`` wrote (``episodes.parquet``, ``sweep.json``) and
writes ``README.md`` (Table II with intervals and the paper's numbers, the differences that answer
the paper's question, the agents against the rule-based drivers, the reactive-traffic test), the
CSV behind each table, and copies of the figures. Only derived numbers: no recording, no trajectory.

Differences between two methods come from the runs' event counts
(:func:`pdrl.experiments.stats.rate_interval`, the arithmetic of
:func:`pdrl.experiments.stats.grid_comparison`): the binomial variance of the test episodes plus the
between-seed variance, pooled over each variant's state modes, t quantile with Satterthwaite's
degrees of freedom; chosen by the coverage test (tests/evaluate/test_coverage.py). A difference whose
interval excludes 0 is called lower or higher; otherwise "no detectable difference", and its minimum
detectable difference (80 % power) says what size that statement rules out. Given only the method
table (no runs), :func:`comparison` and :func:`against_rules` fall back to MOVER intervals from the
two methods' own intervals (:func:`pdrl.experiments.stats.difference`).

The same question is asked of the measures the ego itself causes (:data:`EGO_MEASURES`: ego-at-fault
collisions, unsafe lane changes per 100 episodes and as a share of the lane changes, TET below 1.5 s
and 3 s per km), each with the method its kind of number needs (:func:`family_of`): a count per
episode that is at most one (binomial), a count that may exceed it (Poisson), a continuous rate per
run (:func:`pdrl.experiments.stats.value_cells`). A forest plot (``forest.png``;
:func:`pdrl.experiments.figures.plot_forest`) shows the collision differences against the paper's
claims and the band the comparison cannot resolve; a second one the ego-caused measure that resolves
most, where the runs have the safety measures. "How much this test resolves" (``resolution.csv``,
:func:`resolution_table`) puts every mean-over-variants interval's half-width beside issue 22's target.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.agents import variant_label, variant_names
from pdrl.envs.config import StateMode
from pdrl.experiments.condition_tables import ConditionTables, page_lines, read_conditions
from pdrl.experiments.figures import forest_frame, plot_collisions, plot_forest
from pdrl.experiments.run_sources import PAGE_JSON, merge_runs, page_record, read_source
from pdrl.experiments.stats import (
    Interval,
    RateCell,
    difference,
    interval_mdd,
    mean_difference,
    rate_cells,
    rate_interval,
    resolution_sentence,
    value_cells,
)
from pdrl.experiments.tables import (
    METRIC_TABLE,
    PROPORTIONS,
    _fmt_ci,
    agents_in,
    method_label,
    method_metrics,
    methods_markdown,
    table2_by_traffic,
    table2_markdown,
)
from pdrl.experiments.tables import _fmt as _f
from pdrl.experiments.train import git_commit


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table II, as printed."""

    base: float
    ground_truth: float
    ground_truth_pct: float
    """The improvement the paper prints, %."""
    predicted: float
    predicted_pct: float


PAPER_TABLE2: dict[str, PaperRow] = {
    "dqn": PaperRow(12.73, 10.84, 17.43, 12.44, 2.33),
    "double": PaperRow(13.11, 12.60, 4.04, 12.02, 9.06),
    "averaged": PaperRow(12.33, 9.53, 29.3, 9.93, 19.46),
    "duelling": PaperRow(13.82, 11.40, 21.22, 12.57, 9.94),
    "noisy": PaperRow(11.55, 10.93, 5.6, 11.53, 0.17),
}
"""Table II of the paper ("collision number", the mean over 45 test runs of an unstated length;
the improvements as printed: several do not follow from the printed collision numbers, e.g.
Averaged DQN (12.33 - 9.53) / 12.33 = 22.7 %, printed 29.3 %)."""

RULE_ROWS = ("idm", "mobil", "intention-mobil")


@dataclass(frozen=True)
class Measure:
    """An ego-caused measure the page asks the intentions question of (a column of the run table)."""

    key: str
    """Its table (``comparison_<key>.csv``) and forest plot (``forest_<key>.png``)."""
    metric: str
    title: str
    short: str
    """Its name in a sentence."""
    unit: str
    """The unit of its numbers in a sentence ("per 100": per 100 test episodes)."""
    axis: str
    """The unit on a figure's axis."""
    family: str
    """"binomial", "poisson" or "value": see :func:`family_of`."""
    trials: str | None
    """What its count counts per run ("test episodes", "lane changes"); None: no count (a continuous rate)."""
    text: str
    """What it is and how its differences are computed, as the page says it."""


_VALUE_TEXT = ("A continuous rate per run, not a count: a difference is that of the cells' means over seeds, each "
               "cell's variance from its runs' spread (which holds the test episodes' noise and the seeds'), modelled "
               "as a relative spread pooled over the variant's three state modes (6 degrees of freedom), t quantile "
               "with Satterthwaite's degrees of freedom; in simulated grids like this one it covers the true "
               "difference in 94.7-96.1 % (docs/evaluation.md).")
EGO_MEASURES: tuple[Measure, ...] = (
    Measure("ego_fault", "ego_fault_per_100", "Ego at fault: collisions per 100 test episodes", "Ego-at-fault collisions",
            "per 100", "ego-at-fault collisions per 100 test episodes", "binomial", "test episodes",
            "What the intentions could prevent: a lane change into a car that was about to move, or a car cutting in "
            "that the ego could have left room for. Rear-ends by blind replayed followers are the others' fault and "
            "no intention predicts them. Differences as for Table II."),
    Measure("unsafe_lane_changes", "unsafe_lane_changes_per_100", "Unsafe lane changes per 100 test episodes",
            "Unsafe lane changes", "per 100", "unsafe lane changes per 100 test episodes", "poisson", "test episodes",
            "A lane change of the ego during which the new follower's DRAC exceeded 3.4 m/s² or a time headway to or "
            "from the ego fell below 0.5 s (docs/evaluation.md). An episode can have several, so a run's count is "
            "not binomial: its within-run variance is Poisson's (m / n), dispersion beyond it (episodes with "
            "several) shows in the runs' spread and enters the seed variance; otherwise as Table II (covers "
            "95.1-96.9 % in simulated grids with counts clustered in episodes, docs/evaluation.md)."),
    Measure("unsafe_lane_change_share", "unsafe_lane_change_pct", "Share of the ego's lane changes that are unsafe (%)",
            "Unsafe share of lane changes", "% of lane changes", "% of the ego's lane changes", "binomial",
            "lane changes",
            "Unsafe lane changes out of the run's lane changes: binomial over its lane changes (each is unsafe or "
            "not), each run's share weighted alike as in the tables, the seeds' spread as for Table II (covers "
            "95.1-96.9 % in simulated grids, docs/evaluation.md); a run without a lane change has no share and "
            "is left out."),
    Measure("tet_1_5", "tet_1_5_per_km", "Time exposed to a TTC below 1.5 s (TET, s per km)", "TET 1.5 s", "s/km",
            "s per km", "value", None, _VALUE_TEXT),
    Measure("tet_3", "tet_3_per_km", "Time exposed to a TTC below 3 s (TET, s per km)", "TET 3 s", "s/km",
            "s per km", "value", None, _VALUE_TEXT),
)
"""The ego-caused measures of the page, in its order."""

POISSON_COUNTS = ("unsafe_lane_changes_per_100",)
"""Run-table rates per 100 episodes of a count that may exceed one per episode."""
_SINCE_SAFETY = frozenset(m.name for m in METRIC_TABLE if m.since_safety)
_SAFETY_MARKER = "tet_3_per_km"
"""A run has the safety measures where this is not NaN: a run evaluated without them has NaN in its
float measures, but 0 in its counts (pdrl.experiments.episodes), which alone cannot tell."""


def family_of(metric: str) -> str:
    """How a run-table metric's differences are computed: ``binomial`` for a proportion (a count of at
    most one per trial: collisions per episode, unsafe lane changes out of lane changes), ``poisson``
    for a count per 100 episodes that may exceed one per episode (:data:`POISSON_COUNTS`), ``value``
    for a continuous rate per run (TET per km)."""
    if metric in PROPORTIONS:
        return "binomial"
    return "poisson" if metric in POISSON_COUNTS else "value"


def measured(runs: pd.DataFrame, metric: str) -> pd.Series:
    """The runs that have ``metric``: not NaN, and for a safety measure a run evaluated with them
    (:data:`_SAFETY_MARKER`)."""
    if metric not in runs:
        return pd.Series(False, index=runs.index)
    ok = runs[metric].notna()
    if metric in _SINCE_SAFETY:
        ok &= runs[_SAFETY_MARKER].notna() if _SAFETY_MARKER in runs else False
    return ok


def _interval(row: pd.Series | None, metric: str = "collisions_per_100") -> Interval:
    if row is None:
        return Interval(math.nan, math.nan, math.nan, 0)
    return Interval(float(row[metric]), float(row[f"{metric}_low"]), float(row[f"{metric}_high"]), int(row["seeds"]))


def _ci(iv: Interval) -> str:
    return _fmt_ci(iv.estimate, iv.low, iv.high)


def _signed(iv: Interval, digits: int = 2) -> str:
    if math.isnan(iv.estimate):
        return "–"

    def z(x: float) -> float:  # no "-0.00" for a difference that is 0 up to rounding
        return round(x, 9) + 0.0

    s = f"{z(iv.estimate):+.{digits}f}"
    if not (math.isnan(iv.low) or math.isnan(iv.high)):
        s += f" [{z(iv.low):+.{digits}f}, {z(iv.high):+.{digits}f}]"
    return s


def _digits(x: float) -> int:
    """Decimals that show about three significant digits of a small number (2 from 0.1 up)."""
    if math.isnan(x) or x <= 0 or x >= 0.1:
        return 2
    return min(6, 2 - math.floor(math.log10(x)))


def _scaled(iv: Interval, k: float = 100.0) -> Interval:
    return Interval(k * iv.estimate, k * iv.low, k * iv.high, iv.n, k * iv.se, iv.df)


RateKey = tuple[str, str, str]
"""(kind, variant, state) of a cell in one traffic."""


def rate_table(runs: pd.DataFrame, traffic: str = "replay", metric: str = "collisions_per_100") -> dict[RateKey, RateCell]:
    """Every cell's runs of ``metric`` in ``traffic``, as :class:`~pdrl.experiments.stats.RateCell`;
    an agent variant's state modes pool their seed spread. A proportion (in % of its trials: the
    episodes, or ``<metric>_trials``) or a count per 100 episodes (:data:`POISSON_COUNTS`) enters as
    its per-run counts, in rates per trial; a continuous metric as its per-run values, in its unit
    (:func:`family_of`). Runs without the metric (NaN) are left out."""
    r = runs[(runs["traffic"] == traffic) & measured(runs, metric)] if len(runs) else runs
    if not len(r):
        return {}
    family = family_of(metric)
    group = lambda key: key[:2] if key[0] == "agent" else key  # noqa: E731
    if family == "value":
        values = {(str(kind), str(variant), str(state)): [float(x) for x in g.sort_values("seed")[metric]]
                  for (kind, variant, state), g in r.groupby(["kind", "variant", "state"], sort=False)}
        return value_cells(values, group_of=group)
    cells: dict[RateKey, tuple[list[int], list[int]]] = {}
    trials_col = f"{metric}_trials"
    for (kind, variant, state), g in r.groupby(["kind", "variant", "state"], sort=False):
        g = g.sort_values("seed")
        trials = g[trials_col] if trials_col in g and g[trials_col].notna().all() else g["episodes"]
        n = [int(x) for x in trials]
        k = [int(round(float(x) * t / 100.0)) if t else 0 for x, t in zip(g[metric], n, strict=True)]
        cells[(str(kind), str(variant), str(state))] = (k, n)
    return rate_cells(cells, group_of=group, variance="poisson" if family == "poisson" else "binomial")


def _rate_difference(cells: Mapping[RateKey, RateCell], a: RateKey, b: RateKey, scale: float = 100.0) -> Interval:
    if a not in cells or b not in cells:
        return Interval(math.nan, math.nan, math.nan, 0)
    return _scaled(rate_interval([(1.0, cells[a]), (-1.0, cells[b])]), scale)


def verdict(d: Interval, lower: str = "lower", higher: str = "higher") -> str:
    """What the interval of a difference says: ``lower`` (it lies below 0), ``higher``, or none."""
    if math.isnan(d.low) or math.isnan(d.high):
        return "no interval"
    if d.high < 0:
        return lower
    if d.low > 0:
        return higher
    return "no detectable difference"


def _pct(base: float, x: float) -> float:
    return 100.0 * (base - x) / base if base > 0 and not math.isnan(x) else math.nan


def _rel(d: float, base: float) -> float:
    return 100.0 * d / base if base > 0 and not math.isnan(d) else math.nan


class Cells:
    """Per-method collision intervals of one evaluation, looked up by (variant, state, traffic)."""

    def __init__(self, meth: pd.DataFrame) -> None:
        self.meth = meth

    def get(self, variant: str, state: str, traffic: str, kind: str = "agent") -> pd.Series | None:
        m = self.meth
        hit = m[(m["kind"] == kind) & (m["variant"] == variant) & (m["state"] == state) & (m["traffic"] == traffic)]
        return hit.iloc[0] if len(hit) else None

    def rule(self, name: str, traffic: str) -> pd.Series | None:
        m = self.meth
        hit = m[(m["kind"] == "rule") & (m["variant"] == name) & (m["traffic"] == traffic)]
        if not len(hit):
            return None
        if name == "intention-mobil":  # the recorded intentions where they exist
            gt = hit[hit["state"] == StateMode.GROUND_TRUTH]
            return (gt if len(gt) else hit).iloc[0]
        return hit.iloc[0]


def comparison(meth: pd.DataFrame, traffic: str = "replay", metric: str = "collisions_per_100",
               runs: pd.DataFrame | None = None) -> pd.DataFrame:
    """Table II with the differences: per variant, each state's ``metric`` (collisions per 100, or
    e.g. ``ego_fault_per_100``, ``tet_3_per_km``) [95 %], the difference to base [95 %] with its
    verdict and minimum detectable difference (``_mdd``, 80 % power), the relative difference
    (``_rel_pct``: 100 (x - base) / base), the improvement %, and the paper's row; a last row with
    the mean over the variants (its relative difference: the mean difference over the mean of the
    bases that enter it). The differences come from the run table ``runs`` (the page passes it;
    :func:`rate_table`, by the metric's :func:`family_of`); without it, MOVER from the cells' intervals."""
    cells = Cells(meth)
    rates = rate_table(runs, traffic, metric) if runs is not None else None
    scale = 1.0 if family_of(metric) == "value" else 100.0
    rows = []
    pairs: dict[str, list[tuple[Interval, Interval]]] = {s: [] for s in ("ground_truth", "predicted")}
    terms: dict[str, list[tuple[RateCell, RateCell]]] = {s: [] for s in ("ground_truth", "predicted")}
    for v in variant_names():
        base = _interval(cells.get(v, "base", traffic), metric)
        row: dict[str, object] = {"variant": v, "label": variant_label(v), "base": base.estimate,
                                  "base_low": base.low, "base_high": base.high, "seeds": base.n}
        for s in ("ground_truth", "predicted"):
            x = _interval(cells.get(v, s, traffic), metric)
            if rates is None:
                d = difference(x, base)
            else:
                d = _rate_difference(rates, ("agent", v, s), ("agent", v, "base"), scale)
            if not math.isnan(x.estimate) and not math.isnan(base.estimate):
                pairs[s].append((x, base))
                if rates is not None:
                    terms[s].append((rates["agent", v, s], rates["agent", v, "base"]))
            row.update({s: x.estimate, f"{s}_low": x.low, f"{s}_high": x.high,
                        f"{s}_minus_base": d.estimate, f"{s}_minus_base_low": d.low, f"{s}_minus_base_high": d.high,
                        f"{s}_minus_base_mdd": interval_mdd(d), f"{s}_minus_base_rel_pct": _rel(d.estimate, base.estimate),
                        f"{s}_verdict": verdict(d) if not math.isnan(d.estimate) else "–",
                        f"{s}_improvement_pct": _pct(base.estimate, x.estimate)})
        p = PAPER_TABLE2.get(v)
        if p is not None:
            row.update(paper_base=p.base, paper_ground_truth=p.ground_truth, paper_ground_truth_pct=p.ground_truth_pct,
                       paper_predicted=p.predicted, paper_predicted_pct=p.predicted_pct)
        rows.append(row)
    per, paper = pd.DataFrame(rows), pd.DataFrame([asdict(p) for p in PAPER_TABLE2.values()]).mean()
    mean: dict[str, object] = {"variant": "mean", "label": "Mean over variants",
                               **{c: per[c].mean() for c in ("base", "ground_truth", "predicted")},
                               **{f"paper_{k}": v for k, v in paper.items()}}
    for s in ("ground_truth", "predicted"):
        if rates is None:
            d = mean_difference(pairs[s])
        else:
            k = len(terms[s])
            d = _scaled(rate_interval([t for x, b in terms[s] for t in ((1.0 / k, x), (-1.0 / k, b))]), scale)
        bases = [b.estimate for _, b in pairs[s]]
        mean.update({f"{s}_minus_base": d.estimate, f"{s}_minus_base_low": d.low, f"{s}_minus_base_high": d.high,
                     f"{s}_minus_base_mdd": interval_mdd(d),
                     f"{s}_minus_base_rel_pct": _rel(d.estimate, sum(bases) / len(bases) if bases else math.nan),
                     f"{s}_verdict": verdict(d) if pairs[s] else "–",
                     f"{s}_improvement_pct": per[f"{s}_improvement_pct"].mean()})
    rows.append(mean)
    return pd.DataFrame(rows)


def against_rules(meth: pd.DataFrame, traffic: str = "replay", rule: str = "mobil",
                  runs: pd.DataFrame | None = None) -> pd.DataFrame:
    """Every agent cell's collisions minus the rule-based driver's, with interval, verdict and minimum
    detectable difference; from the run table ``runs`` (the page passes it), else MOVER."""
    cells = Cells(meth)
    rule_row = cells.rule(rule, traffic)
    r = _interval(rule_row)
    rates = rate_table(runs, traffic) if runs is not None else None
    rows = []
    for _, m in agents_in(meth, traffic).iterrows():
        a = _interval(m)
        if rates is None:
            d = difference(a, r)
        elif rule_row is None:
            d = Interval(math.nan, math.nan, math.nan, 0)
        else:
            d = _rate_difference(rates, ("agent", str(m["variant"]), str(m["state"])),
                                 ("rule", rule, str(rule_row["state"])))
        rows.append({"method": method_label(m), "variant": m["variant"], "state": m["state"], "collisions_per_100": a.estimate,
                     "minus_rule": d.estimate, "minus_rule_low": d.low, "minus_rule_high": d.high,
                     "minus_rule_mdd": interval_mdd(d), "verdict": verdict(d, "fewer", "more")})
    return pd.DataFrame(rows)


def _grid_text(record: Mapping[str, Any], runs: pd.DataFrame) -> str:
    meta = record.get("sweep", {})
    agents = runs[runs["kind"] == "agent"]
    seeds = sorted({int(s) for s in agents["seed"]}) if len(agents) else []
    budget = (f"{meta['episodes']} training episodes" if meta.get("episodes") else
              f"{meta['timesteps']} training decisions" if meta.get("timesteps") else "the trainer's default budget")
    per_traffic = runs.groupby("traffic")["episodes"].agg(lambda e: sorted(set(e)))
    n_eps = ("; ".join(f"{', '.join(f'{n:,}' for n in per_traffic[t])} in {t}"
                       for t in sorted(per_traffic.index, key=lambda t: (t != "replay", t)))
             if len(per_traffic) > 1 else ", ".join(f"{n:,}" for n in sorted(set(runs["episodes"]))))
    text = (f"{len(set(agents['variant']))} variants x {len(set(agents['state']))} state modes x "
            f"{len(seeds)} training seeds ({', '.join(map(str, seeds))}), {budget} each on "
            f"{meta.get('traffic', 'replay')} traffic; every method tested on the same test episodes ({n_eps}; "
            f"scenario '{meta.get('scenario') or 'synthetic'}', test split).")
    short = [(method_label(g.iloc[0]), sorted({int(s) for s in g["seed"]}))
             for _, g in agents.groupby(["variant", "state"], sort=False)]
    short = [(label, have) for label, have in short if have != seeds]
    if short:
        text += (" Not every cell has every seed (the grid is not finished): "
                 + "; ".join(f"{label} has seed{'s' if len(have) > 1 else ''} {', '.join(map(str, have))}"
                             for label, have in short) + ".")
    return text + _cpu_text(runs)


def _cpu_text(runs: pd.DataFrame) -> str:
    """Which CPU kinds played the agents' test episodes, by seed (predicted-state ones replay alike only on
    the same kind)."""
    if "cpu_capability" not in runs.columns or not len(runs):
        return ""
    agents = runs[runs["kind"] == "agent"]
    kinds = agents["cpu_capability"].fillna("").astype(str)
    if not len(agents) or not kinds.str.len().any():
        return ""
    by_kind = {k or "not recorded": sorted({int(s) for s in agents.loc[kinds == k, "seed"]})
               for k in sorted(set(kinds), key=lambda k: (k == "", k))}
    return (" CPU kind that played the agents' test episodes (torch's CPU capability; predicted-state "
            "episodes replay alike only on the same kind): "
            + "; ".join(f"{k}: seed{'s' if len(s) > 1 else ''} {', '.join(map(str, s))}" for k, s in by_kind.items())
            + ".")


def resolution_lines(cmp: pd.DataFrame, runs: pd.DataFrame, traffic: str = "replay",
                     measure: Measure | None = None) -> list[str]:
    """Whether the paper's mean improvements (its Table II: 15.5 % fewer collisions with ground-truth
    TTLC, 8.2 % with predicted) lie inside what the mean over variants of :func:`comparison` resolves.
    ``measure``: the comparison is of that ego-caused measure, and the paper's relative improvements
    in collisions are applied to it (its unit; for a count, the episodes or lane changes it needs)."""
    mean = cmp[cmp["variant"] == "mean"]
    if not len(mean):
        return []
    m = mean.iloc[0]
    per = cmp[cmp["variant"] != "mean"]
    out = []
    for s, label in (("ground_truth", "Ground-truth TTLC, mean over variants, against the paper's printed mean"),
                     ("predicted", "Predicted TTLC, mean over variants, against the paper's printed mean")):
        both = per[per[s].notna() & per["base"].notna()]
        if not len(both) or pd.isna(m.get(f"paper_{s}_pct", math.nan)):
            continue
        base_runs = runs[(runs["kind"] == "agent") & (runs["traffic"] == traffic) & (runs["state"] == "base")
                         & runs["variant"].isin(list(both["variant"]))]
        claimed, base = -float(m[f"paper_{s}_pct"]) / 100.0, float(both["base"].mean())
        mdd = float(m[f"{s}_minus_base_mdd"])
        iv = (float(m[f"{s}_minus_base_low"]), float(m[f"{s}_minus_base_high"]))
        if measure is None:
            out.append("- " + resolution_sentence(label, claimed, base, mdd, per_arm=int(base_runs["episodes"].sum()),
                                                  interval=iv))
            continue
        base_runs = base_runs[measured(base_runs, measure.metric)]
        trials_col = f"{measure.metric}_trials"
        per_arm = (None if measure.trials is None else
                   int(base_runs[trials_col].sum()) if trials_col in base_runs else int(base_runs["episodes"].sum()))
        state = StateMode(s).label
        what = (f"{measure.short}, {state[0].lower() + state[1:]} (mean over variants), the paper's mean "
                "improvement in collisions applied")
        out.append("- " + resolution_sentence(what, claimed, base, mdd, per_arm=per_arm, unit=measure.unit,
                                              trials=measure.trials, digits=_digits(base), interval=iv,
                                              variance="poisson" if measure.family == "poisson" else "binomial"))
    return out


def _comparison_lines(cmp: pd.DataFrame, *, paper: bool, relative: bool = False, digits: int = 2) -> list[str]:
    """The Markdown table of :func:`comparison`; ``relative``: the relative difference (x - base) / base
    in place of the paper's improvement (base - x) / base; ``digits``: decimals of the numbers."""
    pct = "Rel. %" if relative else "Impr. %"
    head = (f"| Variant | Base | Ground-truth TTLC | GT - base | MDD | {pct} | Predicted TTLC | Pred. - base | MDD | {pct} |"
            + (" Paper: base / GT (impr. %) / pred. (impr. %) |" if paper else ""))
    L = [head, "|" + "---|" * (11 if paper else 10)]

    def ci(iv: Interval) -> str:
        if math.isnan(iv.estimate):
            return "–"
        if math.isnan(iv.low) or math.isnan(iv.high):
            return _f(iv.estimate, digits)
        return f"{_f(iv.estimate, digits)} [{_f(iv.low, digits)}, {_f(iv.high, digits)}]"

    for _, r in cmp.iterrows():
        dd = {s: Interval(r[f"{s}_minus_base"], r[f"{s}_minus_base_low"], r[f"{s}_minus_base_high"], 0)
              for s in ("ground_truth", "predicted")}
        mean = r["variant"] == "mean"
        if mean:
            cell = {s: _f(r[s], digits) for s in ("base", "ground_truth", "predicted")}
        else:
            cell = {s: ci(Interval(r[s], r[f"{s}_low"], r[f"{s}_high"], 0)) for s in ("base", "ground_truth", "predicted")}
        rel = {s: r.get(f"{s}_minus_base_rel_pct", math.nan) if relative else r[f"{s}_improvement_pct"]
               for s in ("ground_truth", "predicted")}
        line = (f"| {'**' + r['label'] + '**' if mean else r['label']} | {cell['base']} | {cell['ground_truth']} | "
                f"{_signed(dd['ground_truth'], digits)} ({r['ground_truth_verdict']}) | "
                f"{_f(r.get('ground_truth_minus_base_mdd', math.nan), digits)} | {_f(rel['ground_truth'], 1)} | "
                f"{cell['predicted']} | {_signed(dd['predicted'], digits)} ({r['predicted_verdict']}) | "
                f"{_f(r.get('predicted_minus_base_mdd', math.nan), digits)} | {_f(rel['predicted'], 1)} |")
        if paper:
            line += (f" {_f(r['paper_base'])} / {_f(r['paper_ground_truth'])} ({_f(r['paper_ground_truth_pct'], 1)}) / "
                     f"{_f(r['paper_predicted'])} ({_f(r['paper_predicted_pct'], 1)}) |"
                     if not pd.isna(r.get("paper_base", math.nan)) else " – |")
        L.append(line)
    return L


RESOLVE_HALF_WIDTH = 0.15
"""Largest half-width of the mean-over-variants interval, as a share of the base, at which a comparison
resolves the paper's effect either way (issue 22: the paper's 15.5 % with ground truth)."""
RESOLVE_COLLISIONS = 0.3
"""Largest half-width (per 100 episodes) of the collision number's mean-over-variants interval (issue 22)."""


def resolution_table(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """For the collision number and each ego-caused measure on the page, ground truth and predicted minus
    base, mean over variants: the difference with its interval, its half-width absolute and as a share of
    the base, the MDD as a share of the base, the paper's claimed change applied to the base, and whether
    the half-width meets its target (RESOLVE_HALF_WIDTH of the base; RESOLVE_COLLISIONS for collisions),
    and the seeds per cell that would meet it (:func:`seeds_for_target`)."""
    rows = []
    measures: list[tuple[str, str, Measure | None]] = [("comparison", "Collisions per 100 episodes", None)]
    measures += [(f"comparison_{m.key}", f"{m.short} ({m.unit})", m) for m in EGO_MEASURES]
    for key, label, measure in measures:
        cmp = tables.get(key)
        if cmp is None or not (cmp["variant"] == "mean").any():
            continue
        m = cmp[cmp["variant"] == "mean"].iloc[0]
        base = float(m["base"])
        seeds = cmp.loc[cmp["variant"] != "mean", "seeds"].dropna()
        seeds = seeds[seeds > 0]
        n = int(seeds.min()) if len(seeds) else 0
        for s in ("ground_truth", "predicted"):
            d, lo, hi = (float(m[f"{s}_minus_base{x}"]) for x in ("", "_low", "_high"))
            if math.isnan(d):
                continue
            half = (hi - lo) / 2.0
            share = half / base if base > 0 else math.nan
            target = RESOLVE_COLLISIONS if measure is None else RESOLVE_HALF_WIDTH * base
            rows.append({"measure": label, "key": key, "state": s, "base": base, "difference": d,
                         "low": lo, "high": hi, "half_width": half, "half_width_pct_of_base": 100.0 * share,
                         "mdd_pct_of_base": 100.0 * float(m[f"{s}_minus_base_mdd"]) / base if base > 0 else math.nan,
                         "paper_change_pct": -float(m.get(f"paper_{s}_pct", math.nan)),
                         "target_half_width": target, "meets_target": bool(half <= target),
                         "seeds": n, "seeds_for_target": seeds_for_target(half, target, n)})
    return pd.DataFrame(rows)


def seeds_for_target(half_width: float, target: float, seeds: int) -> float:
    """Seeds per cell at which an interval of ``half_width`` from ``seeds`` seeds would shrink to
    ``target``, projected: each seed tested on as many episodes as now and the seed spread as measured,
    so the variance falls as 1/seeds (the binomial part and the spread alike); the t quantile's fall with
    the degrees of freedom is left out, which errs towards more seeds. ``seeds`` itself when met; NaN
    without a width or seeds."""
    if seeds < 1 or not half_width > 0 or not target > 0:
        return math.nan
    if half_width <= target:
        return float(seeds)
    return float(math.ceil(seeds * (half_width / target) ** 2 - 1e-9))


def _digits_apart(x: float, target: float, digits: int) -> int:
    """Decimals (``digits`` or up to 3 more) at which ``x`` no longer prints as ``target``, so that a
    half-width just above its target does not read "0.30 | not met (≤ 0.30)"."""
    if math.isnan(x) or math.isnan(target) or x == target:
        return digits
    return next((d for d in range(digits, digits + 3) if _f(x, d) != _f(target, d)), digits + 3)


def _resolution_lines(res: pd.DataFrame) -> list[str]:
    if not len(res):
        return []
    L = ["## How much this test resolves", "",
         "Mean over the variants, intention state minus base (replay traffic): the 95 % interval's half-width, "
         f"absolute and as a share of the base, against the target of issue 22 (at most {RESOLVE_HALF_WIDTH:.0%} of "
         f"the base on an ego-caused measure, at most {RESOLVE_COLLISIONS:g} per 100 on collisions), and the MDD "
         "(80 % power) as a share of the base beside the paper's claimed change in collisions. *Seeds for the "
         "target*: the seeds per cell at which the half-width would meet the target, projected from this grid "
         "(every seed on as many test episodes as now, the seed spread as measured; the variance falls as "
         "1/seeds).", "",
         "| Measure | State | Base | Difference [95 %] | Half-width | % of base | Target | MDD % of base | Paper's change % "
         "| Seeds now / for the target |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in res.iterrows():
        dg = _digits(r["base"])
        iv = Interval(r["difference"], r["low"], r["high"], 0)
        L.append(f"| {r['measure']} | {StateMode(r['state']).label} | {_f(r['base'], dg)} | {_signed(iv, dg)} | "
                 f"{_f(r['half_width'], _digits_apart(r['half_width'], r['target_half_width'], dg))} | "
                 f"{_f(r['half_width_pct_of_base'], 1)} | "
                 f"{'met' if r['meets_target'] else 'not met'} (≤ {_f(r['target_half_width'], dg)}) | "
                 f"{_f(r['mdd_pct_of_base'], 1)} | {_f(r['paper_change_pct'], 1)} | "
                 f"{int(r['seeds'])} / {_f(r['seeds_for_target'], 0)} |")
    ego = res[res["key"] != "comparison"]
    col = res[res["key"] == "comparison"]
    both = {s: bool(ego[ego["state"] == s]["meets_target"].any()) for s in ("ground_truth", "predicted")}
    L += ["", f"An ego-caused measure within target: ground truth {'yes' if both['ground_truth'] else 'no'}, "
              f"predicted {'yes' if both['predicted'] else 'no'}; collisions within target: "
              f"{'yes' if len(col) and bool(col['meets_target'].all()) else 'no'}."]
    fewest = []
    for s in ("ground_truth", "predicted"):
        mine = ego[(ego["state"] == s) & ego["seeds_for_target"].notna()]
        if len(mine):
            best = mine.iloc[int(mine["seeds_for_target"].to_numpy().argmin())]
            label = StateMode(s).label
            fewest.append(f"{label[:1].lower() + label[1:]} {int(best['seeds_for_target'])} ({best['measure']})")
    if fewest:
        L.append(f"Fewest seeds per cell that put an ego-caused measure within target (now {int(ego['seeds'].min())}): "
                 f"{'; '.join(fewest)}.")
    return L


def ego_comparisons(runs: pd.DataFrame, meth: pd.DataFrame | None = None,
                    traffic: str = "replay") -> tuple[dict[str, pd.DataFrame], list[Measure]]:
    """:func:`comparison` of each of :data:`EGO_MEASURES` the runs have (``comparison_<key>``), from
    the agent runs in ``traffic`` that have it (:func:`measured`), and the measures none has."""
    meth = method_metrics(runs) if meth is None else meth
    tables: dict[str, pd.DataFrame] = {}
    missing: list[Measure] = []
    for m in EGO_MEASURES:
        have = measured(runs, m.metric)
        if not (have & (runs["kind"] == "agent") & (runs["traffic"] == traffic)).any():
            missing.append(m)
            continue
        sub = runs if have.all() else runs[have]
        tables[f"comparison_{m.key}"] = comparison(meth if have.all() else method_metrics(sub), traffic, m.metric, runs=sub)
    return tables, missing


def _resolving(cmp: pd.DataFrame) -> float:
    """How much of its base rate the mean over variants of a comparison cannot resolve: the mean over
    the two intention states of MDD / base (smaller resolves more; NaN where it has none)."""
    mean = cmp[cmp["variant"] == "mean"]
    if not len(mean):
        return math.nan
    base = float(mean["base"].iloc[0])
    mdds = [float(mean[f"{s}_minus_base_mdd"].iloc[0]) for s in ("ground_truth", "predicted")]
    mdds = [x for x in mdds if not math.isnan(x)]
    return sum(mdds) / len(mdds) / base if mdds and base > 0 else math.nan


def page_forests(tables: Mapping[str, pd.DataFrame]) -> dict[str, tuple[str, Measure | None]]:
    """The page's forest plots, file name -> (its comparison table, its measure; None: collisions):
    ``forest.png`` of Table II's collisions where it has a difference, and, where the runs have the
    safety measures, ``forest_<key>.png`` of the ego-caused measure whose mean over variants
    resolves most (:func:`_resolving`: the smallest MDD relative to its base rate)."""
    out: dict[str, tuple[str, Measure | None]] = {}
    cmp = tables.get("comparison")
    if cmp is not None and len(forest_frame(cmp)):
        out["forest.png"] = ("comparison", None)
    have = [m for m in EGO_MEASURES if f"comparison_{m.key}" in tables]
    if any(m.metric in _SINCE_SAFETY for m in have):
        scored = [(score, i, m) for i, m in enumerate(have)
                  if not math.isnan(score := _resolving(tables[f"comparison_{m.key}"]))]
        if scored:
            best = min(scored, key=lambda t: (t[0], t[1]))[2]
            if len(forest_frame(tables[f"comparison_{best.key}"])):
                out[f"forest_{best.key}.png"] = (f"comparison_{best.key}", best)
    return out


_FOREST_TEXT = ("Each row: the difference to base with its 95 % interval (the mean over variants last, a diamond); "
                "grey: 0 +/- the MDD, the differences this comparison cannot tell from none (80 % power); red x: "
                "the paper's printed improvement for that variant (for the mean, its mean) as a difference at our "
                "base rate.")


def _ego_lines(runs: pd.DataFrame, ego_tables: Mapping[str, pd.DataFrame], forests: Mapping[str, object]) -> list[str]:
    """The page's section on the ego-caused measures (replay): one table per measure the runs have."""
    agents = agents_in(runs, "replay")
    L = ["", "## What the ego causes: the same question on ego-caused measures (replay traffic)", "",
          "Collisions also count rear-ends by blind replayed followers, which no intention can prevent. Below, "
          "ground truth minus base and predicted minus base per variant and their mean over variants for the "
          "measures the ego itself causes, each difference with its 95 % interval, its MDD (80 % power) and "
          "the relative difference to base (Rel. %: (x - base) / base; for the mean, the mean difference over "
          "the mean base), and whether the paper's mean improvements in collisions (15.5 % with ground-truth "
          "TTLC, 8.2 % with predicted), applied to the measure, lie inside what the mean over variants resolves."]
    for m in EGO_MEASURES:
        t = ego_tables.get(f"comparison_{m.key}")
        if t is None:
            continue
        sub = runs[measured(runs, m.metric)]
        digits = _digits(float(t.loc[t["variant"] == "mean", "base"].iloc[0]))
        have, of = int(measured(agents, m.metric).sum()), len(agents)
        L += ["", f"### {m.title}", "", m.text + ("" if have == of else
              f" From the {have} of {of} agent runs that have it (the others were evaluated before it existed)."), ""]
        L += _comparison_lines(t, paper=False, relative=True, digits=digits)
        L += ["", *resolution_lines(t, sub, measure=m)]
        figure = f"forest_{m.key}.png"
        if figure in forests:
            L += ["", f"![forest_{m.key}]({figure})", "",
                  f"The ego-caused measure that resolves most (smallest MDD relative to its base rate). {_FOREST_TEXT}"]
    return L


def _others_lines(runs: pd.DataFrame, meth: pd.DataFrame, tables: dict[str, pd.DataFrame]) -> list[str]:
    """The collisions not of the ego's making, where the runs record them; adds ``comparison_other_fault``."""
    L: list[str] = []
    agents = agents_in(runs, "replay")
    if len(agents) and measured(agents, "other_fault_per_100").any():
        others = comparison(meth, "replay", "other_fault_per_100", runs=runs)
        tables["comparison_other_fault"] = others
        L += ["", "### What the others cause: collisions per 100 test episodes not of the ego's making", "",
              "Rear-ends by replayed followers and cut-ins by replayed vehicles, which follow their recording "
              "whatever the ego does. Table II is this plus the ego-at-fault collisions above; a change here is "
              "a change in how the ego exposes itself to vehicles that cannot react to it (where it drives, how "
              "it brakes), not in the collisions it causes. Differences as for Table II.", ""]
        L += _comparison_lines(others, paper=False, relative=True)
    return L


def _rule_lines(meth: pd.DataFrame, traffics: Sequence[str]) -> list[str]:
    """The rule-based drivers' rows, per traffic."""
    L = ["", "## Rule-based drivers on the same episodes", "",
          "| Driver | Traffic | Collisions /100 | Ego at fault /100 | Others at fault /100 | Mean speed (m/s) | Return |",
          "|---|---|---|---|---|---|---|"]
    for traffic in traffics:
        for name in RULE_ROWS:
            for _, m in meth[(meth["kind"] == "rule") & (meth["variant"] == name) & (meth["traffic"] == traffic)].iterrows():
                L.append(f"| {method_label(m)} | {traffic} | {_ci(_interval(m))} | {_ci(_interval(m, 'ego_fault_per_100'))} | "
                         f"{_ci(_interval(m, 'other_fault_per_100'))} | {_f(m['mean_speed_mps'])} | {_f(m['return_mean'], 3)} |")
    return L


def _mobil_lines(runs: pd.DataFrame, meth: pd.DataFrame, tables: dict[str, pd.DataFrame]) -> list[str]:
    """Each agent cell against MOBIL on replay traffic; adds ``agents_vs_mobil``."""
    L: list[str] = []
    vs = against_rules(meth, "replay", "mobil", runs=runs)
    tables["agents_vs_mobil"] = vs
    if len(vs):
        counts = vs["verdict"].value_counts()
        L += ["", "## Agents against MOBIL (replay traffic)", "",
              f"Of {len(vs)} agent cells: {int(counts.get('fewer', 0))} collide less than MOBIL, "
              f"{int(counts.get('more', 0))} more, {int(counts.get('no detectable difference', 0) + counts.get('no interval', 0))} "
              "not distinguishable (95 %).", "",
              "| Agent | Collisions /100 | minus MOBIL | MDD | Verdict |", "|---|---|---|---|---|"]
        for _, r in vs.iterrows():
            L.append(f"| {r['method']} | {_f(r['collisions_per_100'])} | "
                     f"{_signed(Interval(r['minus_rule'], r['minus_rule_low'], r['minus_rule_high'], 0))} | "
                     f"{_f(r['minus_rule_mdd'])} | {r['verdict']} |")
    return L


def _reactive_lines(runs: pd.DataFrame, meth: pd.DataFrame, cells: Cells, tables: dict[str, pd.DataFrame]) -> list[str]:
    """Trained on replay, tested on reactive traffic, and the intentions question there; adds
    ``reactive``, ``intentions_reactive`` and ``agents_vs_mobil_reactive``."""
    L = ["", "## Trained on replay, tested on reactive traffic", "",
          "Ground-truth TTLC exists in replay only (the recorded labels describe recorded trajectories), so "
          "its agents are not in this table; intention-MOBIL reads the predicted intentions here.", "",
          "| Variant | Base, replay | Base, reactive | reactive - replay | Predicted, replay | Predicted, reactive | reactive - replay |",
          "|---|---|---|---|---|---|---|"]
    rows = []
    rates = {t: rate_table(runs, t) for t in ("replay", "reactive")}
    for v in variant_names():
        line = [variant_label(v)]
        row: dict[str, object] = {"variant": v}
        for s in ("base", "predicted"):
            a, b = _interval(cells.get(v, s, "replay")), _interval(cells.get(v, s, "reactive"))
            key = ("agent", v, s)
            if key in rates["replay"] and key in rates["reactive"]:
                d = _scaled(rate_interval([(1.0, rates["reactive"][key]), (-1.0, rates["replay"][key])]))
            else:
                d = Interval(math.nan, math.nan, math.nan, 0)
            mdd = interval_mdd(d)
            line += [_ci(a), _ci(b), f"{_signed(d)} ({verdict(d)}; MDD {_f(mdd)})" if not math.isnan(d.estimate) else "–"]
            row.update({f"{s}_replay": a.estimate, f"{s}_reactive": b.estimate, f"{s}_reactive_low": b.low,
                        f"{s}_reactive_high": b.high, f"{s}_reactive_minus_replay": d.estimate,
                        f"{s}_reactive_minus_replay_low": d.low, f"{s}_reactive_minus_replay_high": d.high,
                        f"{s}_reactive_minus_replay_mdd": mdd})
        rows.append(row)
        L.append("| " + " | ".join(line) + " |")
    tables["reactive"] = pd.DataFrame(rows)
    react = reactive_intentions(runs, meth)
    if len(react):
        tables["intentions_reactive"] = react
        L += ["", *_reactive_intentions_lines(react)]
    vs_r = against_rules(meth, "reactive", "mobil", runs=runs)
    if len(vs_r):
        c = vs_r["verdict"].value_counts()
        L += ["", f"Against MOBIL on reactive traffic: of {len(vs_r)} agent cells {int(c.get('fewer', 0))} collide less, "
                  f"{int(c.get('more', 0))} more, the others are not distinguishable (95 %)."]
        tables["agents_vs_mobil_reactive"] = vs_r
    return L


def report_markdown(runs: pd.DataFrame, record: Mapping[str, Any] | None = None, command: str = "pdrl report",
                    figures: Sequence[str] = (), conditions: ConditionTables | None = None,
                    ) -> tuple[str, dict[str, pd.DataFrame]]:
    """The page's text and the tables behind it, from the run table (``run_metrics``) and what
    :func:`pdrl.experiments.run_sources.page_record` records of its sources; ``conditions``: the
    ``pdrl conditions`` tables to add (:func:`.condition_tables.page_lines`)."""
    record = record or {}
    meth = method_metrics(runs)
    cells = Cells(meth)
    cmp_replay = comparison(meth, "replay", runs=runs)
    tables = {"comparison": cmp_replay}
    traffics = sorted(set(runs["traffic"]), key=lambda t: (t != "replay", t))
    parts = record.get("sources", [])
    parts_text = ("" if len(parts) < 2 else " Merged from " + "; ".join(
        f"{p['path']} ({p['runs']} runs, from its {'test episodes' if p['read'] == 'episodes' else p['read']})"
        for p in parts) + ".")
    L: list[str] = [
        "# Results: the paper's experiment on the synthetic default",
        "",
        f"Written by `{command}` at commit {(git_commit() or 'unknown')[:7]}; the runs were trained at "
        f"{', '.join(record.get('training_commits', [])) or 'an unrecorded commit'}. {_grid_text(record, runs)}"
        f"{parts_text}",
        "Collisions per 100 test episodes; [95 % interval]: t over training seeds, widened where needed to "
        "contain the Wilson interval of all the seeds' test episodes pooled (with 2-3 seeds that agree by "
        "chance the t interval alone shrinks to nothing) and kept at or above 0; Wilson over episodes for "
        "a single seed and for a rule-based driver, which has no seed. Differences [95 %]: from the runs' "
        "collision counts, the binomial variance of the test episodes plus the spread between training seeds "
        "(pooled over each variant's three state modes), t quantile with Satterthwaite's degrees of freedom; "
        "this covers the true difference in 95-97.4 % of simulated grids like this one (docs/evaluation.md). "
        "*lower* / *higher* when the interval excludes 0. MDD: the minimum detectable difference, the true "
        "difference this comparison would call lower or higher 80 % of the time (two-sided 5 %); a *no "
        "detectable difference* rules out differences of about that size, not smaller ones. The paper's "
        "\"collision number\" is a mean over 45 test runs of unstated length: compare its improvements, not "
        "its absolute numbers.",
        "",
        "## Table II (replay traffic)",
        "",
    ]
    L += _comparison_lines(cmp_replay, paper=True)
    L += ["", *resolution_lines(cmp_replay, runs)]
    ego_tables, missing = ego_comparisons(runs, meth) if len(runs) else ({}, list(EGO_MEASURES))
    tables.update(ego_tables)
    forests = page_forests(tables)
    if "forest.png" in forests:
        L += ["", "![forest](forest.png)", "", _FOREST_TEXT]
    L += _ego_lines(runs, ego_tables, forests)
    L += _others_lines(runs, meth, tables)
    if missing:
        L += ["", f"Not in these runs: {'; '.join(m.short for m in missing)} (the runs were evaluated before the "
                  "safety measures existed, so their columns are empty): no table."]
    res = resolution_table(tables)
    if len(res):
        tables["resolution"] = res
        L += ["", *_resolution_lines(res)]
    L += _rule_lines(meth, traffics)
    L += _mobil_lines(runs, meth, tables)
    if "reactive" in traffics:
        L += _reactive_lines(runs, meth, cells, tables)
    if conditions is not None:
        L += ["", *page_lines(conditions)]
        tables["conditions"] = conditions.table
        if conditions.trained is not None:
            tables["trained_for"] = conditions.trained
    L += ["", "## Figures", ""]
    for name in figures:
        L.append(f"![{Path(name).stem}]({name})")
    if record.get("curves"):
        L += ["", f"The training curves (loss_*, score_*) show the runs of {record['curves']}."]
    L += ["", "Every method's metrics: [methods.md](methods.md); per run: runs.csv; the tables above as CSV "
          "(comparison.csv, agents_vs_mobil*.csv, reactive.csv). `pdrl report` can rebuild this page from "
          "its folder (runs.csv, page.json) or merge it with more runs.", ""]
    tables["methods"] = meth
    tables["runs"] = runs
    return "\n".join(L), tables


def reactive_intentions(runs: pd.DataFrame, meth: pd.DataFrame | None = None) -> pd.DataFrame:
    """Predicted minus base in reactive traffic, mean over variants, for the collision number and each
    ego-caused measure the runs have: where followers brake for the ego, rear-ends by blind followers
    no longer dominate the collisions (ground truth exists in replay only)."""
    meth = method_metrics(runs) if meth is None else meth
    react = agents_in(runs, "reactive")
    if not len(react) or not (react["state"] == "predicted").any():
        return pd.DataFrame()
    tables = {"Collisions per 100 episodes": comparison(meth, "reactive", "collisions_per_100", runs=runs)}
    ego, _ = ego_comparisons(runs, meth, traffic="reactive")
    tables.update({f"{m.short} ({m.unit})": ego[f"comparison_{m.key}"] for m in EGO_MEASURES
                   if f"comparison_{m.key}" in ego})
    rows = []
    for label, cmp in tables.items():
        m = cmp[cmp["variant"] == "mean"].iloc[0]
        if math.isnan(float(m["predicted_minus_base"])):
            continue
        rows.append({"measure": label, "base": m["base"], "predicted": m["predicted"],
                     **{f"predicted_minus_base{k}": m[f"predicted_minus_base{k}"]
                        for k in ("", "_low", "_high", "_mdd", "_rel_pct")},
                     "verdict": m["predicted_verdict"]})
    return pd.DataFrame(rows)


def _reactive_intentions_lines(react: pd.DataFrame) -> list[str]:
    k = len(react)
    L = ["### The intentions question in reactive traffic (predicted TTLC only)", "",
         "Mean over the variants, predicted TTLC minus base, on the reactive test episodes; differences as in "
         f"the replay sections. {k} comparisons at 5 % each: if none differed, at least one would read *lower* or "
         f"*higher* with a chance of up to {100 * (1 - 0.95 ** k):.0f} % (independent tests), so one verdict "
         "alone is a lead, not a finding.", "",
         "| Measure | Base | Predicted TTLC | Pred. - base [95 %] | MDD | Rel. % |", "|---|---|---|---|---|---|"]
    for _, r in react.iterrows():
        dg = _digits(float(r["base"]))
        iv = Interval(r["predicted_minus_base"], r["predicted_minus_base_low"], r["predicted_minus_base_high"], 0)
        L.append(f"| {r['measure']} | {_f(r['base'], dg)} | {_f(r['predicted'], dg)} | {_signed(iv, dg)} "
                 f"({r['verdict']}) | {_f(r['predicted_minus_base_mdd'], dg)} | {_f(r['predicted_minus_base_rel_pct'], 1)} |")
    return L


def _copy_into(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` atomically, unless they are the same file (a page rebuilt in place)."""
    if src.resolve() != dst.resolve():
        with atomic_file(dst, mode="wb") as fh, open(src, "rb") as src_fh:
            shutil.copyfileobj(src_fh, fh)


def write_report(results: str | Path | Sequence[str | Path], out: str | Path,
                 conditions: str | Path | None = None) -> dict[str, Path]:
    """Write the results page of ``results`` to ``out``: one folder or several parts of one grid,
    each an evaluation (``pdrl sweep``'s output) or an earlier page (:mod:`.run_sources`).
    ``conditions``: a ``pdrl conditions`` output folder to add; None: the first of ``results`` that
    has a condition table (an earlier page keeps its section)."""
    folders = [Path(results)] if isinstance(results, (str, Path)) else [Path(r) for r in results]
    sources = [read_source(f) for f in folders]
    runs = merge_runs(sources)
    record = page_record(sources)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    curves: dict[str, tuple[Path, str]] = {}
    for src in sources:
        for png in sorted(src.path.glob("*.png")):
            # collisions.png and the forest plots are redrawn from the merged runs; the conditions' figures
            # come with their tables
            if (png.name not in ("collisions.png", "conditions.png", "trained_for.png")
                    and not png.name.startswith("forest") and png.name not in curves):
                curves[png.name] = (png, src.curves)
    for name, (png, _) in curves.items():
        _copy_into(png, out / name)
        paths[name] = out / name
    record["curves"] = ", ".join(sorted({who for _, who in curves.values()}))
    command = "pdrl report " + " ".join(str(f) for f in folders)
    figures = sorted([*paths, *(["collisions.png"] if len(runs) else [])])
    where = Path(conditions) if conditions is not None else next(
        (f for f in folders if (f / "conditions.csv").exists()), None)
    ct = read_conditions(where) if where is not None else None
    if ct is not None:
        command += f" --conditions {ct.folder}" if conditions is not None else ""
        for name in ("conditions.png", "trained_for.png"):
            if (ct.folder / name).exists():
                _copy_into(ct.folder / name, out / name)
    text, tables = report_markdown(runs, record, command, figures, conditions=ct)
    meth = tables["methods"]
    if len(meth):
        paths["collisions.png"] = plot_collisions(meth, out / "collisions.png")
    for name, (table, measure) in page_forests(tables).items():
        frame = forest_frame(tables[table])
        if measure is None:
            paths[name] = plot_forest(frame, out / name)
        else:
            paths[name] = plot_forest(frame, out / name, unit=measure.axis, title=f"{measure.title}: intention state minus base")
    for name, t in tables.items():
        with atomic_file(out / f"{name}.csv") as fh:
            # runs.csv is a source of later pages (run_sources): kept at full precision
            t.to_csv(fh, index=False, float_format="%.17g" if name == "runs" else "%.6g", lineterminator="\n")
        paths[name] = out / f"{name}.csv"
    texts = {"methods.md": methods_markdown(meth)}
    for suffix, traffic, t2 in table2_by_traffic(meth):
        mine: list[int] = [int(n) for n in runs.loc[runs["traffic"] == traffic, "episodes"]] if len(runs) else []
        texts[f"table2{suffix}.md"] = table2_markdown(t2, episodes=max(mine) if mine else None, traffic=traffic)
    texts[PAGE_JSON] = json.dumps(record, indent=2) + "\n"
    texts["README.md"] = text
    for name, body in texts.items():
        with atomic_file(out / name) as fh:
            fh.write(body)
        paths[name] = out / name
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="pdrl report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+",
                   help="a `pdrl sweep` output folder (holds episodes.parquet), or an earlier page's folder "
                        "(runs.csv); several: parts of one grid, merged (e.g. seeds evaluated apart)")
    p.add_argument("--out", default=None, help="where the page goes (default: the first RESULTS/report)")
    p.add_argument("--conditions", default=None, metavar="DIR",
                   help="add the traffic conditions' section from a `pdrl conditions` output folder (default: "
                        "kept from a RESULTS page that has one)")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        paths = write_report(args.results, args.out or Path(args.results[0]) / "report", args.conditions)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"pdrl report: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {paths['README.md']} and {len(paths) - 1} more files")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
