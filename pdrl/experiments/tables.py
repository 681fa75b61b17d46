"""Tables computed from the per-episode file (``pdrl evaluate``).

- :func:`run_metrics`: one row per run (or rule-based policy): collisions per 100
  episodes split by fault, success rate (Wilson intervals), mean speed, lane
  changes per km, mean return.
  Safety measures (pdrl.sim.safety): ego at fault by nuPlan's rule per 100 episodes,
  episodes whose minimum TTC was at most 1.5 s, TET (1.5 s, 3 s) and TIT (3 s) per km,
  unsafe lane changes per 100 episodes and as a share of the lane changes (Wilson over the
  run's lane changes), hard brakes per km.
- :func:`method_metrics`: one row per method (variant x state x traffic, or policy):
  means over training seeds with 95 % Student t intervals (Wilson from the pooled
  episodes when a method has a single seed).
- :func:`table2`: the paper's Table II (collision number per variant for the base,
  ground-truth TTLC and predicted TTLC states, improvement over base in %).

Everything is a function of the per-episode table only, so the same episodes give
byte-identical files (written by :mod:`pdrl.experiments.results`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from pdrl.agents import canonical_variant, variant_label, variant_names
from pdrl.envs.config import STATE_MODES, StateMode
from pdrl.envs.rules import RULES
from pdrl.experiments.stats import t_interval, wilson_interval
from pdrl.sim.safety import TTC_LOW

RUN_KEYS = ["kind", "method", "variant", "state", "traffic", "seed", "run"]
METHOD_KEYS = ["kind", "method", "variant", "state", "traffic"]


@dataclass(frozen=True)
class Metric:
    """A column of the run and method tables, computed from one run's episodes."""

    name: str
    header: str
    """Its title in the Markdown summary."""
    value: Callable[[pd.DataFrame], float] | None = None
    """The run's value from its episodes (means over seeds get a t interval)."""
    count: Callable[[pd.DataFrame], int] | None = None
    """For a proportion: how many of the run's episodes count; the value is then that share in %,
    with a Wilson interval per run."""
    since_safety: bool = False
    """One of the safety measures (issue 22): a run table written before them lacks its columns,
    which are then read as NaN (pdrl.experiments.run_sources)."""
    trials: Callable[[pd.DataFrame], int] | None = None
    """For a proportion of something other than the run's episodes (its lane changes, the episodes
    where a measure exists): its number of trials (None: the episodes). Kept per run as
    ``<name>_trials`` for the pooled interval of :func:`method_metrics`."""


def _per_km(g: pd.DataFrame) -> float:
    km = float(g["distance_m"].sum()) / 1000.0
    return float(g["lane_changes"].sum()) / km if km > 0 else math.nan


def _sum_per_km(column: str) -> Callable[[pd.DataFrame], float]:
    """The run's total of ``column`` per km driven (NaN when an episode lacks it)."""
    def value(g: pd.DataFrame) -> float:
        km = float(g["distance_m"].sum()) / 1000.0
        return float(g[column].sum(min_count=len(g))) / km if km > 0 else math.nan
    return value


def _measured(column: str) -> Callable[[pd.DataFrame], int]:
    return lambda g: int(g[column].notna().sum())


METRIC_TABLE: tuple[Metric, ...] = (
    Metric("collisions_per_100", "Collisions /100", count=lambda g: int(g["collision"].sum())),
    Metric("ego_fault_per_100", "Ego at fault /100", count=lambda g: int((g["fault"] == "ego").sum())),
    Metric("other_fault_per_100", "Others at fault /100", count=lambda g: int((g["fault"] == "other").sum())),
    Metric("success_pct", "Success %", count=lambda g: int((g["result"] == "success").sum())),
    Metric("mean_speed_mps", "Mean speed (m/s)", value=lambda g: float(g["mean_speed_mps"].mean())),
    Metric("lane_changes_per_km", "Lane changes /km", value=_per_km),
    Metric("return_mean", "Return", value=lambda g: float(g["return"].mean())),
    # safety measures (pdrl.sim.safety; docs/evaluation.md)
    Metric("ego_fault_nuplan_per_100", "Ego at fault, nuPlan rule /100", since_safety=True,
           count=lambda g: int((g["fault_nuplan"] == "ego").sum())),
    Metric("ttc_1_5_pct", "Min TTC <= 1.5 s %", since_safety=True, count=lambda g: int((g["ttc_min_s"] <= TTC_LOW).sum()),
           trials=_measured("ttc_min_s")),
    Metric("tet_1_5_per_km", "TET 1.5 s (s/km)", since_safety=True, value=_sum_per_km("tet_1_5_s")),
    Metric("tet_3_per_km", "TET 3 s (s/km)", since_safety=True, value=_sum_per_km("tet_3_s")),
    Metric("tit_3_per_km", "TIT 3 s (s²/km)", since_safety=True, value=_sum_per_km("tit_3_s2")),
    Metric("unsafe_lane_changes_per_100", "Unsafe lane changes /100", since_safety=True,
           value=lambda g: 100.0 * float(g["lane_changes_unsafe"].sum()) / len(g)),
    Metric("unsafe_lane_change_pct", "Unsafe lane changes %", since_safety=True, count=lambda g: int(g["lane_changes_unsafe"].sum()),
           trials=lambda g: int(g["lane_changes"].sum())),
    Metric("hard_brakes_per_km", "Hard brakes /km", since_safety=True, value=_sum_per_km("hard_brakes")),
)
"""Every metric of the tables, in column order: a new metric is one entry here (and, if it needs
a new per-episode field, a column of :mod:`pdrl.experiments.episodes`)."""
PROPORTIONS = tuple(m.name for m in METRIC_TABLE if m.count is not None)
"""Per-run metrics that are proportions (in %): Wilson intervals per run."""
_OF_TRIALS = tuple(m.name for m in METRIC_TABLE if m.trials is not None)
"""Proportions over something other than the episodes (their trials kept per run)."""
METRICS = tuple(m.name for m in METRIC_TABLE)
SAFETY_COLUMNS = tuple(
    c for m in METRIC_TABLE if m.since_safety
    for c in (m.name, *((f"{m.name}_low", f"{m.name}_high") if m.count is not None else ()),
              *((f"{m.name}_trials",) if m.trials is not None else ()))
)
"""Run-table columns of the safety measures (absent from pages written before them)."""


def _order_key(variant: str, state: str, kind: str) -> tuple:
    v = canonical_variant(variant)
    names = variant_names()
    rules = list(RULES)
    if kind == "rule":
        return (1, rules.index(v) if v in rules else len(rules), v,
                STATE_MODES.index(state) if state in STATE_MODES else len(STATE_MODES))
    return (0, names.index(v) if v in names else len(names), v,
            STATE_MODES.index(state) if state in STATE_MODES else len(STATE_MODES), state)


def state_label(state: str) -> str:
    return StateMode(state).label if state in STATE_MODES else state


# --- metrics ----------------------------------------------------------------------------------


def run_metrics(episodes: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """One row per run: proportions (in %) with Wilson intervals, and the other metrics."""
    rows = []
    for keys, g in episodes.groupby(RUN_KEYS, sort=False):
        n = len(g)
        row = dict(zip(RUN_KEYS, keys, strict=True))
        row["episodes"] = n
        row["collisions"] = int(g["collision"].sum())
        for m in METRIC_TABLE:
            if m.count is not None:
                trials = n if m.trials is None else m.trials(g)
                if m.trials is not None:
                    row[f"{m.name}_trials"] = trials
                iv = wilson_interval(m.count(g), trials, confidence)
                row[m.name], row[f"{m.name}_low"], row[f"{m.name}_high"] = (
                    100 * iv.estimate, 100 * iv.low, 100 * iv.high)
        row["distance_km"] = float(g["distance_m"].sum()) / 1000.0
        for m in METRIC_TABLE:
            if m.value is not None:
                row[m.name] = m.value(g)
        row["cpu_capability"] = cpu_kinds(g["cpu_capability"] if "cpu_capability" in g else ())
        rows.append(row)
    return sort_runs(pd.DataFrame(rows))


def cpu_kinds(values) -> str:
    """The CPU kinds that played a run's episodes, "+"-joined ("AVX2", "AVX2+AVX512"; "" not recorded)."""
    return "+".join(sorted({k for v in values if isinstance(v, str) for k in v.split("+") if k}))


def sort_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """Runs in table order: agents by variant (the paper's order) and state, then the rule drivers;
    within a method by traffic, seed and run."""
    if runs.empty:
        return runs
    df = runs.reset_index(drop=True)
    order = sorted(range(len(df)), key=lambda i: (_order_key(df.variant[i], df.state[i], df.kind[i]),
                                                   df.traffic[i], int(df.seed[i]), df.run[i]))
    return df.iloc[order].reset_index(drop=True)


CI_SEEDS = "t over seeds, at least wilson over the pooled episodes"
CI_ONE_SEED = "wilson over episodes"


def method_metrics(runs: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """One row per method: each metric's mean over seeds with a t interval (column ``ci``).

    A proportion's interval over several seeds is the t interval widened to contain the Wilson
    interval of all its episodes pooled, and kept inside [0, 100] %: with two or three seeds
    that happen to agree the t interval alone shrinks to nothing, yet the test episodes alone
    leave this much doubt. With a single seed a proportion keeps that run's Wilson interval."""
    rows = []
    for keys, g in runs.groupby(METHOD_KEYS, sort=False):
        row = dict(zip(METHOD_KEYS, keys, strict=True))
        n_seeds = len(g)
        row["seeds"] = n_seeds
        n_episodes = int(g["episodes"].sum())
        row["episodes"] = n_episodes
        row["ci"] = CI_SEEDS if n_seeds > 1 else CI_ONE_SEED
        for m in METRICS:
            iv = t_interval(g[m].tolist(), confidence)
            lo, hi = iv.low, iv.high
            if n_seeds == 1 and m in PROPORTIONS:
                lo, hi = float(g[f"{m}_low"].iloc[0]), float(g[f"{m}_high"].iloc[0])
            elif m in PROPORTIONS:
                of = g[f"{m}_trials"] if m in _OF_TRIALS else g["episodes"]
                hits = int(round(float((g[m] * of).sum()) / 100.0))
                pooled = wilson_interval(hits, int(of.sum()), confidence)
                lo = max(0.0, min(lo, 100.0 * pooled.low))
                hi = min(100.0, max(hi, 100.0 * pooled.high))
            row[m], row[f"{m}_low"], row[f"{m}_high"] = iv.estimate, lo, hi
        rows.append(row)
    return pd.DataFrame(rows)


def agents_in(table: pd.DataFrame, traffic: str) -> pd.DataFrame:
    """The agents' rows of an episode, run or method table in one traffic (an empty table stays as it is)."""
    return table[(table["kind"] == "agent") & (table["traffic"] == traffic)] if len(table) else table


def table2(episodes: pd.DataFrame, traffic: str = "replay", confidence: float = 0.95) -> pd.DataFrame:
    """The paper's Table II from the per-episode table.

    Rows: the five variants (in the paper's order; other variants after them).
    Collision number = collisions per 100 test episodes, mean over training seeds, with
    its 95 % interval; improvement % = (base - x) / base * 100. Missing cells are NaN."""
    agents = agents_in(episodes, traffic)
    return table2_from_methods(method_metrics(run_metrics(agents, confidence), confidence) if len(agents)
                               else pd.DataFrame(), traffic)


def table2_by_traffic(meth: pd.DataFrame) -> list[tuple[str, str, pd.DataFrame]]:
    """``(file suffix, traffic, Table II)`` for each traffic the agents of ``meth`` were tested in:
    suffix "" for replay (or the only traffic), ``_<traffic>`` for the others (``table2_reactive``)."""
    traffics = sorted(set(meth.loc[meth["kind"] == "agent", "traffic"])) if len(meth) else []
    return [("" if t == "replay" or len(traffics) == 1 else f"_{t}", t, table2_from_methods(meth, t))
            for t in traffics]


def table2_from_methods(meth: pd.DataFrame, traffic: str = "replay") -> pd.DataFrame:
    """Table II from the method table (:func:`method_metrics`): its agents in ``traffic``."""
    meth = agents_in(meth, traffic)
    if not len(meth):
        meth = pd.DataFrame(columns=METHOD_KEYS + ["seeds", "collisions_per_100", "collisions_per_100_low",
                                                   "collisions_per_100_high"])
    meth = meth.assign(cv=[canonical_variant(v) for v in meth["variant"]])
    extra = sorted(set(meth["cv"]) - set(variant_names()))
    rows = []
    for v in variant_names() + extra:
        row = {"variant": v, "label": variant_label(v)}
        for state in STATE_MODES:
            hit = meth[(meth["cv"] == v) & (meth["state"] == state)]
            if len(hit) > 1:
                raise ValueError(f"variant {v!r}, state {state!r}: {len(hit)} methods map to one cell "
                                 f"({sorted(hit['variant'])})")
            if len(hit):
                r = hit.iloc[0]
                vals = (float(r["collisions_per_100"]), float(r["collisions_per_100_low"]),
                        float(r["collisions_per_100_high"]), int(r["seeds"]))
            else:
                vals = (math.nan, math.nan, math.nan, 0)
            row[state], row[f"{state}_low"], row[f"{state}_high"], row[f"{state}_seeds"] = vals
        for state in STATE_MODES[1:]:
            base = row[StateMode.BASE]
            ok = not math.isnan(base) and base > 0 and not math.isnan(row[state])
            row[f"{state}_improvement_pct"] = 100.0 * (base - row[state]) / base if ok else math.nan
        rows.append(row)
    cols = ["variant", "label"]
    for state in STATE_MODES:
        cols += [state, f"{state}_low", f"{state}_high", f"{state}_seeds"]
        if state != StateMode.BASE:
            cols.append(f"{state}_improvement_pct")
    return pd.DataFrame(rows, columns=cols)


def _fmt(x: float, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _fmt_ci(est: float, lo: float, hi: float) -> str:
    if math.isnan(est):
        return "–"
    if math.isnan(lo) or math.isnan(hi):
        return _fmt(est)
    return f"{_fmt(est)} [{_fmt(lo)}, {_fmt(hi)}]"


def table2_markdown(t2: pd.DataFrame, *, episodes: int | None = None, traffic: str = "replay") -> str:
    """Table II as Markdown, with the mean improvement over the variants in a last row."""
    lines = [
        f"# Table II: collision number ({traffic} traffic)",
        "",
        "Collision number: collisions per 100 test episodes, mean over training seeds, "
        "[95 % interval] (t over seeds, widened to at least the Wilson interval of the pooled test "
        "episodes and kept in [0, 100]; Wilson over episodes for a single seed). "
        "Improvement: (base - x) / base in %." + (f" {episodes} test episodes per run." if episodes else ""),
        "",
        "| Variant | Base | Ground-truth TTLC | Improvement % | Predicted TTLC | Improvement % |",
        "|---|---|---|---|---|---|",
    ]
    for _, r in t2.iterrows():
        lines.append("| " + " | ".join([
            str(r["label"]),
            _fmt_ci(r["base"], r["base_low"], r["base_high"]),
            _fmt_ci(r["ground_truth"], r["ground_truth_low"], r["ground_truth_high"]),
            _fmt(r["ground_truth_improvement_pct"]),
            _fmt_ci(r["predicted"], r["predicted_low"], r["predicted_high"]),
            _fmt(r["predicted_improvement_pct"]),
        ]) + " |")
    gt = t2["ground_truth_improvement_pct"].dropna()
    pr = t2["predicted_improvement_pct"].dropna()
    lines.append(f"| Mean improvement | | | {_fmt(gt.mean() if len(gt) else math.nan)} | | "
                 f"{_fmt(pr.mean() if len(pr) else math.nan)} |")
    seeds = {s: sorted(set(t2[f"{s}_seeds"][t2[f"{s}_seeds"] > 0])) for s in STATE_MODES}
    lines += ["", "Seeds per cell: " + "; ".join(
        f"{state_label(s)} {', '.join(map(str, v)) if v else '–'}" for s, v in seeds.items()), ""]
    return "\n".join(lines)


def method_label(row: Mapping[str, Any] | pd.Series) -> str:
    if row["kind"] == "rule":
        rule = RULES.get(row["variant"])
        if rule is None:
            return str(row["variant"])
        return f"{rule.label} / {state_label(row['state'])}" if rule.reads_intentions else rule.label
    return f"{variant_label(row['variant'])} / {state_label(row['state'])}"


def methods_markdown(meth: pd.DataFrame) -> str:
    """Every method's metrics as Markdown (collisions, by fault, success, speed, lane changes)."""
    lines = [
        "# Evaluation summary",
        "",
        "Per 100 test episodes / %; mean over training seeds [95 % interval].",
        "",
        "| Method | Traffic | Seeds | Episodes | " + " | ".join(m.header for m in METRIC_TABLE) + " |",
        "|---|---|---|---|" + "---|" * len(METRIC_TABLE),
    ]
    for _, r in meth.iterrows():
        cells = [method_label(r), r["traffic"], str(r["seeds"]), str(r["episodes"])]
        cells += [_fmt_ci(r[m], r[f"{m}_low"], r[f"{m}_high"]) for m in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)
