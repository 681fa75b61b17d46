"""Tiny hand-made HighD folders (every column of the official layout) from simple kinematics.

A vehicle drives along its carriageway with constant acceleration; a lane change moves its
centre between lane centres with a cosine profile. Positions are built in image axes
straight from the markings (not through highd2sumo.roadframe), laneId from the bounding-box
centre and the sorted markings, as HighD defines it. ``make_traffic`` builds a large random
recording the same way (for the benchmark and the round trip at size).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from highd2sumo import schema

MARKINGS_3 = ([6.00, 9.80, 13.50, 17.30], [21.50, 25.30, 29.00, 32.80])
"""Upper and lower markings (image y, m) of a 3+3-lane road; lanes of unequal width."""
MARKINGS_2 = ([8.51, 12.59, 16.43], [21.20, 25.00, 28.90])
STRETCH = 420.0


@dataclass
class Change:
    start: int
    """Frame offset (from the vehicle's first frame) where the lateral motion starts."""
    delta: int
    """+1 left, -1 right (lane index, 0 = rightmost)."""
    frames: int = 100
    """Duration of the lateral motion (frames)."""


@dataclass
class Vehicle:
    id: int
    direction: int
    first_frame: int
    num_frames: int
    lane: int
    """Lane index at the start (0 = rightmost of its carriageway)."""
    s0: float = 20.0
    """Distance (m) of the front bumper from the upstream end of the stretch at the first frame."""
    speed: float = 30.0
    accel: float = 0.0
    cls: str = "Car"
    length: float = 4.5
    width: float = 1.8
    changes: list[Change] = field(default_factory=list)


def lane_centres(markings: list[float], direction: int) -> np.ndarray:
    """Image y of lane centres by lane index (0 = rightmost: top for direction 1, bottom for 2)."""
    m = np.asarray(markings, dtype=np.float64)
    c = 0.5 * (m[1:] + m[:-1])
    return c if direction == 1 else c[::-1]


def _build_rows(vehicles: list[Vehicle], upper, lower) -> dict[str, np.ndarray]:
    n_rows = np.array([v.num_frames for v in vehicles])
    vi = np.repeat(np.arange(len(vehicles)), n_rows)
    k = np.concatenate([np.arange(n) for n in n_rows]).astype(np.float64)
    t = k / 25.0
    get = lambda a: np.array([getattr(v, a) for v in vehicles])[vi]  # noqa: E731
    direction = get("direction")
    v0, a0, s0 = get("speed"), get("accel"), get("s0")
    length, width = get("length"), get("width")
    s = s0 + v0 * t + 0.5 * a0 * t * t
    v = v0 + a0 * t
    front = np.where(direction == 2, s, STRETCH - s)  # image x of the front bumper
    x = np.where(direction == 2, front - length, front)
    sign = np.where(direction == 2, 1.0, -1.0)
    yc = np.zeros(vi.size)
    vy = np.zeros(vi.size)
    ay = np.zeros(vi.size)
    bounds = np.r_[0, np.cumsum(n_rows)]
    for j, veh in enumerate(vehicles):
        rows = slice(bounds[j], bounds[j + 1])
        centres = lane_centres(upper if veh.direction == 1 else lower, veh.direction)
        lane = veh.lane
        yc[rows] = centres[lane]
        kk = k[rows]
        for ch in veh.changes:
            d = centres[lane + ch.delta] - centres[lane]
            u = np.clip((kk - ch.start) / ch.frames, 0.0, 1.0)
            moving = (u > 0) & (u < 1)
            dur = ch.frames / 25.0
            yc[rows] += d * 0.5 * (1 - np.cos(np.pi * u))
            vy[rows] += np.where(moving, d * 0.5 * np.pi / dur * np.sin(np.pi * u), 0.0)
            ay[rows] += np.where(moving, d * 0.5 * (np.pi / dur) ** 2 * np.cos(np.pi * u), 0.0)
            lane += ch.delta
    marks = np.sort(np.r_[upper, lower])
    r2 = lambda a: np.round(a, 2)  # noqa: E731  HighD writes 2 decimals
    out: dict[str, Any] = {
        "frame": get("first_frame") + k.astype(np.int64),
        "id": get("id"),
        "x": r2(x),
        "y": r2(yc - 0.5 * width),
        "width": r2(length),
        "height": r2(width),
        "xVelocity": r2(sign * v),
        "yVelocity": r2(vy),
        "xAcceleration": r2(sign * a0),
        "yAcceleration": r2(ay),
        "frontSightDistance": r2(np.maximum(STRETCH - s, 0)),
        "backSightDistance": r2(np.maximum(s, 0)),
        "dhw": np.zeros(vi.size),
        "thw": np.zeros(vi.size),
        "ttc": np.zeros(vi.size),
        "precedingXVelocity": np.zeros(vi.size),
    }
    for col in schema.NEIGHBOUR_COLUMNS:
        out[col] = np.zeros(vi.size, dtype=np.int64)
    out["laneId"] = np.searchsorted(marks, yc, side="right") + 1
    return out


def _write(path: Path, cols: dict[str, np.ndarray]) -> None:
    pacsv.write_csv(pa.table({c: pa.array(v) for c, v in cols.items()}), path,
                    pacsv.WriteOptions(quoting_style="none"))


def write_recording(root: Path, recording: int, vehicles: list[Vehicle], markings=MARKINGS_3) -> Path:
    """Write ``root/data/NN_{tracks,tracksMeta,recordingMeta}.csv`` (and an empty picture)."""
    upper, lower = markings
    root = Path(root)
    data = root / "data"
    data.mkdir(parents=True, exist_ok=True)
    vehicles = sorted(vehicles, key=lambda v: v.id)
    rows = _build_rows(vehicles, upper, lower)
    files = schema.recording_files(root, recording)
    _write(files["tracks"], {c: rows[c] for c in schema.TRACKS_COLUMNS})
    ids = rows["id"]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:], ids.size]
    absv = np.abs(rows["xVelocity"])
    lid = rows["laneId"]
    change = np.r_[False, (lid[1:] != lid[:-1]) & (ids[1:] == ids[:-1])]
    lane_changes = np.add.reduceat(change.astype(np.int64), starts)
    meta = {
        "id": ids[starts],
        "width": rows["width"][starts],
        "height": rows["height"][starts],
        "initialFrame": rows["frame"][starts],
        "finalFrame": rows["frame"][ends - 1],
        "numFrames": ends - starts,
        "class": np.array([v.cls for v in vehicles]),
        "drivingDirection": np.array([v.direction for v in vehicles]),
        "traveledDistance": np.round(np.abs(rows["x"][ends - 1] - rows["x"][starts]), 2),
        "minXVelocity": np.round(np.minimum.reduceat(absv, starts), 2),
        "maxXVelocity": np.round(np.maximum.reduceat(absv, starts), 2),
        "meanXVelocity": np.round(np.add.reduceat(absv, starts) / (ends - starts), 2),
        "minDHW": np.full(starts.size, -1.0),
        "minTHW": np.full(starts.size, -1.0),
        "minTTC": np.full(starts.size, -1.0),
        "numLaneChanges": lane_changes,
    }
    _write(files["tracksMeta"], meta)
    last = int(rows["frame"].max())
    n_trucks = sum(v.cls == "Truck" for v in vehicles)
    rec = {
        "id": [recording], "frameRate": [25], "locationId": [1], "speedLimit": [-1.0], "month": [9],
        "weekDay": ["Tue"], "startTime": ["08:15"], "duration": [round(last / 25.0, 2)],
        "totalDrivenDistance": [float(meta["traveledDistance"].sum())],
        "totalDrivenTime": [round(float(meta["numFrames"].sum()) / 25.0, 2)],
        "numVehicles": [len(vehicles)], "numCars": [len(vehicles) - n_trucks], "numTrucks": [n_trucks],
        "upperLaneMarkings": [schema.format_markings(upper)],
        "lowerLaneMarkings": [schema.format_markings(lower)],
    }
    _write(files["recordingMeta"], {c: np.array(v) for c, v in rec.items()})
    files["highway"].write_bytes(b"")
    return root


def small_vehicles(lanes: int = 3) -> list[Vehicle]:
    """Both directions, a car and a truck each, known left and right lane changes."""
    top = lanes - 1
    return [
        # direction 2: a left change then, later, a right change
        Vehicle(1, 2, first_frame=1, num_frames=400, lane=0, s0=5.0, speed=30.0,
                changes=[Change(start=60, delta=+1, frames=110), Change(start=250, delta=-1, frames=90)]),
        Vehicle(2, 2, first_frame=30, num_frames=300, lane=0, s0=10.0, speed=22.0, accel=0.2, cls="Truck",
                length=16.5, width=2.5),
        # direction 1: a right change from the left lane, and a left change
        Vehicle(3, 1, first_frame=5, num_frames=350, lane=top, s0=8.0, speed=33.0, accel=-0.3,
                changes=[Change(start=140, delta=-1, frames=120)]),
        Vehicle(4, 1, first_frame=50, num_frames=320, lane=0, s0=30.0, speed=28.0, length=4.1, width=1.7,
                changes=[Change(start=20, delta=+1, frames=100)]),
        Vehicle(5, 1, first_frame=80, num_frames=260, lane=0, s0=3.0, speed=24.0, cls="Truck",
                length=12.0, width=2.4),
    ]


def write_small(root: Path, recording: int = 1, lanes: int = 3) -> Path:
    return write_recording(root, recording, small_vehicles(lanes), MARKINGS_3 if lanes == 3 else MARKINGS_2)


def make_traffic(vehicles: int = 1000, minutes: float = 17.0, seed: int = 0, lanes: int = 3) -> list[Vehicle]:
    """A large random recording: arrivals over ``minutes``, ~20% trucks, ~15% lane changes."""
    rng = np.random.default_rng(seed)
    last = int(minutes * 60 * 25)
    out = []
    for i in range(vehicles):
        truck = rng.random() < 0.2
        speed = rng.normal(23.0, 2.0) if truck else rng.normal(33.0, 4.0)
        speed = float(np.clip(speed, 15.0, 45.0))
        n = int(STRETCH / speed * 25)
        first = int(rng.integers(1, max(2, last - n)))
        lane = 0 if truck else int(rng.integers(0, lanes))
        changes = []
        if rng.random() < 0.15 and n > 160:
            delta = 1 if lane == 0 else (-1 if lane == lanes - 1 else int(rng.choice([-1, 1])))
            changes = [Change(start=int(rng.integers(0, n - 150)), delta=delta, frames=int(rng.integers(100, 150)))]
        out.append(Vehicle(i + 1, int(rng.integers(1, 3)), first, n, lane, s0=float(rng.uniform(0, 5)),
                           speed=speed, accel=float(rng.normal(0, 0.1)), cls="Truck" if truck else "Car",
                           length=float(rng.uniform(12, 18)) if truck else float(rng.uniform(3.8, 5.2)),
                           width=2.5 if truck else float(rng.uniform(1.7, 2.0)), changes=changes))
    return out
