"""The runs a results page is built from, merged into one run table.

A source is a folder: an evaluation (``episodes.parquet`` / ``episodes.csv``, with the sweep's
``sweep.json``) or an earlier results page (``runs.csv``, with its ``page.json``). A grid evaluated
in parts (seeds trained in different sessions or on different machines) gives one page from all
its parts, and a page can be rebuilt from its own ``runs.csv``.

Merging refuses parts that were not trained or tested alike: a different training budget,
traffic, scenario or training overrides, a different number of test episodes per run, or one run
(a rule-based driver is one) evaluated in two parts with different results.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from pdrl.experiments.episodes import read_episodes
from pdrl.experiments.tables import (
    METRICS,
    PROPORTIONS,
    RUN_KEYS,
    SAFETY_COLUMNS,
    cpu_kinds,
    run_metrics,
    sort_runs,
)

RUNS_CSV = "runs.csv"
PAGE_JSON = "page.json"
SWEEP_JSON = "sweep.json"
TRAINING_KEYS = ("scenario", "traffic", "episodes", "timesteps", "train_extra")
"""The sweep settings two parts must share to be one grid."""
_TEXT = ["kind", "method", "variant", "state", "traffic", "run", "cpu_capability"]
_NUMBERS = ["episodes", "collisions", "distance_km", *METRICS,
            *(f"{m}_{end}" for m in PROPORTIONS for end in ("low", "high"))]


@dataclass(frozen=True)
class RunSource:
    """One folder's runs."""

    path: Path
    runs: pd.DataFrame
    """One row per run (:func:`pdrl.experiments.tables.run_metrics`)."""
    from_episodes: bool
    """True: computed from the folder's per-episode file; False: read from its runs.csv."""
    sweep: Mapping[str, Any]
    """The sweep's settings (``sweep.json``'s ``sweep``, or a page's record of them); empty if unknown."""
    commits: tuple[str, ...]
    """The commits its runs were trained at (short form), as far as recorded."""
    curves: str = ""
    """Whose training its loss and score figures show (a page's record, else the folder)."""


def _run_commit(run_dir: Path) -> str | None:
    """The commit a run was trained at: its run_info.json's, or a published agent's manifest's."""
    for name, key in (("run_info.json", "git_commit"), ("manifest.json", "training_commit")):
        try:
            c = json.loads((run_dir / name).read_text()).get(key)
        except (OSError, json.JSONDecodeError, AttributeError):
            continue
        if c:
            return str(c)
    return None


def _run_commits(sweep_json: Path) -> tuple[str, ...]:
    runs = json.loads(sweep_json.read_text()).get("runs", [])
    return tuple(sorted({c[:7] for c in (_run_commit(Path(d)) for d in runs) if c}))


def read_run_table(path: str | Path) -> pd.DataFrame:
    """A ``runs.csv`` written by ``pdrl report`` or ``pdrl results``, checked column by column."""
    path = Path(path)
    try:
        df = pd.read_csv(path, dtype={c: str for c in _TEXT})
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"{path}: not a readable run table ({exc})") from exc
    for c in SAFETY_COLUMNS:  # a page written before the safety measures: they are unknown
        if c not in df.columns:
            df[c] = math.nan
    if "cpu_capability" not in df.columns:  # a page written before it was recorded
        df["cpu_capability"] = ""
    missing = [c for c in RUN_KEYS + _NUMBERS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: column {missing[0]!r} missing (and {len(missing) - 1} more); expected a run "
                         "table written by `pdrl report` or `pdrl results`")
    df[_TEXT] = df[_TEXT].fillna("")
    for c in ["seed", *_NUMBERS]:
        values = pd.to_numeric(df[c], errors="coerce")
        bad = values.isna() & df[c].notna()
        if bad.any():
            row = int(bad.to_numpy().argmax()) + 2  # the file's line: header is line 1
            raise ValueError(f"{path}: field {c!r}, row {row}: expected a number, got {df[c][bad].iloc[0]!r}")
        df[c] = values
    if (df["episodes"] <= 0).any() or (df["episodes"] % 1 != 0).any():
        raise ValueError(f"{path}: field 'episodes': expected a positive whole number of test episodes per run")
    df["seed"] = df["seed"].astype(int)
    df["episodes"] = df["episodes"].astype(int)
    df["collisions"] = df["collisions"].astype(int)
    return df


def read_source(folder: str | Path) -> RunSource:
    """The runs of an evaluation folder (its per-episode file) or of a results page (its runs.csv)."""
    folder = Path(folder)
    episodes = next((folder / n for n in ("episodes.parquet", "episodes.csv") if (folder / n).exists()), None)
    if episodes is not None:
        sweep_json = folder / SWEEP_JSON
        sweep = json.loads(sweep_json.read_text()).get("sweep", {}) if sweep_json.exists() else {}
        commits = _run_commits(sweep_json) if sweep_json.exists() else ()
        return RunSource(folder, run_metrics(read_episodes(episodes)), True, sweep, commits, str(folder))
    if (folder / RUNS_CSV).exists():
        page = json.loads((folder / PAGE_JSON).read_text()) if (folder / PAGE_JSON).exists() else {}
        return RunSource(folder, read_run_table(folder / RUNS_CSV), False, page.get("sweep", {}),
                         tuple(page.get("training_commits", ())), str(page.get("curves") or folder))
    raise FileNotFoundError(f"{folder} has no episodes.parquet, episodes.csv or {RUNS_CSV}: run `pdrl sweep` "
                            "(or `make reproduce`) first, or name a results page's folder")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return bool(a == b)
    x, y = float(a), float(b)
    return (math.isnan(x) and math.isnan(y)) or math.isclose(x, y, rel_tol=1e-5, abs_tol=1e-9)


def _check_alike(sources: Sequence[RunSource]) -> None:
    known = [s for s in sources if s.sweep]
    for s in known[1:]:
        for key in TRAINING_KEYS:
            a, b = known[0].sweep.get(key), s.sweep.get(key)
            if json.dumps(a) != json.dumps(b):
                raise ValueError(f"{known[0].path} and {s.path} are not parts of one grid: sweep setting "
                                 f"{key!r} is {a!r} in one and {b!r} in the other")
    counts = {s.path: sorted(set(s.runs["episodes"])) for s in sources if len(s.runs)}
    if len({tuple(c) for c in counts.values()}) > 1:
        raise ValueError("the parts were tested on different numbers of test episodes per run: "
                         + "; ".join(f"{p}: {', '.join(map(str, c))}" for p, c in counts.items()))


def merge_runs(sources: Sequence[RunSource]) -> pd.DataFrame:
    """One run table from several parts; a run present in two parts must have the same results."""
    if not sources:
        raise ValueError("no source to merge")
    _check_alike(sources)
    seen: dict[tuple, tuple[Path, pd.Series]] = {}
    rows = []
    for s in sources:
        for _, r in s.runs.iterrows():
            key = tuple(r[k] for k in RUN_KEYS)
            if key not in seen:
                seen[key] = (s.path, r.copy())
                rows.append(seen[key][1])
                continue
            path, first = seen[key]
            for c in _NUMBERS:
                if not _same(first[c], r[c]):
                    label = r["run"] or f"{r['method']} ({r['traffic']})"
                    raise ValueError(f"run {label} is in {path} and in {s.path} with different results: "
                                     f"field {c!r} is {first[c]} in one and {r[c]} in the other (not the same "
                                     "code, data or test episodes?)")
            # the same results on each part's CPU kind: the run is reproduced on all of them
            first["cpu_capability"] = cpu_kinds([first.get("cpu_capability", ""), r.get("cpu_capability", "")])
    return sort_runs(pd.DataFrame(rows).reset_index(drop=True))


def page_record(sources: Sequence[RunSource]) -> dict[str, Any]:
    """What a page records of its sources (``page.json``), so that it can be a source itself."""
    sweep = next((dict(s.sweep) for s in sources if s.sweep), {})
    return {
        "sweep": {k: sweep[k] for k in TRAINING_KEYS if k in sweep},
        "training_commits": sorted({c for s in sources for c in s.commits}),
        "sources": [{"path": str(s.path), "read": "episodes" if s.from_episodes else RUNS_CSV, "runs": len(s.runs)}
                    for s in sources],
    }
