"""A converted scenario (docs/formats.md) loaded into flat numpy arrays for the simulation.

Files are read through ``highd2sumo.scenario_format`` (the one module of the format); this
module checks what the simulation relies on and builds the arrays.

Rows stay in the file's order (by ``frame``, then ``id``); ``offsets[k]`` is the first
row of frame ``first_frame + k``, so one frame's vehicles are a contiguous slice.
Loaded scenarios are cached per process (resets reuse them).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TypeVar

import numpy as np
import pyarrow.parquet as pq
from numpy.typing import NDArray

from highd2sumo import scenario_format
from highd2sumo.errors import ScenarioError

MANOEUVRES = ("LK", "RLC", "LLC")
"""Codes 0, 1, 2 of ``Scenario.manoeuvre``, in the order of pdrl.sim.intention.FEATURE_NAMES."""
TRAJ_COLUMNS = ("frame", "id", "x", "y", "speed", "vy", "lane", "manoeuvre", "ttlc", "class", "length", "width")
VEH_COLUMNS = ("id", "class", "length", "width", "first_frame", "last_frame", "x_first", "x_last", "lane_first")
_G = TypeVar("_G", bound=np.generic)

MANIFEST_KEYS = ("lanes", "first_frame", "last_frame", "stretch", "recording", "direction", "step_length")


@dataclass(frozen=True, eq=False)
class Scenario:
    """One recording and driving direction, ready for the simulation."""

    path: Path
    name: str
    recording: int
    direction: int
    lanes: int
    first_frame: int
    last_frame: int
    stretch: tuple[float, float]
    """[x_min, x_max] of front bumpers seen (m)."""
    # per row (trajectories.parquet)
    frame: NDArray[np.int32]
    vidx: NDArray[np.int32]
    """int32: row -> index into the vehicle arrays."""
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    speed: NDArray[np.float64]
    vy: NDArray[np.float64]
    lane: NDArray[np.int8]
    manoeuvre: NDArray[np.int8]
    """int8 codes into MANOEUVRES."""
    ttlc: NDArray[np.float32]
    offsets: NDArray[np.int64]
    """int64 (num_frames + 1,): rows of frame f are offsets[f - first_frame] : offsets[f - first_frame + 1]."""
    # per vehicle (vehicles.parquet)
    ids: NDArray[np.int64]
    """int64 HighD ids."""
    is_car: NDArray[np.bool_]
    length: NDArray[np.float64]
    width: NDArray[np.float64]
    v_first_frame: NDArray[np.int64]
    v_last_frame: NDArray[np.int64]
    x_first: NDArray[np.float64]
    x_last: NDArray[np.float64]
    lane_first: NDArray[np.int64]
    speed_first: NDArray[np.float64]
    speed_max: NDArray[np.float64]
    """Largest recorded speed (m/s): the desired speed in reactive traffic."""
    angle: NDArray[np.float64]
    """per row: SUMO heading (deg, 90 = +x) from (speed, vy)."""
    sids: tuple[str, ...]
    """per vehicle: the SUMO vehicle id (the HighD id as text)."""

    @property
    def num_frames(self) -> int:
        return self.last_frame - self.first_frame + 1

    def rows(self, frame: int) -> slice:
        k = frame - self.first_frame
        return slice(int(self.offsets[k]), int(self.offsets[k + 1]))

    def index_of(self, hid: int) -> int:
        i = int(np.searchsorted(self.ids, hid))
        if i >= len(self.ids) or self.ids[i] != hid:
            raise KeyError(f"{self.path}: no vehicle with id {hid}")
        return i


def _fail(file: Path, problem: str, column: str | None = None) -> ScenarioError:
    where = f" column '{column}':" if column else ""
    return ScenarioError(f"{file}:{where} {problem}")


def _codes(table: pq.Table, file: Path) -> NDArray[np.int8]:
    col = table.column("manoeuvre").combine_chunks()
    import pyarrow as pa
    import pyarrow.compute as pc

    if not pa.types.is_dictionary(col.type):
        col = pc.dictionary_encode(col)
    names = [str(v) for v in col.dictionary.to_pylist()]
    bad = [n for n in names if n not in MANOEUVRES]
    if bad:
        raise _fail(file, f"unknown values {bad}; expected one of {list(MANOEUVRES)}", "manoeuvre")
    lut = np.array([MANOEUVRES.index(n) for n in names], dtype=np.int8)
    idx = col.indices.to_numpy(zero_copy_only=False)
    return lut[idx] if len(lut) else np.zeros(len(idx), np.int8)


def load_scenario(path: str | Path) -> Scenario:
    """Read one scenario folder; clear ScenarioError naming the file and field when malformed.

    Cached per process by absolute path (a str and a Path of one folder share an entry): the env
    and its intention provider read the same scenario at every reset, and a whole default split
    (24 scenarios, about 10 MB each in memory) stays loaded."""
    return _load_scenario(os.path.abspath(path))


@lru_cache(maxsize=32)
def _load_scenario(name: str) -> Scenario:
    path = Path(name)
    mfile = path / scenario_format.MANIFEST_FILE
    manifest = scenario_format.read_manifest(path, MANIFEST_KEYS)
    if abs(float(manifest["step_length"]) - 0.04) > 1e-9:
        raise _fail(mfile, f"step_length {manifest['step_length']}; expected 0.04", "step_length")
    lanes = int(manifest["lanes"])
    if lanes not in (2, 3):
        raise _fail(mfile, f"lanes {lanes}; expected 2 or 3", "lanes")
    tfile, vfile = path / scenario_format.TRAJECTORIES_FILE, path / scenario_format.VEHICLES_FILE
    t = scenario_format.read_table(tfile, TRAJ_COLUMNS)
    v = scenario_format.read_table(vfile, VEH_COLUMNS)

    ids = v.column("id").to_numpy().astype(np.int64)
    order = np.argsort(ids, kind="stable")
    ids = ids[order]
    if len(ids) and np.any(np.diff(ids) == 0):
        raise _fail(vfile, "duplicate ids", "id")

    def vcol(name: str, dtype: type[_G]) -> NDArray[_G]:
        col: NDArray[_G] = v.column(name).to_numpy(zero_copy_only=False).astype(dtype)[order]
        return col

    first, last = int(manifest["first_frame"]), int(manifest["last_frame"])
    frame = t.column("frame").to_numpy().astype(np.int32)
    tid = t.column("id").to_numpy().astype(np.int64)
    if len(frame) and (np.any(np.diff(frame) < 0) or frame[0] < first or frame[-1] > last):
        raise _fail(tfile, f"frames must be sorted and within [{first}, {last}] (manifest)", "frame")
    vidx = np.searchsorted(ids, tid).astype(np.int32)
    if len(tid) and (np.any(vidx >= len(ids)) or np.any(ids[np.minimum(vidx, len(ids) - 1)] != tid)):
        raise _fail(tfile, f"ids not listed in {vfile.name}", "id")
    same = np.diff(frame) == 0
    if np.any(same & (np.diff(tid) <= 0)):
        raise _fail(tfile, "rows of one frame must be sorted by id, each id once", "id")
    offsets = np.searchsorted(frame, np.arange(first, last + 2), side="left").astype(np.int64)
    speed = t.column("speed").to_numpy().astype(np.float64)
    speed_max = np.zeros(len(ids))
    if len(tid):
        np.maximum.at(speed_max, vidx, speed)
    cls = v.column("class").to_pylist()
    is_car = np.array([str(c) == "Car" for c in cls], dtype=bool)[order]
    return Scenario(
        path=path,
        name=path.name,
        recording=int(manifest["recording"]),
        direction=int(manifest["direction"]),
        lanes=lanes,
        first_frame=first,
        last_frame=last,
        stretch=(float(manifest["stretch"][0]), float(manifest["stretch"][1])),
        frame=frame,
        vidx=vidx,
        x=t.column("x").to_numpy().astype(np.float64),
        y=t.column("y").to_numpy().astype(np.float64),
        speed=speed,
        vy=t.column("vy").to_numpy().astype(np.float64),
        lane=t.column("lane").to_numpy().astype(np.int8),
        manoeuvre=_codes(t, tfile),
        ttlc=t.column("ttlc").to_numpy(zero_copy_only=False).astype(np.float32),
        offsets=offsets,
        ids=ids,
        is_car=is_car,
        length=vcol("length", np.float64),
        width=vcol("width", np.float64),
        v_first_frame=vcol("first_frame", np.int64),
        v_last_frame=vcol("last_frame", np.int64),
        x_first=vcol("x_first", np.float64),
        x_last=vcol("x_last", np.float64),
        lane_first=vcol("lane_first", np.int64),
        speed_first=speed[_first_rows(vidx, len(ids))] if len(tid) else np.zeros(len(ids)),
        speed_max=speed_max,
        angle=90.0 - np.degrees(np.arctan2(t.column("vy").to_numpy().astype(np.float64), np.maximum(speed, 0.1))),
        sids=tuple(str(int(i)) for i in ids),
    )


def _first_rows(vidx: NDArray[np.int32], n: int) -> NDArray[np.int64]:
    """Row of each vehicle's first frame (rows are frame-ordered, so the smallest row)."""
    first = np.full(n, len(vidx), dtype=np.int64)
    np.minimum.at(first, vidx, np.arange(len(vidx)))
    return np.minimum(first, len(vidx) - 1)


def ego_candidates(scn: Scenario, margin: float) -> NDArray[np.intp]:
    """Vehicle indices that can be the ego: cars seen from within ``margin`` (m) of the stretch start
    to within ``margin`` of its end."""
    lo, hi = scn.stretch
    ok = scn.is_car & (scn.x_first <= lo + margin) & (scn.x_last >= hi - margin)
    ok &= scn.v_last_frame > scn.v_first_frame
    return np.flatnonzero(ok)


@dataclass(frozen=True)
class IndexEntry:
    name: str
    recording: int
    direction: int
    path: Path


def read_index(scenario_dir: str | Path) -> list[IndexEntry]:
    """The scenarios listed in ``scenario_dir/index.json``; a clear error when it is missing."""
    d = Path(scenario_dir)
    f = d / scenario_format.INDEX_FILE
    if not f.exists():
        raise FileNotFoundError(
            f"no converted scenarios at {d} ({f.name} missing): run `make convert-highd` "
            "(or set PDRL_ROOT to the folder that holds data/scenarios)"
        )
    return [IndexEntry(str(it["name"]), int(it["recording"]), int(it["direction"]), d / str(it["name"]))
            for it in scenario_format.read_index(d)]
