"""``highd2sumo stats DIR``: the statistics of a HighD-format folder that matter here.

Works on any folder in the official layout (real HighD or synthetic). Per
recording and in total: vehicles, truck share, share of truck frames on the
rightmost lane, speed distribution per class (per-vehicle mean speed from
tracksMeta), lane-change share (vehicles with numLaneChanges > 0), lane-change
durations and time/distance headways (rows with a preceding vehicle).

Lane-change duration estimate: around each frame where ``laneId`` changes, the
run of consecutive frames in which the box centre moves towards the new lane
faster than ``LATERAL_THRESHOLD``; runs that touch the start or end of the track
are incomplete and left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from highd2sumo import schema

LATERAL_THRESHOLD = 0.2
"""Lateral speed (m/s) above which a vehicle counts as changing lanes."""
_TRACK_COLUMNS = ["frame", "id", "y", "height", "yVelocity", "dhw", "thw", "precedingId", "laneId"]
_PCTS = (5, 25, 50, 75, 95)


@dataclass
class RecordingStats:
    """Raw per-vehicle and per-event samples of one recording (or of all, pooled)."""

    name: str
    vehicles: int = 0
    trucks: int = 0
    lane_changers: int = 0
    lane_changes: int = 0
    duration: float = 0.0  # recorded time (s)
    truck_rows: int = 0
    truck_rows_right: int = 0
    speed: dict[str, np.ndarray] = field(default_factory=dict)  # class -> per-vehicle mean speed (m/s)
    lc_durations: np.ndarray = field(default_factory=lambda: np.zeros(0))  # s
    visible: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per-vehicle time in view (s)
    traveled: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per-vehicle distance (m)
    dhw: np.ndarray = field(default_factory=lambda: np.zeros(0))  # m
    thw: np.ndarray = field(default_factory=lambda: np.zeros(0))  # s

    @property
    def truck_share(self) -> float:
        return self.trucks / self.vehicles if self.vehicles else float("nan")

    @property
    def flow(self) -> float:
        """Vehicles per hour, both directions."""
        return self.vehicles / self.duration * 3600.0 if self.duration else float("nan")

    @property
    def lane_change_share(self) -> float:
        return self.lane_changers / self.vehicles if self.vehicles else float("nan")

    @property
    def trucks_right_lane(self) -> float:
        return self.truck_rows_right / self.truck_rows if self.truck_rows else float("nan")


def lane_change_durations(tracks: pd.DataFrame, threshold: float = LATERAL_THRESHOLD) -> np.ndarray:
    """Durations (s) of the complete lane changes in a tracks table (see module doc).

    Vectorised: runs of frames moving laterally up / down are labelled once per
    table, and each laneId change picks the run that contains it.
    """
    t = tracks.sort_values(["id", "frame"], kind="stable")
    ids = t["id"].to_numpy()
    lane = t["laneId"].to_numpy()
    vy = t["yVelocity"].to_numpy(float)
    n = len(t)
    if n < 2:
        return np.zeros(0)
    same = np.zeros(n, bool)
    same[1:] = ids[1:] == ids[:-1]
    events = np.flatnonzero(same & (np.append(0, np.diff(lane)) != 0))
    if len(events) == 0:
        return np.zeros(0)
    out = []
    for sign in (1, -1):
        moving = sign * vy > threshold
        run_start = moving & ~(same & np.append(False, moving[:-1]))
        label = np.cumsum(run_start)
        label = np.where(moving, label, 0)
        if label.max() == 0:
            continue
        nxt_same = np.append(same[1:], False)
        run_end = moving & ~(nxt_same & np.append(moving[1:], False))
        first = np.zeros(label.max() + 1, np.int64)
        last = np.zeros(label.max() + 1, np.int64)
        first[label[run_start]] = np.flatnonzero(run_start)
        last[label[run_end]] = np.flatnonzero(run_end)
        # the event row (first frame in the new lane) moves towards increasing y when
        # laneId rises (lane ids count from the top)
        ev = events[np.sign(lane[events] - lane[events - 1]) == sign]
        lab = np.where(label[ev] > 0, label[ev], label[ev - 1])
        ev, lab = ev[lab > 0], lab[lab > 0]
        s, e = first[lab], last[lab]
        complete = same[s] & (e + 1 < n) & (ids[np.minimum(e + 1, n - 1)] == ids[e])
        out.append((e[complete] - s[complete] + 1) / schema.FRAME_RATE)
    return np.concatenate(out) if out else np.zeros(0)


def recording_stats(root: Path, recording: int) -> RecordingStats:
    """Statistics of one recording under ``root`` (a HighD root holding ``data/``)."""
    files = schema.recording_files(root, recording)
    for key in ("tracks", "tracksMeta", "recordingMeta"):
        if not files[key].exists():
            raise FileNotFoundError(f"{files[key]}: missing (stats needs tracks, tracksMeta, recordingMeta)")
    tracks = pd.read_csv(files["tracks"], engine="pyarrow", usecols=_TRACK_COLUMNS)
    meta = pd.read_csv(files["tracksMeta"], engine="pyarrow")
    rec = pd.read_csv(files["recordingMeta"], engine="pyarrow")
    upper = schema.parse_markings(rec["upperLaneMarkings"].iloc[0])
    lower = schema.parse_markings(rec["lowerLaneMarkings"].iloc[0])
    st = RecordingStats(name=f"{recording:02d}")
    st.vehicles = len(meta)
    st.trucks = int((meta["class"] == "Truck").sum())
    st.lane_changers = int((meta["numLaneChanges"] > 0).sum())
    st.lane_changes = int(meta["numLaneChanges"].sum())
    st.duration = float(rec["duration"].iloc[0])
    st.visible = meta["numFrames"].to_numpy(float) / float(rec["frameRate"].iloc[0])
    st.traveled = meta["traveledDistance"].to_numpy(float)
    for cls in schema.CLASSES:
        st.speed[cls] = meta.loc[meta["class"] == cls, "meanXVelocity"].abs().to_numpy(float)
    # rightmost lane in the direction of travel: top lane (laneId 2) for direction 1,
    # bottom lane for direction 2
    right_lane = {1: 2, 2: len(upper) + len(lower)}
    info = meta.set_index("id")
    row_class = info["class"].reindex(tracks["id"]).to_numpy()
    direction = info["drivingDirection"].reindex(tracks["id"]).to_numpy()
    is_truck = row_class == "Truck"
    right = np.where(direction == 1, right_lane[1], right_lane[2])
    st.truck_rows = int(is_truck.sum())
    st.truck_rows_right = int((is_truck & (tracks["laneId"].to_numpy() == right)).sum())
    st.lc_durations = lane_change_durations(tracks)
    has = tracks["precedingId"].to_numpy() > 0
    st.dhw = tracks["dhw"].to_numpy(float)[has]
    st.thw = tracks["thw"].to_numpy(float)[has]
    return st


def pooled(parts: list[RecordingStats]) -> RecordingStats:
    total = RecordingStats(name="total")
    for p in parts:
        total.vehicles += p.vehicles
        total.trucks += p.trucks
        total.lane_changers += p.lane_changers
        total.lane_changes += p.lane_changes
        total.truck_rows += p.truck_rows
        total.truck_rows_right += p.truck_rows_right
        total.duration += p.duration
    for cls in schema.CLASSES:
        total.speed[cls] = np.concatenate([p.speed.get(cls, np.zeros(0)) for p in parts] or [np.zeros(0)])
    total.lc_durations = np.concatenate([p.lc_durations for p in parts] or [np.zeros(0)])
    total.visible = np.concatenate([p.visible for p in parts] or [np.zeros(0)])
    total.traveled = np.concatenate([p.traveled for p in parts] or [np.zeros(0)])
    total.dhw = np.concatenate([p.dhw for p in parts] or [np.zeros(0)])
    total.thw = np.concatenate([p.thw for p in parts] or [np.zeros(0)])
    return total


def summarise(
    root: Path | str, recordings: list[int] | None = None
) -> tuple[list[RecordingStats], RecordingStats]:
    """Per-recording statistics and their pooled total."""
    root = Path(root)
    if not (root / "data").is_dir():
        raise FileNotFoundError(f"{root / 'data'}: no such folder (expected a HighD root holding data/)")
    found = schema.list_recordings(root)
    numbers = found if recordings is None else list(recordings)
    missing = sorted(set(numbers) - set(found))
    if missing:
        raise FileNotFoundError(f"{root / 'data'}: recordings {missing} not found (found {found})")
    if not numbers:
        raise FileNotFoundError(f"{root / 'data'}: no recordings (no NN_tracks.csv)")
    parts = [recording_stats(root, r) for r in numbers]
    return parts, pooled(parts)


# --------------------------------------------------------------------------- tables


def _q(values: np.ndarray, p: float, scale: float = 1.0) -> str:
    return f"{np.percentile(values, p) * scale:.1f}" if len(values) else "-"


def _ms(values: np.ndarray, scale: float = 1.0) -> str:
    if len(values) == 0:
        return "-"
    return f"{values.mean() * scale:.1f} ± {values.std() * scale:.1f}"


def tables(
    parts: list[RecordingStats], total: RecordingStats
) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) of each table."""
    kmh = 3.6
    per_rec = []
    for s in [*parts, total]:
        per_rec.append(
            [
                s.name,
                str(s.vehicles),
                f"{s.flow:.0f}",
                _q(s.visible, 50),
                f"{100 * s.truck_share:.1f}",
                f"{100 * s.trucks_right_lane:.1f}",
                _ms(s.speed.get("Car", np.zeros(0)), kmh),
                _ms(s.speed.get("Truck", np.zeros(0)), kmh),
                f"{100 * s.lane_change_share:.1f}",
                str(s.lane_changes),
                _q(s.lc_durations, 50),
                _q(s.dhw, 50),
                _q(s.thw, 50),
            ]
        )
    header = [
        "rec", "vehicles", "veh/h", "visible s (p50)", "trucks %", "trucks right %", "car km/h", "truck km/h",
        "LC vehicles %", "LCs", "LC s (p50)", "DHW m (p50)", "THW s (p50)",
    ]  # fmt: skip
    speed_rows = []
    for cls in schema.CLASSES:
        v = total.speed.get(cls, np.zeros(0))
        speed_rows.append([cls, str(len(v)), _ms(v, kmh)] + [_q(v, p, kmh) for p in _PCTS])
    dist_header = ["quantity", "n", "mean ± std"] + [f"p{p}" for p in _PCTS]
    other_rows = [
        ["lane-change duration (s)", str(len(total.lc_durations)), _ms(total.lc_durations)]
        + [_q(total.lc_durations, p) for p in _PCTS],
        ["time in view (s)", str(len(total.visible)), _ms(total.visible)]
        + [_q(total.visible, p) for p in _PCTS],
        ["distance travelled (m)", str(len(total.traveled)), _ms(total.traveled)]
        + [_q(total.traveled, p) for p in _PCTS],
        ["distance headway DHW (m)", str(len(total.dhw)), _ms(total.dhw)] + [_q(total.dhw, p) for p in _PCTS],
        ["time headway THW (s)", str(len(total.thw)), _ms(total.thw)] + [_q(total.thw, p) for p in _PCTS],
    ]
    return [
        ("Per recording", header, per_rec),
        ("Speed per class (per-vehicle mean, km/h), all recordings", ["class", *dist_header[1:]], speed_rows),
        ("Lane changes and headways, all recordings", dist_header, other_rows),
    ]


def to_markdown(tabs) -> str:
    out = []
    for title, header, rows in tabs:
        out.append(f"### {title}\n")
        out.append("| " + " | ".join(header) + " |")
        out.append("|" + "|".join("---" for _ in header) + "|")
        out.extend("| " + " | ".join(r) + " |" for r in rows)
        out.append("")
    return "\n".join(out)


def run(args) -> int:
    """``highd2sumo stats DIR [--recordings 1,2] [--markdown FILE]``."""
    from rich.console import Console
    from rich.table import Table

    from highd2sumo.atomic import atomic_file

    parts, total = summarise(args.highd, args.recordings)
    tabs = tables(parts, total)
    console = Console()
    for title, header, rows in tabs:
        table = Table(title=title, show_lines=False)
        for h in header:
            table.add_column(h, justify="right")
        for i, r in enumerate(rows):
            table.add_row(*r, end_section=(title == "Per recording" and i == len(rows) - 2))
        console.print(table)
    if args.markdown:
        with atomic_file(Path(args.markdown)) as fh:
            fh.write(f"Statistics of `{args.highd}` (`highd2sumo stats`)\n\n" + to_markdown(tabs))
        console.print(f"wrote {args.markdown}")
    return 0
