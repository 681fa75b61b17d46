"""HighD recordings -> SUMO scenarios (docs/formats.md, "A converted scenario").

``convert(highd_root, out, ...)`` writes one folder per recording and driving direction,
``OUT/NN-dD/``, then ``OUT/index.json`` and ``OUT/conversion-report.json``. A run is all
or nothing: every scenario is built in a temporary folder and all are renamed into place
only when the whole run succeeded (with ``skip_invalid``, invalid recordings are left out
instead of stopping the run). Re-running is idempotent: a complete scenario whose manifest has
the same source hashes and converter version is left alone ("up to date"); any other
existing scenario is an error unless ``force``, which rebuilds every scenario it converts.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

import highd2sumo
import sumo_net
from highd2sumo import labels, schema, sumo_files
from highd2sumo.atomic import atomic_dir, atomic_file
from highd2sumo.errors import HighDFormatError
from highd2sumo.reader import Recording, lane_id_range, read_meta, read_recording
from highd2sumo.roadframe import RoadFrame, x_mirror

FORMAT_VERSION = 1
INDEX_FILE = "index.json"
REPORT_FILE = "conversion-report.json"
MANIFEST_FILE = "manifest.json"
TWO_LANE_CHOICES = ("convert", "skip")
SCENARIO_FILES = ("trajectories.parquet", "vehicles.parquet", "routes.rou.xml", "network.net.xml",
                  "scenario.sumocfg", MANIFEST_FILE)


@dataclass
class Report:
    """What a conversion run did."""

    converted: list[str] = field(default_factory=list)
    """Scenario names written in this run."""
    up_to_date: list[str] = field(default_factory=list)
    """Scenario names already present from the same sources and converter version."""
    skipped: list[dict] = field(default_factory=list)
    """``{"recording", "direction" (None: the whole recording), "reason"}``."""

    @property
    def invalid(self) -> list[dict]:
        return [s for s in self.skipped if s["direction"] is None]

    def to_dict(self) -> dict:
        return asdict(self)


def scenario_name(recording: int, direction: int) -> str:
    return f"{recording:02d}-d{direction}"


def sumo_version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("eclipse-sumo")
    except importlib.metadata.PackageNotFoundError:
        import sumo

        return sumo.__version__


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 22):
            h.update(chunk)
    return h.hexdigest()


def _read_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


# --------------------------------------------------------------------------- one scenario


def build_scenario(rec: Recording, direction: int, folder: Path, sources: dict[str, str]) -> dict:
    """Write the scenario of ``direction`` of ``rec`` into ``folder``; return its index entry.

    Relies on the reader's guarantees: tracks sorted by (id, frame) with contiguous frames,
    tracksMeta sorted by id with the same ids, so per-vehicle blocks align with its rows.
    """
    import pyarrow.parquet as pq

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
    ids = col("id")
    frames = col("frame")
    length = col("width")
    width = col("height")
    road = frame.to_road(col("x"), col("y"), length, width, col("xVelocity"), col("yVelocity"),
                         col("xAcceleration"))
    first_id, _ = lane_id_range(upper, lower, direction)
    lane = frame.lane_index(col("laneId"), first_id).astype(np.int8)
    code, ttlc = labels.label(ids, lane, schema.FRAME_RATE)

    # per vehicle (rows are sorted by id, frame)
    v_ids = meta["id"].to_numpy()[vsel]
    v_counts = counts[vsel]
    starts = np.r_[0, np.cumsum(v_counts)[:-1]]
    lasts = starts + v_counts - 1
    v_class = meta["class"].to_numpy()[vsel].astype(str)
    is_truck = v_class == "Truck"
    class_row = np.repeat(is_truck, v_counts).astype(np.int8)
    change = np.zeros(ids.size, dtype=np.int64)
    change[1:] = (lane[1:] != lane[:-1]) & (ids[1:] == ids[:-1])
    first_frame = int(frames[starts].min())
    last_frame = int(frames[lasts].max())
    vehicles = pa.table({
        "id": pa.array(v_ids.astype(np.int32)),
        "class": pa.DictionaryArray.from_arrays(pa.array(is_truck.astype(np.int8)), pa.array(list(schema.CLASSES))),
        "length": pa.array(meta["width"].to_numpy()[vsel].astype(np.float32)),
        "width": pa.array(meta["height"].to_numpy()[vsel].astype(np.float32)),
        "first_frame": pa.array(frames[starts].astype(np.int32)),
        "last_frame": pa.array(frames[lasts].astype(np.int32)),
        "x_first": pa.array(road["x"][starts]),
        "x_last": pa.array(road["x"][lasts]),
        "lane_first": pa.array(lane[starts]),
        "lane_last": pa.array(lane[lasts]),
        "speed_first": pa.array(road["speed"][starts].astype(np.float32)),
        "speed_mean": pa.array((np.add.reduceat(road["speed"], starts) / v_counts).astype(np.float32)),
        "num_lane_changes": pa.array(np.add.reduceat(change, starts).astype(np.int32)),
    })

    # rows by (frame, id): a stable sort on frame keeps the id order within a frame
    order = np.argsort(frames, kind="stable")
    dict_str = lambda codes, names: pa.DictionaryArray.from_arrays(  # noqa: E731
        pa.array(codes[order]), pa.array(list(names)))
    trajectories = pa.table({
        "frame": pa.array(frames[order].astype(np.int32)),
        "id": pa.array(ids[order].astype(np.int32)),
        "x": pa.array(road["x"][order]),
        "y": pa.array(road["y"][order]),
        "speed": pa.array(road["speed"][order].astype(np.float32)),
        "vy": pa.array(road["vy"][order].astype(np.float32)),
        "accel": pa.array(road["accel"][order].astype(np.float32)),
        "lane": pa.array(lane[order]),
        "manoeuvre": dict_str(code, labels.MANOEUVRES),
        "ttlc": pa.array(ttlc[order]),
        "class": dict_str(class_row, schema.CLASSES),
        "length": pa.array(length[order].astype(np.float32)),
        "width": pa.array(width[order].astype(np.float32)),
    })
    # dictionary pages only for the label/class columns: dictionary-encoding floats doubles the write;
    # statistics only where readers filter (frame, id, lane): float statistics cost a third of the write
    pq.write_table(trajectories, folder / "trajectories.parquet", compression="snappy",
                   use_dictionary=["manoeuvre", "class", "lane"], write_statistics=["frame", "id", "lane"])
    pq.write_table(vehicles, folder / "vehicles.parquet", compression="snappy", use_dictionary=["class"])

    step = sumo_files.STEP_LENGTH
    lanes = len(markings) - 1
    sumo_files.write_text(folder / "routes.rou.xml", sumo_files.routes_xml(
        v_ids, v_class, meta["width"].to_numpy()[vsel], meta["height"].to_numpy()[vsel],
        (frames[starts] - first_frame) * step, lane[starts], road["x"][starts], road["speed"][starts],
        lanes=lanes))
    shutil.copyfile(sumo_net.net_path(lanes), folder / "network.net.xml")
    sumo_files.write_text(folder / "scenario.sumocfg", sumo_files.sumocfg_xml())
    speed_limit = float(rec.meta["speedLimit"])
    manifest = {
        "format_version": FORMAT_VERSION,
        "converter_version": highd2sumo.__version__,
        "sumo_version": sumo_version(),
        "recording": rec.recording,
        "direction": direction,
        "location_id": int(rec.meta["locationId"]),
        "frame_rate": schema.FRAME_RATE,
        "step_length": step,
        "lanes": lanes,
        "num_vehicles": int(v_ids.size),
        "num_frames": last_frame - first_frame + 1,
        "first_frame": first_frame,
        "last_frame": last_frame,
        "x_mirror": mirror,
        "stretch": [float(road["x"].min()), float(road["x"].max())],
        "lane_markings": list(markings),
        "lane_width": sumo_net.LANE_WIDTH,
        "speed_limit": None if speed_limit < 0 else speed_limit,
        "sources": sources,
    }
    (folder / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2) + "\n")
    return index_entry(scenario_name(rec.recording, direction), manifest)


def index_entry(name: str, manifest: dict) -> dict:
    return {
        "name": name,
        "recording": manifest["recording"],
        "direction": manifest["direction"],
        "lanes": manifest["lanes"],
        "vehicles": manifest["num_vehicles"],
        "frames": manifest["num_frames"],
    }


# --------------------------------------------------------------------------- a run


def _plan(meta: dict, tracks_meta: dict, recording: int, two_lane: str, report: Report) -> list[int]:
    """Directions of a recording to convert; the others go to the report with a reason."""
    todo = []
    for d in (1, 2):
        lanes = len(meta["upperLaneMarkings" if d == 1 else "lowerLaneMarkings"]) - 1
        n = int((tracks_meta["drivingDirection"] == d).sum())
        reason = None
        if lanes not in sumo_net.LANE_COUNTS:
            reason = f"{lanes} lanes: only {' or '.join(map(str, sumo_net.LANE_COUNTS))} lanes per direction are supported"
        elif lanes == 2 and two_lane == "skip":
            reason = "2 lanes, skipped (--two-lane skip)"
        elif n == 0:
            reason = "no vehicles in this direction"
        if reason:
            report.skipped.append({"recording": recording, "direction": d, "reason": reason})
        else:
            todo.append(d)
    return todo


def _source_hashes(rec_files: dict[str, Path]) -> dict[str, str]:
    return {p.name: sha256(p) for k, p in rec_files.items() if k != "highway"}


def write_index(out: Path) -> list[dict]:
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


def convert(highd_root, out, recordings=None, force: bool = False, skip_invalid: bool = False,
            two_lane: str = "convert", progress: bool = False) -> Report:
    """Convert recordings of a HighD root into scenarios under ``out``; see the module docstring.

    Raises HighDFormatError (invalid input, unless ``skip_invalid``), FileExistsError (a
    scenario from other sources without ``force``), NotADirectoryError / FileNotFoundError.
    On any error nothing of this run is left in ``out``.
    """
    root, out = Path(highd_root), Path(out)
    if two_lane not in TWO_LANE_CHOICES:
        raise ValueError(f"two_lane must be one of {TWO_LANE_CHOICES}, got {two_lane!r}")
    if not (root / "data").is_dir():
        raise NotADirectoryError(f"{root}: no data/ folder; expected a HighD root holding data/NN_tracks.csv")
    recs = list(dict.fromkeys(recordings)) if recordings else schema.list_recordings(root)
    if not recs:
        raise FileNotFoundError(f"{root / 'data'}: no NN_tracks.csv files found")
    created = [p for p in [out, *out.parents] if not p.exists()]
    report = Report()
    try:
        with contextlib.ExitStack() as stack, ThreadPoolExecutor(2) as pool:
            it: Iterable[int] = recs
            if progress:
                from tqdm import tqdm

                it = tqdm(recs, desc="convert", unit="rec")
            for r in it:
                try:
                    meta, tracks_meta = read_meta(root, r)
                    todo = _plan(meta, tracks_meta, r, two_lane, report)
                    # hash in a thread (hashlib releases the GIL) while the tracks are read,
                    # unless an existing scenario needs the hashes first
                    hashing = pool.submit(_source_hashes, schema.recording_files(root, r))
                    build = []
                    for d in todo:
                        name = scenario_name(r, d)
                        target = out / name
                        if target.exists() and not force:
                            old = _read_json(target / MANIFEST_FILE) or {}
                            sources = hashing.result()
                            complete = all((target / f).is_file() for f in SCENARIO_FILES)
                            if (complete and old.get("sources") == sources
                                    and old.get("converter_version") == highd2sumo.__version__):
                                report.up_to_date.append(name)
                                continue
                            raise FileExistsError(
                                f"{target} exists and was converted from other sources, by another "
                                f"converter version, or is incomplete; pass --force to overwrite it")
                        build.append(d)
                    if not build:
                        continue
                    rec = read_recording(root, r)
                    sources = hashing.result()
                except HighDFormatError as exc:
                    if not skip_invalid:
                        raise
                    report.skipped = [s for s in report.skipped if s["recording"] != r]
                    report.skipped.append({"recording": r, "direction": None, "reason": str(exc)})
                    continue
                # the directions in parallel threads (numpy, Arrow and Parquet release the GIL)
                jobs = []
                for d in build:
                    tmp = stack.enter_context(atomic_dir(out / scenario_name(r, d), force=True))
                    os.chmod(tmp, 0o755)  # mkdtemp makes it private
                    jobs.append(pool.submit(build_scenario, rec, d, tmp, sources))
                for d, job in zip(build, jobs, strict=True):
                    job.result()
                    report.converted.append(scenario_name(r, d))
        write_index(out)
        with atomic_file(out / REPORT_FILE) as fh:
            json.dump(report.to_dict(), fh, indent=2)
            fh.write("\n")
    except BaseException:
        for p in created:  # remove folders this run created, if it left them empty
            with contextlib.suppress(OSError):
                p.rmdir()
        raise
    return report


def run(args) -> int:
    """``highd2sumo convert``: exit 0 when something was converted or up to date, 2 otherwise."""
    report = convert(args.highd, args.out, recordings=args.recordings, force=args.force,
                     skip_invalid=args.skip_invalid, two_lane=args.two_lane, progress=True)
    for name in report.converted:
        print(f"converted   {name}")
    for name in report.up_to_date:
        print(f"up to date  {name}")
    for s in report.skipped:
        what = f"{s['recording']:02d}" + ("" if s["direction"] is None else f"-d{s['direction']}")
        print(f"skipped     {what}: {s['reason']}")
    print(f"report: {Path(args.out) / REPORT_FILE}")
    if not report.converted and not report.up_to_date and report.invalid:
        print("highd2sumo convert: error: no valid recording to convert", file=sys.stderr)
        return 2
    return 0
