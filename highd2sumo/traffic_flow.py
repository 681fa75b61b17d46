"""Traffic-flow measures of HighD-format trajectories: Edie's cells, capacity, critical density, waves.

Measurement region: per recording, the x range of the box centres trimmed by
``MARGIN`` (10 m) at both ends. Synthetic recordings hold a vehicle only while its
whole box is inside the stretch, so its centre covers ``[length / 2, L - length / 2]``;
after the trim every vehicle up to ``2 * (MARGIN + shortest half-length)`` long (about
23 m) is tracked over the whole region, and real HighD's partially visible vehicles at
the image edges stay outside it.

Edie's generalised definitions per cell (recording, drivingDirection, lane counted
from the right 1..n, complete ``INTERVAL``): each track row is one vehicle for one
frame (``dt = 1 / frameRate``) in the lane of its ``laneId``, at its box centre, having
travelled ``|xVelocity| * dt``. With region length ``L`` and interval ``T``: flow
``q = distance / (L T)`` (veh/h), density ``k = time / (L T)`` (veh/km), space-mean
speed ``q / k`` (km/h).

Waves: per carriageway and lane, the region is cut into equal detector cells about
``DETECTOR_SPACING`` (50 m) long; each detector's series is the space-mean speed of
its cell in ``FIELD_BIN`` (1 s) bins, smoothed as the space-mean speed of a
``SMOOTHING`` (5 s) moving window and interpolated over empty windows. A dip is a
minimum of at least ``DIP_PROMINENCE`` (15 km/h) prominence (``scipy.signal.find_peaks``
on the negated series) whose smoothed speed is at most ``DIP_CEILING`` (70 km/h):
free-flow dips (a truck at 80-90 km/h and its platoon, a gap between two vehicles)
stay above it. A wave is a chain of dips, one per detector, going upstream: from a
dip, the next one or two detectors upstream are searched for dips within the lags of
``WAVE_SPEEDS`` (each starts a candidate chain); every further detector takes the dip
nearest the straight-line prediction of the chain so far, within ``MATCH_TOLERANCE``
(4 s) plus ``LAG_TOLERANCE`` of the lag from the last matched detector; one detector
may miss, two in a row end the chain. The longest candidate (then the straightest)
counts when it holds ``MIN_WAVE_DETECTORS`` (5) detectors, its least-squares speed
(position upstream against dip time) lies in ``WAVE_SPEEDS`` and its RMS residual is
at most ``MATCH_TOLERANCE``; its dips are then used up. Chains start at the downstream
detector first, then at the next ones upstream (a wave whose first dip is too shallow
there). Features that move downstream (vehicles, platoons) make no chain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.ndimage import uniform_filter1d
from scipy.signal import find_peaks

MARGIN = 10.0
"""Trim (m) of the box-centre range at each end, giving the measurement region."""
INTERVAL = 60.0
"""Edie cell length (s)."""
SUSTAINED = 5
"""Consecutive INTERVALs the capacity flow must be held."""
DENSITY_BIN = 2.5
"""Density bin width (veh/km/lane) of the fundamental diagram."""
MIN_BIN_CELLS = 5
"""Cells a density bin needs to count."""
DETECTOR_SPACING = 50.0
"""Target length (m) of a virtual detector's cell."""
FIELD_BIN = 1.0
"""Time bin (s) of the detector series."""
SMOOTHING = 5.0
"""Moving window (s) of the detector series' smoothed space-mean speed."""
DIP_PROMINENCE = 15.0
"""Smallest prominence (km/h) of a speed dip."""
WAVE_SPEEDS = (-40.0, -3.0)
"""Accepted wave speeds (km/h, negative = upstream)."""
DIP_CEILING = 70.0
"""Highest smoothed speed (km/h) at a dip's bottom: free-flowing trucks drive 80-90 km/h."""
MATCH_TOLERANCE = 4.0
"""Time slack (s) of a chain's match and its largest RMS residual."""
LAG_TOLERANCE = 0.1
"""Further slack of a match, as a share of the lag predicted from the last matched detector."""
MIN_WAVE_DETECTORS = 5
"""Detectors a wave must be matched at."""
CONGESTED_SPEED = 60.0
"""Space-mean speed (km/h) below which a carriageway-minute counts as congested."""
FIELD_CELL = 10.0
"""Position bin (m) of the drawn speed field."""

_KMH = 3.6
WAVE_COLUMNS = ["recording", "direction", "lane", "time", "first", "wave_speed", "trough_speed", "duration",
                 "drop", "rms", "detectors", "span"]  # fmt: skip
"""Columns of ``find_waves``'s table."""


@dataclass(frozen=True)
class Trajectories:
    """The track rows of one recording as the traffic-flow measures read them."""

    rows: pd.DataFrame
    """``frame`` (from 1), ``direction`` (1, 2), ``lane`` (1 = rightmost), ``x`` (box centre, m), ``speed`` (m/s)."""
    frame_rate: float
    """Hz."""
    duration: float
    """Recorded time (s); only complete intervals count."""
    lanes: dict[int, int]
    """Lanes per drivingDirection."""
    region: tuple[float, float]
    """Measurement region ``[x0, x1)`` of box centres (m)."""
    recording: int = 0

    @property
    def length(self) -> float:
        """Region length (m)."""
        return self.region[1] - self.region[0]


def measurement_region(x: np.ndarray, width: np.ndarray, margin: float = MARGIN) -> tuple[float, float]:
    """The box-centre range of a recording trimmed by ``margin`` (m) at both ends."""
    centre = np.asarray(x, float) + 0.5 * np.asarray(width, float)
    lo, hi = float(centre.min()) + margin, float(centre.max()) - margin
    if not hi > lo:
        raise ValueError(f"box centres span {hi - lo + 2 * margin:.1f} m: no region left after a {margin} m margin")
    return lo, hi


def trajectories(
    tracks: pd.DataFrame,
    direction: np.ndarray,
    lane: np.ndarray,
    frame_rate: float,
    duration: float,
    lanes: dict[int, int],
    region: tuple[float, float] | None = None,
    recording: int = 0,
) -> Trajectories:
    """Wrap a tracks table (``frame``, ``x``, ``width``, ``xVelocity``) with its per-row direction and lane.

    ``lane`` counts from the right, 1 = rightmost (``stats.lanes_from_right`` + 1); it is
    clipped to the carriageway's ``lanes``. ``region`` defaults to ``measurement_region``.
    """
    d = np.asarray(direction).astype(np.int64)
    top = np.where(d == 1, lanes.get(1, 1), lanes.get(2, 1))
    x = tracks["x"].to_numpy(float)
    w = tracks["width"].to_numpy(float)
    rows = pd.DataFrame(
        {
            "frame": tracks["frame"].to_numpy(np.int64),
            "direction": d,
            "lane": np.clip(np.asarray(lane).astype(np.int64), 1, top),
            "x": x + 0.5 * w,
            "speed": np.abs(tracks["xVelocity"].to_numpy(float)),
        }
    )
    if region is None:
        region = measurement_region(x, w)
    return Trajectories(rows, float(frame_rate), float(duration), dict(lanes), region, recording)


def _bins(traj: Trajectories, span: float) -> tuple[np.ndarray, int]:
    """Index of each row's ``span``-second bin (from frame 1) and the number of complete bins."""
    per = int(round(span * traj.frame_rate))
    n = int(np.floor(traj.duration / span + 1e-9))
    return (traj.rows["frame"].to_numpy() - 1) // per, n


def edie_cells(traj: Trajectories, interval: float = INTERVAL) -> pd.DataFrame:
    """Edie's flow, density and space-mean speed per lane and complete interval.

    One row per (direction, lane, interval), empty cells included: ``recording``,
    ``direction``, ``lane`` (1 = rightmost), ``lanes`` (of the carriageway), ``start``
    (s), ``flow`` (veh/h), ``density`` (veh/km), ``speed`` (km/h; NaN when empty),
    ``length`` (region, m).
    """
    r = traj.rows
    idx, n_int = _bins(traj, interval)
    x = r["x"].to_numpy()
    inside = (x >= traj.region[0]) & (x < traj.region[1]) & (idx >= 0) & (idx < n_int)
    dt = 1.0 / traj.frame_rate
    area = traj.length * interval
    parts = []
    for d, n in sorted(traj.lanes.items()):
        if n < 1:
            continue
        sel = inside & (r["direction"].to_numpy() == d)
        key = idx[sel] * n + r["lane"].to_numpy()[sel] - 1
        time = np.bincount(key, minlength=n_int * n) * dt
        dist = np.bincount(key, weights=r["speed"].to_numpy()[sel], minlength=n_int * n) * dt
        flow = dist / area * 3600.0
        density = time / area * 1000.0
        with np.errstate(invalid="ignore", divide="ignore"):
            speed = np.where(time > 0, flow / density, np.nan)
        parts.append(
            pd.DataFrame(
                {
                    "recording": traj.recording,
                    "direction": d,
                    "lane": np.tile(np.arange(1, n + 1), n_int),
                    "lanes": n,
                    "start": np.repeat(np.arange(n_int) * interval, n),
                    "flow": flow,
                    "density": density,
                    "speed": speed,
                    "length": traj.length,
                }
            )
        )
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def carriageway_minutes(cells: pd.DataFrame) -> pd.DataFrame:
    """Per carriageway and interval: ``flow`` (mean per lane, veh/h/lane) and ``speed`` (space-mean, km/h)."""
    g = cells.groupby(["recording", "direction", "start"], sort=True)
    out = g.agg(flow=("flow", "sum"), density=("density", "sum"), lanes=("lanes", "first")).reset_index()
    with np.errstate(invalid="ignore", divide="ignore"):
        out["speed"] = np.where(out["density"] > 0, out["flow"] / out["density"], np.nan)
    out["flow"] = out["flow"] / out["lanes"]
    out["density"] = out["density"] / out["lanes"]
    return out


def sustained_level(flows: np.ndarray, window: int = SUSTAINED) -> float:
    """Highest level a series stays at or above over ``window`` consecutive values (NaN if shorter)."""
    flows = np.asarray(flows, float)
    if len(flows) < window:
        return float("nan")
    return float(np.lib.stride_tricks.sliding_window_view(flows, window).min(axis=1).max())


def capacity(cells: pd.DataFrame, sustained: int = SUSTAINED) -> pd.DataFrame:
    """Per carriageway: ``lanes``, ``minutes``, ``peak`` (highest 1-minute flow per lane) and ``capacity``.

    Flows are the carriageway's mean per lane (veh/h/lane); ``capacity`` is the highest
    one it holds for ``sustained`` consecutive intervals (NaN for a shorter recording).
    """
    rows = []
    for (rec, d), m in carriageway_minutes(cells).groupby(["recording", "direction"], sort=True):
        flows = m.sort_values("start")["flow"].to_numpy()
        rows.append(
            {"recording": rec, "direction": d, "lanes": int(m["lanes"].iloc[0]), "minutes": len(flows),
             "peak": float(flows.max()), "capacity": sustained_level(flows, sustained)}
        )  # fmt: skip
    return pd.DataFrame(rows, columns=["recording", "direction", "lanes", "minutes", "peak", "capacity"])


def density_bins(cells: pd.DataFrame, width: float = DENSITY_BIN, min_cells: int = MIN_BIN_CELLS) -> pd.DataFrame:
    """Populated density bins of the lane cells: ``density`` (bin centre, veh/km), ``flow`` (mean, veh/h), ``cells``."""
    b = np.floor(cells["density"].to_numpy(float) / width + 1e-9).astype(np.int64)
    g = pd.DataFrame({"bin": b, "flow": cells["flow"].to_numpy(float)}).groupby("bin")["flow"]
    out = pd.DataFrame({"cells": g.size(), "flow": g.mean()}).reset_index()
    out = out[out["cells"] >= min_cells]
    out.insert(0, "density", (out["bin"].to_numpy() + 0.5) * width)
    return out.drop(columns="bin").reset_index(drop=True)


@dataclass(frozen=True)
class CriticalDensity:
    """The peak of the binned fundamental diagram, or why there is none."""

    density: float
    """Centre of the bin with the highest mean flow (veh/km/lane); NaN when no peak is observed."""
    flow: float
    """That bin's mean flow (veh/h/lane)."""
    reason: str = ""
    """Why ``density`` is NaN."""
    bins: pd.DataFrame = field(default_factory=pd.DataFrame)


def critical_density(
    cells: pd.DataFrame, width: float = DENSITY_BIN, min_cells: int = MIN_BIN_CELLS
) -> CriticalDensity:
    """The density whose bin has the highest mean flow, pooled over lane cells (see ``density_bins``)."""
    bins = density_bins(cells, width, min_cells)
    nan = float("nan")
    if len(bins) == 0:
        return CriticalDensity(nan, nan, f"no density bin holds {min_cells} cells", bins)
    i = int(np.argmax(bins["flow"].to_numpy()))
    if i == len(bins) - 1:
        top = bins["density"].iloc[-1]
        return CriticalDensity(
            nan, nan, f"no peak: the flow still rises at the highest populated bin ({top:.1f} veh/km)", bins
        )
    return CriticalDensity(float(bins["density"].iloc[i]), float(bins["flow"].iloc[i]), "", bins)


@dataclass(frozen=True)
class DetectorSeries:
    """Space-mean speed of a lane's detector cells in time bins."""

    time: np.ndarray
    """Bin centres (s from the recording's start)."""
    upstream: np.ndarray
    """Detector cell centres (m upstream of the downstream detector's centre), downstream first."""
    speed: np.ndarray
    """km/h, shape (time, detector); NaN for an empty bin."""
    rows: np.ndarray
    """Track rows per bin, shape (time, detector)."""


def _lane_grid(
    traj: Trajectories, direction: int, lane: int, cells: int, span: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Time-bin centres (s), cell centres (m along travel from the region's upstream end), sum of speeds (m/s), rows."""
    r = traj.rows
    idx, n_t = _bins(traj, span)
    x0, x1 = traj.region
    along = r["x"].to_numpy() - x0 if direction == 2 else x1 - r["x"].to_numpy()
    c = np.floor(along / (traj.length / cells)).astype(np.int64)
    sel = (
        (r["direction"].to_numpy() == direction) & (r["lane"].to_numpy() == lane)
        & (c >= 0) & (c < cells) & (idx >= 0) & (idx < n_t)
    )  # fmt: skip
    key = idx[sel] * cells + c[sel]
    count = np.bincount(key, minlength=n_t * cells).reshape(n_t, cells).astype(float)
    total = np.bincount(key, weights=r["speed"].to_numpy()[sel], minlength=n_t * cells).reshape(n_t, cells)
    centres = (np.arange(cells) + 0.5) * traj.length / cells
    return (np.arange(n_t) + 0.5) * span, centres, total, count


def detector_series(
    traj: Trajectories, direction: int, lane: int, spacing: float = DETECTOR_SPACING, span: float = FIELD_BIN
) -> DetectorSeries:
    """The detector cells (about ``spacing`` m) of one lane, in ``span``-second bins."""
    n = max(2, int(round(traj.length / spacing)))
    t, centres, total, count = _lane_grid(traj, direction, lane, n, span)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = total / count * _KMH
    return DetectorSeries(t, centres[-1] - centres[::-1], speed[:, ::-1], count[:, ::-1])


def _fill(series: np.ndarray) -> np.ndarray:
    ok = np.isfinite(series)
    if ok.sum() < 2:
        return np.full_like(series, np.nan)
    i = np.arange(len(series))
    return np.interp(i, i[ok], series[ok])


@dataclass(frozen=True)
class _Dips:
    time: np.ndarray  # s
    trough: np.ndarray  # space-mean speed over the half-prominence width (km/h)
    width: np.ndarray  # s
    drop: np.ndarray  # prominence (km/h)


def smoothed(speed: np.ndarray, rows: np.ndarray, size: int) -> np.ndarray:
    """Space-mean speed over a moving window of ``size`` bins, interpolated over empty windows (km/h)."""
    total = uniform_filter1d(np.where(rows > 0, speed, 0.0) * rows, size=size, mode="constant")
    count = uniform_filter1d(rows.astype(float), size=size, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        return _fill(np.where(count > 1e-9, total / count, np.nan))


def _dips(speed: np.ndarray, rows: np.ndarray, time: np.ndarray, size: int, prominence: float, ceiling: float) -> _Dips:
    smooth = np.round(smoothed(speed, rows, size), 3)
    if not np.isfinite(smooth).all():
        return _Dips(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    peaks, props = find_peaks(-smooth, prominence=prominence, width=0, rel_height=0.5)
    keep = smooth[peaks] <= ceiling
    peaks = peaks[keep]
    lo = np.minimum(np.ceil(props["left_ips"][keep]).astype(np.int64), peaks)
    hi = np.maximum(np.floor(props["right_ips"][keep]).astype(np.int64), peaks)
    dist = np.concatenate([[0.0], np.cumsum(np.where(rows > 0, speed, 0.0) * rows)])
    spent = np.concatenate([[0.0], np.cumsum(rows)])
    with np.errstate(invalid="ignore", divide="ignore"):
        trough = (dist[hi + 1] - dist[lo]) / (spent[hi + 1] - spent[lo])
    span = float(time[1] - time[0]) if len(time) > 1 else FIELD_BIN
    return _Dips(time[peaks], trough, props["widths"][keep] * span, props["prominences"][keep])


def _fit(dips: list[_Dips], upstream: np.ndarray, chain: list[tuple[int, int]]) -> tuple[float, float, float]:
    """(slope s/m, intercept s, RMS residual s) of dip time against position upstream."""
    p = upstream[[a for a, _ in chain]]
    t = np.array([dips[a].time[b] for a, b in chain])
    slope, icpt = np.polyfit(p, t, 1)
    return float(slope), float(icpt), float(np.sqrt(np.mean((icpt + slope * p - t) ** 2)))


def _lags(dp: float) -> tuple[float, float]:
    """Shortest and longest time (s) a wave in WAVE_SPEEDS takes for ``dp`` m upstream."""
    return dp / (-WAVE_SPEEDS[0] / _KMH), dp / (-WAVE_SPEEDS[1] / _KMH)


def _extend(
    dips: list[_Dips], upstream: np.ndarray, used: list[np.ndarray], chain: list[tuple[int, int]]
) -> list[tuple[int, int]]:
    misses = 0
    for j in range(chain[-1][0] + 1, len(dips)):
        slope, icpt, _ = _fit(dips, upstream, chain)
        pred = icpt + slope * upstream[j]
        jl, il = chain[-1]
        t_last = dips[jl].time[il]
        short, long = _lags(upstream[j] - upstream[jl])
        tol = MATCH_TOLERANCE + LAG_TOLERANCE * max(pred - t_last, 0.0)
        lo, hi = max(t_last + short, pred - tol), min(t_last + long, pred + tol)
        cand = np.flatnonzero((dips[j].time >= lo) & (dips[j].time <= hi) & ~used[j])
        if len(cand) == 0:
            misses += 1
            if misses > 1:
                break
            continue
        misses = 0
        chain = [*chain, (j, int(cand[np.argmin(np.abs(dips[j].time[cand] - pred))]))]
    return chain


def _best_chain(
    dips: list[_Dips], upstream: np.ndarray, used: list[np.ndarray], j0: int, i0: int
) -> list[tuple[int, int]]:
    """The longest chain (then the straightest) from dip ``i0`` of detector ``j0`` upstream."""
    best: list[tuple[int, int]] = [(j0, i0)]
    best_rms = float("inf")
    t0 = dips[j0].time[i0]
    for j in range(j0 + 1, min(j0 + 3, len(dips))):
        short, long = _lags(upstream[j] - upstream[j0])
        for c in np.flatnonzero((dips[j].time >= t0 + short) & (dips[j].time <= t0 + long) & ~used[j]):
            chain = _extend(dips, upstream, used, [(j0, i0), (j, int(c))])
            rms = _fit(dips, upstream, chain)[2]
            if len(chain) > len(best) or (len(chain) == len(best) and rms < best_rms):
                best, best_rms = chain, rms
    return best


def waves_in_series(
    series: DetectorSeries,
    smoothing: float = SMOOTHING,
    prominence: float = DIP_PROMINENCE,
    ceiling: float = DIP_CEILING,
) -> pd.DataFrame:
    """The waves of one lane's detector series (see the module doc).

    Columns: ``time`` (the fitted passage at the downstream detector, s), ``first``
    (m upstream of it: the detector where the chain starts), ``wave_speed`` (km/h,
    negative = upstream), ``trough_speed`` (km/h: per matched dip the space-mean speed
    over its width at half prominence, averaged), ``duration`` (mean of those widths,
    s), ``drop`` (mean prominence, km/h), ``rms`` (residual of the fit, s),
    ``detectors`` (matched) and ``span`` (m between the outer matched detectors).
    """
    span = float(series.time[1] - series.time[0]) if len(series.time) > 1 else FIELD_BIN
    size = max(1, int(round(smoothing / span)))
    dips = [
        _dips(series.speed[:, j], series.rows[:, j], series.time, size, prominence, ceiling)
        for j in range(series.speed.shape[1])
    ]
    used = [np.zeros(len(d.time), bool) for d in dips]
    rows = []
    starts = [(j, i) for j in range(len(dips) - MIN_WAVE_DETECTORS + 1) for i in range(len(dips[j].time))]
    for j0, i0 in starts:
        if used[j0][i0]:
            continue
        chain = _best_chain(dips, series.upstream, used, j0, i0)
        if len(chain) < MIN_WAVE_DETECTORS:
            continue
        slope, icpt, rms = _fit(dips, series.upstream, chain)
        speed = -_KMH / slope if slope > 0 else float("inf")
        if not (WAVE_SPEEDS[0] <= speed <= WAVE_SPEEDS[1]) or rms > MATCH_TOLERANCE:
            continue
        for a, b in chain:
            used[a][b] = True
        rows.append(
            {"time": icpt, "first": float(series.upstream[j0]), "wave_speed": speed,
             "trough_speed": _nanstat(np.nanmean, [dips[a].trough[b] for a, b in chain]),
             "duration": float(np.mean([dips[a].width[b] for a, b in chain])),
             "drop": float(np.mean([dips[a].drop[b] for a, b in chain])), "rms": rms,
             "detectors": len(chain), "span": float(series.upstream[chain[-1][0]] - series.upstream[j0])}
        )  # fmt: skip
    return pd.DataFrame(rows, columns=WAVE_COLUMNS[3:])


def find_waves(traj: Trajectories) -> pd.DataFrame:
    """The waves of every lane of a recording: ``recording``, ``direction``, ``lane`` and ``waves_in_series``'s columns."""
    parts = []
    for d, n in sorted(traj.lanes.items()):
        for lane in range(1, n + 1):
            w = waves_in_series(detector_series(traj, d, lane))
            if len(w):
                w.insert(0, "lane", lane)
                w.insert(0, "direction", d)
                w.insert(0, "recording", traj.recording)
                parts.append(w)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=WAVE_COLUMNS)


@dataclass(frozen=True)
class SpeedField:
    """A time-space diagram of one lane: space-mean speed (km/h) in time x position bins."""

    time: np.ndarray
    """Bin edges (s)."""
    position: np.ndarray
    """Bin edges (m along the direction of travel from the region's upstream end)."""
    speed: np.ndarray
    """Shape (position, time); NaN where empty."""
    title: str


def speed_field(
    traj: Trajectories, direction: int, lane: int, span: float = FIELD_BIN, cell: float = FIELD_CELL, title: str = ""
) -> SpeedField:
    """The speed field of one lane in ``span``-second, about ``cell``-metre bins."""
    n = max(1, int(round(traj.length / cell)))
    t, _, total, count = _lane_grid(traj, direction, lane, n, span)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = (total / count * _KMH).T
    return SpeedField(np.arange(len(t) + 1) * span, np.linspace(0.0, traj.length, n + 1), speed, title)


@dataclass(frozen=True)
class FlowSummary:
    """What the traffic-flow table reads off a folder's cells and waves."""

    carriageways: pd.DataFrame
    """``capacity()``'s table."""
    critical: CriticalDensity
    waves: pd.DataFrame
    peak_lane: float
    """Highest 1-minute flow of one lane (veh/h)."""
    congested_share: float
    """Share of carriageway-minutes with a space-mean speed below CONGESTED_SPEED (0-1)."""
    region: float
    """Median region length (m)."""

    @property
    def capacity_max(self) -> float:
        return _nanstat(np.nanmax, self.carriageways["capacity"])

    @property
    def capacity_median(self) -> float:
        return _nanstat(np.nanmedian, self.carriageways["capacity"])

    @property
    def peak_carriageway(self) -> float:
        """Highest 1-minute flow per lane of a carriageway (veh/h/lane)."""
        return _nanstat(np.nanmax, self.carriageways["peak"])

    def median(self, column: str) -> float:
        return _nanstat(np.nanmedian, self.waves[column]) if len(self.waves) else float("nan")


def _nanstat(fn, values) -> float:
    v = np.asarray(values, float)
    return float(fn(v)) if np.isfinite(v).any() else float("nan")


def summarise(cells: pd.DataFrame, waves: pd.DataFrame) -> FlowSummary:
    """The capacity, critical density, waves and congestion share of a folder's cells and waves."""
    minutes = carriageway_minutes(cells)
    speed = minutes["speed"].to_numpy(float)
    ok = np.isfinite(speed)
    return FlowSummary(
        carriageways=capacity(cells),
        critical=critical_density(cells),
        waves=waves,
        peak_lane=float(cells["flow"].max()),
        congested_share=float((speed[ok] < CONGESTED_SPEED).mean()) if ok.any() else float("nan"),
        region=float(cells.groupby("recording")["length"].first().median()),
    )


def _f(value: float, fmt: str = ",.0f") -> str:
    return "-" if value != value else format(value, fmt)


def flow_rows(s: FlowSummary) -> list[list[str]]:
    """(quantity, value, published) rows of the traffic-flow table."""
    cd = s.critical
    n_cap = int(np.isfinite(s.carriageways["capacity"].to_numpy(float)).sum())
    top = s.critical.bins["density"].max() if len(s.critical.bins) else float("nan")
    return [
        ["measurement region (m, median over recordings)", _f(s.region, ".0f"), ""],
        [f"capacity: highest 1-min flow held {SUSTAINED} min, max over carriageways ({n_cap} with "
         f"{SUSTAINED}+ minutes, veh/h/lane)",
         _f(s.capacity_max), "1,800-2,400"],
        ["capacity, median over carriageways (veh/h/lane)", _f(s.capacity_median), ""],
        ["highest 1-minute flow per lane, carriageway mean (veh/h/lane)", _f(s.peak_carriageway), ""],
        ["highest 1-minute flow of one lane (veh/h)", _f(s.peak_lane), ""],
        [f"critical density ({DENSITY_BIN:g} veh/km bins of >= {MIN_BIN_CELLS} lane-minutes, veh/km/lane)",
         _f(cd.density, ".1f") if cd.density == cd.density else cd.reason, "20-35"],
        ["highest populated density bin (veh/km/lane)", _f(top, ".1f"), ""],
        ["congested waves", str(len(s.waves)), ""],
        ["median wave speed (km/h, negative = upstream)", _f(s.median("wave_speed"), "+.1f"), "-10 to -20 (about -15)"],
        ["median trough speed inside a wave (km/h)", _f(s.median("trough_speed"), ".1f"), "below 60"],
        ["median wave duration at a detector (s, width at half prominence)", _f(s.median("duration"), ".0f"), ""],
        [f"carriageway-minutes below {CONGESTED_SPEED:g} km/h (%)",
         "-" if s.congested_share != s.congested_share else f"{100 * s.congested_share:.1f}", ""],
    ]  # fmt: skip


FLOW_TITLE = (
    f"Traffic flow: Edie's definitions per lane and {INTERVAL:g}-s interval over the measurement region, "
    f"waves at ~{DETECTOR_SPACING:g} m detectors (dips >= {DIP_PROMINENCE:g} km/h to <= {DIP_CEILING:g} km/h)"
)


def flow_table(s: FlowSummary) -> tuple[str, list[str], list[list[str]]]:
    """(title, header, rows) of the traffic-flow table."""
    return FLOW_TITLE, ["quantity", "value", "published"], flow_rows(s)


def comparison_table(
    summaries: Sequence[tuple[str, FlowSummary]], pooled: CriticalDensity | None = None
) -> tuple[str, list[str], list[list[str]]]:
    """The traffic-flow rows of several folders side by side; ``pooled``: the critical density of all
    their lane cells together (the free-flow and the congested branch on one diagram)."""
    cols = [flow_rows(s) for _, s in summaries]
    rows = [[r[0], *(c[i][1] for c in cols), r[2]] for i, r in enumerate(cols[0])]
    if pooled is not None:
        value = f"{pooled.density:.1f}" if np.isfinite(pooled.density) else f"none: {pooled.reason}"
        rows.append(["critical density, all folders' lane cells pooled (veh/km/lane)",
                     *([value] + [""] * (len(summaries) - 1)), "20-35"])
    return "Traffic flow by folder", ["quantity", *(name for name, _ in summaries), "published"], rows


def draw_figure(path: Path | str, folders: Sequence[tuple[str, pd.DataFrame]], field: SpeedField | None = None) -> None:
    """Write the fundamental diagram of each folder's lane cells (and a speed field) to a PNG, atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from highd2sumo.atomic import atomic_path

    panels = 2 if field is not None else 1
    fig = Figure(figsize=(7.0 * panels, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, panels, 1)
    colours = [f"C{i % 10}" for i in range(len(folders))]
    for (name, cells), colour in zip(folders, colours, strict=True):
        ax.scatter(cells["density"], cells["flow"], s=5, alpha=0.25, color=colour, linewidths=0)
        bins = density_bins(cells)
        ax.plot(bins["density"], bins["flow"], color=colour, lw=2, label=name)
    ax.set_xlabel("density (veh/km/lane)")
    ax.set_ylabel("flow (veh/h/lane)")
    ax.set_title(f"Fundamental diagram: {INTERVAL:g}-s lane cells, mean per {DENSITY_BIN:g} veh/km bin")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend()
    if field is not None:
        ax2 = fig.add_subplot(1, 2, 2)
        mesh = ax2.pcolormesh(
            field.time, field.position, np.ma.masked_invalid(field.speed), cmap="RdYlGn", vmin=0, vmax=130
        )
        fig.colorbar(mesh, ax=ax2, label="space-mean speed (km/h)")
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("position along the direction of travel (m)")
        ax2.set_title(field.title)
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
