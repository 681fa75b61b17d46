"""A tiny kinematic traffic model that writes converted scenarios (docs/formats.md).

For the predictor's tests and benchmarks, where no converted data exists yet:
vehicles enter at x = 0 in random lanes at constant speed; each may change lane
at random times with a smooth lateral profile (``lc_duration`` s, the lane
index changing when the centre crosses the line, halfway). Written with
``highd2sumo.scenario_format`` (which labels the rows), plus ``index.json``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from highd2sumo import scenario_format
from highd2sumo.roadframe import RoadTable
from sumo_net import LANE_WIDTH

FRAME_RATE = 25


def write_scene(
    out: Path, table: dict[str, np.ndarray], *, recording: int, direction: int, lanes: int
) -> Path:
    """Write one scenario folder from per-row arrays (frame, id, x, y, speed, vy, lane, length, width,
    optionally accel / class) with ``highd2sumo.scenario_format`` (which labels the rows)."""
    road = RoadTable.from_rows(table, recording=recording, direction=direction, lanes=lanes, frame_rate=FRAME_RATE)
    scenario_format.write_scenario(out, road, converter_version="toytraffic", sources={})
    return Path(out)


def simulate(
    *,
    seconds: float,
    lanes: int = 3,
    seed: int = 0,
    flow: float = 0.6,
    lc_rate: float = 0.06,
    lc_duration: float = 4.0,
    stretch: float = 420.0,
) -> dict[str, np.ndarray]:
    """Per-row arrays of one toy recording. ``flow``: vehicles per second entering; ``lc_rate``: lane
    changes per vehicle and second."""  # fmt: skip
    rng = np.random.default_rng(seed)
    n_frames = int(seconds * FRAME_RATE)
    n_veh = rng.poisson(flow * seconds)
    start = np.sort(rng.integers(1, n_frames, n_veh))
    rows: dict[str, list[np.ndarray]] = {
        k: [] for k in ("frame", "id", "x", "y", "speed", "vy", "lane", "length", "width")
    }
    for vid in range(n_veh):
        lane0 = int(rng.integers(0, lanes))
        speed = float(rng.normal(24 + 4 * lane0, 2.0))
        truck = rng.random() < 0.15
        length, width = (
            (rng.uniform(11, 17), 2.5) if truck else (rng.uniform(3.8, 5.2), rng.uniform(1.7, 2.0))
        )
        dur = int(np.ceil((stretch + length) / speed * FRAME_RATE))
        f = np.arange(start[vid], min(start[vid] + dur, n_frames + 1))
        tt = (f - f[0]) / FRAME_RATE
        x = speed * tt + rng.uniform(0, 2)
        y = np.full(f.size, (lane0 + 0.5) * LANE_WIDTH) + rng.normal(0, 0.05)
        lane_now = lane0
        t_next = rng.exponential(1 / lc_rate)
        while t_next + lc_duration < tt[-1]:
            options = [d for d in (-1, 1) if 0 <= lane_now + d < lanes]
            d = options[rng.integers(len(options))]
            s = np.clip((tt - t_next) / lc_duration, 0, 1)
            y = y + d * LANE_WIDTH * (0.5 - 0.5 * np.cos(np.pi * s))
            lane_now += d
            t_next += lc_duration + rng.exponential(1 / lc_rate)
        vy = np.gradient(y, 1 / FRAME_RATE) if f.size > 1 else np.zeros(f.size)
        lane = np.clip(np.floor(y / LANE_WIDTH), 0, lanes - 1).astype(np.int8)
        for k, v in (("frame", f), ("id", np.full(f.size, vid + 1)), ("x", x), ("y", y), ("speed", np.full(f.size, speed)),
                     ("vy", vy), ("lane", lane), ("length", np.full(f.size, length)), ("width", np.full(f.size, width))):  # fmt: skip
            rows[k].append(v)
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in rows.items()}


def write_dataset(
    root: Path, recordings: list[int], *, seconds: float = 120.0, lanes: int = 3, seed: int = 0, **kw
) -> Path:
    """Toy scenarios ``root/NN-d2`` for each recording, and ``root/index.json``."""
    root = Path(root)
    for r in recordings:
        table = simulate(seconds=seconds, lanes=lanes, seed=seed + r, **kw)
        write_scene(root / scenario_format.scenario_name(r, 2), table, recording=r, direction=2, lanes=lanes)
    scenario_format.write_index(root)
    return root


def write_config(path: Path, scenario_dir: Path, *, train, validation, test, name: str = "toy") -> Path:
    """A scenario config TOML for ``highd2sumo.splits.load_config``."""
    text = (
        f'[dataset]\nname = "{name}"\nhighd_dir = "unused"\nscenario_dir = "{Path(scenario_dir).as_posix()}"\n\n'
        f"[splits.drl]\ntrain = {list(train)}\ntest = {list(test)}\n\n"
        f"[splits.predictor]\ntrain = {list(train)}\nvalidation = {list(validation)}\ntest = {list(test)}\n"
    )
    Path(path).write_text(text)
    return Path(path)
