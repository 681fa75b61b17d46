"""Finished episodes of an evaluation that has not finished yet, kept so that a rerun only plays
what is missing.

``OUT/episodes.partial/<method key>/<episode>.json``: one file per finished episode, written
atomically by the worker that played it (a worker killed mid-write leaves no file). The method
key is a hash of everything that decides the episode's outcome apart from the episode itself:
the method (policy, env id and options), the bytes of the run's model file and the per-episode
columns. A kept row is used only when its episode matches the episode list's entry (scenario,
recording, ego, reset seed). Rows pass through JSON both when they are played and when they are
read back, so a kept episode and a freshly played one give the same bytes in ``episodes.csv``.
The folder is removed once the evaluation has written its per-episode file.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from highd2sumo.atomic import atomic_file
from pdrl.experiments.episodes import EPISODE_COLUMNS, EpisodeSpec

FOLDER = "episodes.partial"
SPEC_FIELDS = (("episode", "episode"), ("scenario", "scenario"), ("recording", "recording"),
               ("ego_id", "ego_id"), ("episode_seed", "seed"))
"""(row column, EpisodeSpec field): what must match for a kept row to stand for an episode."""


def partial_dir(out_dir: str | Path) -> Path:
    return Path(out_dir) / FOLDER


def method_dir(root: str | Path, m: Any) -> Path:
    """Where the finished episodes of ``m`` (a ``pdrl.experiments.evaluate.Method``) go under
    ``root`` (a partial_dir)."""
    h = hashlib.sha256(json.dumps([asdict(m), list(EPISODE_COLUMNS)], sort_keys=True, default=str).encode())
    if m.model_path:
        h.update(Path(m.model_path).read_bytes())
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{m.method}-s{m.seed}-{m.traffic}")
    return Path(root) / f"{name}-{h.hexdigest()[:16]}"


def normalise(row: dict[str, Any]) -> dict[str, Any]:
    """The row as it reads back from its file (numpy scalars become Python numbers)."""
    return json.loads(_dumps(row))


def save(folder: Path, row: dict[str, Any]) -> None:
    """Keep one finished episode (atomic: the file is complete or absent)."""
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_file(folder / f"{int(row['episode'])}.json") as fh:
        fh.write(_dumps(row) + "\n")


def load(folder: Path, specs: Sequence[EpisodeSpec]) -> dict[int, dict[str, Any]]:
    """The kept rows of ``specs`` in ``folder``, by episode; a file that does not match its
    episode of the list (another list, a damaged file) is ignored."""
    if not folder.is_dir():
        return {}
    kept = {}
    for spec in specs:
        path = folder / f"{spec.episode}.json"
        try:
            row = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(row, dict) and set(EPISODE_COLUMNS) <= set(row) and all(
                row[col] == getattr(spec, attr) for col, attr in SPEC_FIELDS):
            kept[spec.episode] = row
    return kept


def remove(root: Path) -> None:
    shutil.rmtree(root, ignore_errors=True)


def _dumps(row: dict[str, Any]) -> str:
    return json.dumps(row, sort_keys=True, default=_plain)


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):  # numpy scalar
        return value.item()
    raise TypeError(f"cannot keep a value of type {type(value).__name__} in an episode row")
