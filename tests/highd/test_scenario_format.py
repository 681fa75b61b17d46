"""The format module on its own: a dataset reader that only produces a road-frame table converts."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from highd2sumo import scenario_format
from highd2sumo.convert import convert, sha256
from highd2sumo.errors import DatasetFormatError, ScenarioError
from highd2sumo.roadframe import RoadTable


def _rows(frames: int = 200) -> dict[str, np.ndarray]:
    """Two cars; car 2 changes left (lane 0 -> 1) at its frame 101."""
    f = np.arange(1, frames + 1)
    lane2 = np.where(f >= 101, 1, 0)
    return {
        "id": np.r_[np.full(frames, 1), np.full(frames, 2)],
        "frame": np.r_[f, f],
        "x": np.r_[10 + 1.2 * f, 5 + 1.0 * f],
        "y": np.r_[np.full(frames, 1.875), 1.875 + 3.75 * lane2],
        "speed": np.r_[np.full(frames, 30.0), np.full(frames, 25.0)],
        "vy": np.zeros(2 * frames),
        "lane": np.r_[np.zeros(frames, int), lane2],
        "length": np.full(2 * frames, 4.5),
        "width": np.full(2 * frames, 1.8),
    }


def fake_reader(bad: set[int] = frozenset()):
    """A dataset 'reader' module with the five functions convert() calls, no files of its own."""

    def road_table(rec, direction):
        return RoadTable.from_rows(_rows(), recording=rec, direction=direction, lanes=3)

    def read_recording(root, r):
        if r in bad:
            raise DatasetFormatError(f"recording {r}: broken")
        return r

    return SimpleNamespace(
        recordings=lambda root, wanted: list(wanted or [1, 2]),
        source_files=lambda root, r: [Path(root) / "source.txt"],
        carriageways=lambda root, r: {1: (3, 2)},
        read_recording=read_recording,
        road_table=road_table,
    )


def test_a_reader_of_road_tables_is_enough(tmp_path):
    (tmp_path / "source.txt").write_text("x")
    out = tmp_path / "out"
    report = convert(tmp_path, out, reader=fake_reader())
    assert report.converted == ["01-d1", "02-d1"]
    index = scenario_format.read_index(out)
    assert [e["name"] for e in index] == ["01-d1", "02-d1"] and index[0]["vehicles"] == 2
    m = scenario_format.read_manifest(out / "01-d1")
    assert m["sources"] == {"source.txt": sha256(tmp_path / "source.txt")}
    assert m["lane_markings"] == [0.0, 3.75, 7.5, 11.25] and m["stretch"] == [6.0, 250.0]
    assert all((out / "01-d1" / f).is_file() for f in scenario_format.SCENARIO_FILES)
    t = pd.read_parquet(out / "01-d1" / "trajectories.parquet")
    car2 = t[t["id"] == 2].set_index("frame")
    assert car2.loc[100, "manoeuvre"] == "LLC" and car2.loc[100, "ttlc"] == pytest.approx(0.04)
    assert (t[t["id"] == 1]["manoeuvre"] == "LK").all()
    assert convert(tmp_path, out, reader=fake_reader()).up_to_date == ["01-d1", "02-d1"]


def test_an_invalid_recording_of_any_reader_is_skipped(tmp_path):
    (tmp_path / "source.txt").write_text("x")
    report = convert(tmp_path, tmp_path / "out", skip_invalid=True, reader=fake_reader(bad={2}))
    assert report.converted == ["01-d1"] and report.invalid[0]["reason"] == "recording 2: broken"


def test_readers_name_the_file(tmp_path):
    with pytest.raises(ScenarioError, match="index.json: not found"):
        scenario_format.read_index(tmp_path)
    (tmp_path / "index.json").write_text(json.dumps({"scenarios": [{"name": "01-d1"}]}))
    with pytest.raises(ScenarioError, match="entry 0: needs name, recording, direction"):
        scenario_format.read_index(tmp_path)
    (tmp_path / "01-d1").mkdir()
    (tmp_path / "01-d1" / "manifest.json").write_text(json.dumps({"format_version": 2}))
    with pytest.raises(ScenarioError, match="format_version 2, expected 1"):
        scenario_format.read_manifest(tmp_path / "01-d1")
