"""The traffic conditions' tables as text and figures (``pdrl conditions``' output, the results page's section).

Kept apart from :mod:`pdrl.experiments.conditions` (which evaluates) and :mod:`pdrl.experiments.report`
(which writes the page), so that both can read it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from highd2sumo.atomic import atomic_file

MEASURES: tuple[tuple[str, str], ...] = (
    ("collisions_per_100", "Collisions per 100 episodes"),
    ("ego_fault_per_100", "Ego-at-fault collisions per 100"),
    ("unsafe_lane_changes_per_100", "Unsafe lane changes per 100"),
    ("tet_3_per_km", "TET 3 s (s/km)"),
)
"""The measures the condition table reports: the paper's number and the ego-caused ones."""


def _num(x: object, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{float(x):.{digits}f}"  # type: ignore[arg-type]


def _diff(row: pd.Series, s: str) -> str:
    est = row.get(f"{s}_minus_base", math.nan)
    if est is None or math.isnan(float(est)):
        return "–"
    return (f"{float(est):+.2f} [{float(row[f'{s}_minus_base_low']):+.2f}, {float(row[f'{s}_minus_base_high']):+.2f}]"
            f" (MDD {float(row[f'{s}_minus_base_mdd']):.2f})")


def row_label(r: pd.Series) -> str:
    """A row's condition, and what its agents were trained on where that is not the default."""
    trained = r.get("trained_on", "default")
    return str(r["condition"]) if trained in ("default", None) or pd.isna(trained) else f"{r['condition']} (trained on {trained})"


def table_markdown(table: pd.DataFrame, heading: str = "###", first: str = "Condition") -> str:
    """The condition table: one block per measure, one row per condition (and training)."""
    lines: list[str] = []
    for metric, title in MEASURES:
        sub = table[table["measure"] == metric]
        if not len(sub):
            continue
        lines += [f"{heading} {title}", "",
                  f"| {first} | Episodes | Base | Ground truth | Predicted | GT − base [95 %] (MDD) | "
                  "Predicted − base [95 %] (MDD) | Keep lane | MOBIL | Intention-MOBIL |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for _, r in sub.iterrows():
            lines.append(f"| {row_label(r)} | {int(r['episodes']):,} | {_num(r.get('base'))} | "
                         f"{_num(r.get('ground_truth'))} | {_num(r.get('predicted'))} | {_diff(r, 'ground_truth')} | "
                         f"{_diff(r, 'predicted')} | {_num(r['idm'])} | {_num(r['mobil'])} | {_num(r['intention-mobil'])} |")
        lines.append("")
    return "\n".join(lines)


def figure(table: pd.DataFrame, path: Path) -> Path:
    """One panel per measure: per condition the intentions' differences to base (mean over the
    variants, 95 % interval) and, on a second axis row, the values of base and the rule drivers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measures = [(m, t) for m, t in MEASURES if (table["measure"] == m).any()]
    fig, axes = plt.subplots(2, len(measures), figsize=(4.2 * len(measures), 6.4), squeeze=False)
    for j, (metric, title) in enumerate(measures):
        sub = table[table["measure"] == metric].reset_index(drop=True)
        x = range(len(sub))
        ax = axes[0][j]
        for k, (s, label, colour) in enumerate((("ground_truth", "ground truth − base", "tab:blue"),
                                                ("predicted", "predicted − base", "tab:orange"))):
            if f"{s}_minus_base" not in sub:
                continue
            est = sub[f"{s}_minus_base"].astype(float)
            err = [est - sub[f"{s}_minus_base_low"].astype(float), sub[f"{s}_minus_base_high"].astype(float) - est]
            ax.errorbar([i + (k - 0.5) * 0.2 for i in x], est, yerr=err, fmt="o", capsize=4, color=colour, label=label)
        ax.axhline(0.0, color="grey", lw=0.8)
        ax.set_xticks(list(x), [row_label(r).replace(" (", "\n(") for _, r in sub.iterrows()])
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("difference to base (mean over variants)")
        ax = axes[1][j]
        for name, label, marker in (("base", "agents, base", "s"), ("idm", "keep lane", "v"),
                                    ("mobil", "MOBIL", "^"), ("intention-mobil", "intention-MOBIL", "D")):
            if name in sub and sub[name].notna().any():
                ax.plot(list(x), sub[name].astype(float), marker=marker, label=label)
        ax.set_xticks(list(x), [row_label(r).replace(" (", "\n(") for _, r in sub.iterrows()])
        ax.set_ylabel(title)
    axes[0][0].legend(fontsize=8)
    axes[1][0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_file(path, mode="wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path


TRAINED_FOR_TEXT = ("The grid's agents were trained on the default. Agents of the same variants trained on the "
                    "condition itself, tested there on the same episodes: their base row says what training for the "
                    "traffic buys, their differences to base what the intentions are worth to an agent that knows it.")


def trained_for_markdown(table: pd.DataFrame, heading: str = "###") -> str:
    """The trained-for-the-condition table (:func:`trained_for_table`), one block per measure."""
    if not len(table):
        return ""
    return TRAINED_FOR_TEXT + "\n\n" + table_markdown(table, heading, first="Tested in (variants)")


def markdown(table: pd.DataFrame, trained: pd.DataFrame | None = None) -> str:
    """``conditions.md``: the condition table, then the trained-for-the-condition one."""
    text = "# The agents and the rule drivers by traffic condition (replay)\n\n" + table_markdown(table)
    if trained is not None and len(trained):
        text += "\n## Trained for the condition\n\n" + trained_for_markdown(trained)
    return text


@dataclass(frozen=True)
class ConditionTables:
    """What ``pdrl conditions`` wrote (``conditions.csv``, ``trained_for.csv``) and the folder it is in."""

    table: pd.DataFrame
    trained: pd.DataFrame | None
    folder: Path


def read_conditions(folder: str | Path) -> ConditionTables:
    """The tables of a ``pdrl conditions`` output folder (or of a page that has them)."""
    folder = Path(folder)
    path = folder / "conditions.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no condition table (write one with `pdrl conditions ... --out {folder}`)")
    table = pd.read_csv(path)
    missing = [c for c in ("condition", "measure", "episodes") if c not in table]
    if missing:
        raise ValueError(f"{path}: column {missing[0]!r} missing; expected `pdrl conditions`' table")
    trained = folder / "trained_for.csv"
    return ConditionTables(table, pd.read_csv(trained) if trained.exists() else None, folder)


def page_lines(ct: ConditionTables) -> list[str]:
    """The results page's section on the traffic conditions (issue 23): the condition table and its
    figure, and the agents trained for a condition."""
    L = ["## By traffic condition (replay)", "",
         "The grid's agents (trained on the default) and the rule drivers on each condition's test split, the "
         "same episode list for every method (`pdrl conditions`; the conditions: docs/synthetic.md). Base, "
         "ground truth and predicted are means over the variants; the differences to base come with their 95 % "
         "interval and MDD as above; the rule drivers' values are per driver. Does the intentions' value grow "
         "with density? Read the differences down each table.", "",
         table_markdown(ct.table, "###"), "![conditions](conditions.png)"]
    if ct.trained is not None and len(ct.trained):
        L += ["", "### Trained for the condition", "", trained_for_markdown(ct.trained, "####"),
              "![trained_for](trained_for.png)"]
    return L
