"""Dataset recordings (HighD by default) -> SUMO scenarios (docs/formats.md, "A converted scenario").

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
import sys
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import highd2sumo
import sumo_net
from highd2sumo.atomic import atomic_dir, atomic_file
from highd2sumo.errors import DatasetFormatError, ScenarioError
from highd2sumo.readers import highd
from highd2sumo.roadframe import RoadTable
from highd2sumo.scenario_format import (
    SCENARIO_FILES,
    index_entry,
    read_manifest,
    scenario_name,
    write_index,
    write_scenario,
)

REPORT_FILE = "conversion-report.json"
TWO_LANE_CHOICES = ("convert", "skip")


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


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 22):
            h.update(chunk)
    return h.hexdigest()


# --------------------------------------------------------------------------- one scenario


def build_scenario(table: RoadTable, folder: Path, sources: dict[str, str]) -> dict:
    """Write the scenario of one road-frame table (any dataset) into ``folder``; return its index entry."""
    manifest = write_scenario(folder, table, converter_version=highd2sumo.__version__, sources=sources)
    return index_entry(scenario_name(table.recording, table.direction), manifest)


def _build(reader, rec, direction: int, folder: Path, sources: dict[str, str]) -> dict:
    return build_scenario(reader.road_table(rec, direction), folder, sources)


# --------------------------------------------------------------------------- a run


def _plan(directions: dict[int, tuple[int, int]], recording: int, two_lane: str, report: Report) -> list[int]:
    """Directions of a recording to convert (``directions``: direction -> (lanes, vehicles)); the
    others go to the report with a reason."""
    todo = []
    for d, (lanes, n) in directions.items():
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


def _source_hashes(files: list[Path]) -> dict[str, str]:
    return {p.name: sha256(p) for p in files}


def convert(highd_root, out, recordings=None, force: bool = False, skip_invalid: bool = False,
            two_lane: str = "convert", progress: bool = False, reader=highd) -> Report:
    """Convert recordings of a dataset root into scenarios under ``out``; see the module docstring.

    ``reader``: the dataset's reader module (``highd2sumo.readers.highd``; the functions
    ``recordings``, ``source_files``, ``carriageways``, ``read_recording``, ``road_table``).
    Raises the reader's DatasetFormatError (invalid input, unless ``skip_invalid``),
    FileExistsError (a scenario from other sources without ``force``), NotADirectoryError /
    FileNotFoundError. On any error nothing of this run is left in ``out``.
    """
    root, out = Path(highd_root), Path(out)
    if two_lane not in TWO_LANE_CHOICES:
        raise ValueError(f"two_lane must be one of {TWO_LANE_CHOICES}, got {two_lane!r}")
    recs = reader.recordings(root, recordings)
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
                    todo = _plan(reader.carriageways(root, r), r, two_lane, report)
                    # hash in a thread (hashlib releases the GIL) while the tracks are read,
                    # unless an existing scenario needs the hashes first
                    hashing = pool.submit(_source_hashes, reader.source_files(root, r))
                    build = []
                    for d in todo:
                        name = scenario_name(r, d)
                        target = out / name
                        if target.exists() and not force:
                            try:
                                old = read_manifest(target)
                            except ScenarioError:  # missing, unreadable or of another format: rebuilt with --force
                                old = {}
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
                    rec = reader.read_recording(root, r)
                    sources = hashing.result()
                except DatasetFormatError as exc:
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
                    jobs.append(pool.submit(_build, reader, rec, d, tmp, sources))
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
