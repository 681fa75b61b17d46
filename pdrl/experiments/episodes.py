"""The per-episode record: one row per (method, test episode), the file every table and figure is
computed from (``episodes.csv`` / ``episodes.parquet``, docs/evaluation.md).

A new evaluation metric is a :class:`Column` here (with the line of :func:`outcome` that fills it
from the env's final ``info``) and its aggregate in :mod:`pdrl.experiments.tables`; nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import pandas as pd

from highd2sumo.atomic import atomic_file, atomic_path


@dataclass(frozen=True)
class Column:
    name: str
    dtype: str
    """pandas dtype: "str", "int64", "float64" or "bool"."""
    doc: str
    default: Any = None
    """The value :func:`episodes_frame` gives a row that lacks the column (None: no default, the row
    must have it; float columns are NaN where missing)."""


COLUMNS: tuple[Column, ...] = (
    Column("method", "str", "table label: variant/state for runs, the rule's name for rule-based policies "
           "(name/state for those reading intentions)"),
    Column("kind", "str", '"agent" or "rule"'),
    Column("variant", "str", "DQN variant, or the rule's name"),
    Column("state", "str", "state mode: base, ground_truth, predicted"),
    Column("traffic", "str", "traffic mode: replay, reactive"),
    Column("seed", "int64", "training seed (0 for rule-based policies)"),
    Column("run", "str", 'run directory name ("" for rule-based policies)'),
    Column("episode", "int64", "position in the episode list (0-based)"),
    Column("scenario", "str", "converted scenario NN-dD"),
    Column("recording", "int64", "recording number"),
    Column("ego_id", "int64", "HighD id of the ego slot's recorded car (replace: the car the ego replaces; "
                              "insert: the car whose entry places the ego)"),
    Column("episode_seed", "int64", "seed given to env.reset"),
    Column("result", "str", "collision, success (reached the goal) or timeout"),
    Column("collision", "bool", "the episode ended in a collision"),
    Column("fault", "str", 'ego, other, unknown, or "" without a collision'),
    Column("cause", "str", "the env's collision cause (rear_end, cut_in, ...)"),
    Column("distance_m", "float64", "distance driven (m)"),
    Column("duration_s", "float64", "simulated time (s)"),
    Column("mean_speed_mps", "float64", "distance / duration (m/s)"),
    Column("lane_changes", "int64", "lane changes the ego started"),
    Column("return", "float64", "undiscounted sum of rewards"),
    Column("decisions", "int64", "env steps (decisions) of the episode"),
    # safety measures (pdrl.sim.safety, every 0.04 s step; docs/evaluation.md)
    Column("fault_nuplan", "str", 'the collision\'s fault by nuPlan\'s rule: ego, other, unknown, or "" without '
           "a collision", default=""),
    Column("cause_nuplan", "str", "nuPlan's collision type: stopped_ego, stopped_track, active_rear, active_front, "
           'active_lateral, or ""', default=""),
    Column("ttc_min_s", "float64", "smallest time to collision (s; inf: nothing ever closed in)"),
    Column("tet_1_5_s", "float64", "time exposed to TTC <= 1.5 s (s)"),
    Column("tet_3_s", "float64", "time exposed to TTC <= 3 s (s)"),
    Column("tit_3_s2", "float64", "time integrated TTC below 3 s (s^2)"),
    Column("lane_changes_unsafe", "int64", "lane changes with a new follower's DRAC > 3.4 m/s^2 or a new "
           "neighbour's headway < 0.5 s", default=0),
    Column("hard_brakes", "int64", "ego decelerations beyond b_safe = 4 m/s^2 (consecutive steps count once)",
           default=0),
    Column("decel_max_mps2", "float64", "largest ego deceleration (m/s^2)"),
    Column("cpu_capability", "str", 'instruction set of torch\'s CPU kernels in the process that played the '
           'episode ("AVX512", "AVX2", ...; "" not recorded): predicted-state episodes replay alike only on '
           "the same kind", default=""),
)
EPISODE_COLUMNS = [c.name for c in COLUMNS]
"""Columns of the per-episode file, in order."""
ADDED_LATER = ("cpu_capability",)
"""Columns a per-episode file written before them may lack: read as their default."""
_FLOATS = tuple(c.name for c in COLUMNS if c.dtype == "float64")


@dataclass(frozen=True)
class EpisodeSpec:
    """One test: an ego slot of a recording, with the seed its reset gets."""

    episode: int
    """Position in the episode list (0-based)."""
    scenario: str
    """Converted scenario folder name, ``NN-dD``."""
    recording: int
    ego_id: int
    """HighD id of the ego slot's recorded car (the one the ego replaces, or with insert the one whose entry places it)."""
    seed: int
    """Seed passed to ``env.reset``."""


def outcome(info: Mapping[str, Any], terminated: bool, truncated: bool) -> dict[str, Any]:
    """One episode's outcome columns from the env's final ``info``.

    result: "collision", "success" (reached the end of the track) or "timeout"
    (truncated: time limit or end of recording). fault: "ego", "other", "unknown"
    (a collision without attribution) or "" (no collision)."""
    collision = bool(info.get("collision", False))
    if collision:
        result = "collision"
        at_fault = info.get("at_fault")
        fault = "unknown" if at_fault is None else ("ego" if bool(at_fault) else "other")
    else:
        result = "success" if terminated and not truncated else "timeout"
        fault = ""
    nuplan = info.get("at_fault_nuplan")
    fault_nuplan = ("unknown" if nuplan is None else "ego" if bool(nuplan) else "other") if collision else ""
    return {
        "result": result,
        "collision": collision,
        "fault": fault,
        "cause": str(info.get("cause") or ""),
        "distance_m": _num(info, "distance"),
        "duration_s": _num(info, "time"),
        "mean_speed_mps": _num(info, "mean_speed"),
        "lane_changes": int(_num(info, "lane_changes", default=0.0)),
        "fault_nuplan": fault_nuplan,
        "cause_nuplan": str(info.get("cause_nuplan") or "") if collision else "",
        "ttc_min_s": _num(info, "ttc_min"),
        "tet_1_5_s": _num(info, "tet_1_5"),
        "tet_3_s": _num(info, "tet_3"),
        "tit_3_s2": _num(info, "tit_3"),
        "lane_changes_unsafe": int(_num(info, "lane_changes_unsafe", default=0.0)),
        "hard_brakes": int(_num(info, "hard_brakes", default=0.0)),
        "decel_max_mps2": _num(info, "decel_max"),
    }


def _num(info: Mapping[str, Any], key: str, default: float = math.nan) -> float:
    value = info.get(key)
    return default if value is None else float(value)


def episodes_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """The per-episode table with its documented columns and types, in a canonical order."""
    df = pd.DataFrame(rows, columns=EPISODE_COLUMNS)
    for c in COLUMNS:  # rows made without a later column (hand-made rows, an env without the measures)
        if c.default is not None and len(df):
            missing = df[c.name].isna()
            if missing.any():
                df[c.name] = df[c.name].astype(object).where(~missing, c.default)
    if len(df):  # a collision without nuPlan's verdict: unknown
        df.loc[(df["fault_nuplan"] == "") & df["collision"].astype(bool), "fault_nuplan"] = "unknown"
    df = df.astype({c.name: c.dtype for c in COLUMNS if c.dtype != "str"})
    for c in COLUMNS:
        if c.dtype == "str":
            df[c.name] = df[c.name].astype(str)
    return df.sort_values(["kind", "method", "traffic", "seed", "run", "episode"], kind="stable") \
             .reset_index(drop=True)


def write_episodes(df: pd.DataFrame, out_dir: str | Path) -> dict[str, Path]:
    """``episodes.csv`` and ``episodes.parquet`` in ``out_dir`` (atomic writes)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"episodes_csv": out / "episodes.csv", "episodes_parquet": out / "episodes.parquet"}
    with atomic_file(paths["episodes_csv"]) as fh:
        df.to_csv(fh, index=False, lineterminator="\n")
    with atomic_path(paths["episodes_parquet"]) as tmp:
        df.to_parquet(tmp, index=False)
    return paths


def read_episodes(path: str | Path) -> pd.DataFrame:
    """The per-episode table from ``episodes.parquet``/``.csv`` (or a folder holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / "episodes.parquet" if (p / "episodes.parquet").exists() else p / "episodes.csv"
    if not p.exists():
        raise FileNotFoundError(f"per-episode file {p} does not exist (run `pdrl evaluate` first)")
    if p.suffix == ".parquet":
        df = pd.read_parquet(p)
    else:  # empty strings are meaningful in fault/cause; only the float columns have NaN
        df = pd.read_csv(p, keep_default_na=False, na_values={c: ["", "NaN", "nan"] for c in _FLOATS})
    for c in COLUMNS:
        if c.name in ADDED_LATER and c.name not in df.columns:
            df[c.name] = c.default
    missing = [c for c in EPISODE_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{p}: missing column(s) {missing}; expected {EPISODE_COLUMNS}")
    return episodes_frame(cast("list[dict[str, Any]]", df[EPISODE_COLUMNS].to_dict("records")))  # str columns
