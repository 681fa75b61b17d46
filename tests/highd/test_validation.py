"""Every validation error class, on small broken copies, through the real CLI (exit 2, no output)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from highd2sumo import schema
from highd2sumo.errors import HighDFormatError
from highd2sumo.readers.highd import read_recording
from tests.highd.conftest import run_cli


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def _write(path: Path, rows: list[list[str]]) -> None:
    with open(path, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)


def set_cell(path: Path, line: int, column: str, value: str) -> None:
    """Set ``column`` on CSV line ``line`` (header = line 1)."""
    rows = _rows(path)
    rows[line - 1][rows[0].index(column)] = value
    _write(path, rows)


def line_of(path: Path, **match) -> int:
    """The CSV line (header = 1) of the first row whose columns equal ``match``."""
    rows = _rows(path)
    idx = {c: rows[0].index(c) for c in match}
    for i, row in enumerate(rows[1:], start=2):
        if all(float(row[idx[c]]) == float(v) for c, v in match.items()):
            return i
    raise AssertionError(f"no row with {match} in {path}")


def files(root: Path) -> dict[str, Path]:
    return schema.recording_files(root, 1)


def expect_error(root: Path, tmp_path: Path, *parts: str) -> str:
    """The CLI exits 2 with an error naming all ``parts``; no output folder is left behind."""
    out = tmp_path / "out"
    res = run_cli("convert", "--highd", root, "--out", out)
    assert res.returncode == 2, res.stdout + res.stderr
    for part in parts:
        assert part in res.stderr, f"{part!r} not in {res.stderr!r}"
    assert not out.exists(), f"{out} left behind: {list(out.rglob('*'))}"
    return res.stderr


def test_valid_fixture_passes(small_root):
    rec = read_recording(small_root, 1)
    assert len(rec.tracks_meta) == 5 and rec.lanes(1) == rec.lanes(2) == 3
    res = run_cli("validate", "--highd", small_root)
    assert res.returncode == 0, res.stderr
    assert "recording 01: ok" in res.stdout


def test_missing_file(small_copy, tmp_path):
    files(small_copy)["tracksMeta"].unlink()
    expect_error(small_copy, tmp_path, "01_tracksMeta.csv", "file not found")


def test_missing_root(tmp_path):
    res = run_cli("convert", "--highd", tmp_path / "nowhere", "--out", tmp_path / "out")
    assert res.returncode == 2 and "data/" in res.stderr
    assert not (tmp_path / "out").exists()


def test_missing_column(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    rows = _rows(path)
    k = rows[0].index("xVelocity")
    _write(path, [r[:k] + r[k + 1:] for r in rows])
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'xVelocity'", "row 1", "missing")


def test_wrong_type(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    set_cell(path, 17, "x", "12,5m".replace(",", "."))
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'x'", "row 17", "'12.5m'", "a decimal number")


def test_float_in_integer_column(small_copy, tmp_path):
    path = files(small_copy)["tracksMeta"]
    set_cell(path, 3, "numFrames", "300.5")
    expect_error(small_copy, tmp_path, "01_tracksMeta.csv", "column 'numFrames'", "row 3", "an integer")


def test_empty_value(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    set_cell(path, 40, "yVelocity", "")
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'yVelocity'", "row 40", "missing value")


def test_nan_value(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    set_cell(path, 41, "laneId", "NaN")
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'laneId'", "row 41", "missing value")


def test_duplicate_meta_id(small_copy, tmp_path):
    path = files(small_copy)["tracksMeta"]
    set_cell(path, 4, "id", "2")  # track 3's row now claims id 2
    expect_error(small_copy, tmp_path, "01_tracksMeta.csv", "column 'id'", "row 4", "track 2", "unique")


def test_duplicate_frame(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    line = line_of(path, id=1, frame=11)
    set_cell(path, line, "frame", "10")
    err = expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'frame'", "track 1", "twice")
    assert f"row {line}" in err or f"row {line - 1}" in err


def test_frame_gap(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    rows = _rows(path)
    line = line_of(path, id=3, frame=100)
    del rows[line - 1]
    _write(path, rows)
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'frame'", f"row {line}", "track 3",
                 "jump from 99 to 101", "contiguous")


@pytest.mark.parametrize("column", ["initialFrame", "finalFrame", "numFrames"])
def test_meta_frames_inconsistent(small_copy, tmp_path, column):
    path = files(small_copy)["tracksMeta"]
    line = line_of(path, id=4)
    rows = _rows(path)
    value = int(rows[line - 1][rows[0].index(column)])
    set_cell(path, line, column, str(value + 1))
    expect_error(small_copy, tmp_path, "01_tracksMeta.csv", f"column '{column}'", f"row {line}", "track 4",
                 f"expected {value}")


def test_meta_size_inconsistent(small_copy, tmp_path):
    path = files(small_copy)["tracksMeta"]
    set_cell(path, line_of(path, id=2), "width", "15.0")
    tracks = files(small_copy)["tracks"]
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'width'",
                 f"row {line_of(tracks, id=2, frame=30)}", "track 2")


def test_track_missing_from_meta(small_copy, tmp_path):
    path = files(small_copy)["tracksMeta"]
    rows = _rows(path)
    del rows[line_of(path, id=5) - 1]
    _write(path, rows)
    tracks = files(small_copy)["tracks"]
    expect_error(small_copy, tmp_path, "01_tracks.csv", "track 5", f"row {line_of(tracks, id=5, frame=80)}",
                 "01_tracksMeta.csv")


def test_direction_against_velocity(small_copy, tmp_path):
    path = files(small_copy)["tracksMeta"]
    set_cell(path, line_of(path, id=1), "drivingDirection", "1")
    tracks = files(small_copy)["tracks"]
    # track 1 now fails as a direction-1 vehicle: its first row moves towards +x
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'xVelocity'", "track 1",
                 f"row {line_of(tracks, id=1, frame=1)}", "drivingDirection 1")


def test_bad_class(small_copy, tmp_path):
    path = files(small_copy)["tracksMeta"]
    set_cell(path, 3, "class", "Bus")
    expect_error(small_copy, tmp_path, "01_tracksMeta.csv", "column 'class'", "row 3", "'Car' or 'Truck'")


def test_frame_rate(small_copy, tmp_path):
    set_cell(files(small_copy)["recordingMeta"], 2, "frameRate", "30")
    expect_error(small_copy, tmp_path, "01_recordingMeta.csv", "column 'frameRate'", "row 2", "expected 25")


def test_markings_unparseable(small_copy, tmp_path):
    set_cell(files(small_copy)["recordingMeta"], 2, "upperLaneMarkings", "6.0;abc;13.5")
    expect_error(small_copy, tmp_path, "01_recordingMeta.csv", "column 'upperLaneMarkings'", "'6.0;abc;13.5'")


def test_markings_not_increasing(small_copy, tmp_path):
    set_cell(files(small_copy)["recordingMeta"], 2, "lowerLaneMarkings", "21.5;29.0;25.3;32.8")
    expect_error(small_copy, tmp_path, "01_recordingMeta.csv", "column 'lowerLaneMarkings'", "not increasing")


def test_lane_id_outside_carriageway(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    line = line_of(path, id=2, frame=100)
    set_cell(path, line, "laneId", "3")  # an upper-carriageway lane for a direction-2 track
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'laneId'", f"row {line}", "track 2",
                 "laneId in 6..8")


def test_lane_id_against_markings(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    line = line_of(path, id=5, frame=200)  # truck in the top lane of the upper carriageway (laneId 2)
    set_cell(path, line, "laneId", "3")
    expect_error(small_copy, tmp_path, "01_tracks.csv", "column 'laneId'", f"row {line}", "track 5",
                 "expected laneId 2")


def test_lane_id_tolerance_near_marking(small_copy):
    """A centre just across a marking may keep the laneId of the other side (HighD smoothing)."""
    path = files(small_copy)["tracks"]
    line = line_of(path, id=5, frame=200)
    rows = _rows(path)
    h = float(rows[line - 1][rows[0].index("height")])
    set_cell(path, line, "y", f"{9.80 + 0.1 - h / 2:.2f}")  # centre 0.1 m below the marking at 9.80
    read_recording(small_copy, 1)  # laneId 2 is still accepted
    set_cell(path, line, "y", f"{9.80 + 0.6 - h / 2:.2f}")
    with pytest.raises(HighDFormatError, match="laneId"):
        read_recording(small_copy, 1)


def test_recording_id_mismatch(small_copy, tmp_path):
    set_cell(files(small_copy)["recordingMeta"], 2, "id", "7")
    expect_error(small_copy, tmp_path, "01_recordingMeta.csv", "column 'id'", "row 2", "expected 1")


def test_validate_reports_every_recording(small_copy, tmp_path):
    from highd2sumo import fixtures

    fixtures.write_small(small_copy, 2)
    set_cell(files(small_copy)["tracks"], 5, "laneId", "1")
    res = run_cli("validate", "--highd", small_copy)
    assert res.returncode == 2
    assert "recording 01: invalid" in res.stderr and "column 'laneId', row 5" in res.stderr
    assert "recording 02: ok" in res.stdout


def test_ragged_row(small_copy, tmp_path):
    path = files(small_copy)["tracks"]
    lines = path.read_text().splitlines(keepends=True)
    lines[9] = lines[9].rsplit(",", 1)[0] + "\n"  # line 10 loses its last value
    path.write_text("".join(lines))
    expect_error(small_copy, tmp_path, "01_tracks.csv", "row 10", "malformed CSV", "one value per header column")


def test_unsorted_tracks(small_root, small_copy, tmp_path):
    """Rows in any order read like the sorted file; errors still name the line of the file."""
    path = files(small_copy)["tracks"]
    rows = _rows(path)
    body = rows[1:]
    perm = np.random.default_rng(3).permutation(len(body))
    _write(path, [rows[0]] + [body[i] for i in perm])
    a, b = read_recording(small_root, 1), read_recording(small_copy, 1)
    assert a.tracks.equals(b.tracks) and a.tracks_meta.equals(b.tracks_meta)
    line = line_of(path, id=5, frame=200)
    set_cell(path, line, "laneId", "3")
    with pytest.raises(HighDFormatError, match=f"row {line}, track 5"):
        read_recording(small_copy, 1)


def test_month_as_text(small_copy):
    """HighD's month may read like "09.2017" (its own reader keeps it as text)."""
    set_cell(files(small_copy)["recordingMeta"], 2, "month", "09.2017")
    assert read_recording(small_copy, 1).meta["month"] == "09.2017"


def test_integral_floats_in_integer_columns(small_root, small_copy, tmp_path):
    """drivingDirection written as 2.0 (HighD's own reader parses it as a float) reads as 2."""
    path = files(small_copy)["tracksMeta"]
    rows = _rows(path)
    k = rows[0].index("drivingDirection")
    for r in rows[1:]:
        r[k] = r[k] + ".0"
    _write(path, rows)
    got = read_recording(small_copy, 1).tracks_meta
    assert got["drivingDirection"].dtype == np.int64
    assert got.equals(read_recording(small_root, 1).tracks_meta)
    set_cell(path, 3, "drivingDirection", "1.5")
    expect_error(small_copy, tmp_path, "01_tracksMeta.csv", "column 'drivingDirection'", "row 3", "an integer")
