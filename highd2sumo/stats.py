"""``highd2sumo stats DIR``: the statistics of a HighD-format folder that matter here.

Works on any folder in the official layout (real HighD or synthetic). Per
recording and in total: vehicles, truck share, share of truck frames on the
rightmost lane, speed distribution per class (per-vehicle mean speed from
tracksMeta), lane-change share (vehicles with numLaneChanges > 0), lane-change
durations and time/distance headways (rows with a preceding vehicle), and lane use:
per carriageway and 5-minute interval, each lane's share of the vehicles passing the
stretch's middle, its flow and its highest 1-minute flow, by flow class (the pattern
of keep-right motorways: the left lane's share grows with flow). The traffic-flow
table (capacity, critical density, congested waves) comes from
:mod:`highd2sumo.traffic_flow`; ``--figure`` draws its fundamental diagram.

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

from highd2sumo import schema, traffic_flow

LATERAL_THRESHOLD = 0.2
"""Lateral speed (m/s) above which a vehicle counts as changing lanes."""
_TRACK_COLUMNS = [
    "frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity", "dhw", "thw",
    "precedingId", "followingId", "laneId",
]  # fmt: skip
INTERVAL = 300.0
"""Counting interval (s) of the lane shares: 5 minutes, as in loop-detector lane-use studies."""
MINUTE = 60.0
"""Short counting interval (s) of the lane flows."""
FLOW_CLASSES = (0.0, 600.0, 900.0, 1200.0, 1500.0, float("inf"))
"""Class bounds (veh/h/lane) of an interval's mean flow per lane, for the lane-share table."""
THW_BIN = 0.1
"""Bin width (s) of the THW histograms whose mode is reported."""
SPEED_BIN = 5.0
"""Bin width (km/h) of the per-vehicle speed histograms whose mode is reported."""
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
    cut_thw: np.ndarray = field(default_factory=lambda: np.zeros(0))  # new-follower THW per lane change (s)
    cut_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the follower's speed then (m/s)
    cut_left: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # the change was to the left
    lane_speed_sum: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per lane from the right (m/s)
    lane_rows: np.ndarray = field(default_factory=lambda: np.zeros(0))  # frames per lane from the right
    lane_use: pd.DataFrame = field(default_factory=lambda: pd.DataFrame())  # see lane_intervals()
    flow_cells: pd.DataFrame = field(default_factory=lambda: pd.DataFrame())  # see traffic_flow.edie_cells()
    waves: pd.DataFrame = field(default_factory=lambda: pd.DataFrame())  # see traffic_flow.find_waves()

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


def histogram_mode(values: np.ndarray, width: float) -> float:
    """Centre of the most populated bin ``[k * width, (k + 1) * width)`` (NaN if empty)."""
    values = np.asarray(values, float)
    if len(values) == 0:
        return float("nan")
    k = np.floor(values / width + 1e-9).astype(np.int64)
    ks, counts = np.unique(k, return_counts=True)
    return float((ks[np.argmax(counts)] + 0.5) * width)


def share_below(values: np.ndarray, limit: float) -> float:
    """Share of ``values`` strictly below ``limit`` (NaN if empty)."""
    values = np.asarray(values, float)
    return float((values < limit).mean()) if len(values) else float("nan")


def lanes_from_right(lane_id: np.ndarray, direction: np.ndarray, n_upper: int, n_lower: int) -> np.ndarray:
    """Lane index counted from the right in the direction of travel (0 = rightmost).

    ``n_upper`` / ``n_lower``: number of markings of each carriageway. Direction 1
    (upper, drives -x) has its rightmost lane at the top (laneId 2); direction 2
    (lower) at the bottom (laneId n_upper + n_lower).
    """
    return np.where(direction == 1, lane_id - 2, n_upper + n_lower - lane_id)


def new_follower_headways(tracks: pd.DataFrame, direction: dict[int, int] | pd.Series):
    """(thw, follower speed, to the left) of every lane change with a follower in the new lane.

    See the module doc: first frame in the new lane, gap from the changer's rear to
    the follower's front over the follower's |xVelocity|.
    """
    t = tracks.sort_values(["id", "frame"], kind="stable")
    ids = t["id"].to_numpy()
    lane = t["laneId"].to_numpy()
    n = len(t)
    empty = (np.zeros(0), np.zeros(0), np.zeros(0, bool))
    if n < 2:
        return empty
    change = np.zeros(n, bool)
    change[1:] = (ids[1:] == ids[:-1]) & (lane[1:] != lane[:-1])
    follower = t["followingId"].to_numpy()
    ev = np.flatnonzero(change & (follower > 0))
    if len(ev) == 0:
        return empty
    frame = t["frame"].to_numpy()
    key = pd.MultiIndex.from_arrays([frame, ids])
    pos = key.get_indexer(pd.MultiIndex.from_arrays([frame[ev], follower[ev]]))
    ok = pos >= 0
    ev, pos = ev[ok], pos[ok]
    x = t["x"].to_numpy(float)
    w = t["width"].to_numpy(float)
    d = pd.Series(direction).reindex(ids[ev]).to_numpy()
    # direction 2 drives +x (rear = x), direction 1 drives -x (rear = x + width)
    gap = np.where(d == 2, x[ev] - (x[pos] + w[pos]), x[pos] - (x[ev] + w[ev]))
    v = np.abs(t["xVelocity"].to_numpy(float)[pos])
    keep = v > 0.5
    step = lane[ev] - lane[ev - 1]
    left = np.where(d == 2, step < 0, step > 0)  # direction 2: left is up (laneId falls)
    return gap[keep] / v[keep], v[keep], left[keep]


def middle_crossings(
    tracks: pd.DataFrame, direction: pd.Series, n_upper: int, n_lower: int, frame_rate: float
) -> pd.DataFrame:
    """Every vehicle passing the middle of the recorded stretch: its direction, time, lane and speed.

    The middle is that of the x range the boxes cover. A vehicle counts in the first
    frame whose box centre is at or past the middle in its direction of travel, after
    a frame before it (a track that starts past the middle never passes it here).
    Columns: ``direction``, ``t`` (s from frame 0), ``lane`` (0 = rightmost),
    ``speed`` (m/s).
    """
    t = tracks.sort_values(["id", "frame"], kind="stable")
    ids = t["id"].to_numpy()
    x = t["x"].to_numpy(float) + 0.5 * t["width"].to_numpy(float)
    mid = 0.5 * (float(t["x"].min()) + float((t["x"] + t["width"]).max())) if len(t) else 0.0
    d = direction.reindex(ids).to_numpy()
    past = np.where(d == 2, x >= mid, x <= mid)  # direction 2 drives +x, direction 1 -x
    cross = np.zeros(len(t), bool)
    cross[1:] = past[1:] & ~past[:-1] & (ids[1:] == ids[:-1])
    lane = lanes_from_right(t["laneId"].to_numpy()[cross], d[cross], n_upper, n_lower)
    return pd.DataFrame(
        {
            "direction": d[cross].astype(np.int64),
            "t": t["frame"].to_numpy()[cross] / frame_rate,
            "lane": np.clip(lane, 0, max(n_upper, n_lower) - 2),
            "speed": np.abs(t["xVelocity"].to_numpy(float)[cross]),
        }
    )


def lane_intervals(crossings: pd.DataFrame, lanes: int, duration: float) -> pd.DataFrame:
    """Per carriageway and complete INTERVAL: each lane's share, flow and highest 1-minute flow.

    One row per (direction, interval) with ``start`` (s), ``lanes``, ``flow`` (the
    interval's mean flow per lane, veh/h/lane) and, per lane k from the right,
    ``share_k`` (of the vehicles passing the middle), ``flow_k`` (veh/h over the
    interval), ``peak1_k`` (highest MINUTE flow inside it, veh/h) and ``speed_k``
    (mean speed of its vehicles, km/h; NaN for an empty lane). Intervals that the
    recording does not cover completely are left out.
    """
    n_int = int(np.floor(duration / INTERVAL + 1e-9))
    c = crossings[crossings["t"] < n_int * INTERVAL]
    rows = []
    per_int = int(round(INTERVAL / MINUTE))
    for d in (1, 2):
        cd = c[c["direction"] == d]
        k = np.floor(cd["t"].to_numpy() / INTERVAL).astype(np.int64)
        m = np.floor(cd["t"].to_numpy() / MINUTE).astype(np.int64)
        lane = cd["lane"].to_numpy()
        speed = cd["speed"].to_numpy()
        counts = np.zeros((n_int, lanes))
        np.add.at(counts, (k, lane), 1.0)
        speeds = np.zeros((n_int, lanes))
        np.add.at(speeds, (k, lane), speed)
        minute = np.zeros((n_int * per_int, lanes))
        np.add.at(minute, (m, lane), 1.0)
        peak = minute.reshape(n_int, per_int, lanes).max(axis=1) * 3600.0 / MINUTE
        for i in range(n_int):
            total = counts[i].sum()
            row: dict[str, float] = {
                "direction": d, "start": i * INTERVAL, "lanes": lanes,
                "flow": total / lanes * 3600.0 / INTERVAL,
            }  # fmt: skip
            for j in range(lanes):
                row[f"share_{j}"] = counts[i, j] / total if total else float("nan")
                row[f"flow_{j}"] = counts[i, j] * 3600.0 / INTERVAL
                row[f"peak1_{j}"] = peak[i, j]
                row[f"speed_{j}"] = speeds[i, j] / counts[i, j] * 3.6 if counts[i, j] else float("nan")
            rows.append(row)
    return pd.DataFrame(rows)


def rank_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (average ranks for ties); NaN for fewer than 3 pairs."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    ra = pd.Series(a[ok]).rank().to_numpy()
    rb = pd.Series(b[ok]).rank().to_numpy()
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


@dataclass(frozen=True)
class LaneUse:
    """The lane-use summary of a set of 5-minute intervals (one lane count)."""

    lanes: int
    intervals: int
    low_left: float
    """Mean left-lane share over the intervals below 1,200 veh/h/lane (0-1)."""
    low_right: float
    """Mean right-lane share over the same intervals (0-1)."""
    low_intervals: int
    rank_flow_left: float
    """Spearman correlation of an interval's flow per lane and its left-lane share."""
    peak5: float
    """Highest 5-minute flow of any lane (veh/h)."""
    peak1: float
    """Highest 1-minute flow of any lane (veh/h)."""


LOW_FLOW = 1200.0
"""Flow per lane (veh/h/lane) below which keep-right traffic leaves the left lane the smallest share."""


def lane_use_summary(use: pd.DataFrame, lanes: int) -> LaneUse:
    """What the lane-usage targets read off the intervals of ``lanes``-lane carriageways."""
    u = use[use["lanes"] == lanes] if len(use) else use
    left = f"share_{lanes - 1}"
    if len(u) == 0:
        nan = float("nan")
        return LaneUse(lanes, 0, nan, nan, 0, nan, nan, nan)
    low = u[u["flow"] < LOW_FLOW]
    return LaneUse(
        lanes=lanes,
        intervals=len(u),
        low_left=float(low[left].mean()) if len(low) else float("nan"),
        low_right=float(low["share_0"].mean()) if len(low) else float("nan"),
        low_intervals=len(low),
        rank_flow_left=rank_correlation(u["flow"].to_numpy(float), u[left].to_numpy(float)),
        peak5=float(u[[f"flow_{j}" for j in range(lanes)]].to_numpy().max()),
        peak1=float(u[[f"peak1_{j}" for j in range(lanes)]].to_numpy().max()),
    )


def _read(root: Path, recording: int) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame, list, list]:
    """(tracks, tracksMeta, recordingMeta, upper markings, lower markings) of one recording."""
    files = schema.recording_files(root, recording)
    for key in ("tracks", "tracksMeta", "recordingMeta"):
        if not files[key].exists():
            raise FileNotFoundError(f"{files[key]}: missing (stats needs tracks, tracksMeta, recordingMeta)")
    tracks = pd.read_csv(files["tracks"], engine="pyarrow", usecols=_TRACK_COLUMNS)
    meta = pd.read_csv(files["tracksMeta"], engine="pyarrow")
    rec = pd.read_csv(files["recordingMeta"], engine="pyarrow")
    upper = schema.parse_markings(rec["upperLaneMarkings"].iloc[0])
    lower = schema.parse_markings(rec["lowerLaneMarkings"].iloc[0])
    return tracks, meta, rec, upper, lower


def flow_trajectories(
    tracks: pd.DataFrame, meta: pd.DataFrame, rec: pd.DataFrame, upper: list, lower: list, recording: int
) -> traffic_flow.Trajectories | None:
    """The recording as :mod:`highd2sumo.traffic_flow` reads it; None when its box centres span no region."""
    direction = meta.set_index("id")["drivingDirection"].reindex(tracks["id"]).to_numpy()
    lane = lanes_from_right(tracks["laneId"].to_numpy(), direction, len(upper), len(lower)) + 1
    try:
        region = traffic_flow.measurement_region(tracks["x"].to_numpy(float), tracks["width"].to_numpy(float))
    except ValueError:
        return None
    return traffic_flow.trajectories(
        tracks, direction, lane, float(rec["frameRate"].iloc[0]), float(rec["duration"].iloc[0]),
        {1: len(upper) - 1, 2: len(lower) - 1}, region, recording,
    )  # fmt: skip


def recording_stats(root: Path, recording: int) -> RecordingStats:
    """Statistics of one recording under ``root`` (a HighD root holding ``data/``)."""
    tracks, meta, rec, upper, lower = _read(root, recording)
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
    st.cut_thw, st.cut_speed, st.cut_left = new_follower_headways(tracks, info["drivingDirection"])
    k = lanes_from_right(tracks["laneId"].to_numpy(), direction, len(upper), len(lower))
    n_lanes = max(len(upper), len(lower)) - 1
    k = np.clip(k, 0, n_lanes - 1)
    st.lane_rows = np.bincount(k, minlength=n_lanes).astype(float)
    st.lane_speed_sum = np.bincount(k, weights=np.abs(tracks["xVelocity"].to_numpy(float)), minlength=n_lanes)
    crossings = middle_crossings(
        tracks, info["drivingDirection"], len(upper), len(lower), float(rec["frameRate"].iloc[0])
    )
    st.lane_use = lane_intervals(crossings, n_lanes, st.duration)
    st.lane_use.insert(0, "recording", recording)
    traj = flow_trajectories(tracks, meta, rec, upper, lower, recording) if len(tracks) else None
    if traj is not None:
        st.flow_cells = traffic_flow.edie_cells(traj)
        st.waves = traffic_flow.find_waves(traj)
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
    total.cut_thw = np.concatenate([p.cut_thw for p in parts] or [np.zeros(0)])
    total.cut_speed = np.concatenate([p.cut_speed for p in parts] or [np.zeros(0)])
    total.cut_left = np.concatenate([p.cut_left for p in parts] or [np.zeros(0, bool)])
    width = max((len(p.lane_rows) for p in parts), default=0)
    total.lane_rows = np.zeros(width)
    total.lane_speed_sum = np.zeros(width)
    for p in parts:  # lane k from the right pooled over 2- and 3-lane recordings
        total.lane_rows[: len(p.lane_rows)] += p.lane_rows
        total.lane_speed_sum[: len(p.lane_speed_sum)] += p.lane_speed_sum
    use = [p.lane_use for p in parts if len(p.lane_use)]
    total.lane_use = pd.concat(use, ignore_index=True) if use else pd.DataFrame()
    cells = [p.flow_cells for p in parts if len(p.flow_cells)]
    total.flow_cells = pd.concat(cells, ignore_index=True) if cells else pd.DataFrame()
    waves = [p.waves for p in parts if len(p.waves)]
    total.waves = pd.concat(waves, ignore_index=True) if waves else pd.DataFrame(columns=traffic_flow.WAVE_COLUMNS)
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


def _pct(share: float) -> str:
    return "-" if share != share else f"{100 * share:.1f}"


def lane_mean_speeds(s: RecordingStats) -> np.ndarray:
    """Mean speed (m/s, over frames) per lane from the right; NaN for an empty lane."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return s.lane_speed_sum / s.lane_rows


def _lane_names(n: int) -> list[str]:
    return {1: ["right"], 2: ["right", "left"], 3: ["right", "middle", "left"]}.get(
        n, [f"lane {k + 1} from right" for k in range(n)]
    )


def _q2(values: np.ndarray, p: float) -> str:
    return f"{np.percentile(values, p):.2f}" if len(values) else "-"


def _headway_row(name: str, values: np.ndarray) -> list[str]:
    mode = histogram_mode(values, THW_BIN)
    return [
        name, str(len(values)), _q2(values, 50), "-" if mode != mode else f"{mode:.2f}",
        _pct(share_below(values, 1.0)), _pct(share_below(values, 0.5)),
    ] + [_q2(values, p) for p in (5, 25, 75, 95)]  # fmt: skip


SPEED_BANDS_KMH = ((60, 90), (90, 110), (110, 130), (130, 150), (150, 200))
"""Follower-speed bands (km/h) of the new-follower THW medians (the highD paper plots them by speed)."""


def behaviour_tables(total: RecordingStats) -> list[tuple[str, list[str], list[list[str]]]]:
    """The headway, cut-in, lane-speed and speed-mode tables (issue #11's quantities)."""
    kmh = 3.6
    hw_header = [
        "quantity", "n", "median s", "mode s (0.1 s bins)", "< 1 s %", "< 0.5 s %", "p5", "p25", "p75", "p95",
    ]  # fmt: skip
    hw_rows = [
        _headway_row("THW, rows with a preceding vehicle", total.thw),
        _headway_row("new-follower THW at lane changes", total.cut_thw),
        _headway_row("  changes to the left", total.cut_thw[total.cut_left]),
        _headway_row("  changes to the right", total.cut_thw[~total.cut_left]),
    ]
    band_rows = []
    for lo, hi in SPEED_BANDS_KMH:
        sel = (total.cut_speed * kmh >= lo) & (total.cut_speed * kmh < hi)
        band_rows.append([f"{lo}-{hi}", str(int(sel.sum())), _q2(total.cut_thw[sel], 50)])
    lanes = lane_mean_speeds(total)
    names = _lane_names(len(lanes))
    lane_rows = [
        [nm, f"{100 * r / max(total.lane_rows.sum(), 1):.1f}", "-" if v != v else f"{v * kmh:.1f}"]
        for nm, r, v in zip(names, total.lane_rows, lanes, strict=True)
    ]
    increasing = bool(len(lanes) > 1 and np.all(np.diff(lanes) > 0))
    lane_rows.append(["strictly increasing right -> left", "", "yes" if increasing else "no"])
    allv = np.concatenate([total.speed.get(c, np.zeros(0)) for c in schema.CLASSES])
    speed_rows = []
    for name, v in [*((c, total.speed.get(c, np.zeros(0))) for c in schema.CLASSES), ("all", allv)]:
        mode = histogram_mode(v * kmh, SPEED_BIN)
        speed_rows.append(
            [
                name,
                str(len(v)),
                "-" if not len(v) else f"{v.mean() * kmh:.1f}",
                "-" if mode != mode else f"{mode:.1f}",
            ]
        )
    per100 = [
        ["laneId changes (numLaneChanges)", str(total.lane_changes),
         f"{100 * total.lane_changes / total.vehicles:.1f}" if total.vehicles else "-"],
        ["complete lane changes (lateral motion measured)", str(len(total.lc_durations)),
         f"{100 * len(total.lc_durations) / total.vehicles:.1f}" if total.vehicles else "-"],
    ]  # fmt: skip
    return [
        ("Time headways: following vehicles and new followers at lane changes, all recordings", hw_header, hw_rows),
        ("Median new-follower THW by the follower's speed (km/h)", ["follower km/h", "n", "median THW s"], band_rows),
        ("Mean speed per lane, counted from the right in the direction of travel (over frames)",
         ["lane", "frames %", "mean km/h"], lane_rows),
        (f"Per-vehicle mean speed per class (km/h; mode in {SPEED_BIN:g} km/h bins)",
         ["class", "vehicles", "mean", "mode"], speed_rows),
        ("Lane changes per 100 vehicles", ["counted as", "n", "per 100 vehicles"], per100),
    ]  # fmt: skip


def _class_name(lo: float, hi: float) -> str:
    if lo == 0:
        return f"up to {hi:,.0f}"
    return f"{lo:,.0f} and more" if hi == float("inf") else f"{lo:,.0f}-{hi:,.0f}"


def lane_use_tables(total: RecordingStats) -> list[tuple[str, list[str], list[list[str]]]]:
    """Lane shares by flow class and the lane-usage summary, per lane count present."""
    use = total.lane_use
    out: list[tuple[str, list[str], list[list[str]]]] = []
    if len(use) == 0:
        return out
    for lanes in sorted(int(n) for n in use["lanes"].unique()):
        u = use[use["lanes"] == lanes]
        names = _lane_names(lanes)
        header = ["mean flow per lane (veh/h)", "intervals", *(f"{nm} %" for nm in names)]
        header += [f"{names[-1]}-lane km/h", "highest 5-min lane flow (veh/h)", "highest 1-min lane flow (veh/h)"]
        rows = []
        for lo, hi in zip(FLOW_CLASSES, FLOW_CLASSES[1:], strict=False):
            sel = u[(u["flow"] >= lo) & (u["flow"] < hi)]
            if len(sel) == 0:
                continue
            flows = sel[[f"flow_{j}" for j in range(lanes)]].to_numpy()
            peaks = sel[[f"peak1_{j}" for j in range(lanes)]].to_numpy()
            rows.append(
                [_class_name(lo, hi), str(len(sel))]
                + [_pct(float(sel[f"share_{j}"].mean())) for j in range(lanes)]
                + [f"{sel[f'speed_{lanes - 1}'].mean():.0f}", f"{flows.max():,.0f}", f"{peaks.max():,.0f}"]
            )
        s = lane_use_summary(use, lanes)
        rows.append(
            [f"all ({lanes}-lane carriageways)", str(s.intervals)]
            + [_pct(float(u[f"share_{j}"].mean())) for j in range(lanes)]
            + [f"{u[f'speed_{lanes - 1}'].mean():.0f}", f"{s.peak5:,.0f}", f"{s.peak1:,.0f}"]
        )
        out.append(
            (
                f"Lane shares of the vehicles passing the stretch's middle, per carriageway and "
                f"{INTERVAL / 60:g}-minute interval, by the interval's mean flow per lane ({lanes} lanes)",
                header,
                rows,
            )
        )
        out.append(
            (
                f"Lane use against keep-right motorways ({lanes} lanes)",
                ["quantity", "value"],
                [
                    [f"{names[-1]} lane, mean share below {LOW_FLOW:,.0f} veh/h/lane "
                     f"({s.low_intervals} intervals)", _pct(s.low_left)],
                    [f"right lane, mean share below {LOW_FLOW:,.0f} veh/h/lane", _pct(s.low_right)],
                    [f"rank correlation (Spearman) of flow and {names[-1]}-lane share", f"{s.rank_flow_left:+.2f}"],
                    ["highest 5-minute lane flow (veh/h)", f"{s.peak5:,.0f}"],
                    ["highest 1-minute lane flow (veh/h)", f"{s.peak1:,.0f}"],
                ],
            )
        )  # fmt: skip
    return out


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
        *behaviour_tables(total),
        *lane_use_tables(total),
        *flow_tables(total),
    ]


def flow_summary(total: RecordingStats) -> traffic_flow.FlowSummary | None:
    """The traffic-flow summary of a folder's pooled statistics (None without complete minutes)."""
    if len(total.flow_cells) == 0:
        return None
    return traffic_flow.summarise(total.flow_cells, total.waves)


def flow_tables(total: RecordingStats) -> list[tuple[str, list[str], list[list[str]]]]:
    """The traffic-flow table (none for recordings without a complete minute)."""
    s = flow_summary(total)
    return [] if s is None else [traffic_flow.flow_table(s)]


def to_markdown(tabs) -> str:
    out = []
    for title, header, rows in tabs:
        out.append(f"### {title}\n")
        out.append("| " + " | ".join(header) + " |")
        out.append("|" + "|".join("---" for _ in header) + "|")
        out.extend("| " + " | ".join(r) + " |" for r in rows)
        out.append("")
    return "\n".join(out)


def parse_folders(items: list[str]) -> list[tuple[str, str]]:
    """``[name=]path`` arguments -> (label, path); an existing path is never split, the label defaults to the path."""
    out = []
    for item in items:
        name, sep, path = item.partition("=")
        if sep and name and path and "/" not in name and not Path(item).exists():
            out.append((name, path))
        else:
            out.append((item, item))
    return out


def _print(console, tabs) -> None:
    from rich.table import Table

    for title, header, rows in tabs:
        table = Table(title=title, show_lines=False)
        for h in header:
            table.add_column(h, justify="right")
        for i, r in enumerate(rows):
            table.add_row(*r, end_section=(title == "Per recording" and i == len(rows) - 2))
        console.print(table)


def _congested_field(folders: list[tuple[str, str, RecordingStats]]) -> traffic_flow.SpeedField | None:
    """The speed field of the lane with the most waves over all folders (None without waves)."""
    best: tuple[int, str, str, int, int, int] | None = None
    for label, root, total in folders:
        if len(total.waves) == 0:
            continue
        counts = total.waves.groupby(["recording", "direction", "lane"]).size().reset_index(name="n")
        top = counts.iloc[int(np.argmax(counts["n"].to_numpy()))]
        if best is None or int(top["n"]) > best[0]:
            best = (int(top["n"]), label, root, int(top["recording"]), int(top["direction"]), int(top["lane"]))
    if best is None:
        return None
    n, label, root, rec, d, lane = best
    tracks, meta, recm, upper, lower = _read(Path(root), rec)
    traj = flow_trajectories(tracks, meta, recm, upper, lower, rec)
    if traj is None:
        return None
    title = f"{label}: recording {rec:02d}, direction {d}, lane {lane} from the right ({n} waves)"
    return traffic_flow.speed_field(traj, d, lane, title=title)


def run(args) -> int:
    """``highd2sumo stats [NAME=]DIR... [--recordings 1,2] [--markdown FILE] [--figure PNG]``."""
    from rich.console import Console

    from highd2sumo.atomic import atomic_file

    folders = parse_folders(list(args.highd))
    console = Console()
    done: list[tuple[str, str, RecordingStats, list]] = []
    for label, root in folders:
        parts, total = summarise(root, args.recordings)
        tabs = tables(parts, total)
        if len(folders) > 1:
            console.rule(f"{label}: {root}")
        _print(console, tabs)
        done.append((label, root, total, tabs))
    summaries = [(label, s) for label, _, total, _ in done if (s := flow_summary(total)) is not None]
    all_cells = [total.flow_cells for _, _, total, _ in done if len(total.flow_cells)]
    pooled = traffic_flow.critical_density(pd.concat(all_cells, ignore_index=True)) if all_cells else None
    compare = [traffic_flow.comparison_table(summaries, pooled)] if len(folders) > 1 and summaries else []
    if compare:
        console.rule("all folders")
        _print(console, compare)
    if args.markdown:
        if len(folders) == 1:
            text = f"Statistics of `{folders[0][1]}` (`highd2sumo stats`)\n\n" + to_markdown(done[0][3])
        else:
            text = f"Statistics of {len(folders)} folders (`highd2sumo stats`)\n\n" + to_markdown(compare)
            text += "".join(f"\n## {label}: `{root}`\n\n" + to_markdown(tabs) for label, root, _, tabs in done)
        with atomic_file(Path(args.markdown)) as fh:
            fh.write(text)
        console.print(f"wrote {args.markdown}")
    if getattr(args, "figure", None):
        cells = [(label, total.flow_cells) for label, _, total, _ in done if len(total.flow_cells)]
        field = _congested_field([(label, root, total) for label, root, total, _ in done])
        traffic_flow.draw_figure(args.figure, cells, field)
        console.print(f"wrote {args.figure}")
    return 0
