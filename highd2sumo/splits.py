"""Scenario configs (``scenarios/*.toml``): where a dataset lives and its splits.

A split is a list of HighD recording numbers; every later command (training,
the predictor, evaluation) selects recordings through it.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import scenarios

DEFAULT_CONFIG = "synthetic"


@dataclass(frozen=True)
class SynthSettings:
    """How the default synthetic dataset is generated."""

    recordings: int = 12
    """Number of recordings."""
    minutes: float = 5.0
    """Length of each recording (min)."""
    seed: int = 2026
    """Master seed; recording k uses seed + k."""
    condition: str = "default"
    """Traffic condition (``highd2sumo.synth.CONDITIONS``): default, dense or congested."""


@dataclass(frozen=True)
class ScenarioConfig:
    """One dataset: its HighD-format source, its converted scenarios, its splits."""

    name: str
    highd_dir: Path
    """HighD-format root (holds ``data/NN_tracks.csv`` ...)."""
    scenario_dir: Path
    """Converted SUMO scenarios (``highd2sumo convert --out``)."""
    splits: dict[str, dict[str, tuple[int, ...]]]
    """family ("drl", "predictor") -> split name ("train", ...) -> recordings."""
    synth: SynthSettings | None = None
    source: Path | None = field(default=None, compare=False)
    """The TOML file this config came from."""

    def split(self, family: str, name: str) -> tuple[int, ...]:
        """Recordings of split ``name`` in ``family``; a clear KeyError otherwise."""
        if family not in self.splits:
            raise KeyError(f"{self.source}: no [splits.{family}] table; have {sorted(self.splits)}")
        if name not in self.splits[family]:
            raise KeyError(
                f"{self.source}: [splits.{family}] has no split '{name}'; have {sorted(self.splits[family])}"
            )
        return self.splits[family][name]


def _resolve(path: str, base: Path | None) -> Path:
    p = Path(path)
    return p if p.is_absolute() or base is None else (base / p)


def load_config(name_or_path: str | Path = DEFAULT_CONFIG, *, base: Path | None = None) -> ScenarioConfig:
    """Load the shipped config ``<name>`` (``scenarios.config_path``) or a TOML path; relative data paths resolve against ``base``
    (default: ``$PDRL_ROOT`` when set, else the current folder, as for the env and the predictor)."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = scenarios.config_path(str(name_or_path))
    elif not p.exists():
        raise FileNotFoundError(f"scenario config {p} not found; known configs: {scenarios.names()}")
    with open(p, "rb") as fh:
        raw = tomllib.load(fh)
    try:
        ds = raw["dataset"]
        splits_raw = raw["splits"]
    except KeyError as exc:
        raise ValueError(f"{p}: missing table [{exc.args[0]}]") from None
    for key in ("name", "highd_dir", "scenario_dir"):
        if key not in ds:
            raise ValueError(f"{p}: [dataset] needs '{key}'")
    base = Path(os.environ.get("PDRL_ROOT", Path.cwd())) if base is None else base
    splits: dict[str, dict[str, tuple[int, ...]]] = {}
    for family, table in splits_raw.items():
        splits[family] = {}
        for split, recs in table.items():
            if not isinstance(recs, list) or not all(isinstance(r, int) and r > 0 for r in recs):
                raise ValueError(f"{p}: splits.{family}.{split} must be a list of positive integers")
            splits[family][split] = tuple(recs)
        _check_disjoint(p, family, splits[family])
    synth = _synth_settings(p, raw["synth"]) if "synth" in raw else None
    return ScenarioConfig(
        name=ds["name"],
        highd_dir=_resolve(ds["highd_dir"], base),
        scenario_dir=_resolve(ds["scenario_dir"], base),
        splits=splits,
        synth=synth,
        source=p,
    )


def _synth_settings(path: Path, table: dict) -> SynthSettings:
    from highd2sumo.synth import CONDITIONS

    known = {f.name for f in fields(SynthSettings)}
    if set(table) - known:
        raise ValueError(f"{path}: [synth] has unknown keys {sorted(set(table) - known)}; expected {sorted(known)}")
    settings = SynthSettings(**table)
    if settings.condition not in CONDITIONS:
        raise ValueError(f"{path}: [synth] condition must be one of {list(CONDITIONS)}, got {settings.condition!r}")
    return settings


def _check_disjoint(path: Path, family: str, table: dict[str, tuple[int, ...]]) -> None:
    # "test_unseen"-style subsets of another split are allowed; train/validation/test must not overlap.
    main = [s for s in ("train", "validation", "test") if s in table]
    seen: dict[int, str] = {}
    for split in main:
        for r in table[split]:
            if r in seen:
                raise ValueError(f"{path}: recording {r} is in both splits.{family}.{seen[r]} and .{split}")
            seen[r] = split
