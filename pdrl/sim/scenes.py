"""Crafted scenes: tiny converted scenarios (docs/formats.md) for tests, benchmarks and smoke runs.

A scene is a list of :class:`Track` (one vehicle, 25 Hz, road frame); :func:`write_scene` gives
them a lane index (the lane of the centre) and writes them with
``highd2sumo.scenario_format.write_scenario``, which derives the labels as the format specifies.
:func:`traffic` is plausible free-flowing traffic (the benchmarks' fallback without converted data).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import sumo_net
from highd2sumo import scenario_format
from highd2sumo.roadframe import RoadTable

DT = 0.04
LW = sumo_net.LANE_WIDTH


@dataclass
class Track:
    id: int
    first_frame: int
    x: np.ndarray
    """front bumper per frame (m)"""
    y: np.ndarray
    """lateral centre per frame (m)"""
    length: float = 4.5
    width: float = 1.8
    cls: str = "Car"
    speed: np.ndarray | None = field(default=None)

    @property
    def last_frame(self) -> int:
        return self.first_frame + len(self.x) - 1


def lane_y(lane: int) -> float:
    return sumo_net.lane_center(lane)


def straight(id: int, first_frame: int, frames: int, x0: float, lane: int, speed: float, **kw: Any) -> Track:
    """Constant speed in the centre of ``lane``."""
    x = x0 + speed * DT * np.arange(frames)
    return Track(id, first_frame, x, np.full(frames, lane_y(lane)), speed=np.full(frames, speed), **kw)


def until(track: Track, x_max: float) -> Track:
    """Cut a track where its front passes ``x_max``."""
    n = int(np.searchsorted(track.x, x_max, side="right"))
    sp = None if track.speed is None else track.speed[:n]
    return Track(track.id, track.first_frame, track.x[:n], track.y[:n], track.length, track.width, track.cls, sp)


def with_lane_change(track: Track, start_frame: int, to_lane: int, duration: float = 4.0) -> Track:
    """The same track, moving laterally (cosine profile) to ``to_lane`` from ``start_frame``."""
    y = track.y.copy()
    k0 = start_frame - track.first_frame
    n = int(round(duration / DT))
    y0, y1 = y[k0], lane_y(to_lane)
    s = np.clip((np.arange(len(y)) - k0) / n, 0.0, 1.0)
    y[k0:] = (y0 + (y1 - y0) * (1 - np.cos(np.pi * s)) / 2)[k0:]
    return Track(track.id, track.first_frame, track.x, y, track.length, track.width, track.cls, track.speed)


def write_scene(
    root: str | Path,
    tracks: list[Track],
    *,
    recording: int = 1,
    direction: int = 2,
    lanes: int = 3,
    first_frame: int = 1,
    last_frame: int | None = None,
    stretch: tuple[float, float] | None = None,
) -> Path:
    """Write ``root/NN-dD/`` (highd2sumo.scenario_format) and (re)write ``root/index.json``
    listing every scene in ``root``."""
    root = Path(root)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("frame", "id", "x", "y", "speed", "vy", "accel", "lane",
                                                          "class", "length", "width")}
    for t in tracks:
        n = len(t.x)
        speed = t.speed if t.speed is not None else np.gradient(t.x, DT) if n > 1 else np.zeros(n)
        for k, v in (("frame", np.arange(t.first_frame, t.first_frame + n)), ("id", np.full(n, t.id)),
                     ("x", t.x), ("y", t.y), ("speed", speed),
                     ("vy", np.gradient(t.y, DT) if n > 1 else np.zeros(n)),
                     ("accel", np.gradient(speed, DT) if n > 1 else np.zeros(n)),
                     ("lane", np.clip(np.floor(t.y / LW), 0, lanes - 1).astype(np.int8)),
                     ("class", np.full(n, t.cls, dtype=object)), ("length", np.full(n, t.length)),
                     ("width", np.full(n, t.width))):
            rows[k].append(np.asarray(v))
    table = RoadTable.from_rows({k: np.concatenate(v) if v else np.zeros(0) for k, v in rows.items()},
                                recording=recording, direction=direction, lanes=lanes)
    if stretch is None and not tracks:
        stretch = (0.0, 420.0)
    out = root / scenario_format.scenario_name(recording, direction)
    scenario_format.write_scenario(out, table, converter_version="pdrl.sim.scenes", sources={},
                                   first_frame=first_frame, last_frame=last_frame, stretch=stretch)
    scenario_format.write_index(root)
    return out


def traffic(seed: int = 0, minutes: float = 2.0, lanes: int = 3, headway: float = 2.0,
            stretch: float = 420.0) -> list[Track]:
    """Plausible free-flowing traffic: per lane a stream of vehicles at the lane's speed entering at
    x = 0 every ~``headway`` s and leaving at ``stretch``; some trucks on the right lane and a few
    lane changes into gaps. For benchmarks and smoke tests, not a traffic model."""
    rng = np.random.default_rng(seed)
    n_frames = int(minutes * 60 / DT)
    lane_speed = np.linspace(24.0, 36.0, lanes)
    tracks: list[Track] = []
    hid = 1
    for lane in range(lanes):
        t = rng.uniform(0, headway)
        while t < minutes * 60:
            first = int(t / DT) + 1
            v = lane_speed[lane] * rng.uniform(0.97, 1.03)
            truck = lane == 0 and rng.random() < 0.3
            frames = min(int(stretch / (v * DT)) + 1, n_frames - first + 1)
            if frames > 10:
                tr = straight(hid, first, frames, 0.0, lane, v, length=16.0 if truck else rng.uniform(4.0, 5.0),
                              width=2.5 if truck else 1.8, cls="Truck" if truck else "Car")
                if not truck and lanes > 1 and rng.random() < 0.15 and frames > 200:
                    to = lane + (1 if lane == 0 else -1 if lane == lanes - 1 else rng.choice([-1, 1]))
                    tr = with_lane_change(tr, first + int(rng.integers(25, frames - 150)), int(to))
                tracks.append(tr)
                hid += 1
            t += headway * rng.uniform(0.7, 1.6) * (lane_speed[lane] / lane_speed[0])
    return tracks


def write_scenario_set(root: str | Path, name: str = "crafted") -> Path:
    """Four recordings of crafted traffic (both directions each) and a scenario config naming them,
    with DRL and predictor splits train [1], validation [2], test [3, 4]; returns the config's path.
    The scenario set of the evaluation tests and the cluster benchmark."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for rec in (1, 2, 3, 4):
        for direction in (1, 2):
            write_scene(root, traffic(seed=10 * rec + direction, minutes=1.0, headway=1.5),
                        recording=rec, direction=direction, stretch=(0.0, 420.0))
    toml = root / f"{name}.toml"
    toml.write_text(
        f'[dataset]\nname = "{name}"\nhighd_dir = "{root}"\nscenario_dir = "{root}"\n'
        "[splits.drl]\ntrain = [1]\nvalidation = [2]\ntest = [3, 4]\n"
        "[splits.predictor]\ntrain = [1]\nvalidation = [2]\ntest = [3, 4]\n"
    )
    return toml
