"""The converted-scenario format (docs/formats.md, "A converted scenario"): write and read it.

One scenario folder ``OUT/NN-dD/`` per recording and driving direction, written by
:func:`write_scenario` from a :class:`highd2sumo.roadframe.RoadTable` (whatever the dataset),
and ``OUT/index.json`` (:func:`write_index`) listing the folders. Every writer of the format
(the converter, ``pdrl.predictor.toytraffic``, ``pdrl.sim.scenes``, the test helpers) goes
through this module, and every reader (the env's ``pdrl.sim.scenario``, the tests) reads
through :func:`read_index`, :func:`read_manifest` and :func:`read_table`.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from highd2sumo.atomic import atomic_file
from highd2sumo.errors import ScenarioError

if TYPE_CHECKING:
    import pyarrow as pa

    from highd2sumo.roadframe import RoadTable

FORMAT_VERSION = 1
"""The format written and read here (manifest and index ``format_version``)."""
INDEX_FILE = "index.json"
MANIFEST_FILE = "manifest.json"
TRAJECTORIES_FILE = "trajectories.parquet"
VEHICLES_FILE = "vehicles.parquet"
ROUTES_FILE = "routes.rou.xml"
NETWORK_FILE = "network.net.xml"
SUMOCFG_FILE = "scenario.sumocfg"
SCENARIO_FILES = (TRAJECTORIES_FILE, VEHICLES_FILE, ROUTES_FILE, NETWORK_FILE, SUMOCFG_FILE, MANIFEST_FILE)
"""The files of a complete scenario folder."""
CLASSES = ("Car", "Truck")
"""Values of the ``class`` columns."""


def scenario_name(recording: int, direction: int) -> str:
    return f"{recording:02d}-d{direction}"


def sumo_version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("eclipse-sumo")
    except importlib.metadata.PackageNotFoundError:
        import sumo

        return sumo.__version__


def index_entry(name: str, manifest: dict) -> dict:
    return {
        "name": name,
        "recording": manifest["recording"],
        "direction": manifest["direction"],
        "lanes": manifest["lanes"],
        "vehicles": manifest["num_vehicles"],
        "frames": manifest["num_frames"],
    }


# --------------------------------------------------------------------------- writing


def write_scenario(folder: str | Path, table: RoadTable, *, converter_version: str, sources: dict[str, str],
                   first_frame: int | None = None, last_frame: int | None = None,
                   stretch: tuple[float, float] | None = None) -> dict:
    """Write the six files of one scenario into ``folder`` (created); return its manifest.

    Labels (``manoeuvre``, ``ttlc``) and the per-vehicle table are derived here from the
    table's lanes and rows. ``first_frame``, ``last_frame`` and ``stretch`` default to those of
    the rows (crafted scenes may claim a longer span).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    import sumo_net
    from highd2sumo import labels, sumo_files

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t = table
    ids, frames, lane = np.asarray(t.id), np.asarray(t.frame), np.asarray(t.lane).astype(np.int8, copy=False)
    n = ids.size
    code, ttlc = labels.label(ids, lane, t.frame_rate)
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]]) if n else np.zeros(0, np.int64)
    v_counts = np.diff(np.append(starts, n)).astype(np.int64)
    lasts = starts + v_counts - 1
    v_ids = ids[starts]
    v_class = np.asarray(t.vehicle_class).astype(str)
    is_truck = v_class == "Truck"
    class_row = np.repeat(is_truck, v_counts).astype(np.int8)
    change = np.zeros(n, dtype=np.int64)
    change[1:] = (lane[1:] != lane[:-1]) & (ids[1:] == ids[:-1])
    first = int(frames[starts].min()) if n else 1
    last = int(frames[lasts].max()) if n else 1
    first = first if first_frame is None else int(first_frame)
    last = last if last_frame is None else int(last_frame)
    v_length, v_width = np.asarray(t.vehicle_length), np.asarray(t.vehicle_width)
    x, speed = np.asarray(t.x, np.float64), np.asarray(t.speed, np.float64)
    vehicles = pa.table({
        "id": pa.array(v_ids.astype(np.int32)),
        "class": pa.DictionaryArray.from_arrays(pa.array(is_truck.astype(np.int8)), pa.array(list(CLASSES))),
        "length": pa.array(v_length.astype(np.float32)),
        "width": pa.array(v_width.astype(np.float32)),
        "first_frame": pa.array(frames[starts].astype(np.int32)),
        "last_frame": pa.array(frames[lasts].astype(np.int32)),
        "x_first": pa.array(x[starts]),
        "x_last": pa.array(x[lasts]),
        "lane_first": pa.array(lane[starts]),
        "lane_last": pa.array(lane[lasts]),
        "speed_first": pa.array(speed[starts].astype(np.float32)),
        "speed_mean": pa.array((np.add.reduceat(speed, starts) / v_counts if n else np.zeros(0)).astype(np.float32)),
        "num_lane_changes": pa.array((np.add.reduceat(change, starts) if n else np.zeros(0)).astype(np.int32)),
    })

    # rows by (frame, id): a stable sort on frame keeps the id order within a frame
    order = np.argsort(frames, kind="stable")
    dict_str = lambda codes, names: pa.DictionaryArray.from_arrays(  # noqa: E731
        pa.array(codes[order]), pa.array(list(names)))
    trajectories = pa.table({
        "frame": pa.array(frames[order].astype(np.int32)),
        "id": pa.array(ids[order].astype(np.int32)),
        "x": pa.array(x[order]),
        "y": pa.array(np.asarray(t.y, np.float64)[order]),
        "speed": pa.array(speed[order].astype(np.float32)),
        "vy": pa.array(np.asarray(t.vy)[order].astype(np.float32)),
        "accel": pa.array(np.asarray(t.accel)[order].astype(np.float32)),
        "lane": pa.array(lane[order]),
        "manoeuvre": dict_str(code, labels.MANOEUVRES),
        "ttlc": pa.array(ttlc[order]),
        "class": dict_str(class_row, CLASSES),
        "length": pa.array(np.asarray(t.length)[order].astype(np.float32)),
        "width": pa.array(np.asarray(t.width)[order].astype(np.float32)),
    })
    # dictionary pages only for the label/class columns: dictionary-encoding floats doubles the write;
    # statistics only where readers filter (frame, id, lane): float statistics cost a third of the write
    pq.write_table(trajectories, folder / TRAJECTORIES_FILE, compression="snappy",
                   use_dictionary=["manoeuvre", "class", "lane"], write_statistics=["frame", "id", "lane"])
    pq.write_table(vehicles, folder / VEHICLES_FILE, compression="snappy", use_dictionary=["class"])

    step = sumo_files.STEP_LENGTH
    sumo_files.write_text(folder / ROUTES_FILE, sumo_files.routes_xml(
        v_ids, v_class, v_length, v_width, (frames[starts] - first) * step, lane[starts], x[starts],
        speed[starts], lanes=t.lanes))
    shutil.copyfile(sumo_net.net_path(t.lanes), folder / NETWORK_FILE)
    sumo_files.write_text(folder / SUMOCFG_FILE, sumo_files.sumocfg_xml())
    if stretch is None:
        stretch = (float(x.min()), float(x.max())) if n else (0.0, 0.0)
    manifest = {
        "format_version": FORMAT_VERSION,
        "converter_version": converter_version,
        "sumo_version": sumo_version(),
        "recording": int(t.recording),
        "direction": int(t.direction),
        "location_id": int(t.location_id),
        "frame_rate": int(t.frame_rate),
        "step_length": step,
        "lanes": int(t.lanes),
        "num_vehicles": int(v_ids.size),
        "num_frames": last - first + 1,
        "first_frame": first,
        "last_frame": last,
        "x_mirror": t.x_mirror,
        "stretch": [float(stretch[0]), float(stretch[1])],
        "lane_markings": list(t.lane_markings) or [sumo_net.LANE_WIDTH * k for k in range(t.lanes + 1)],
        "lane_width": sumo_net.LANE_WIDTH,
        "speed_limit": t.speed_limit,
        "sources": sources,
    }
    (folder / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _read_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def write_index(out: str | Path) -> list[dict]:
    """(Re)write ``OUT/index.json`` from the manifests of the scenario folders in ``out``."""
    entries = []
    for m in sorted(Path(out).glob(f"*/{MANIFEST_FILE}")):
        manifest = _read_json(m)
        if manifest is not None and not m.parent.name.startswith("."):
            entries.append(index_entry(m.parent.name, manifest))
    with atomic_file(Path(out) / INDEX_FILE) as fh:
        json.dump({"format_version": FORMAT_VERSION, "scenarios": entries}, fh, indent=2)
        fh.write("\n")
    return entries


# --------------------------------------------------------------------------- reading


def read_index(out: str | Path) -> list[dict]:
    """The scenarios listed in ``OUT/index.json`` (name, recording, direction, lanes, vehicles, frames).

    A ScenarioError when it is missing or malformed, or an entry lacks name, recording or direction.
    """
    path = Path(out) / INDEX_FILE
    if not path.is_file():
        raise ScenarioError(f"{path}: not found; run `highd2sumo convert --out {out}` first")
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:
        raise ScenarioError(f"{path}: malformed ({exc}); expected the index written by highd2sumo convert") from None
    items = data["scenarios"] if isinstance(data, dict) and "scenarios" in data else data
    if not isinstance(items, list):  # a bare list: hand-written or older indexes
        raise ScenarioError(f"{path}: expected a list of scenarios (or {{'scenarios': [...]}})")
    for i, it in enumerate(items):
        try:
            str(it["name"]), int(it["recording"]), int(it["direction"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ScenarioError(f"{path}: entry {i}: needs name, recording, direction ({exc})") from None
    return items


def read_manifest(folder: str | Path, keys: tuple[str, ...] = ()) -> dict:
    """A scenario's ``manifest.json``, of this format version, holding ``keys``."""
    path = Path(folder) / MANIFEST_FILE
    if not path.is_file():
        raise ScenarioError(f"{path}: missing; expected a converted scenario folder (docs/formats.md)")
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:
        raise ScenarioError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format_version") != FORMAT_VERSION:
        got = data.get("format_version") if isinstance(data, dict) else None
        raise ScenarioError(f"{path}: format_version {got}, expected {FORMAT_VERSION}")
    for key in keys:
        if key not in data:
            raise ScenarioError(f"{path}: missing key '{key}'")
    return data


def read_table(file: str | Path, columns: tuple[str, ...]) -> pa.Table:
    """A scenario's Parquet file (all its columns), checked to hold ``columns``."""
    import pyarrow.parquet as pq

    file = Path(file)
    if not file.exists():
        raise ScenarioError(f"{file}: missing; expected a converted scenario folder (docs/formats.md)")
    table = pq.read_table(file)
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise ScenarioError(f"{file}: missing columns {missing}; expected {list(columns)}")
    return table
