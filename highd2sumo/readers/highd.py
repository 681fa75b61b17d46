"""The HighD reader: read and validate one recording (official layout), map it onto the road frame.

``read_recording(root, recording)`` parses the three CSV files with Arrow's CSV reader and
explicit column types, then checks the whole recording with vectorised numpy (no per-row
Python). Every failure is a :class:`HighDFormatError` naming the file, the column, the CSV
line (header = line 1) or the track id, and what was expected. ``road_table(rec, direction)``
is one carriageway of it in the road frame (:class:`highd2sumo.roadframe.RoadTable`), what
the converter writes.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from highd2sumo import schema
from highd2sumo.errors import HighDFormatError
from highd2sumo.roadframe import RoadFrame, RoadTable, x_mirror

if TYPE_CHECKING:
    import pandas as pd

# pandas and pyarrow.compute are imported where used: a failing check then costs no pandas import

LANE_TOLERANCE = 0.3
"""How far (m) a bounding-box centre may lie across a lane marking and still count for
the laneId on the other side (HighD assigns lanes from smoothed positions)."""
DIRECTION_SPEED_TOLERANCE = 0.5
"""xVelocity (m/s) a vehicle may have against its drivingDirection (noise at standstill)."""
SIZE_TOLERANCE = 0.011
"""Allowed difference (m) between a track's width/height in tracks and tracksMeta (2 decimals)."""
FINITE_COLUMNS = ("x", "y", "width", "height", "xVelocity", "yVelocity", "xAcceleration", "yAcceleration")
"""Columns that must be finite (the others may hold HighD's +-inf-like sentinels, never NaN)."""

_ARROW_TYPES = {schema.INT: pa.int64(), schema.FLOAT: pa.float64(), schema.STR: pa.string()}
_INT_RE = r"^\s*[+-]?\d+(\.0*)?\s*$"  # "2" or "2.0": some writers put integral floats in integer columns
_FLOAT_RE = r"^\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\s*$|^\s*[+-]?(inf|Inf|INF|infinity|Infinity)\s*$"


@dataclass
class Recording:
    """One validated HighD recording."""

    recording: int
    tracks: pd.DataFrame
    """NN_tracks.csv, sorted by (id, frame)."""
    tracks_meta: pd.DataFrame
    """NN_tracksMeta.csv, sorted by id."""
    meta: dict
    """NN_recordingMeta.csv's single row (markings parsed into lists of floats)."""
    files: dict[str, Path]
    """Source files by kind ("tracks", "tracksMeta", "recordingMeta")."""

    @property
    def upper_markings(self) -> list[float]:
        return self.meta["upperLaneMarkings"]

    @property
    def lower_markings(self) -> list[float]:
        return self.meta["lowerLaneMarkings"]

    def lanes(self, direction: int) -> int:
        """Number of lanes of the carriageway driven in ``direction`` (1 upper, 2 lower)."""
        return len(self.upper_markings if direction == 1 else self.lower_markings) - 1


def lane_id_range(upper: list[float], lower: list[float], direction: int) -> tuple[int, int]:
    """First and last HighD laneId of a carriageway (from the number of markings, never assumed).

    laneId is the 1-based index of the region between the sorted markings of both
    carriageways; region 1 lies above the first upper marking.
    """
    if direction == 1:
        return 2, len(upper)
    return len(upper) + 2, len(upper) + len(lower)


# --------------------------------------------------------------------------- CSV parsing


def _header(path: Path) -> list[str]:
    with open(path, encoding="utf-8-sig", newline="") as fh:
        line = fh.readline()
    return [c.strip().strip('"') for c in line.rstrip("\r\n").split(",")]


def _check_columns(path: Path, columns: dict[str, str]) -> None:
    if path.stat().st_size == 0:
        raise HighDFormatError(path, "the file is empty", expected="a header line with the HighD columns")
    have = set(_header(path))
    for col in columns:
        if col not in have:
            raise HighDFormatError(
                path, "column missing from the header", column=col, row=1,
                expected=f"the columns {', '.join(columns)}",
            )


def _ragged_line(path: Path) -> int | None:
    """The first line (1-based) whose number of commas differs from the header's (no quoting in HighD)."""
    buf = np.frombuffer(Path(path).read_bytes(), dtype=np.uint8)
    ends = np.flatnonzero(buf == ord("\n"))
    if buf.size and buf[-1] != ord("\n"):
        ends = np.r_[ends, buf.size]
    starts = np.r_[0, ends[:-1] + 1]
    commas = np.r_[0, np.cumsum(buf == ord(","))]
    per_line = commas[ends] - commas[starts]
    blank = ends - starts <= 1  # empty lines (or a lone CR) are skipped by the parser
    bad = np.flatnonzero((per_line != per_line[0]) & ~blank)
    return int(bad[0]) + 1 if bad.size else None


def _find_bad_value(path: Path, columns: dict[str, str]) -> HighDFormatError | None:
    """Diagnose a failed typed parse: re-read as text and find the first unparsable cell
    (None when every cell parses, integers possibly written as integral floats)."""
    import pyarrow.compute as pc

    opts = pacsv.ConvertOptions(
        column_types={c: pa.string() for c in columns}, include_columns=list(columns),
        strings_can_be_null=True,
    )
    try:
        table = pacsv.read_csv(path, convert_options=opts)
    except pa.ArrowInvalid as exc:  # not even text: a ragged row, bad quoting
        return HighDFormatError(path, f"malformed CSV ({str(exc).splitlines()[0]})", row=_ragged_line(path),
                                expected="one value per header column in every row")
    for col, kind in columns.items():
        if kind not in (schema.INT, schema.FLOAT):
            continue
        arr = table.column(col)
        if arr.null_count == len(arr):
            continue
        ok = pc.match_substring_regex(arr, _INT_RE if kind == schema.INT else _FLOAT_RE)
        bad = pc.and_(pc.invert(ok), pc.is_valid(arr))
        idx = np.flatnonzero(bad.to_numpy(zero_copy_only=False))
        if idx.size:
            value = arr[int(idx[0])].as_py()
            return HighDFormatError(
                path, f"value {value!r} is not {'an integer' if kind == schema.INT else 'a number'}",
                column=col, row=int(idx[0]) + 2,
                expected="an integer" if kind == schema.INT else "a decimal number",
            )
    return None


def _integral_floats(path: Path, table: pa.Table, columns: dict[str, str]) -> pa.Table:
    """Integer columns read as float64 (values like "2.0") cast to int64 when every value is integral."""
    import pyarrow.compute as pc

    for col, kind in columns.items():
        arr = table.column(col)
        if kind == schema.INT and pa.types.is_floating(arr.type):
            try:
                table = table.set_column(table.column_names.index(col), col, pc.cast(arr, pa.int64()))
            except pa.ArrowInvalid:
                vals = arr.to_numpy(zero_copy_only=False)
                bad = np.flatnonzero(np.isfinite(vals) & ((vals != np.round(vals)) | (np.abs(vals) > 2.0**62)))
                i = int(bad[0]) if bad.size else None
                raise HighDFormatError(path, f"value {float(vals[i])!r} is not an integer" if i is not None
                                       else "a value is not a 64-bit integer", column=col,
                                       row=None if i is None else i + 2, expected="an integer") from None
    return table


def _read_csv(path: Path, columns: dict[str, str]) -> pa.Table:
    """Typed Arrow table of ``columns``; a HighDFormatError for missing columns or bad values."""
    if not path.is_file():
        raise HighDFormatError(path, "file not found", expected="the HighD file in <root>/data/")
    _check_columns(path, columns)
    opts = pacsv.ConvertOptions(
        column_types={c: _ARROW_TYPES[t] for c, t in columns.items() if t in _ARROW_TYPES},
        include_columns=list(columns),
        strings_can_be_null=False,
    )
    try:
        table = pacsv.read_csv(path, convert_options=opts)
    except pa.ArrowInvalid:
        err = _find_bad_value(path, columns)
        if err is not None:
            raise err from None
        # only integral floats in integer columns: read those as float64, then cast
        opts.column_types = {c: (pa.float64() if t == schema.INT else _ARROW_TYPES[t])
                             for c, t in columns.items() if t in _ARROW_TYPES}
        try:
            table = pacsv.read_csv(path, convert_options=opts)
        except pa.ArrowInvalid as exc:
            raise HighDFormatError(path, f"the file could not be parsed ({str(exc).splitlines()[0]})",
                                   expected="comma-separated HighD columns") from None
        table = _integral_floats(path, table, columns)
    if table.num_rows == 0:
        raise HighDFormatError(path, "the file has a header but no rows", expected="at least one row")
    for col in columns:
        arr = table.column(col)
        if arr.null_count:
            import pyarrow.compute as pc

            row = int(np.flatnonzero(pc.is_null(arr).to_numpy(zero_copy_only=False))[0]) + 2
            raise HighDFormatError(path, "missing value (empty or NaN)", column=col, row=row,
                                   expected="a value in every row")
    return table


# --------------------------------------------------------------------------- recordingMeta


RECORDING_META_TEXT = ("month",)
"""recordingMeta columns read as text whatever schema.py says: HighD's own reader parses
``month`` as a string (values like "09.2017"), and the conversion does not use it."""


def _read_recording_meta(path: Path) -> dict:
    cols = {c: (schema.STR if t == schema.MARKINGS or c in RECORDING_META_TEXT else t)
            for c, t in schema.RECORDING_META_COLUMNS.items()}
    table = _read_csv(path, cols)
    if table.num_rows != 1:
        raise HighDFormatError(path, f"{table.num_rows} rows", row=3, expected="exactly one row")
    meta = {c: table.column(c)[0].as_py() for c in cols}
    for col in ("upperLaneMarkings", "lowerLaneMarkings"):
        text = meta[col]
        if not re.fullmatch(r"\s*[+-]?\d+(\.\d*)?(\s*;\s*[+-]?\d+(\.\d*)?)*\s*;?\s*", text or ""):
            raise HighDFormatError(path, f"cannot parse {text!r}", column=col, row=2,
                                   expected="';'-separated lane-marking y values in metres, e.g. '8.51;12.59;16.43'")
        values = schema.parse_markings(text)
        if len(values) < 2:
            raise HighDFormatError(path, f"{len(values)} marking(s)", column=col, row=2,
                                   expected="at least 2 markings (one lane)")
        if np.any(np.diff(values) <= 0):
            raise HighDFormatError(path, f"markings {values} are not increasing", column=col, row=2,
                                   expected="strictly increasing y values (top to bottom)")
        meta[col] = values
    if meta["upperLaneMarkings"][-1] >= meta["lowerLaneMarkings"][0]:
        raise HighDFormatError(path, "upper carriageway markings overlap the lower ones", column="lowerLaneMarkings",
                               row=2, expected="every lower marking below (greater y than) every upper marking")
    if meta["frameRate"] != schema.FRAME_RATE:
        raise HighDFormatError(path, f"frameRate {meta['frameRate']}", column="frameRate", row=2,
                               expected=str(schema.FRAME_RATE))
    return meta


# --------------------------------------------------------------------------- validation


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _validate_tracks(path: Path, t: dict[str, np.ndarray]) -> np.ndarray | None:
    """Checks on tracks alone; returns the (id, frame) sort order, None when already sorted."""
    for col in FINITE_COLUMNS:
        i = _first(~np.isfinite(t[col]))
        if i is not None:
            raise HighDFormatError(path, f"value {t[col][i]}", column=col, row=i + 2, expected="a finite number")
    for col, kind in schema.TRACKS_COLUMNS.items():
        if kind == schema.FLOAT and col not in FINITE_COLUMNS:
            i = _first(np.isnan(t[col]))
            if i is not None:
                raise HighDFormatError(path, "NaN", column=col, row=i + 2, expected="a number")
    for col in ("width", "height"):
        i = _first(t[col] <= 0)
        if i is not None:
            raise HighDFormatError(path, f"value {t[col][i]}", column=col, row=i + 2, expected="a positive size (m)")
    for col in ("frame", "id"):
        i = _first(t[col] < 1)
        if i is not None:
            raise HighDFormatError(path, f"value {t[col][i]}", column=col, row=i + 2, expected="an integer >= 1")
    for col in schema.NEIGHBOUR_COLUMNS:
        i = _first(t[col] < 0)
        if i is not None:
            raise HighDFormatError(path, f"value {t[col][i]}", column=col, row=i + 2,
                                   expected="a track id, or 0 for none")
    ids, frames = t["id"], t["frame"]
    in_order = bool(np.all((ids[1:] > ids[:-1]) | ((ids[1:] == ids[:-1]) & (frames[1:] > frames[:-1]))))
    order = None if in_order else np.lexsort((frames, ids))
    sid, sfr = (ids, frames) if in_order else (ids[order], frames[order])
    line = (lambda i: i + 2) if order is None else (lambda i: int(order[i]) + 2)  # noqa: E731
    same = sid[1:] == sid[:-1]
    dup = same & (sfr[1:] == sfr[:-1])
    i = _first(dup)
    if i is not None:
        raise HighDFormatError(path, f"frame {sfr[i + 1]} appears twice", column="frame", row=line(i + 1),
                               track=int(sid[i + 1]), expected="one row per (frame, id)")
    gap = same & (sfr[1:] != sfr[:-1] + 1)
    i = _first(gap)
    if i is not None:
        raise HighDFormatError(path, f"frames jump from {sfr[i]} to {sfr[i + 1]}", column="frame", row=line(i + 1),
                               track=int(sid[i + 1]), expected="contiguous frames per track")
    return order


def _validate_meta(path: Path, m: dict[str, np.ndarray], classes: np.ndarray) -> None:
    ids = m["id"]
    i = _first(ids < 1)
    if i is not None:
        raise HighDFormatError(path, f"value {ids[i]}", column="id", row=i + 2, expected="an integer >= 1")
    order = np.argsort(ids, kind="stable")
    sid = ids[order]
    i = _first(sid[1:] == sid[:-1])
    if i is not None:
        raise HighDFormatError(path, f"id {sid[i + 1]} appears twice", column="id", row=int(order[i + 1]) + 2,
                               track=int(sid[i + 1]), expected="unique track ids")
    bad = ~np.isin(classes, schema.CLASSES)
    i = _first(bad)
    if i is not None:
        raise HighDFormatError(path, f"value {str(classes[i])!r}", column="class", row=i + 2, track=int(ids[i]),
                               expected=" or ".join(repr(c) for c in schema.CLASSES))
    i = _first(~np.isin(m["drivingDirection"], (1, 2)))
    if i is not None:
        raise HighDFormatError(path, f"value {m['drivingDirection'][i]}", column="drivingDirection", row=i + 2,
                               track=int(ids[i]), expected="1 (upper, towards -x) or 2 (lower, towards +x)")


def _validate_consistency(files: dict[str, Path], t: dict[str, np.ndarray], order: np.ndarray | None,
                          m: dict[str, np.ndarray], meta: dict) -> None:
    """tracksMeta against tracks, and laneId against the lane markings (``order``: see
    _validate_tracks)."""
    tpath, mpath = files["tracks"], files["tracksMeta"]
    if order is None:
        order = np.arange(t["id"].size)
        s = t  # already sorted: views, no copies
    else:
        s = {c: t[c][order] for c in ("id", "frame", "width", "height", "xVelocity", "laneId", "y")}
    sid = s["id"]
    sfr = s["frame"]
    starts = np.flatnonzero(np.r_[True, sid[1:] != sid[:-1]])
    ends = np.r_[starts[1:], sid.size] - 1
    track_ids = sid[starts]
    meta_order = np.argsort(m["id"])
    meta_ids = m["id"][meta_order]
    # every track id of tracks in tracksMeta and vice versa
    pos = np.searchsorted(meta_ids, track_ids)
    pos_c = np.minimum(pos, meta_ids.size - 1)
    missing = meta_ids[pos_c] != track_ids
    i = _first(missing)
    if i is not None:
        raise HighDFormatError(tpath, f"track {track_ids[i]} has no row in {mpath.name}", column="id",
                               row=int(order[starts[i]]) + 2, track=int(track_ids[i]),
                               expected=f"every track id listed in {mpath.name}")
    extra = ~np.isin(meta_ids, track_ids)
    i = _first(extra)
    if i is not None:
        raise HighDFormatError(mpath, f"track {meta_ids[i]} has no rows in {tpath.name}", column="id",
                               row=int(meta_order[i]) + 2, track=int(meta_ids[i]),
                               expected=f"rows in {tpath.name} for every track")
    # now meta_ids == track_ids; meta rows aligned with tracks
    mrow = meta_order
    for col, got in (("initialFrame", sfr[starts]), ("finalFrame", sfr[ends]), ("numFrames", ends - starts + 1)):
        want = m[col][mrow]
        i = _first(want != got)
        if i is not None:
            raise HighDFormatError(mpath, f"{col} is {want[i]}", column=col, row=int(mrow[i]) + 2,
                                   track=int(track_ids[i]), expected=f"{got[i]} (from {tpath.name})")
    counts = ends - starts + 1
    for col in ("width", "height"):
        per_row = np.repeat(m[col][mrow], counts)
        i = _first(np.abs(s[col] - per_row) > SIZE_TOLERANCE)
        if i is not None:
            raise HighDFormatError(tpath, f"{col} {s[col][i]} differs from {mpath.name}'s {per_row[i]}",
                                   column=col, row=int(order[i]) + 2, track=int(sid[i]),
                                   expected=f"the track's {col} in {mpath.name}")
    direction = np.repeat(m["drivingDirection"][mrow], counts)
    xv = s["xVelocity"]
    wrong = ((direction == 1) & (xv > DIRECTION_SPEED_TOLERANCE)) | ((direction == 2) & (xv < -DIRECTION_SPEED_TOLERANCE))
    i = _first(wrong)
    if i is not None:
        d = int(direction[i])
        raise HighDFormatError(tpath, f"xVelocity {xv[i]} against drivingDirection {d}", column="xVelocity",
                               row=int(order[i]) + 2, track=int(sid[i]),
                               expected="xVelocity <= 0 for drivingDirection 1" if d == 1
                               else "xVelocity >= 0 for drivingDirection 2")
    # lanes: laneId inside the track's own carriageway, and the region of the centre y
    upper, lower = meta["upperLaneMarkings"], meta["lowerLaneMarkings"]
    lane = s["laneId"]
    lo = np.where(direction == 1, 2, len(upper) + 2)
    hi = np.where(direction == 1, len(upper), len(upper) + len(lower))
    i = _first((lane < lo) | (lane > hi))
    if i is not None:
        d = int(direction[i])
        raise HighDFormatError(tpath, f"laneId {lane[i]} is not a lane of drivingDirection {d}", column="laneId",
                               row=int(order[i]) + 2, track=int(sid[i]),
                               expected=f"a laneId in {lo[i]}..{hi[i]} (from the lane markings in {files['recordingMeta'].name})")
    marks = np.sort(np.asarray(upper + lower, dtype=np.float64))
    yc = s["y"] + 0.5 * s["height"]
    lo_id = np.searchsorted(marks, yc - LANE_TOLERANCE, side="right") + 1
    hi_id = np.searchsorted(marks, yc + LANE_TOLERANCE, side="right") + 1
    i = _first((lane < lo_id) | (lane > hi_id))
    if i is not None:
        region = int(np.searchsorted(marks, yc[i], side="right")) + 1
        raise HighDFormatError(tpath, f"laneId {lane[i]} but the bounding-box centre y = {yc[i]:.2f} m lies in lane "
                               f"region {region}", column="laneId", row=int(order[i]) + 2, track=int(sid[i]),
                               expected=f"laneId {region} from the lane markings {marks.tolist()}")


def _files(root: Path, recording: int) -> dict[str, Path]:
    files = schema.recording_files(root, recording)
    del files["highway"]  # the picture is not needed for conversion
    if not (root / "data").is_dir():
        raise HighDFormatError(root / "data", "folder not found", expected="a HighD root holding data/NN_tracks.csv")
    for path in files.values():
        if not path.is_file():
            raise HighDFormatError(path, "file not found", expected="the HighD file in <root>/data/")
    return files


def _read_meta(files: dict[str, Path]) -> tuple[dict, dict[str, np.ndarray], np.ndarray]:
    meta = _read_recording_meta(files["recordingMeta"])
    mt = _read_csv(files["tracksMeta"], schema.TRACKS_META_COLUMNS)
    m = {c: mt.column(c).to_numpy() for c, k in schema.TRACKS_META_COLUMNS.items() if k != schema.STR}
    classes = mt.column("class").to_numpy(zero_copy_only=False).astype(str)
    _validate_meta(files["tracksMeta"], m, classes)
    return meta, m, classes


def _meta_frame(m: dict[str, np.ndarray], classes: np.ndarray) -> pd.DataFrame:
    import pandas as pd

    mo = np.argsort(m["id"])
    return pd.DataFrame({c: (classes[mo] if c == "class" else m[c][mo]) for c in schema.TRACKS_META_COLUMNS})


def read_meta(root: str | Path, recording: int) -> tuple[dict, dict[str, np.ndarray]]:
    """recordingMeta (dict) and tracksMeta (column -> numpy array, rows sorted by id) of a
    recording, validated on their own: cheap, for planning a conversion before reading tracks."""
    files = _files(Path(root), recording)
    meta, m, classes = _read_meta(files)
    mo = np.argsort(m["id"])
    return meta, {c: (classes[mo] if c == "class" else m[c][mo]) for c in schema.TRACKS_META_COLUMNS}


def read_recording(root: str | Path, recording: int) -> Recording:
    """Read and validate recording ``recording`` under the HighD root ``root``."""
    files = _files(Path(root), recording)
    meta, m, classes = _read_meta(files)
    if meta["id"] != recording:
        raise HighDFormatError(files["recordingMeta"], f"id {meta['id']} in the file of recording {recording:02d}",
                               column="id", row=2, expected=str(recording))
    tt = _read_csv(files["tracks"], schema.TRACKS_COLUMNS).combine_chunks()  # then zero-copy to numpy
    t = {c: tt.column(c).to_numpy() for c in schema.TRACKS_COLUMNS}
    order = _validate_tracks(files["tracks"], t)
    _validate_consistency(files, t, order, m, meta)
    if order is not None:
        t = {c: v[order] for c, v in t.items()}
    import pandas as pd

    tracks = pd.DataFrame(t, copy=False)
    return Recording(recording=recording, tracks=tracks, tracks_meta=_meta_frame(m, classes), meta=meta, files=files)


# --------------------------------------------------------------------------- the reader interface
# (what highd2sumo.convert.convert calls; docs/formats.md, "A new dataset")


def recordings(root: str | Path, wanted: list[int] | None = None) -> list[int]:
    """The recordings to convert: ``wanted`` (each once) or every one found under ``root``."""
    root = Path(root)
    if not (root / "data").is_dir():
        raise NotADirectoryError(f"{root}: no data/ folder; expected a HighD root holding data/NN_tracks.csv")
    recs = list(dict.fromkeys(wanted)) if wanted else schema.list_recordings(root)
    if not recs:
        raise FileNotFoundError(f"{root / 'data'}: no NN_tracks.csv files found")
    return recs


def source_files(root: str | Path, recording: int) -> list[Path]:
    """The files a recording's scenarios are made from (hashed into their manifests)."""
    return [p for k, p in schema.recording_files(Path(root), recording).items() if k != "highway"]


def carriageways(root: str | Path, recording: int) -> dict[int, tuple[int, int]]:
    """Lanes and vehicles of each driving direction, from the meta files alone (cheap)."""
    meta, tracks_meta = read_meta(root, recording)
    return {d: (len(meta["upperLaneMarkings" if d == 1 else "lowerLaneMarkings"]) - 1,
                int((tracks_meta["drivingDirection"] == d).sum())) for d in (1, 2)}


def road_table(rec: Recording, direction: int) -> RoadTable:
    """The vehicles of ``rec`` driving in ``direction``, in the road frame.

    Relies on the reader's guarantees: tracks sorted by (id, frame) with contiguous frames,
    tracksMeta sorted by id with the same ids, so per-vehicle blocks align with its rows.
    """
    t = rec.tracks
    meta = rec.tracks_meta
    upper, lower = rec.upper_markings, rec.lower_markings
    counts = meta["numFrames"].to_numpy()
    row_dir = np.repeat(meta["drivingDirection"].to_numpy(), counts)
    sel = np.flatnonzero(row_dir == direction)  # a take is faster than a boolean mask per column
    vsel = meta["drivingDirection"].to_numpy() == direction
    col = lambda c: t[c].to_numpy().take(sel)  # noqa: E731
    mirror = x_mirror(t["x"].to_numpy(), t["width"].to_numpy()) if direction == 1 else None
    markings = upper if direction == 1 else lower
    frame = RoadFrame(direction, tuple(markings), mirror)
    length = col("width")
    width = col("height")
    road = frame.to_road(col("x"), col("y"), length, width, col("xVelocity"), col("yVelocity"),
                         col("xAcceleration"))
    first_id, _ = lane_id_range(upper, lower, direction)
    speed_limit = float(rec.meta["speedLimit"])
    return RoadTable(
        recording=rec.recording, direction=direction, lanes=len(markings) - 1,
        id=col("id"), frame=col("frame"), x=road["x"], y=road["y"], speed=road["speed"], vy=road["vy"],
        accel=road["accel"], lane=frame.lane_index(col("laneId"), first_id).astype(np.int8),
        length=length, width=width,
        vehicle_class=meta["class"].to_numpy()[vsel].astype(str),
        vehicle_length=meta["width"].to_numpy()[vsel], vehicle_width=meta["height"].to_numpy()[vsel],
        frame_rate=schema.FRAME_RATE, lane_markings=tuple(markings), x_mirror=mirror,
        location_id=int(rec.meta["locationId"]), speed_limit=None if speed_limit < 0 else speed_limit,
    )


def run_validate(args) -> int:
    """``highd2sumo validate --highd DIR [--recordings ...]``: check, print a line per recording."""
    root = Path(args.highd)
    if not (root / "data").is_dir():
        raise NotADirectoryError(f"{root}: no data/ folder; expected a HighD root holding data/NN_tracks.csv")
    recs = args.recordings or schema.list_recordings(root)
    if not recs:
        raise FileNotFoundError(f"{root / 'data'}: no NN_tracks.csv files found")
    bad = 0
    for r in recs:
        try:
            rec = read_recording(root, r)
        except HighDFormatError as exc:
            bad += 1
            print(f"recording {r:02d}: invalid: {exc}", file=sys.stderr)
            continue
        print(f"recording {r:02d}: ok ({len(rec.tracks)} rows, {len(rec.tracks_meta)} tracks, "
              f"{rec.lanes(1)}+{rec.lanes(2)} lanes)")
    if bad:
        print(f"highd2sumo validate: {bad} of {len(recs)} recording(s) invalid", file=sys.stderr)
        return 2
    return 0
